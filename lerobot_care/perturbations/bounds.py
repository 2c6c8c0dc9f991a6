"""StateBounds: the state upper bounds that state_spike and random_state read, with the paper's fallbacks."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

# Appendix "Perturbation Implementation", State spike: "we use the fallback upper bound 1 for each
# of these components" when the env gives no finite bound.
SPIKE_FALLBACK = 1.0
# Appendix "Perturbation Implementation", Random state: fallback bounds for the 8-dim (LIBERO) state,
# eef position (3), axis-angle (3), gripper (2).
RANDOM_STATE_FALLBACK_8D = (1.0, 1.0, 1.0, math.pi, math.pi, math.pi, 1.0, 1.0)
# Not in the paper: the fallback for a state that is not 8-dim and has no finite bound.
RANDOM_STATE_FALLBACK_OTHER = 1.0

# Meta-World 3.0.0, metaworld/sawyer_xyz_env.py:146-150, SawyerXYZEnv._HAND_SPACE = Box(
# [-0.525, 0.348, -0.0525], [+0.525, 1.025, 0.7]); the observation space (sawyer_observation_space,
# same file, lines 538-576) puts the gripper in [gripper_low, gripper_high] = [-1, +1] (lines 551-552).
# (The per-task hand_low/hand_high in metaworld/envs/*.py are mocap/reset ranges, not observation bounds.)
METAWORLD_HAND_LOW = (-0.525, 0.348, -0.0525)
METAWORLD_HAND_HIGH = (0.525, 1.025, 0.7)
METAWORLD_GRIPPER_HIGH = 1.0

# X-VLA on LIBERO sees a different state from every other policy. LeRobot 0.6.1 gives any XVLAConfig
# the env processor of lerobot/policies/xvla/processor_xvla.py (make_env_pre_post_processors in
# lerobot/envs/factory.py), whose LiberoProcessorStep builds a 20-dim state: the eef position (3), the
# eef rotation as 6D (the first two columns of its rotation matrix), one constant 0, then 10 zeros.
# In X-VLA's ee6d layout (lerobot/policies/xvla/action_hub.py, EE6DActionSpace: 2 x [xyz, rot6d,
# gripper], gripper_idx = (9, 19)) component 9 is the gripper slot, which LeRobot fills with 0 (X-VLA
# gets no gripper reading on LIBERO) and 10-19 are the absent second arm.
XVLA_STATE_DIM = 20
XVLA_POSITION = slice(0, 3)
XVLA_ROTATION_6D = slice(3, 9)
XVLA_GRIPPER = 9
XVLA_SECOND_ARM = slice(10, 20)
# Entries of a rotation matrix lie in [-1, 1]: an exact bound for the 6D rotation, not a fallback.
ROTATION_6D_HIGH = 1.0


# eq=False: the generated __eq__ would compare tensors elementwise and fail on truth-testing;
# identity equality (and hashing) is what a frozen value holding a tensor can honestly offer.
@dataclass(frozen=True, eq=False)
class StateBounds:
    """Upper bounds of a (D,) state vector; non-finite entries mean "unknown" and trigger fallbacks."""

    high: Tensor  # (D,) float64 upper bounds, may contain +-inf or nan
    source: str  # where ``high`` came from, e.g. "env", "metaworld-hand-space", "env-infinite"

    def __post_init__(self) -> None:
        high = torch.as_tensor(self.high, dtype=torch.float64).detach().cpu()
        if high.ndim != 1 or high.numel() == 0:
            raise ValueError(
                f"StateBounds.high must be a non-empty 1-D vector (D,), got shape {tuple(high.shape)}"
            )
        if not isinstance(self.source, str) or not self.source:
            raise ValueError(f"StateBounds.source must be a non-empty string, got {self.source!r}")
        object.__setattr__(self, "high", high.clone())

    @classmethod
    def unknown(cls, dim: int) -> StateBounds:
        """Bounds of a ``dim``-dim state for which the env gives nothing: every perturbation falls back."""
        if not isinstance(dim, int) or isinstance(dim, bool) or dim < 1:
            raise ValueError(f"state dim must be an integer >= 1, got {dim!r}")
        return cls(torch.full((dim,), math.inf, dtype=torch.float64), "unknown")

    @property
    def dim(self) -> int:
        return self.high.numel()

    def spike_values(self, components: slice = slice(0, 3)) -> Tensor:
        """The values state_spike writes to ``components`` (its ``bounds_read``, the first three): their
        upper bounds, non-finite ones -> 1.0."""
        needed = components.stop if components.stop is not None else self.dim
        if self.dim < needed:
            raise ValueError(
                f"state_spike needs a state of at least {needed} components, bounds have D={self.dim}"
            )
        head = self.high[components]
        return torch.where(torch.isfinite(head), head, torch.full_like(head, SPIKE_FALLBACK))

    def abs_bounds(self) -> Tensor:
        """The (D,) magnitudes b_j = |high_j| that random_state uses, non-finite ones -> the fallback."""
        if self.dim == len(RANDOM_STATE_FALLBACK_8D):
            fallback = torch.tensor(RANDOM_STATE_FALLBACK_8D, dtype=torch.float64)
        else:
            fallback = torch.full((self.dim,), RANDOM_STATE_FALLBACK_OTHER, dtype=torch.float64)
        return torch.where(torch.isfinite(self.high), self.high.abs(), fallback)

    def source_used_for(self, perturbation) -> str:
        """"env" / "fallback" / "mixed": where the bounds that ``perturbation`` (an id or a transform)
        writes come from, over the components its class declares in ``bounds_read``.

        "unused" for perturbations that read no bounds. Meant for the results table, so a number
        produced with fallback bounds is never mistaken for one produced with the env's.
        """
        from lerobot_care.perturbations.registry import perturbation_class  # registry imports this module

        components = perturbation_class(perturbation).bounds_read
        if components is None:
            return "unused"
        finite = torch.isfinite(self.high[components])
        if bool(finite.all()):
            return "env"
        if not bool(finite.any()):
            return "fallback"
        return "mixed"


def bounds_from_space(box) -> StateBounds:
    """Bounds from a gymnasium ``Box`` of the state: its ``high`` as is (infinite entries -> fallbacks)."""
    from gymnasium.spaces import Box

    if not isinstance(box, Box):
        raise ValueError(
            f"bounds_from_space expects a gymnasium.spaces.Box, got {type(box).__name__}: {box!r}"
        )
    if len(box.shape) != 1:
        raise ValueError(
            f"bounds_from_space expects a 1-D Box (D,), got shape {box.shape}; "
            "for a vector env pass its single_observation_space"
        )
    return StateBounds(torch.as_tensor(box.high, dtype=torch.float64), "env")


def metaworld_state_bounds() -> StateBounds:
    """Bounds of Meta-World's 4-dim ``agent_pos`` (hand xyz, gripper opening).

    LeRobot 0.6.1's wrapper (lerobot/envs/metaworld.py:131-136, the "pixels_agent_pos" space)
    declares an arbitrary +-1000 for agent_pos; spiking to 1000 would be a different perturbation
    from the paper's, so the true observation-space bounds of Meta-World itself are used instead.
    """
    high = (*METAWORLD_HAND_HIGH, METAWORLD_GRIPPER_HIGH)
    return StateBounds(torch.tensor(high, dtype=torch.float64), "metaworld-hand-space")


def libero_state_bounds(dim: int = 8) -> StateBounds:
    """Bounds of LIBERO's state: its observation boxes are +-inf, so every perturbation uses the fallbacks."""
    if not isinstance(dim, int) or isinstance(dim, bool) or dim < 1:
        raise ValueError(f"state dim must be an integer >= 1, got {dim!r}")
    return StateBounds(torch.full((dim,), math.inf, dtype=torch.float64), "env-infinite")


