"""l_inf PGD on a dict of raw [0, 1] camera tensors (Madry et al.; RobustVLA's image attack).

Uniform init in [-eps, eps], ``steps`` signed-gradient ascent steps of ``step_size``, each followed by
the projection onto the l_inf ball of radius eps and onto the valid pixel range [0, 1]. All cameras are
attacked jointly, against one loss. Gradients are taken with respect to the perturbations only
(``torch.autograd.grad``), so the attack leaves the parameters' ``.grad`` untouched. (The reference
port calls ``loss.backward()`` inside its loop, which also accumulates the attack's parameter
gradients into the update; it also evaluates its final adversarial loss under ``no_grad``.)
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor


def _project(x: Tensor, delta: Tensor, epsilon: float) -> Tensor:
    delta = delta.clamp(-epsilon, epsilon)
    return (x + delta).clamp(0, 1) - x


def linf_pgd(
    loss_fn: Callable[[dict[str, Tensor]], Tensor],
    images: dict[str, Tensor],
    *,
    epsilon: float,
    step_size: float,
    steps: int,
    generator: torch.Generator | None = None,
) -> dict[str, Tensor]:
    """Adversarial images x + delta, ||delta||_inf <= epsilon, x + delta in [0, 1] (detached).

    ``loss_fn`` maps a dict of raw images to the loss to *increase* (a per-sample loss is summed).
    ``images`` must lie in [0, 1]; ``generator`` (on the images' device) drives the uniform init.
    """
    x = {k: v.detach() for k, v in images.items()}
    delta = {}
    for k, v in x.items():
        init = 2 * torch.rand(v.shape, generator=generator, device=v.device, dtype=v.dtype) - 1
        delta[k] = _project(v, init * epsilon, epsilon)
    for _ in range(steps):
        for d in delta.values():
            d.requires_grad_(True)
        loss = loss_fn({k: x[k] + delta[k] for k in x})
        grads = torch.autograd.grad(loss.sum(), list(delta.values()), allow_unused=True)
        with torch.no_grad():
            delta = {
                k: _project(x[k], d + step_size * (g.sign() if g is not None else 0), epsilon)
                for (k, d), g in zip(delta.items(), grads, strict=True)
            }
    return {k: (x[k] + delta[k]).detach() for k in x}
