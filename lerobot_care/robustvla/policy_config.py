"""RobustVLAConfigMixin: keeps the ``robustvla`` block out of config.json and in its sidecars.

It chains with CARE's ``CarePolicyConfigMixin._save_pretrained`` (put it before that mixin in the
bases): that one writes config.json and care_config.json; this one then takes ``robustvla`` back out
of config.json, so the file stays exactly what vanilla LeRobot writes, and saves the block to
``robustvla_config.json`` and the bandit of the policy built from this config to
``robustvla_state.json``. Both are removed when RobustVLA is off. lerobot-train saves the policy
config on both of its paths (``policy.save_pretrained`` and, under PEFT,
``policy.config.save_pretrained``), so the bandit state is saved with every checkpoint.
"""

from __future__ import annotations

import json
from pathlib import Path

from huggingface_hub.constants import CONFIG_NAME

from .sidecar import ROBUSTVLA_CONFIG_NAME, ROBUSTVLA_STATE_NAME, write_sidecar

# Attribute, outside the dataclass fields, through which a policy lends its objective to its config.
OBJECTIVE_ATTR = "_robustvla_objective"


class RobustVLAConfigMixin:
    """Put first in the bases of a ``@dataclass`` LeRobot policy config that declares
    ``robustvla: RobustVLAConfig = field(default_factory=RobustVLAConfig)``."""

    def _save_pretrained(self, save_directory: Path) -> None:
        super()._save_pretrained(save_directory)
        config_file = Path(save_directory) / CONFIG_NAME
        encoded = json.loads(config_file.read_text())
        block = encoded.pop("robustvla", None)
        with open(config_file, "w") as f:
            json.dump(encoded, f, indent=4)
        enabled = self.robustvla.enabled
        write_sidecar(save_directory, ROBUSTVLA_CONFIG_NAME, block if enabled else None)
        objective = getattr(self, OBJECTIVE_ATTR, None)
        if not enabled:
            write_sidecar(save_directory, ROBUSTVLA_STATE_NAME, None)
        elif objective is not None:  # a config saved on its own leaves an existing state file alone
            write_sidecar(save_directory, ROBUSTVLA_STATE_NAME, objective.state_dict())