def xvla_libero_state_bounds() -> StateBounds:
    """Bounds of the 20-dim state that X-VLA's LIBERO env processor builds (layout above).

    This is the space state perturbations act in for X-VLA: they run after the env preprocessor, as
    for every model (paper, Appendix "Perturbation Implementation": after preprocessing, before model
    inference), and X-VLA's preprocessor has already replaced LIBERO's 8-dim state by this one.
    - position (0-2): LIBERO's boxes are +-inf, so the paper's fallback 1 applies, as for the 8-dim state;
    - 6D rotation (3-8): 1, the exact bound of a rotation-matrix entry (the paper's pi is the bound of
      an axis-angle component, which this state does not have);
    - gripper slot (9): +-inf, so the fallback 1. LeRobot writes 0 there, and X-VLA's ee6d action space
      zeroes proprio[..., (9, 19)] before the model, so corrupting it changes nothing X-VLA sees;
    - second arm (10-19): 0. These are constant zeros, not state: random_state draws |x'| from
      [0, 0], so it leaves them 0, and state_spike never reaches them.
    """
    high = torch.full((XVLA_STATE_DIM,), math.inf, dtype=torch.float64)
    high[XVLA_ROTATION_6D] = ROTATION_6D_HIGH
    high[XVLA_SECOND_ARM] = 0.0
    return StateBounds(high, "xvla-libero-layout")
