"""The call contract every perturbation shares: an explicit generator, and a corrupted copy back."""

from __future__ import annotations

import abc
from typing import ClassVar

import torch

from lerobot_care.perturbations.bounds import StateBounds


def require_generator(perturbation_id: str, generator: object) -> torch.Generator:
    """Every transform takes its randomness from an explicit generator; refuse anything else."""
    if not isinstance(generator, torch.Generator):
        raise ValueError(
            f"{perturbation_id!r} needs generator=torch.Generator (explicit seeding), got {generator!r}"
        )
    return generator


class Transform(abc.ABC):
    """Base of the perturbation dataclasses: checks the generator once, then calls ``_apply``.

    Subclasses implement ``_apply(obs, generator, bounds, clean) -> dict``, returning a new dict and
    never mutating ``obs``, and state their facts as class variables. The rest of the package derives
    its bookkeeping from these facts and keeps no list of ids of its own:

    - ``id``: the name in configs and rows;
    - ``modalities``: what it corrupts, a subset of {"image", "state"} (checked against the env);
    - ``bounds_read``: the state components whose upper bounds it writes, as a slice of the state
      vector; None when it reads no bounds (``StateBounds.source_used_for`` reports "unused");
    - ``needs_clean``: whether it reads the last clean observation (``clean=``), which the schedule
      then keeps per env.
    """

    id: ClassVar[str]
    modalities: ClassVar[frozenset[str]]
    bounds_read: ClassVar[slice | None] = None
    needs_clean: ClassVar[bool] = False

    @property
    def reads_bounds(self) -> bool:
        return self.bounds_read is not None

    def __call__(
        self,
        obs: dict,
        *,
        generator: torch.Generator,
        bounds: StateBounds | None = None,
        clean: dict | None = None,
    ) -> dict:
        return self._apply(obs, require_generator(self.id, generator), bounds, clean)

    @abc.abstractmethod
    def _apply(self, obs: dict, generator: torch.Generator, bounds: StateBounds | None, clean: dict | None) -> dict:
        """The corrupted copy of ``obs``."""
