"""CareConfig: the validated hyperparameters of CARE, nested in a policy config as ``care``.

Draccus turns every field into a flag: ``--policy.care.tau=1.0``, ``--policy.care.gamma=0.9`` …
CARE is on exactly when ``tau`` is set; with ``tau`` unset the policy is vanilla LeRobot.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, fields

logger = logging.getLogger(__name__)

# Paper defaults (Appendix "Proposed Method Implementation").
DEFAULT_GAMMA = 0.85
DEFAULT_CAP = 15
DEFAULT_INIT_LENGTH = 1
DEFAULT_EPS = 1e-6
# tau per model in the paper's LIBERO experiments; Meta-World uses 1.5 for every model.
PAPER_TAU = {"pi0": 1.5, "pi0_fast": 1.5, "smolvla": 1.5, "pi05": 1.0, "xvla": 1.0}


def _is_number(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


@dataclass
class CareConfig:
    """Hyperparameters of the CARE execution-length rule (Algorithm 1)."""

    tau: float | None = None  # threshold on the discounted cumulative discrepancy; None = CARE off
    gamma: float = DEFAULT_GAMMA  # discount factor, paper: 0.85
    max_length: int = DEFAULT_CAP  # cap on H; the rule uses H_max = min(max_length, K // 2), paper: 15
    init_length: int = DEFAULT_INIT_LENGTH  # H_init, executed on the cold start, paper: 1
    eps: float = DEFAULT_EPS  # denominator constant of r_i ("a small constant" in the paper)

    def __post_init__(self) -> None:
        if self.tau is not None and (not _is_number(self.tau) or not math.isfinite(self.tau) or self.tau <= 0):
            raise ValueError(f"care.tau must be a finite number > 0, got {self.tau!r}")
        if not _is_number(self.gamma) or not (0 < self.gamma <= 1):
            raise ValueError(f"care.gamma must lie in (0, 1], got {self.gamma!r}")
        if not isinstance(self.max_length, int) or isinstance(self.max_length, bool) or self.max_length < 1:
            raise ValueError(f"care.max_length (the cap on H) must be an integer >= 1, got {self.max_length!r}")
        if not isinstance(self.init_length, int) or isinstance(self.init_length, bool) or self.init_length < 1:
            raise ValueError(f"care.init_length must be an integer >= 1, got {self.init_length!r}")
        if self.init_length > self.max_length:
            raise ValueError(
                f"care.init_length must lie in [1, care.max_length={self.max_length}], got {self.init_length!r}"
            )
        if not _is_number(self.eps) or not math.isfinite(self.eps) or self.eps <= 0:
            raise ValueError(f"care.eps must be a finite number > 0, got {self.eps!r}")
        if self.tau is None:
            changed = [f.name for f in fields(self) if f.name != "tau" and getattr(self, f.name) != f.default]
            if changed:
                raise ValueError(
                    f"care.{changed[0]}={getattr(self, changed[0])!r} was set but care.tau is not; CARE is "
                    "enabled by --policy.care.tau (paper: 1.5 for pi0/pi0_fast/smolvla, 1.0 for pi05/xvla)"
                )

    @property
    def enabled(self) -> bool:
        return self.tau is not None

    def horizon_cap(self, chunk_length: int, *, where: str = "policy") -> int:
        """H_max = min(max_length, K // 2) (Section "Formulation"), validating init_length against it.

        A cap above K // 2 is clipped with a logged warning rather than rejected, so the paper's default
        cap of 15 works on any chunk length; init_length above the clipped cap is an error.
        """
        half = chunk_length // 2
        if half < 1:
            raise ValueError(f"CARE needs a chunk of at least 2 actions; {where} returns {chunk_length}")
        h_max = min(self.max_length, half)
        if self.max_length > half:
            logger.warning(
                "care.max_length=%d exceeds floor(K/2)=%d for %s (K=%d); using H_max=%d",
                self.max_length, half, where, chunk_length, h_max,
            )
        if self.init_length > h_max:
            raise ValueError(
                f"care.init_length must lie in [1, H_max={h_max}] (H_max = min(care.max_length, K // 2), "
                f"K={chunk_length} for {where}), got {self.init_length!r}"
            )
        return h_max

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @staticmethod
    def field_names() -> list[str]:
        return [f.name for f in fields(CareConfig)]
