"""RobustVLAPolicyMixin: a LeRobot policy whose training ``forward`` is RobustVLA's objective.

``forward`` is the seam: lerobot-train's ``update_policy`` calls ``policy.forward(batch)`` once per
update and owns everything else (optimizer, scheduler, accelerate, checkpointing, resume, logging).
The mixin overrides only ``__init__`` and ``forward``. With ``config.robustvla.enabled`` false, or in
eval mode, or under ``no_grad`` (lerobot-train's held-out eval loss), ``forward`` is LeRobot's own.
"""

from __future__ import annotations

import logging
from typing import Any

import torch
from torch import Tensor

from .objective import RobustVLAObjective
from .pixels import ChannelAffine
from .policy_config import OBJECTIVE_ATTR
from .sidecar import ROBUSTVLA_STATE_NAME, read_sidecar

logger = logging.getLogger(__name__)


class RobustVLAPolicyMixin:
    """Put first in the bases of a LeRobot policy subclass: ``class X(RobustVLAPolicyMixin, ..., ACTPolicy)``.

    Per-model adapters override ``_robustvla_before_normalizer`` when the policy preprocessor maps
    the raw frames before its normalizer step (X-VLA's ImageNet step).
    """

    def __init__(self, config, *args, **kwargs) -> None:
        super().__init__(config, *args, **kwargs)
        self.robustvla_objective: RobustVLAObjective | None = None
        settings = getattr(config, "robustvla", None)
        if settings is None or not settings.enabled:
            return
        # lerobot-train's make_policy passes the dataset stats, which its preprocessor also uses.
        stats = kwargs.get("dataset_stats")
        cameras = [k for k in config.image_features if ".empty_camera_" not in k]
        objective = RobustVLAObjective(
            settings,
            cameras,
            normalization_mapping=config.normalization_mapping,
            stats=stats,
            before_normalizer=self._robustvla_before_normalizer(),
        )
        source = getattr(config, "pretrained_path", None)
        saved = read_sidecar(source, ROBUSTVLA_STATE_NAME) if source else None
        if saved is not None:
            objective.load_state_dict(saved)
            logger.info("RobustVLA: bandit state restored from %s (%d updates)", source, objective.bandit.updates)
        self.robustvla_objective = objective
        setattr(config, OBJECTIVE_ATTR, objective)  # saved with the config, see policy_config.py

    def _robustvla_before_normalizer(self) -> ChannelAffine | None:
        """The per-channel map the preprocessor applies to raw frames before its normalizer."""
        return None

    def forward(self, batch: dict[str, Any], *args, **kwargs) -> tuple[Tensor, dict | None]:
        objective = self.robustvla_objective
        if objective is None or not self.training or not torch.is_grad_enabled():
            return super().forward(batch, *args, **kwargs)
        native = super().forward
        return objective(lambda b: native(b, *args, **kwargs), batch)
