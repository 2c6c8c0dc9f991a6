"""The call contract every perturbation shares: an explicit generator, and a corrupted copy back."""

from __future__ import annotations

import abc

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

    Subclasses set ``id`` and ``modalities`` as class variables and implement
    ``_apply(obs, generator, bounds, clean) -> dict``, returning a new dict and never mutating ``obs``.
    """

    id: str
    modalities: frozenset[str]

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
