"""The CARE execution-length rule (Algorithm 1) as a pure, batched tensor function.

Nothing here knows about LeRobot or ``nn.Module``: it maps two stacks of action chunks to
execution lengths, so researchers can call it on chunks from any source.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

__all__ = ["select_execution_length", "discount_weights"]

_WEIGHTS: dict[tuple[float, int, torch.dtype, torch.device], Tensor] = {}


def discount_weights(gamma: float, length: int, dtype: torch.dtype, device: torch.device) -> Tensor:
    """gamma**i for i in [0, length), cached because the rule runs at every inference."""
    key = (float(gamma), int(length), dtype, device)
    w = _WEIGHTS.get(key)
    if w is None:
        w = float(gamma) ** torch.arange(length, dtype=torch.float64)
        w = w.to(dtype=dtype, device=device)
        _WEIGHTS[key] = w
    return w


def select_execution_length(
    chunk: Tensor,
    reference: Tensor | None,
    *,
    tau: float,
    gamma: float,
    max_length: int,
    eps: float = 1e-6,
    init_length: int = 1,
) -> tuple[Tensor, Tensor]:
    """Pick, per batch row, how many leading actions of ``chunk`` to execute.

    Args:
        chunk: new action chunk A_t, shape (B, >=max_length, D).
        reference: the previous chunk's unexecuted tail aligned to the same future steps,
            i.e. A_prev[H_prev : H_prev + max_length] (0-based), shape (B, >=max_length, D);
            ``None`` on a cold start.
        tau: threshold on the cumulative discrepancy (> 0).
        gamma: discount factor in (0, 1].
        max_length: H_max, the largest length that may be returned (already capped by the
            caller at min(cap, K // 2), Section "Formulation").
        eps: the denominator constant of the per-step discrepancy (Eq. action_inconsistency).
        init_length: H_init, returned for every row on a cold start.

    Returns:
        ``(lengths, curve)``. ``lengths`` is a LongTensor (B,) with values in [1, max_length].
        ``curve`` is float32 (B, max_length): ``curve[b, h-1] = sum_{i<h} gamma**i r_i``, the
        discounted cumulative discrepancy R_h. On a cold start it is all zeros.

    The per-step discrepancy is r_i = ||a_i - â_i|| / (||a_i|| + ||â_i|| + eps). H is the largest
    h <= max_length with R_h <= tau, and 1 when R_1 > tau already (Algorithm 1, lines 5-11).
    A row whose compared window holds a NaN or Inf in either chunk gets R_h = +inf for every h,
    hence H = 1: it never raises and never compares NaN against tau.
    """
    if chunk.dim() != 3:
        raise ValueError(f"chunk must have shape (B, K, D); got {tuple(chunk.shape)}")
    batch, horizon = chunk.shape[0], chunk.shape[1]
    if max_length < 1 or horizon < max_length:
        raise ValueError(f"max_length={max_length} must lie in [1, chunk length {horizon}]")
    if reference is None:
        if not 1 <= init_length <= max_length:
            raise ValueError(f"init_length={init_length} must lie in [1, max_length={max_length}]")
        lengths = torch.full((batch,), init_length, dtype=torch.long, device=chunk.device)
        return lengths, torch.zeros(batch, max_length, dtype=torch.float32, device=chunk.device)
    if reference.dim() != 3 or reference.shape[0] != batch or reference.shape[2] != chunk.shape[2]:
        raise ValueError(
            f"reference shape {tuple(reference.shape)} does not match chunk shape {tuple(chunk.shape)}"
        )
    if reference.shape[1] < max_length:
        raise ValueError(f"reference has {reference.shape[1]} steps, fewer than max_length={max_length}")

    if chunk.device.type == "cpu" and reference.device.type == "cpu":
        return _rule_numpy(chunk, reference, tau, gamma, max_length, eps)
    return _rule_torch(chunk, reference, tau, gamma, max_length, eps)


def _rule_torch(chunk: Tensor, reference: Tensor, tau, gamma, max_length, eps) -> tuple[Tensor, Tensor]:
    a = chunk[:, :max_length].float()
    a_hat = reference[:, :max_length].float()
    # r_i (Section "Design of the Discrepancy Function"); its value lies in [0, 1).
    r = torch.linalg.vector_norm(a - a_hat, dim=-1) / (
        torch.linalg.vector_norm(a, dim=-1) + torch.linalg.vector_norm(a_hat, dim=-1) + eps
    )
    curve = torch.cumsum(r * discount_weights(gamma, max_length, r.dtype, r.device), dim=-1)
    # A NaN/Inf entry at step i makes r_i NaN or Inf (inf-x, inf/inf, nan arithmetic) and, r being
    # >= 0, the cumulative sum carries it to the last step: checking R_Hmax finds every such row.
    curve = curve.masked_fill(~torch.isfinite(curve[:, -1:]), float("inf"))
    # Length of the prefix with R_h <= tau (R is non-decreasing, so this is Algorithm 1's break).
    lengths = (curve <= tau).sum(dim=-1).clamp_(min=1)
    return lengths, curve


def _rule_numpy(chunk: Tensor, reference: Tensor, tau, gamma, max_length, eps) -> tuple[Tensor, Tensor]:
    """The same arithmetic as _rule_torch in NumPy. On CPU, per-op overhead dominates at these sizes,
    so the norms and the discounted cumulative sum are written as small BLAS products
    (benchmarks/bench_care_overhead.py measures the difference)."""
    batch, _, dim = chunk.shape
    a = chunk[:, :max_length].detach().float().numpy().reshape(-1, dim)
    a_hat = reference[:, :max_length].detach().float().numpy().reshape(-1, dim)
    ones, tri = _constants_np(gamma, max_length, dim)
    d = a - a_hat
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        r = np.sqrt((d * d) @ ones) / (np.sqrt((a * a) @ ones) + np.sqrt((a_hat * a_hat) @ ones) + eps)
        # curve[b, h] = sum_{i <= h} gamma**i r[b, i]: one product with the weighted upper triangle.
        # A NaN/Inf anywhere in a row poisons the whole row here (x * 0 = NaN), which is then set to inf.
        curve = r.reshape(batch, max_length) @ tri
    bad = ~np.isfinite(curve[:, -1])
    if bad.any():
        curve[bad] = np.inf
    lengths = np.maximum((curve <= tau).sum(axis=-1), 1).astype(np.int64)
    return torch.from_numpy(lengths), torch.from_numpy(curve)


_CONSTANTS_NP: dict[tuple[float, int, int], tuple[np.ndarray, np.ndarray]] = {}


def _constants_np(gamma: float, length: int, dim: int) -> tuple[np.ndarray, np.ndarray]:
    key = (float(gamma), int(length), int(dim))
    found = _CONSTANTS_NP.get(key)
    if found is None:
        w = float(gamma) ** np.arange(length, dtype=np.float64)
        tri = (np.triu(np.ones((length, length))) * w[:, None]).astype(np.float32)
        found = _CONSTANTS_NP[key] = (np.ones(dim, dtype=np.float32), tri)
    return found
