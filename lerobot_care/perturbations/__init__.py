"""The paper's eight one-step observation perturbations, as pure transforms seeded by an explicit generator.

``get(id, **params)`` builds one; calling it as ``p(obs, generator=g, bounds=..., clean=...)`` returns a
corrupted copy of a LeRobot observation dict. *What* to corrupt lives here; *when* is the schedule's job.
"""

from lerobot_care.perturbations.bounds import (
    StateBounds,
    bounds_from_space,
    libero_state_bounds,
    metaworld_state_bounds,
    xvla_libero_state_bounds,
)
from lerobot_care.perturbations.image import (
    IMAGENET_NORMALIZATION,
    Blackout,
    MotionBlur,
    Overexposure,
    PacketLayout,
    PacketLoss,
    apply_packet_layout,
    line_kernel,
    sample_angles,
    sample_packet_layout,
)
from lerobot_care.perturbations.registry import (
    DataLoss,
    Perturbation,
    available,
    get,
    ids_with,
    perturbation_class,
)
from lerobot_care.perturbations.state import RandomState, StateSpike, ZeroFill

__all__ = [
    "IMAGENET_NORMALIZATION",
    "Blackout",
    "DataLoss",
    "MotionBlur",
    "Overexposure",
    "PacketLayout",
    "PacketLoss",
    "Perturbation",
    "RandomState",
    "StateBounds",
    "StateSpike",
    "ZeroFill",
    "apply_packet_layout",
    "available",
    "bounds_from_space",
    "get",
    "ids_with",
    "libero_state_bounds",
    "line_kernel",
    "metaworld_state_bounds",
    "perturbation_class",
    "sample_angles",
    "sample_packet_layout",
    "xvla_libero_state_bounds",
]
