"""The two RobustVLA files saved next to a checkpoint's config.json, and how they are read back.

* ``robustvla_config.json``: the ``robustvla`` block (kept out of config.json, which vanilla LeRobot
  parses strictly). With the plugin, ``PreTrainedConfig.from_pretrained`` turns it into CLI
  overrides placed before the user's, as ``care_config.json`` is.
* ``robustvla_state.json``: the bandit's state at that step, read by the policy when it is built
  from the checkpoint, so that ``lerobot-train --resume=true`` continues the bandit.

Vanilla LeRobot ignores both files.
"""

from __future__ import annotations

import json
from pathlib import Path

ROBUSTVLA_CONFIG_NAME = "robustvla_config.json"
ROBUSTVLA_STATE_NAME = "robustvla_state.json"
HUB_KWARGS = ("revision", "cache_dir", "force_download", "token", "local_files_only")


def read_sidecar(pretrained_name_or_path, filename: str, **hub_kwargs) -> dict | None:
    """The JSON file ``filename`` of a checkpoint (local directory or Hub repo), or None if it has none."""
    path = Path(str(pretrained_name_or_path))
    if path.is_dir():
        sidecar = path / filename
        return json.loads(sidecar.read_text()) if sidecar.is_file() else None
    from huggingface_hub import hf_hub_download
    from huggingface_hub.errors import (
        EntryNotFoundError,
        HFValidationError,
        LocalEntryNotFoundError,
        RepositoryNotFoundError,
    )

    hub_kwargs = {k: v for k, v in hub_kwargs.items() if k in HUB_KWARGS}
    try:
        sidecar = hf_hub_download(repo_id=str(pretrained_name_or_path), filename=filename, **hub_kwargs)
    except (EntryNotFoundError, LocalEntryNotFoundError, RepositoryNotFoundError, HFValidationError):
        return None
    return json.loads(Path(sidecar).read_text())


def write_sidecar(save_directory, filename: str, content: dict | None) -> None:
    """Write ``content`` as ``filename``, or remove a stale file when ``content`` is None."""
    path = Path(save_directory) / filename
    if content is None:
        path.unlink(missing_ok=True)
        return
    with open(path, "w") as f:
        json.dump(content, f, indent=4)
