"""PixelCodec: maps the camera tensors a policy's ``forward`` receives back to raw [0, 1] pixels and on.

LeRobot's training loop hands ``forward`` the *preprocessed* batch. Every step of the supported
preprocessors that touches a camera is a per-channel affine map of the raw [0, 1] frame:

* the ``NormalizerProcessorStep`` with the policy's ``normalization_mapping["VISUAL"]`` and the
  dataset stats (ACT and Diffusion: MEAN_STD; lerobot-train's ``use_imagenet_stats`` default puts
  ImageNet's mean/std there; pi0, pi0.5, pi0-FAST, SmolVLA and X-VLA: IDENTITY);
* X-VLA's ``XVLAImageNetNormalizeProcessorStep`` before it.

So each camera key gets one ``ChannelAffine`` (model = raw * scale + shift), built with the same
formulas and the same ``eps`` as ``lerobot.processor.normalize_processor``, and inverted exactly.
As in that step, a camera whose stats are missing is passed through unnormalized.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import torch
from lerobot.configs.types import NormalizationMode
from torch import Tensor

logger = logging.getLogger(__name__)

NORMALIZER_EPS = 1e-8  # NormalizerProcessorStep's default eps, used by every LeRobot factory


def _stat(stats: dict, name: str, key: str) -> Tensor:
    if name not in stats:
        raise ValueError(
            f"RobustVLA needs the {name!r} stat of camera {key!r} to un-normalize it; it has {sorted(stats)}"
        )
    value = stats[name]
    value = value.detach().cpu() if isinstance(value, Tensor) else torch.as_tensor(np.asarray(value))
    return value.to(torch.float64).reshape(-1, 1, 1)


@dataclass(frozen=True)
class ChannelAffine:
    """y = x * scale + shift, with per-channel (C, 1, 1) float64 scale and shift."""

    scale: Tensor
    shift: Tensor

    @staticmethod
    def identity() -> "ChannelAffine":
        return ChannelAffine(torch.ones(1, 1, 1, dtype=torch.float64), torch.zeros(1, 1, 1, dtype=torch.float64))

    @staticmethod
    def standardize(mean, std) -> "ChannelAffine":
        """(x - mean) / std."""
        mean = torch.as_tensor(np.asarray(mean), dtype=torch.float64).reshape(-1, 1, 1)
        std = torch.as_tensor(np.asarray(std), dtype=torch.float64).reshape(-1, 1, 1)
        return ChannelAffine(1 / std, -mean / std)

    def then(self, other: "ChannelAffine") -> "ChannelAffine":
        """The map x -> other(self(x))."""
        return ChannelAffine(self.scale * other.scale, self.shift * other.scale + other.shift)

    def apply(self, x: Tensor) -> Tensor:
        return x * self.scale.to(x.device, x.dtype) + self.shift.to(x.device, x.dtype)

    def invert(self, y: Tensor) -> Tensor:
        return (y - self.shift.to(y.device, y.dtype)) / self.scale.to(y.device, y.dtype)


def normalizer_affine(mode: NormalizationMode, stats: dict, key: str, eps: float = NORMALIZER_EPS) -> ChannelAffine:
    """The affine map of ``NormalizerProcessorStep._apply_transform`` for one camera."""
    if mode is NormalizationMode.IDENTITY:
        return ChannelAffine.identity()
    if mode is NormalizationMode.MEAN_STD:
        mean, std = _stat(stats, "mean", key), _stat(stats, "std", key)
        return ChannelAffine(1 / (std + eps), -mean / (std + eps))
    lo_hi = {
        NormalizationMode.MIN_MAX: ("min", "max"),
        NormalizationMode.QUANTILES: ("q01", "q99"),
        NormalizationMode.QUANTILE10: ("q10", "q90"),
    }
    if mode not in lo_hi:
        raise ValueError(f"RobustVLA cannot un-normalize camera {key!r} under normalization mode {mode!r}")
    lo, hi = (_stat(stats, n, key) for n in lo_hi[mode])
    denom = hi - lo
    denom = torch.where(denom == 0, torch.full_like(denom, eps), denom)
    return ChannelAffine(2 / denom, -2 * lo / denom - 1)  # 2 (x - lo) / denom - 1


class PixelCodec:
    """Per-camera raw [0, 1] <-> model-input maps."""

    def __init__(self, affines: dict[str, ChannelAffine]) -> None:
        self.affines = dict(affines)

    @classmethod
    def for_policy(
        cls,
        camera_keys: list[str],
        normalization_mapping: dict,
        stats: dict | None,
        before_normalizer: ChannelAffine | None = None,
    ) -> "PixelCodec":
        mode = normalization_mapping.get("VISUAL", NormalizationMode.IDENTITY)
        mode = NormalizationMode(mode)
        pre = before_normalizer or ChannelAffine.identity()
        affines = {}
        for key in camera_keys:
            if mode is NormalizationMode.IDENTITY:
                norm = ChannelAffine.identity()
            elif stats is None:
                raise ValueError(
                    f"RobustVLA perturbs raw pixels, but the policy normalizes its cameras ({mode.value}) and "
                    "was built without dataset stats; build it with dataset_stats=... (lerobot-train does, "
                    "through make_policy(ds_meta=...))"
                )
            elif key not in stats:
                logger.warning("no stats for camera %r: LeRobot's normalizer passes it through, so does RobustVLA", key)
                norm = ChannelAffine.identity()
            else:
                norm = normalizer_affine(mode, stats[key], key)
            affines[key] = pre.then(norm)
        return cls(affines)

    def to_raw(self, key: str, z: Tensor) -> Tensor:
        return self.affines[key].invert(z).clamp(0, 1)

    def to_model(self, key: str, x: Tensor) -> Tensor:
        return self.affines[key].apply(x)
