"""Per-environment chunk buffer: which chunk each env is executing, its chosen length and cursor.

LeRobot's own action queues are shared by the whole batch; CARE gives every env its own execution
length, so each env row here has its own chunk, its own H and its own position in it.
"""

from __future__ import annotations

import torch
from torch import Tensor


class ChunkBuffer:
    """Batched state for B envs. Rows are independent; no row ever reads another row's data."""

    def __init__(self, batch_size: int, chunk_length: int, action_dim: int, *, dtype, device) -> None:
        self.batch_size = batch_size
        self.chunks = torch.zeros(batch_size, chunk_length, action_dim, dtype=dtype, device=device)
        self.lengths = torch.zeros(batch_size, dtype=torch.long, device=device)  # H of the current chunk
        self.cursor = torch.zeros(batch_size, dtype=torch.long, device=device)  # actions already executed
        self.has_chunk = torch.zeros(batch_size, dtype=torch.bool, device=device)
        self.steps = torch.zeros(batch_size, dtype=torch.long, device=device)  # env steps since reset
        self._rows = torch.arange(batch_size, device=device)

    def due(self) -> Tensor:
        """Indices of envs that have executed their whole prefix (or never had a chunk)."""
        return torch.nonzero(self.cursor >= self.lengths, as_tuple=False).flatten()

    def reference(self, idx: Tensor, max_length: int) -> tuple[Tensor, Tensor]:
        """The unexecuted tail A_prev[H_prev : H_prev + max_length] for rows ``idx`` (Algorithm 1, line 4).

        Returns ``(reference, warm)``; ``warm[j]`` is False where row ``idx[j]`` has no previous chunk
        (its reference rows are then meaningless and must be treated as a cold start).
        """
        offsets = self.lengths[idx].unsqueeze(1) + torch.arange(max_length, device=idx.device)
        offsets = offsets.clamp_(max=self.chunks.shape[1] - 1)  # only reached by cold rows (length 0)
        return self.chunks[idx.unsqueeze(1), offsets], self.has_chunk[idx]

    def start(self, idx: Tensor, chunks: Tensor, lengths: Tensor) -> None:
        """Begin executing ``chunks`` (b, K, D) with prefix lengths ``lengths`` (b,) in rows ``idx``."""
        self.chunks[idx] = chunks.to(self.chunks.dtype)
        self.lengths[idx] = lengths
        self.cursor[idx] = 0
        self.has_chunk[idx] = True

    def pop(self) -> Tensor:
        """The next action of every env, (B, D); advances each env by one step."""
        actions = self.chunks[self._rows, self.cursor]
        self.cursor += 1
        self.steps += 1
        return actions
