"""SlidingWindowUCB: RobustVLA's arm selector, a sliding-window UCB over EMA-standardized loss improvement.

Pure Python, with a JSON-able ``state_dict`` so that ``lerobot-train --resume`` continues it. The
update follows the reference port (HongyouZhou/vla-attacker, ``UCBAugmentationBalancer``):

* reward (its Eq. 3): r = clip((mu_prev(i) - L) / (sigma_prev(i) + eps), 0, 1), where L is the native
  loss of the update on the batch that arm i augmented. The sign rewards *improvement*: an arm earns
  reward when its loss falls below its own running mean, i.e. while the policy is still learning to
  handle it, and 0 when its loss rises;
* per-arm EMA, newest loss weighted by beta: mu <- (1 - beta) mu + beta L,
  sigma^2 <- (1 - beta) sigma^2 + beta (L - mu)^2 (with the new mu), sigma >= sqrt(eps);
  mu starts at 0 and sigma at 1, as in the reference;
* index (its Eq. 4): UCB(i) = Q(i) + alpha sqrt(ln N / max(1, n(i))), with Q(i) the mean reward and
  n(i) the pulls of arm i among the last ``window`` updates, N = sum n(i) (clamped to >= 1 + eps).
  An arm with no pull in the window has index +inf; ties go to the lowest arm index.
"""

from __future__ import annotations

import math
from collections import deque

from lerobot_care.care.config import ConfigError


class SlidingWindowUCB:
    def __init__(
        self, arms: list[str], *, alpha: float = 1.0, window: int = 100, ema_beta: float = 0.9, eps: float = 1e-6
    ) -> None:
        if not arms:
            raise ValueError("SlidingWindowUCB needs at least one arm")
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window!r}")
        self.arms = list(arms)
        self.alpha, self.window, self.ema_beta, self.eps = alpha, window, ema_beta, eps
        self.reset()

    def reset(self) -> None:
        n = len(self.arms)
        self.mu = [0.0] * n
        self.sigma = [1.0] * n
        self.history: deque[tuple[int, float]] = deque(maxlen=self.window)  # (arm, reward)
        self.updates = 0  # total updates, including those that left the window
        self.total_pulls = [0] * n

    # ---- statistics over the window ---------------------------------------------------------
    def counts(self) -> list[int]:
        """Pulls of each arm among the last ``window`` updates."""
        out = [0] * len(self.arms)
        for arm, _ in self.history:
            out[arm] += 1
        return out

    def indices(self) -> list[float]:
        counts = self.counts()
        sums = [0.0] * len(self.arms)
        for arm, reward in self.history:
            sums[arm] += reward
        log_total = math.log(max(sum(counts), 1.0 + self.eps))
        return [
            math.inf if n == 0 else sums[i] / n + self.alpha * math.sqrt(log_total / max(1, n))
            for i, n in enumerate(counts)
        ]

    # ---- the two calls per update -----------------------------------------------------------
    def select(self) -> int:
        idx = self.indices()
        best = max(idx)
        return idx.index(best)

    def update(self, arm: int, loss: float) -> float:
        """Record the native loss of an update made with ``arm``; returns the reward."""
        if not 0 <= arm < len(self.arms):
            raise ValueError(f"arm index {arm!r} outside [0, {len(self.arms)})")
        if math.isfinite(loss):
            reward = (self.mu[arm] - loss) / (self.sigma[arm] + self.eps)
            reward = min(max(reward, 0.0), 1.0)
            b = self.ema_beta
            mu = (1 - b) * self.mu[arm] + b * loss
            var = (1 - b) * self.sigma[arm] ** 2 + b * (loss - mu) ** 2
            self.mu[arm], self.sigma[arm] = mu, math.sqrt(max(var, self.eps))
        else:
            reward = 0.0  # a non-finite loss earns nothing and leaves the arm's EMA alone
        self.history.append((arm, reward))
        self.updates += 1
        self.total_pulls[arm] += 1
        return reward

    # ---- persistence ------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {
            "arms": list(self.arms),
            "updates": self.updates,
            "total_pulls": list(self.total_pulls),
            "mu": list(self.mu),
            "sigma": list(self.sigma),
            "history": [[a, r] for a, r in self.history],
            "window_counts": self.counts(),  # derived; for people reading the file
        }

    def load_state_dict(self, state: dict) -> None:
        if list(state["arms"]) != self.arms:
            raise ConfigError(
                f"saved RobustVLA bandit has arms {state['arms']!r} but robustvla.arms is {self.arms!r}; "
                "pass the saved arms, or delete robustvla_state.json to start a fresh bandit"
            )
        self.reset()
        self.mu = [float(v) for v in state["mu"]]
        self.sigma = [float(v) for v in state["sigma"]]
        self.history.extend((int(a), float(r)) for a, r in state["history"])  # keeps the newest `window`
        self.updates = int(state["updates"])
        self.total_pulls = [int(v) for v in state["total_pulls"]]
