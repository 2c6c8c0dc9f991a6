"""Reads ``robustvla_config.json`` back through ``PreTrainedConfig.from_pretrained``.

The hook wraps whatever ``from_pretrained`` is installed when it runs (vanilla, or CARE's own hook
from ``lerobot_care.registry``); the order does not matter, because each hook only places its saved
values before the CLI overrides it receives, so the user's ``--policy.robustvla.*`` flags win and
draccus validates everything.
"""

from __future__ import annotations

import json

from lerobot.configs.policies import PreTrainedConfig

from lerobot_care.care.config import ConfigError

from .config import RobustVLAConfig
from .sidecar import HUB_KWARGS, ROBUSTVLA_CONFIG_NAME, read_sidecar

_INSTALLED = False


def _flag_value(value) -> str:
    # PreTrainedConfig.from_pretrained parses overrides under draccus.config_type("json"), and the
    # plain parser reads YAML; JSON literals (true, 0.03, ["blur", "none"]) are valid in both.
    return json.dumps(value)


def saved_overrides(pretrained_name_or_path, **hub_kwargs) -> list[str]:
    """The saved ``robustvla`` block of a checkpoint as ``--robustvla.<field>=<value>`` overrides."""
    saved = read_sidecar(pretrained_name_or_path, ROBUSTVLA_CONFIG_NAME, **hub_kwargs) or {}
    return [f"--robustvla.{k}={_flag_value(v)}" for k, v in saved.items()]


def check_flags(args: list[str]) -> None:
    """Reject ``--robustvla.<name>`` flags that RobustVLAConfig does not have, listing the valid ones."""
    valid = RobustVLAConfig.field_names()
    for arg in args:
        if arg.startswith("--robustvla."):
            key = arg[len("--robustvla.") :].split("=", 1)[0]
            if key not in valid:
                raise ConfigError(
                    f"unknown RobustVLA option --policy.robustvla.{key} (in {arg!r}); valid options: "
                    + ", ".join(f"--policy.robustvla.{v}" for v in valid)
                )


def install() -> None:
    """Patch ``PreTrainedConfig.from_pretrained`` once per process (idempotent)."""
    global _INSTALLED
    if _INSTALLED:
        return
    original = PreTrainedConfig.from_pretrained.__func__

    def from_pretrained(cls, pretrained_name_or_path, **kwargs):
        user = list(kwargs.pop("cli_overrides", None) or [])
        check_flags(user)
        hub_kwargs = {k: kwargs[k] for k in HUB_KWARGS if k in kwargs}
        saved = saved_overrides(pretrained_name_or_path, **hub_kwargs)
        return original(cls, pretrained_name_or_path, cli_overrides=saved + user, **kwargs)

    PreTrainedConfig.from_pretrained = classmethod(from_pretrained)
    _INSTALLED = True
