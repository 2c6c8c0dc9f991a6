"""When a perturbation fires: per-env armed step t and duration d, resolved against inference calls.

A perturbation armed at env step t with duration d corrupts every observation that the policy
consumes at an inference call during [s, s + d), where s is the first inference step >= t. With
d = 1 exactly one inference is corrupted, whatever the execution rule (fixed H, CARE, a baseline).
Each env of a vectorized batch has its own t, so one batched rollout covers many intervention steps.
"""


from dataclasses import dataclass, field

import torch
from torch import Tensor

from lerobot_care.perturbations.bounds import StateBounds
from lerobot_care.perturbations.registry import Perturbation, available, get


@dataclass
class PerturbationConfig:
    """``--perturbation.type=data_loss --perturbation.step=30 --perturbation.duration=1``."""

    type: str | None = None  # perturbation id (see lerobot_care.perturbations.available()); None = clean
    step: int = 0  # armed env step t (0-based); the first inference at or after it is hit
    duration: int = 1  # d: corrupt inference calls during [s, s + d)
    seed: int = 0  # seeds the perturbation's generator (per env: seed + env index)

    def __post_init__(self) -> None:
        if self.type is not None and self.type not in available():
            raise ValueError(f"perturbation.type={self.type!r} is unknown; valid: {', '.join(available())}")
        if isinstance(self.step, bool) or not isinstance(self.step, int) or self.step < 0:
            raise ValueError(f"perturbation.step must be an integer >= 0, got {self.step!r}")
        if isinstance(self.duration, bool) or not isinstance(self.duration, int) or self.duration < 1:
            raise ValueError(f"perturbation.duration must be an integer >= 1, got {self.duration!r}")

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

    def fires(self, step: int, infers: bool) -> bool:
        """Whether the observation consumed at ``step`` (if ``infers``) is to be corrupted."""
        if self.armed_step is None or not infers or step < self.armed_step:
            return False
        if self.first_hit is None:
            self.first_hit = step
        if step < self.first_hit + self.duration:
            self.hit_steps.append(step)
            return True
        return False


class ObservationCorruptor:
    """Applies one perturbation to the rows of a batched observation that the schedule selects.

    It keeps, per env, the most recent clean observation (``packet_loss`` copies stale regions from
    it) and a generator seeded ``seed + env`` so that each env's corruption does not depend on its
    batch mates. ``step`` counts calls since construction: build one per rollout.
    """

    def __init__(
        self,
        perturbation: Perturbation,
        armed_steps: list[int | None],
        *,
        duration: int = 1,
        bounds: StateBounds | None = None,
        seed: int = 0,
    ) -> None:
        if duration < 1:
            raise ValueError(f"duration must be >= 1, got {duration!r}")
        for t in armed_steps:
            if t is not None and t < 0:
                raise ValueError(f"armed step must be >= 0, got {t!r}")
        self.perturbation = perturbation
        self.schedules = [EnvSchedule(t, duration) for t in armed_steps]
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
        self._remember_clean(obs, fire)
        self.step += 1
        return out

    def _remember_clean(self, obs: dict, fire: list[bool]) -> None:
        if self.perturbation.id != "packet_loss":  # the only transform that reads the last clean frame
            return
        images = {k: v for k, v in obs.items() if k.startswith("observation.image") and isinstance(v, Tensor)}
        if self._clean is None:
            self._clean = {k: v.clone() for k, v in images.items()}
            return
        keep = torch.tensor([not f for f in fire])
        for k, v in images.items():
            self._clean[k][keep] = v[keep]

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


__all__ = ["PerturbationConfig", "EnvSchedule", "ObservationCorruptor", "get"]
