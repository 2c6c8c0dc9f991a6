"""When a perturbation fires: per-env armed step t and duration d, resolved against inference calls.

A perturbation armed at env step t with duration d corrupts the observations that the policy
consumes at inference calls from s on, where s is the first inference step >= t. With d = 1 exactly
one inference is corrupted, whatever the execution rule (fixed H, CARE, a baseline). Each env of a
vectorized batch has its own t, so one batched rollout covers many intervention steps.

How d counts (``duration_unit``):

* ``env_steps`` (default): every inference call during env steps [s, s + d) is corrupted. This is
  the paper's multi-step protocol (Appendix "Robustness to multi-step perturbations": perturbations
  "that last for 5 and 10 consecutive steps"). Its steps are env (control) steps, as everywhere in
  the paper (intervention steps, "a maximum of 300 environment steps"), and its explanation needs
  that reading: "observations remain corrupted at the next inference step even if CARE selects a
  short execution length" holds only if the corruption covers a stretch of *time* that re-planning
  sooner cannot leave. Counted in env steps, the corrupted window is a property of the sensor and the
  same for every method; a fixed H = 15 still sees one corrupted inference at d = 5, and CARE at
  H = 1 sees five.
* ``inferences``: the next d inference calls from s on are corrupted, however far apart they are (an
  ablation: the exposure then depends on the method, e.g. d = 5 spans 75 env steps at H = 15).

With d = 1 both units corrupt the same single inference.
"""


from dataclasses import dataclass, field, fields
from typing import ClassVar

import torch
from torch import Tensor

from lerobot_care.care.config import ConfigError
from lerobot_care.perturbations.bounds import StateBounds
from lerobot_care.perturbations.registry import Perturbation, available, get

DURATION_UNITS = ("env_steps", "inferences")  # what a duration d counts; see the module docstring


def check_duration_unit(value: object, name: str = "duration_unit") -> None:
    """Raise ``ConfigError`` naming ``name`` and ``value`` unless it is one of ``DURATION_UNITS``."""
    if value not in DURATION_UNITS:
        raise ConfigError(f"{name} must be one of {', '.join(DURATION_UNITS)}, got {value!r}")


@dataclass
class PerturbationConfig:
    """``--perturbation.type=data_loss --perturbation.step=30 --perturbation.duration=1``."""

    type: str | None = None  # perturbation id (see lerobot_care.perturbations.available()); None = clean
    step: int = 0  # armed env step t (0-based); the first inference at or after it is hit
    duration: int = 1  # d: corrupt inference calls during env steps [s, s + d) (see duration_unit)
    seed: int = 0  # seeds the perturbation's generator (per env: seed + env index)
    # what d counts: env_steps (paper, "5 and 10 consecutive steps") or inferences (the next d calls)
    duration_unit: str = "env_steps"

    MINIMA: ClassVar[dict[str, int]] = {"step": 0, "duration": 1, "seed": 0}  # the integer fields

    def __post_init__(self) -> None:
        if self.type is not None and self.type not in available():
            raise ConfigError(f"perturbation.type={self.type!r} is unknown; valid: {', '.join(available())}")
        for name, low in self.MINIMA.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ConfigError(f"perturbation.{name} must be an integer >= {low}, got {value!r}")
        check_duration_unit(self.duration_unit, "perturbation.duration_unit")

    @classmethod
    def check_cli_args(cls, args: list[str], prefix: str = "--perturbation.") -> None:
        """Refuse, before the CLI's parser sees them, ``--perturbation.*`` flags naming no field or
        holding a non-integer where an integer belongs, with the same messages as ``__post_init__``
        (the parser would print its usage, or a draccus message without the rule)."""
        valid = [f.name for f in fields(cls)]
        for i, arg in enumerate(args):
            if not arg.startswith(prefix):
                continue
            name, eq, value = arg[len(prefix):].partition("=")
            if not eq:  # "--perturbation.step 5"
                value = args[i + 1] if i + 1 < len(args) else ""
            if name not in valid:
                raise ConfigError(
                    f"unknown option {prefix}{name} (in {arg!r}); valid options: "
                    + ", ".join(prefix + v for v in valid)
                )
            if name in cls.MINIMA:
                try:
                    int(value)
                except ValueError:
                    raise ConfigError(
                        f"perturbation.{name} must be an integer >= {cls.MINIMA[name]}, got {value!r}"
                    ) from None

    @property
    def enabled(self) -> bool:
        return self.type is not None


@dataclass
class EnvSchedule:
    """One env's schedule state; ``hit_steps`` lists the inference steps actually corrupted."""

    armed_step: int | None
    duration: int = 1
    first_hit: int | None = None
    hit_steps: list[int] = field(default_factory=list)
    duration_unit: str = "env_steps"  # what ``duration`` counts (module docstring)

    def __post_init__(self) -> None:
        check_duration_unit(self.duration_unit)

    def fires(self, step: int, infers: bool) -> bool:
        """Whether the observation consumed at ``step`` (if ``infers``) is to be corrupted."""
        if self.armed_step is None or not infers or step < self.armed_step:
            return False
        if self.first_hit is None:
            self.first_hit = step
        if self.duration_unit == "inferences":
            inside = len(self.hit_steps) < self.duration  # the first d inference calls from s on
        else:
            inside = step < self.first_hit + self.duration  # inference calls during env steps [s, s + d)
        if inside:
            self.hit_steps.append(step)
        return inside


