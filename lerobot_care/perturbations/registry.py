"""Perturbations by name: the Perturbation protocol, the composite data_loss, ``get`` / ``available``, and
the per-class facts (``modalities``, ``bounds_read``, ``needs_clean``) looked up by id."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import ClassVar

import torch

from lerobot_care.care.config import ConfigError
from lerobot_care.perturbations.base import Transform
from lerobot_care.perturbations.bounds import StateBounds
from lerobot_care.perturbations.image import (
    Blackout,
    MotionBlur,
    Normalization,
    Overexposure,
    PacketLoss,
    _check_normalization,
    image_keys,
)
from lerobot_care.perturbations.state import RandomState, StateSpike, ZeroFill, state_of

# A one-step observation corruption: pure, seeded only by ``generator``, returning a new dict.
Perturbation = Transform


@dataclass(frozen=True)
class DataLoss(Transform):
    """Blackout and zero_fill at once: every image and state value becomes 0 (Appendix, "Data loss")."""

    id: ClassVar[str] = "data_loss"
    modalities: ClassVar[frozenset[str]] = frozenset({"image", "state"})
    image_normalization: Normalization | None = None  # passed to the blackout

    def __post_init__(self) -> None:
        object.__setattr__(self, "image_normalization", _check_normalization(self.image_normalization))

    def _apply(self, obs: dict, generator: torch.Generator, bounds: StateBounds | None, clean: dict | None) -> dict:
        # Check both modalities up front, so the error names data_loss rather than a part of it.
        image_keys(self.id, obs)
        state_of(self.id, obs)
        blacked = Blackout(self.image_normalization)(obs, generator=generator)
        return ZeroFill()(blacked, generator=generator)


_REGISTRY: dict[str, type] = {
    cls.id: cls
    for cls in (Blackout, Overexposure, MotionBlur, PacketLoss, ZeroFill, StateSpike, RandomState, DataLoss)
}


def available() -> list[str]:
    """The perturbation ids, in the paper's order (four image, three state, one combined)."""
    return list(_REGISTRY)


def perturbation_class(perturbation) -> type[Transform]:
    """The class of ``perturbation`` (an id, a transform or a transform class), whose class variables
    hold its facts, without building it."""
    if isinstance(perturbation, type) and issubclass(perturbation, Transform):
        return perturbation
    if isinstance(perturbation, Transform):
        return type(perturbation)
    if not isinstance(perturbation, str) or perturbation not in _REGISTRY:
        raise ConfigError(f"unknown perturbation id {perturbation!r}; valid ids: {available()}")
    return _REGISTRY[perturbation]


def ids_with(modality: str) -> list[str]:
    """The ids of the perturbations that corrupt ``modality`` ("image" or "state"), in the paper's order;
    data_loss is in both."""
    if modality not in ("image", "state"):
        raise ValueError(f"modality must be 'image' or 'state', got {modality!r}")
    return [pid for pid, cls in _REGISTRY.items() if modality in cls.modalities]


def get(id: str, **params) -> Perturbation:  # noqa: A002 - "id" is the perturbation's name in every config
    """The perturbation ``id`` built with ``params`` (e.g. ``get("overexposure", alpha=0.5)``)."""
    if not isinstance(id, str):
        raise ConfigError(f"unknown perturbation id {id!r}; valid ids: {available()}")
    cls = perturbation_class(id)
    valid = [f.name for f in fields(cls)]
    unknown = sorted(set(params) - set(valid))
    if unknown:
        raise ValueError(f"perturbation {id!r} has no parameter(s) {unknown}; its parameters are {valid}")
    return cls(**params)
