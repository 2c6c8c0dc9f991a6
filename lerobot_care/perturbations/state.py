"""State perturbations (zero_fill, state_spike, random_state) on ``observation.state``, as seeded transforms.

Each transform returns a new observation dict whose ``observation.state`` is a new tensor of the same
shape, dtype and device; every other entry is shared by reference, never modified (as LeRobot's
processor steps copy an observation). Values follow the paper's Appendix "Perturbation Implementation".
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import Tensor

from lerobot_care.perturbations.base import Transform
from lerobot_care.perturbations.bounds import StateBounds

STATE_KEY = "observation.state"  # lerobot.utils.constants.OBS_STATE


def state_of(perturbation_id: str, obs: dict) -> Tensor:
    """The ``observation.state`` tensor (..., D); a missing state is an error, never a silent no-op."""
    if not isinstance(obs, dict):
        raise ValueError(f"{perturbation_id!r} expects an observation dict, got {type(obs).__name__}")
    if STATE_KEY not in obs:
        raise ValueError(
            f"perturbation {perturbation_id!r} corrupts the state modality, but the observation has no "
            f"{STATE_KEY!r}; its keys are {sorted(obs)}"
        )
    state = obs[STATE_KEY]
    if not isinstance(state, Tensor) or not state.dtype.is_floating_point or state.ndim < 1:
        raise ValueError(
            f"{perturbation_id!r}: {STATE_KEY!r} must be a float tensor (B, D), got "
            f"{type(state).__name__} {getattr(state, 'dtype', '')} {tuple(getattr(state, 'shape', ()))}"
        )
    return state


def resolve_bounds(perturbation_id: str, bounds: StateBounds | None, dim: int) -> StateBounds:
    """``bounds`` checked against the state dim D; None means the env gave none (all fallbacks)."""
    if bounds is None:
        return StateBounds.unknown(dim)
    if not isinstance(bounds, StateBounds):
        raise ValueError(f"{perturbation_id!r}: bounds must be a StateBounds or None, got {bounds!r}")
    if bounds.dim != dim:
        raise ValueError(
            f"{perturbation_id!r}: bounds (source {bounds.source!r}) have D={bounds.dim}, "
            f"but observation.state has D={dim}"
        )
    return bounds


@dataclass(frozen=True)
class ZeroFill(Transform):
    """Every state component becomes 0 (Appendix, "Zero fill")."""

    id: ClassVar[str] = "zero_fill"
    modalities: ClassVar[frozenset[str]] = frozenset({"state"})

    def _apply(self, obs: dict, generator: torch.Generator, bounds: StateBounds | None, clean: dict | None) -> dict:
        state = state_of(self.id, obs)
        return {**obs, STATE_KEY: torch.zeros_like(state)}


@dataclass(frozen=True)
class StateSpike(Transform):
    """The first three components (end-effector position) become their upper bounds (Appendix, "State spike").

    Non-finite bounds (or ``bounds=None``) fall back to 1.0; ``StateBounds.source_used_for`` says which.
    """

    id: ClassVar[str] = "state_spike"
    modalities: ClassVar[frozenset[str]] = frozenset({"state"})
    bounds_read: ClassVar[slice | None] = slice(0, 3)  # the end-effector position

    def _apply(self, obs: dict, generator: torch.Generator, bounds: StateBounds | None, clean: dict | None) -> dict:
        state = state_of(self.id, obs)
        values = resolve_bounds(self.id, bounds, state.shape[-1]).spike_values(self.bounds_read)
        out = state.clone()
        out[..., self.bounds_read] = values.to(dtype=state.dtype, device=state.device)
        return {**obs, STATE_KEY: out}


@dataclass(frozen=True)
class RandomState(Transform):
    """Component j becomes s * m, s uniform on {-1, +1}, m ~ U[b_j, 2 b_j] (Appendix, "Random state").

    b_j = |high_j|; non-finite bounds fall back to (1, 1, 1, pi, pi, pi, 1, 1) for an 8-dim state and
    to 1.0 otherwise. Draws are independent per row and per component; the magnitudes are drawn first
    (one ``torch.rand`` of the state's shape), then the signs (one ``torch.randint``).
    """

    id: ClassVar[str] = "random_state"
    modalities: ClassVar[frozenset[str]] = frozenset({"state"})
    bounds_read: ClassVar[slice | None] = slice(None)  # every component

    def _apply(self, obs: dict, generator: torch.Generator, bounds: StateBounds | None, clean: dict | None) -> dict:
        state = state_of(self.id, obs)
        b = resolve_bounds(self.id, bounds, state.shape[-1]).abs_bounds().to(generator.device)
        u = torch.rand(state.shape, generator=generator, dtype=torch.float64, device=generator.device)
        sign = torch.randint(0, 2, state.shape, generator=generator, device=generator.device) * 2 - 1
        values = sign * (b + u * b)  # u in [0, 1) -> magnitude in [b, 2b)
        return {**obs, STATE_KEY: values.to(dtype=state.dtype, device=state.device)}
