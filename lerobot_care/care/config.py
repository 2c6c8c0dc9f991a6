"""CareConfig: the validated hyperparameters of CARE, nested in a policy config as ``care``.

Draccus turns every field into a flag: ``--policy.care.tau=1.0``, ``--policy.care.gamma=0.9`` …
CARE is on exactly when ``tau`` is set; with ``tau`` unset the policy is vanilla LeRobot.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, fields
from typing import ClassVar

logger = logging.getLogger(__name__)

# Paper defaults (Appendix "Proposed Method Implementation").
DEFAULT_GAMMA = 0.85
DEFAULT_CAP = 15
DEFAULT_INIT_LENGTH = 1
DEFAULT_EPS = 1e-6
# tau per model in the paper's LIBERO experiments; Meta-World uses 1.5 for every model.
PAPER_TAU = {"pi0": 1.5, "pi0_fast": 1.5, "smolvla": 1.5, "pi05": 1.0, "xvla": 1.0}


class ConfigError(ValueError):
    """A bad configuration value. The message names the field and the value (``care.tau must be a
    finite number > 0, got -1.0``) and stands on its own, so the CLIs print it as one line and exit 2
    (``lerobot_care.registry.exit_on_config_error``). A ``ValueError``, so API callers catch it as one."""


def config_error_message(exc: BaseException) -> str | None:
    """The one-line message for ``exc`` when it comes from a bad config value, else None.

    Draccus wraps a failing ``__post_init__`` in ``ParsingError("Couldn't instantiate class ...")``
    and puts the real error in the chain. The first ``ConfigError`` in the chain wins. Otherwise the
    innermost draccus error speaks for itself: a ``DecodingError`` (a value it cannot decode, e.g.
    ``--policy.care.tau=abc``) carries the field's path, and a ``ParsingError`` that has no cause is
    draccus' own complaint about the input. Anything else is not a config error.
    """
    from draccus.utils import DecodingError, ParsingError

    seen: set[int] = set()
    innermost = None
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, ConfigError):
            return str(e)
        if isinstance(e, ParsingError):
            innermost = e
        e = e.__cause__ or e.__context__
    if isinstance(innermost, DecodingError):
        text = _one_line(innermost.message)
        path = ".".join(str(k) for k in innermost.key_path)
        return f"{path}: {text}" if path else text
    if innermost is not None and innermost.__cause__ is None and innermost.__context__ is None:
        return _one_line(str(innermost))
    return None


def _one_line(text: str) -> str:
    return " ".join(line.strip() for line in str(text).splitlines() if line.strip())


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

    # What each field must be: the one source of the messages for bad values, whether draccus could
    # decode them (``__post_init__``) or not (``decoding_message``, e.g. --policy.care.tau=abc).
    REQUIREMENTS: ClassVar[dict[str, str]] = {
        "tau": "must be a finite number > 0",
        "gamma": "must lie in (0, 1]",
        "max_length": "(the cap on H) must be an integer >= 1",
        "init_length": "must be an integer >= 1",
        "eps": "must be a finite number > 0",
    }

    @classmethod
    def bad_value(cls, name: str, value: object) -> ConfigError:
        return ConfigError(f"care.{name} {cls.REQUIREMENTS[name]}, got {value!r}")

    def __post_init__(self) -> None:
        if self.tau is not None and (not _is_number(self.tau) or not math.isfinite(self.tau) or self.tau <= 0):
            raise self.bad_value("tau", self.tau)
        if not _is_number(self.gamma) or not (0 < self.gamma <= 1):
            raise self.bad_value("gamma", self.gamma)
        if not isinstance(self.max_length, int) or isinstance(self.max_length, bool) or self.max_length < 1:
            raise self.bad_value("max_length", self.max_length)
        if not isinstance(self.init_length, int) or isinstance(self.init_length, bool) or self.init_length < 1:
            raise self.bad_value("init_length", self.init_length)
        if self.init_length > self.max_length:
            raise ConfigError(
                f"care.init_length must lie in [1, care.max_length={self.max_length}], got {self.init_length!r}"
            )
        if not _is_number(self.eps) or not math.isfinite(self.eps) or self.eps <= 0:
            raise self.bad_value("eps", self.eps)
        if self.tau is None:
            changed = [f.name for f in fields(self) if f.name != "tau" and getattr(self, f.name) != f.default]
            if changed:
                raise ConfigError(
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
            raise ConfigError(f"CARE needs a chunk of at least 2 actions; {where} returns {chunk_length}")
        h_max = min(self.max_length, half)
        if self.max_length > half:
            logger.warning(
                "care.max_length=%d exceeds floor(K/2)=%d for %s (K=%d); using H_max=%d",
                self.max_length, half, where, chunk_length, h_max,
            )
        if self.init_length > h_max:
            raise ConfigError(
                f"care.init_length must lie in [1, H_max={h_max}] (H_max = min(care.max_length, K // 2), "
                f"K={chunk_length} for {where}), got {self.init_length!r}"
            )
        return h_max

    @classmethod
    def decoding_message(cls, exc: BaseException, args: list[str]) -> str | None:
        """For a care value draccus could not decode at all (``tau=abc``), the field's own message,
        ``care.tau must be a finite number > 0, got 'abc'``, with the raw value taken from the last
        ``--care.<field>=`` (or ``--<field>=``) flag in ``args``; None for any other error."""
        from draccus.utils import DecodingError

        e, seen, path = exc, set(), None
        while e is not None and id(e) not in seen:
            seen.add(id(e))
            if isinstance(e, DecodingError) and e.key_path:
                path = tuple(str(k) for k in e.key_path)
            e = e.__cause__ or e.__context__
        if path is None or path[-1] not in cls.REQUIREMENTS or (len(path) > 1 and path[-2] != "care"):
            return None
        name = path[-1]
        flags = (f"--care.{name}", f"--{name}")
        raw = [a.split("=", 1)[1] for a in args if "=" in a and a.split("=", 1)[0] in flags]
        if not raw:
            return None
        return str(cls.bad_value(name, raw[-1]))

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @staticmethod
    def field_names() -> list[str]:
        return [f.name for f in fields(CareConfig)]
