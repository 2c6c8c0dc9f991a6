"""Coverage of the report's nominal intervals, by simulation (``metrics`` module docstring, "Intervals").

Each scenario gives every simulated task known per-step success probabilities (15 intervention
steps, 10 episodes per step, as in the paper) and a known clean success probability (10 clean
episodes). A simulated sweep draws the outcomes; the interval code of ``lerobot_care.evaluation.metrics``
(the same functions the report uses) turns the counts into intervals; coverage is the share of sweeps
whose interval holds the truth:
  * clean SR: the mean over tasks of the clean probabilities;
  * Bottom10%-SR: the mean over tasks of the mean of the lowest ceil(10%) true step probabilities;
  * paired differences (``--paired``): those truths of method A minus method B, with A's and B's
    episodes coupled through one uniform per episode (success iff u < p), the strongest pairing.
The "before" columns are the intervals the report printed before: Wilson for clean SR and the normal
interval of a Binomial(n, s/n) bootstrap for Bottom10%-SR.

    python benchmarks/interval_coverage.py                  # the README table (a few minutes)
    python benchmarks/interval_coverage.py --sims=100 --tasks=1,10 --paired
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from lerobot_care.evaluation import metrics as M

STEPS, EPISODES, CLEAN_EPISODES = 15, 10, 10


def _separated(T, rng):
    """Two vulnerable steps per task at 0-0.5 (including exact zeros), the rest 0.9-1 (three at exactly 1)."""
    p = rng.uniform(0.9, 1.0, (T, STEPS))
    p[:, :3] = 1.0
    for t in range(T):
        p[t, 5] = (0.0, 0.02, 0.1, 0.3)[t % 4]
        p[t, 9] = (0.05, 0.2, 0.0, 0.5)[t % 4]
    return p, rng.uniform(0.9, 1.0, T)


def _one_vulnerable(T, rng):
    """One step at 0.05, fourteen at 0.9: the second-lowest step is picked from a plateau."""
    p = np.full((T, STEPS), 0.9)
    p[:, 4] = 0.05
    return p, np.full(T, 0.9)


def _zero_one(T, rng):
    """Exact 0 and 1: one step never succeeds, the others and the clean runs always do."""
    p = np.ones((T, STEPS))
    p[:, 3] = 0.0
    return p, np.ones(T)


def _equal(value):
    def scenario(T, rng):
        return np.full((T, STEPS), value), np.full(T, value)

    scenario.__doc__ = f"Every step and the clean runs at {value}: the lowest 10% are pure noise."
    return scenario


def _beta51(T, rng):
    """Step probabilities Beta(5, 1) (mostly high, a tail of low steps); clean U(0.6, 1)."""
    return rng.beta(5, 1, (T, STEPS)), rng.uniform(0.6, 1.0, T)


def _mixture(T, rng):
    """15% of steps Beta(1, 5) (vulnerable), the rest Beta(8, 1); clean Beta(8, 1)."""
    low = rng.random((T, STEPS)) < 0.15
    return np.where(low, rng.beta(1, 5, (T, STEPS)), rng.beta(8, 1, (T, STEPS))), rng.beta(8, 1, T)


SCENARIOS: dict[str, Callable[[int, np.random.Generator], tuple[np.ndarray, np.ndarray]]] = {
    "separated": _separated,
    "one_vulnerable": _one_vulnerable,
    "zero_one": _zero_one,
    "equal_0.5": _equal(0.5),
    "equal_0.98": _equal(0.98),
    "near_zero_0.02": _equal(0.02),
    "beta51": _beta51,
    "mixture": _mixture,
}
PAIRED = [("one_vulnerable", "one_vulnerable"), ("equal_0.98", "one_vulnerable"), ("separated", "equal_0.5"),
          ("beta51", "separated")]


def truth_bottom10(step_p: np.ndarray, fraction: float = 0.10) -> float:
    k = M._bottom_k_count(step_p.shape[1], fraction)
    return float(np.sort(step_p, axis=1)[:, :k].mean())


def bottom10_replicates(k: np.ndarray, n: np.ndarray, n_boot: int, rng, fraction: float = 0.10) -> M.Replicates:
    """k, n: (tasks, steps) counts."""
    return M.bottom_k_replicates(list(zip(k, n, strict=False)), fraction, n_boot, rng)


def before_bottom10(k: np.ndarray, n: np.ndarray, n_boot: int, rng, confidence: float, fraction: float = 0.10):
    """The previous interval: value +- z * sd of a Binomial(n, s/n) bootstrap, clipped to [0, 1]."""
    j = M._bottom_k_count(k.shape[1], fraction)
    point = float(np.sort(k / n, axis=1)[:, :j].mean())
    reps = np.sort(rng.binomial(n, k / n, size=(n_boot, *k.shape)) / n, axis=2)[:, :, :j].mean(axis=(1, 2))
    hw = M._z(confidence) * reps.std(ddof=1)
    return max(0.0, point - hw), min(1.0, point + hw)


def _covers(lo: float, hi: float, truth: float) -> bool:
    return lo - 1e-12 <= truth <= hi + 1e-12


def coverage(scenario: str, n_tasks: int, sims: int, n_boot: int, seed: int = 0, confidence: float = 0.95) -> dict:
    """Coverage and mean width of the clean SR and Bottom10%-SR intervals over ``sims`` simulated sweeps."""
    step_p, clean_p = SCENARIOS[scenario](n_tasks, np.random.default_rng([seed, 1]))
    truth_clean, truth_b10 = float(clean_p.mean()), truth_bottom10(step_p)
    rng = np.random.default_rng([seed, 2])
    n, n_clean = np.full(step_p.shape, EPISODES), np.full(n_tasks, CLEAN_EPISODES)
    hits = dict.fromkeys(("clean", "clean_before", "b10", "b10_before"), 0)
    width = dict.fromkeys(hits, 0.0)
    z = M._z(confidence)
    for _ in range(sims):
        k, kc = rng.binomial(n, step_p), rng.binomial(n_clean, clean_p)
        lo_hi = {
            "clean": M.pooled_replicates(kc, n_clean, n_boot, rng).interval(confidence),
            "clean_before": M.wilson_interval(int(kc.sum()), int(n_clean.sum()), z),
            "b10": bottom10_replicates(k, n, n_boot, rng).interval(confidence),
            "b10_before": before_bottom10(k, n, n_boot, rng, confidence),
        }
        for name, (lo, hi) in lo_hi.items():
            truth = truth_clean if name.startswith("clean") else truth_b10
            hits[name] += _covers(lo, hi, truth)
            width[name] += hi - lo
    return {"scenario": scenario, "tasks": n_tasks, "truth_clean": truth_clean, "truth_b10": truth_b10,
            **{f"cov_{k}": v / sims for k, v in hits.items()}, **{f"width_{k}": v / sims for k, v in width.items()}}


def _joint(u: np.ndarray, pa: np.ndarray, pb: np.ndarray) -> np.ndarray:
    """Joint outcome counts (both, only A, only B, neither) over the last axis of ``u`` (episodes)."""
    a, b = u < pa[..., None], u < pb[..., None]
    return np.stack([(a & b).sum(-1), (a & ~b).sum(-1), (~a & b).sum(-1), (~a & ~b).sum(-1)], axis=-1)


def paired_coverage(a: str, b: str, n_tasks: int, sims: int, n_boot: int, seed: int = 0,
                    confidence: float = 0.95) -> dict:
    """Coverage of A - B for clean SR and Bottom10%-SR from comonotone paired episodes."""
    pa, ca = SCENARIOS[a](n_tasks, np.random.default_rng([seed, 1]))
    pb, cb = SCENARIOS[b](n_tasks, np.random.default_rng([seed, 1]))
    truth_clean, truth_b10 = float(ca.mean() - cb.mean()), truth_bottom10(pa) - truth_bottom10(pb)
    rng = np.random.default_rng([seed, 3])
    hits, width = {"clean": 0, "b10": 0}, {"clean": 0.0, "b10": 0.0}
    for _ in range(sims):
        tc = _joint(rng.random((n_tasks, CLEAN_EPISODES)), ca, cb)  # (tasks, 4)
        w = np.full(n_tasks, 1.0 / n_tasks)
        ra, rb = M.paired_weighted_replicates(tc, w, w, n_boot, rng)
        tg = _joint(rng.random((n_tasks, STEPS, EPISODES)), pa, pb)  # (tasks, steps, 4)
        ba, bb = M.paired_bottom_k_replicates(list(tg), 0.10, n_boot, rng)
        clean, b10 = ra - rb, ba - bb
        for name, rep, truth in (("clean", clean, truth_clean), ("b10", b10, truth_b10)):
            lo, hi = rep.interval(confidence, -1.0, 1.0)
            hits[name] += _covers(lo, hi, truth)
            width[name] += hi - lo
    return {"pair": f"{a} - {b}", "tasks": n_tasks, "truth_clean": truth_clean, "truth_b10": truth_b10,
            **{f"cov_{k}": v / sims for k, v in hits.items()}, **{f"width_{k}": v / sims for k, v in width.items()}}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sims", type=int, default=400, help="simulated sweeps per row")
    ap.add_argument("--boot", type=int, default=500, help="replicates per interval")
    ap.add_argument("--tasks", default="1,10,40", help="comma-separated task counts")
    ap.add_argument("--confidence", type=float, default=0.95)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--paired", action="store_true", help="also the paired differences")
    args = ap.parse_args(argv)
    tasks = [int(t) for t in args.tasks.split(",")]
    start = time.perf_counter()
    pct = f"{args.confidence * 100:g}%"
    print(f"Nominal {pct} intervals; {args.sims} simulated sweeps per row, {args.boot} replicates per interval; "
          f"{STEPS} steps x {EPISODES} episodes and {CLEAN_EPISODES} clean episodes per task.\n")
    print("| scenario | tasks | truth clean | clean: coverage (width) | before (Wilson) | truth B10 | "
          "B10: coverage (width) | before (binomial bootstrap) |")
    print("|---|---|---|---|---|---|---|---|")
    for T in tasks:
        for name in SCENARIOS:
            r = coverage(name, T, args.sims, args.boot, args.seed, args.confidence)
            print(f"| {name} | {T} | {r['truth_clean']:.3f} | {r['cov_clean']:.3f} ({r['width_clean']:.3f}) | "
                  f"{r['cov_clean_before']:.3f} ({r['width_clean_before']:.3f}) | {r['truth_b10']:.3f} | "
                  f"{r['cov_b10']:.3f} ({r['width_b10']:.3f}) | "
                  f"{r['cov_b10_before']:.3f} ({r['width_b10_before']:.3f}) |",
                  flush=True)
    if args.paired:
        print("\n| A - B (paired) | tasks | truth Δ clean | Δ clean: coverage (width) | truth Δ B10 | "
              "Δ B10: coverage (width) |")
        print("|---|---|---|---|---|---|")
        for T in tasks:
            for a, b in PAIRED:
                r = paired_coverage(a, b, T, args.sims, args.boot, args.seed, args.confidence)
                print(f"| {r['pair']} | {T} | {r['truth_clean']:+.3f} | "
                      f"{r['cov_clean']:.3f} ({r['width_clean']:.3f}) | "
                      f"{r['truth_b10']:+.3f} | {r['cov_b10']:.3f} ({r['width_b10']:.3f}) |", flush=True)
    print(f"\n({time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()
