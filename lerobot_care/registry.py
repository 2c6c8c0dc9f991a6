"""Hooks CARE into LeRobot's policy registry, so stock CLIs and checkpoints pick it up by type name.

LeRobot resolves ``"type": "pi05"`` (config.json, ``--policy.type``) through draccus' choice
registry, and derives the modeling and processor modules from the registered config class. Mapping
each supported name to its CARE subclass therefore makes ``--policy.path=<any pi05 checkpoint>
--policy.care.tau=1.0`` work in lerobot-eval, lerobot-train and lerobot-rollout. With ``care.tau``
unset the subclasses are vanilla LeRobot (see tests/test_parity.py).
"""

from __future__ import annotations

import importlib
import json
from pathlib import Path

from lerobot.configs.policies import PreTrainedConfig

from lerobot_care.care.config import CareConfig
from lerobot_care.care.policy_config import CARE_CONFIG_NAME

# type name -> (vanilla config class path, CARE config class path)
SUPPORTED = {
    "pi0": ("lerobot.policies.pi0.configuration_pi0:PI0Config", "pi0.configuration_care_pi0:CarePI0Config"),
    "pi05": ("lerobot.policies.pi05.configuration_pi05:PI05Config", "pi05.configuration_care_pi05:CarePI05Config"),
    "pi0_fast": (
        "lerobot.policies.pi0_fast.configuration_pi0_fast:PI0FastConfig",
        "pi0_fast.configuration_care_pi0_fast:CarePI0FastConfig",
    ),
    "smolvla": (
        "lerobot.policies.smolvla.configuration_smolvla:SmolVLAConfig",
        "smolvla.configuration_care_smolvla:CareSmolVLAConfig",
    ),
    "xvla": ("lerobot.policies.xvla.configuration_xvla:XVLAConfig", "xvla.configuration_care_xvla:CareXVLAConfig"),
    "act": ("lerobot.policies.act.configuration_act:ACTConfig", "act.configuration_care_act:CareACTConfig"),
    "diffusion": (
        "lerobot.policies.diffusion.configuration_diffusion:DiffusionConfig",
        "diffusion.configuration_care_diffusion:CareDiffusionConfig",
    ),
}

_VANILLA_NAMES: dict[type, str] = {}
_INSTALLED = False


def _load(path: str, package: str | None = None):
    module, name = path.split(":")
    if package:
        module = f"{package}.{module}"
    return getattr(importlib.import_module(module), name)


def care_config_class(policy_type: str) -> type:
    return _load(SUPPORTED[policy_type][1], "lerobot_care.policies")


def install() -> None:
    """Register the CARE subclasses under LeRobot's names (idempotent)."""
    global _INSTALLED
    if _INSTALLED:
        return
    registry = PreTrainedConfig._choice_registry
    for name, (vanilla_path, care_path) in SUPPORTED.items():
        _VANILLA_NAMES[_load(vanilla_path)] = name
        registry[name] = _load(care_path, "lerobot_care.policies")
    _patch_choice_name()
    _patch_from_pretrained()
    _INSTALLED = True


def _patch_choice_name() -> None:
    # A vanilla config instance (e.g. PI05Config built directly) must keep its type name after the
    # registry entry points at the CARE subclass; draccus looks names up by class identity.
    original = PreTrainedConfig.get_choice_name.__func__

    def get_choice_name(cls, subcls):
        if subcls in _VANILLA_NAMES:
            return _VANILLA_NAMES[subcls]
        return original(cls, subcls)

    PreTrainedConfig.get_choice_name = classmethod(get_choice_name)


def _patch_from_pretrained() -> None:
    # Checkpoints keep `care` in the sidecar care_config.json. Its values become CLI overrides placed
    # *before* the user's, so an explicit --policy.care.* flag still wins, and draccus validates both.
    original = PreTrainedConfig.from_pretrained.__func__

    def from_pretrained(cls, pretrained_name_or_path, **kwargs):
        user = list(kwargs.pop("cli_overrides", None) or [])
        check_care_flags(user)
        hub_kwargs = {
            k: kwargs[k] for k in ("revision", "cache_dir", "force_download", "token", "local_files_only") if k in kwargs
        }
        saved = load_saved_care(pretrained_name_or_path, **hub_kwargs)
        saved_args = [f"--care.{k}={v}" for k, v in saved.items()] if saved else []
        return original(cls, pretrained_name_or_path, cli_overrides=saved_args + user, **kwargs)

    PreTrainedConfig.from_pretrained = classmethod(from_pretrained)


def check_care_flags(args: list[str]) -> None:
    """Reject ``--care.<name>`` flags that CareConfig does not have, listing the valid ones."""
    valid = CareConfig.field_names()
    for arg in args:
        if arg.startswith("--care."):
            key = arg[len("--care.") :].split("=", 1)[0]
            if key not in valid:
                raise ValueError(
                    f"unknown CARE option --policy.care.{key} (in {arg!r}); valid options: "
                    + ", ".join(f"--policy.care.{v}" for v in valid)
                )


def load_saved_care(pretrained_name_or_path, **hub_kwargs) -> dict | None:
    """The ``care`` block saved next to a checkpoint's config.json (local dir or Hub repo), if any."""
    path = Path(str(pretrained_name_or_path))
    if path.is_dir():
        sidecar = path / CARE_CONFIG_NAME
        if not sidecar.is_file():
            return None
        with open(sidecar) as f:
            return json.load(f)
    from huggingface_hub import hf_hub_download
    from huggingface_hub.errors import EntryNotFoundError, LocalEntryNotFoundError, RepositoryNotFoundError

    try:
        sidecar = hf_hub_download(repo_id=str(pretrained_name_or_path), filename=CARE_CONFIG_NAME, **hub_kwargs)
    except (EntryNotFoundError, LocalEntryNotFoundError, RepositoryNotFoundError):
        return None  # no sidecar: CARE off unless the CLI turns it on
    with open(sidecar) as f:
        return json.load(f)