class ObservationCorruptor:
    """Applies one perturbation to the rows of a batched observation that the schedule selects.

    It keeps, per env, the most recent clean images when the perturbation's class sets ``needs_clean``
    (``packet_loss`` copies stale regions from them), and a generator seeded ``seed + env`` so that
    each env's corruption does not depend on its batch mates. ``step`` counts calls since
    construction: build one per rollout.
    """

    def __init__(
        self,
        perturbation: Perturbation,
        armed_steps: list[int | None],
        *,
        duration: int = 1,
        duration_unit: str = "env_steps",
        bounds: StateBounds | None = None,
        seed: int = 0,
    ) -> None:
        if duration < 1:
            raise ValueError(f"duration must be >= 1, got {duration!r}")
        check_duration_unit(duration_unit)
        for t in armed_steps:
            if t is not None and t < 0:
                raise ValueError(f"armed step must be >= 0, got {t!r}")
        self.perturbation = perturbation
        self.schedules = [EnvSchedule(t, duration, duration_unit=duration_unit) for t in armed_steps]
        self.bounds = bounds
        self.generators = [torch.Generator().manual_seed(seed + i) for i in range(len(armed_steps))]
        self.step = 0
        self._clean: dict | None = None

    def __call__(self, obs: dict, will_infer: Tensor) -> dict:
        n = len(self.schedules)
        fire = [s.fires(self.step, bool(will_infer[i])) for i, s in enumerate(self.schedules)]
        out = obs
        if any(fire):
            out = dict(obs)
            rows = [i for i, f in enumerate(fire) if f]
            for i in rows:
                one = _rows(obs, i, n)
                clean = _rows(self._clean, i, n) if self._clean is not None else None
                bad = self.perturbation(one, generator=self.generators[i], bounds=self.bounds, clean=clean)
                for key in _corrupted_keys(obs, bad):
                    if out[key] is obs[key]:
                        out[key] = obs[key].clone()
                    out[key][i : i + 1] = bad[key]
        self._remember_clean(obs, fire, will_infer)
        self.step += 1
        return out

    def _remember_clean(self, obs: dict, fire: list[bool], will_infer: Tensor) -> None:
        """Keep, per env, the last clean frame the policy *read* (an inference step that was not
        corrupted). Frames at steps without inference are never read, and a lazy sweep does not even
        render them, so they are not remembered: eager and lazy rendering give the same stale regions."""
        if not self.perturbation.needs_clean:
            return
        images = {k: v for k, v in obs.items() if k.startswith("observation.image") and isinstance(v, Tensor)}
        if self._clean is None:
            self._clean = {k: v.clone() for k, v in images.items()}
            return
        keep = torch.tensor([bool(w) and not f for f, w in zip(fire, will_infer.tolist(), strict=True)])
        for k, v in images.items():
            self._clean[k][keep] = v[keep]

    def clean_frames(self) -> dict | None:
        """A copy of the clean frames kept so far (see ``_remember_clean``), for ``resume_at``."""
        return None if self._clean is None else {k: v.clone() for k, v in self._clean.items()}

    def resume_at(self, step: int, clean_frames: dict | None) -> None:
        """Continue a rollout forked at ``step`` (a fresh corruptor, not yet fired): as if it had
        seen the clean prefix, whose clean frames a corruptor armed nowhere kept (``clean_frames``).
        Before its armed steps a corruptor changes nothing and draws no random numbers."""
        if self.step != 0 or any(s.first_hit is not None for s in self.schedules):
            raise RuntimeError("resume_at needs a fresh corruptor")
        too_late = [t for t in self.armed_steps if t is not None and t < step]
        if too_late:
            raise ValueError(f"cannot resume at step {step}: an env is armed at {too_late[0]}, before it")
        self.step = step
        self._clean = None if clean_frames is None else {k: v.clone() for k, v in clean_frames.items()}

    @property
    def armed_steps(self) -> list[int | None]:
        return [s.armed_step for s in self.schedules]

    @property
    def hit_steps(self) -> list[int | None]:
        """First corrupted inference step per env (None: the episode ended before one came)."""
        return [s.first_hit for s in self.schedules]


def _rows(obs: dict, i: int, n: int) -> dict:
    return {
        k: (v[i : i + 1] if isinstance(v, Tensor) and v.dim() > 0 and v.shape[0] == n else v)
        for k, v in obs.items()
    }


def _corrupted_keys(obs: dict, bad: dict) -> list[str]:
    return [k for k, v in bad.items() if isinstance(v, Tensor) and k in obs and isinstance(obs[k], Tensor)]


__all__ = ["DURATION_UNITS", "PerturbationConfig", "EnvSchedule", "ObservationCorruptor", "check_duration_unit", "get"]
