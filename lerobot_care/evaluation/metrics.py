"""Pure metrics over per-episode records (``records.EpisodeRecord``), each with an uncertainty.

Every metric takes a list of records (or the DataFrame ``to_frame`` builds from them) and returns
plain data; nothing is cached or read from anywhere else. Metrics are registered by name in
``METRICS`` with a direction (``higher_is_better``; None for diagnostics without one) and the
aggregation they perform, after lm-evaluation-harness.

Conventions
-----------
- A *grid cell* is (model, method, suite, task, perturbation, armed_step); its success rate (SR) is
  successes / episodes over every episode armed at that step, including episodes that ended before
  the armed step was reached (``hit_step is None``): that is the outcome of the protocol at that step.
- Task-level statistics are computed per task and then averaged over tasks with equal weight
  (paper: "averaged over 40 tasks"). Clean SR is pooled successes / episodes, which equals the task
  average when every task has the same number of clean episodes (as in the paper's protocol).
- Intervals are two-sided at ``confidence`` (default 95%):
  * clean SR: Wilson score interval (``wilson_interval``);
  * grid statistics (Bottom10%-SR, mean SR over steps, clean-minus-Bottom10 drop): normal
    bootstrap interval, value +- z * se, where se is the standard deviation of a bootstrap that
    resamples episodes with replacement *within each (task, step) cell*, tasks and steps held
    fixed (resampling n episodes with k successes gives a Binomial(n, k/n) count, which is how it
    is drawn). Percentile intervals are not used here: the lowest of noisy rates is biased low, and
    the bootstrap adds that bias a second time, so its distribution sits below the estimate -- on a
    15-step grid of equal true rates the percentile interval can exclude the point estimate. The
    bootstrap's own bias (mean of replicates - estimate) is reported as ``boot_bias``. Intervals
    cover episode-sampling noise only, not task-sampling noise; SR bounds are clipped to [0, 1].
    The generator is seeded from ``seed`` and the group key, so a group's numbers do not depend on
    which other groups are present;
  * execution lengths: percentile bootstrap over episodes (lengths within an episode are
    correlated, so episodes, not calls, are resampled; the statistic is a ratio of sums);
  * costs: normal approximation, mean +- z * sd / sqrt(n) over episodes (n >= 2, else NaN).
- ``stderr`` is the bootstrap standard deviation for bootstrap metrics, sqrt(p(1-p)/n) for clean SR,
  and sd / sqrt(n) for costs; ``halfwidth`` (z * stderr) is given where the interval is symmetric.
"""

from __future__ import annotations

import math
import zlib
from statistics import NormalDist
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from lerobot_care.evaluation.records import CLEAN, KEY_FIELDS, EpisodeRecord, clean_lengths

GROUP = ("model", "method", "suite", "perturbation")
CLEAN_GROUP = ("model", "method", "suite")


# --------------------------------------------------------------------------------------------
# Registry
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MetricSpec:
    name: str
    fn: Callable[..., Any]
    higher_is_better: bool | None  # None: a diagnostic with no preferred direction
    aggregation: str
    description: str


METRICS: dict[str, MetricSpec] = {}


def register_metric(name: str, *, higher_is_better: bool | None, aggregation: str, description: str):
    """Decorator: add ``fn`` to ``METRICS`` under ``name`` (names are unique)."""

    def deco(fn):
        if name in METRICS:
            raise ValueError(f"metric {name!r} is already registered")
        METRICS[name] = MetricSpec(name, fn, higher_is_better, aggregation, description)
        return fn

    return deco


# --------------------------------------------------------------------------------------------
# Frames
# --------------------------------------------------------------------------------------------

Records = Iterable[EpisodeRecord] | pd.DataFrame


def to_frame(records: Records) -> pd.DataFrame:
    """One row per episode with the record fields as columns; raises on duplicated ``KEY_FIELDS``."""
    if isinstance(records, pd.DataFrame):
        df = records
    else:
        rows = [r.to_dict() if isinstance(r, EpisodeRecord) else EpisodeRecord.from_dict(r).to_dict() for r in records]
        df = pd.DataFrame(rows)
        if df.empty:
            df = pd.DataFrame(columns=[*EpisodeRecord.__dataclass_fields__, "schema_version"])
    if not df.empty:
        dup = df.duplicated(subset=list(KEY_FIELDS), keep=False)
        if dup.any():
            first = tuple(df.loc[dup.idxmax(), list(KEY_FIELDS)])
            raise ValueError(
                f"{int(dup.sum())} records share a key, e.g. {first!r}; deduplicate first "
                "(records.deduplicate) so that no episode is counted twice"
            )
    return df


def _perturbed(df: pd.DataFrame) -> pd.DataFrame:
    sub = df[df["perturbation"] != CLEAN].copy()
    sub["armed_step"] = sub["armed_step"].astype(int)
    sub["success"] = sub["success"].astype(bool)
    return sub


def _clean(df: pd.DataFrame) -> pd.DataFrame:
    sub = df[df["perturbation"] == CLEAN].copy()
    sub["success"] = sub["success"].astype(bool)
    return sub


def pool_suites(records: Records, groups: Mapping[str, str]) -> pd.DataFrame:
    """Relabel suites into pooled groups (e.g. the four LIBERO suites -> "libero", as the paper
    averages over 40 tasks). Tasks become "suite/task" so that they stay distinct; suites not in
    ``groups`` are dropped; the original suite is kept in ``origin_suite`` (used by
    ``relative_timing`` to normalise each episode by its own suite's horizon)."""
    df = to_frame(records)
    df = df[df["suite"].isin(list(groups))].copy()
    df["origin_suite"] = df.get("origin_suite", df["suite"])
    df["task"] = df["suite"] + "/" + df["task"]
    df["suite"] = df["suite"].map(groups)
    return df


def _rng(seed: int, *key: Any) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(repr(key).encode())])


def _percentile_ci(reps: np.ndarray, confidence: float) -> tuple[float, float]:
    reps = reps[np.isfinite(reps)]
    if reps.size == 0:
        return math.nan, math.nan
    alpha = 1.0 - confidence
    lo, hi = np.quantile(reps, [alpha / 2, 1 - alpha / 2])
    return float(lo), float(hi)


def _normal_ci(point: float, reps: np.ndarray, confidence: float, lo_clip: float, hi_clip: float):
    """(ci_low, ci_high, stderr, halfwidth, boot_bias) of a normal bootstrap interval."""
    if reps.size < 2:
        return math.nan, math.nan, math.nan, math.nan, math.nan
    se = float(reps.std(ddof=1))
    hw = _z(confidence) * se
    return (max(lo_clip, point - hw), min(hi_clip, point + hw), se, hw, float(reps.mean() - point))


def _check_confidence(confidence: float) -> float:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    return confidence


def _z(confidence: float) -> float:
    return NormalDist().inv_cdf(0.5 + _check_confidence(confidence) / 2)


# --------------------------------------------------------------------------------------------
# Primitive statistics
# --------------------------------------------------------------------------------------------


def wilson_interval(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval for k successes in n Bernoulli trials."""
    if n <= 0:
        raise ValueError(f"n must be > 0, got {n!r}")
    if not 0 <= k <= n:
        raise ValueError(f"k must be in [0, n={n}], got {k!r}")
    p = k / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def _bottom_k_count(n: int, fraction: float) -> int:
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must be in (0, 1], got {fraction!r}")
    # The epsilon keeps float noise from adding a step: 0.28 * 25 == 7.000000000000001.
    return max(1, math.ceil(fraction * n - 1e-9))


def bottom_k_sr(rates: Sequence[float], fraction: float = 0.10) -> float:
    """Bottom10%-SR (paper, Evaluation Protocol): the mean of the lowest ceil(fraction * n) rates,
    at least one. 15 steps -> mean of the lowest 2; 10 -> the minimum; 11 -> lowest 2."""
    arr = np.asarray(list(rates), dtype=float)
    if arr.size == 0:
        raise ValueError("bottom_k_sr needs at least one rate, got an empty list")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"rates must be finite, got {arr.tolist()!r}")
    k = _bottom_k_count(arr.size, fraction)
    return float(np.sort(arr)[:k].mean())


def _bottom_k_rows(fraction: float) -> Callable[[np.ndarray], np.ndarray]:
    def reduce(m: np.ndarray) -> np.ndarray:  # (replicates, steps) -> (replicates,)
        k = _bottom_k_count(m.shape[1], fraction)
        return np.sort(m, axis=1)[:, :k].mean(axis=1)

    return reduce


def _mean_rows(m: np.ndarray) -> np.ndarray:
    return m.mean(axis=1)


# --------------------------------------------------------------------------------------------
# Success-rate metrics
# --------------------------------------------------------------------------------------------


@register_metric(
    "success_rate_by_step",
    higher_is_better=True,
    aggregation="per (task, armed step): successes / episodes",
    description="Success rate of the episodes perturbed at each intervention step.",
)
def success_rate_by_step(records: Records) -> dict[tuple, dict[int, float]]:
    """{(model, method, suite, task, perturbation): {armed_step: SR}} over perturbed records."""
    sub = _perturbed(to_frame(records))
    out: dict[tuple, dict[int, float]] = {}
    if sub.empty:
        return out
    cells = sub.groupby(["model", "method", "suite", "task", "perturbation", "armed_step"])["success"].mean()
    for (*key, step), sr in cells.items():
        out.setdefault(tuple(key), {})[int(step)] = float(sr)
    return {k: dict(sorted(v.items())) for k, v in sorted(out.items())}


def _task_grids(sub: pd.DataFrame) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per task: (successes per step, episodes per step), steps sorted."""
    cells = sub.groupby(["task", "armed_step"])["success"].agg(["sum", "count"])
    grids = []
    for _, g in cells.groupby(level="task"):
        grids.append((g["sum"].to_numpy(dtype=np.int64), g["count"].to_numpy(dtype=np.int64)))
    return grids


def _grid_statistic(sub, reduce, n_boot, rng) -> tuple[float, np.ndarray]:
    """Task-averaged ``reduce`` over step SRs: the point value and ``n_boot`` bootstrap replicates."""
    grids = _task_grids(sub)
    point = float(np.mean([reduce((k / n)[None, :])[0] for k, n in grids]))
    reps = np.zeros(n_boot)
    for k, n in grids:
        draws = rng.binomial(n[None, :], (k / n)[None, :], size=(n_boot, n.size)) / n[None, :]
        reps += reduce(draws)
    reps /= len(grids)
    return point, reps


def _grid_metric(records, reduce, name, n_boot, seed, confidence) -> pd.DataFrame:
    _check_confidence(confidence)
    if n_boot < 1:
        raise ValueError(f"n_boot must be >= 1, got {n_boot!r}")
    sub = _perturbed(to_frame(records))
    cols = [*GROUP, "value", "ci_low", "ci_high", "stderr", "halfwidth", "boot_bias",
            "n_tasks", "n_cells", "min_steps", "max_steps", "n_episodes"]
    rows = []
    for key, g in sub.groupby(list(GROUP), sort=True):
        point, reps = _grid_statistic(g, reduce, n_boot, _rng(seed, name, *key))
        steps = g.groupby("task")["armed_step"].nunique()  # intervention steps per task
        rows.append([*key, point, *_normal_ci(point, reps, confidence, 0.0, 1.0),
                     len(steps), int(steps.sum()), int(steps.min()), int(steps.max()), len(g)])
    return pd.DataFrame(rows, columns=cols)


@register_metric(
    "bottom10_sr",
    higher_is_better=True,
    aggregation="per task: mean of the lowest ceil(10%) step SRs; then mean over tasks",
    description="Bottom10%-SR: success rate at the most vulnerable intervention steps (paper Tables 1, 2).",
)
def bottom10_sr(
    records: Records, fraction: float = 0.10, n_boot: int = 1000, seed: int = 0, confidence: float = 0.95
) -> pd.DataFrame:
    """Per (model, method, suite, perturbation): value, ci_low, ci_high, stderr, halfwidth,
    boot_bias, n_tasks, n_cells ((task, step) cells), min_steps / max_steps (steps per task), n_episodes."""
    return _grid_metric(records, _bottom_k_rows(fraction), "bottom10_sr", n_boot, seed, confidence)


@register_metric(
    "mean_sr_over_steps",
    higher_is_better=True,
    aggregation="per task: mean of step SRs; then mean over tasks",
    description="Success rate averaged over all intervention steps (timing-agnostic robustness).",
)
def mean_sr_over_steps(
    records: Records, n_boot: int = 1000, seed: int = 0, confidence: float = 0.95
) -> pd.DataFrame:
    return _grid_metric(records, _mean_rows, "mean_sr_over_steps", n_boot, seed, confidence)


@register_metric(
    "clean_sr",
    higher_is_better=True,
    aggregation="pooled successes / episodes over clean episodes",
    description="Clean success rate with a Wilson interval.",
)
def clean_sr(records: Records, confidence: float = 0.95) -> pd.DataFrame:
    z = _z(confidence)
    sub = _clean(to_frame(records))
    cols = [*CLEAN_GROUP, "value", "ci_low", "ci_high", "stderr", "n_tasks", "n_episodes", "n_success"]
    rows = []
    for key, g in sub.groupby(list(CLEAN_GROUP), sort=True):
        k, n = int(g["success"].sum()), len(g)
        p = k / n
        lo, hi = wilson_interval(k, n, z=z)
        rows.append([*key, p, lo, hi, math.sqrt(p * (1 - p) / n), g["task"].nunique(), n, k])
    return pd.DataFrame(rows, columns=cols)


@register_metric(
    "robustness_drop",
    higher_is_better=False,
    aggregation="clean SR minus Bottom10%-SR (clean and perturbed cells resampled together)",
    description="Points lost at the most vulnerable step (the drop shown in paper Table 1).",
)
def robustness_drop(
    records: Records, fraction: float = 0.10, n_boot: int = 1000, seed: int = 0, confidence: float = 0.95
) -> pd.DataFrame:
    """Clean SR - Bottom10%-SR per (model, method, suite, perturbation); clean episodes are
    resampled within each task, perturbed ones within each (task, step) cell."""
    _check_confidence(confidence)
    df = to_frame(records)
    clean, sub = _clean(df), _perturbed(df)
    reduce = _bottom_k_rows(fraction)
    cols = [*GROUP, "value", "ci_low", "ci_high", "stderr", "halfwidth", "boot_bias", "n_tasks"]
    rows = []
    for key, g in sub.groupby(list(GROUP), sort=True):
        c = clean[(clean["model"] == key[0]) & (clean["method"] == key[1]) & (clean["suite"] == key[2])]
        if c.empty:
            continue
        rng = _rng(seed, "robustness_drop", *key)
        b10, b10_reps = _grid_statistic(g, reduce, n_boot, rng)
        cells = c.groupby("task")["success"].agg(["sum", "count"])
        k, n = cells["sum"].to_numpy(np.int64), cells["count"].to_numpy(np.int64)
        clean_reps = rng.binomial(n[None, :], (k / n)[None, :], size=(n_boot, n.size)).sum(1) / n.sum()
        point = k.sum() / n.sum() - b10
        rows.append([*key, point, *_normal_ci(point, clean_reps - b10_reps, confidence, -1.0, 1.0),
                     g["task"].nunique()])
    return pd.DataFrame(rows, columns=cols)


# --------------------------------------------------------------------------------------------
# Execution lengths (paper Table 3) and cost (paper Figure "Computational cost comparison")
# --------------------------------------------------------------------------------------------


def _ratio_bootstrap(sums: np.ndarray, counts: np.ndarray, n_boot: int, rng, confidence: float):
    total = counts.sum()
    if total == 0:
        return math.nan, math.nan, math.nan, math.nan
    point = float(sums.sum() / total)
    idx = rng.integers(0, sums.size, size=(n_boot, sums.size))
    with np.errstate(invalid="ignore", divide="ignore"):
        reps = sums[idx].sum(1) / counts[idx].sum(1)
    lo, hi = _percentile_ci(reps, confidence)
    finite = reps[np.isfinite(reps)]
    return point, lo, hi, float(finite.std(ddof=1)) if finite.size > 1 else math.nan


@register_metric(
    "execution_length_clean_vs_perturbed",
    higher_is_better=None,
    aggregation="mean selected H over inference calls (ratio of sums over episodes)",
    description="Mean execution length at clean vs. corrupted inference calls (paper Table 3).",
)
def execution_length_clean_vs_perturbed(
    records: Records, n_boot: int = 1000, seed: int = 0, confidence: float = 0.95
) -> pd.DataFrame:
    """Per (model, method, suite, perturbation) and condition in {"clean", "perturbed"}.

    Perturbed calls: ``perturbed_lengths`` of that perturbation's episodes. Clean calls: the other
    lengths of those episodes plus every length of the clean episodes of the same (model, method, suite).
    """
    _check_confidence(confidence)
    df = to_frame(records)
    clean, sub = _clean(df), _perturbed(df)
    cols = [*GROUP, "condition", "value", "ci_low", "ci_high", "stderr", "n_calls", "n_episodes"]
    rows = []

    def sums_counts(series_of_lists):
        lists = list(series_of_lists)
        return (np.array([sum(x) for x in lists], dtype=float), np.array([len(x) for x in lists], dtype=float))

    for key, g in sub.groupby(list(GROUP), sort=True):
        c = clean[(clean["model"] == key[0]) & (clean["method"] == key[1]) & (clean["suite"] == key[2])]
        pert = list(g["perturbed_lengths"])
        rest = [clean_lengths(list(e), list(p)) for e, p in zip(g["execution_lengths"], pert)]
        conditions = {
            "clean": rest + list(c["execution_lengths"]),
            "perturbed": [p for p in pert if p],  # episodes never hit contribute no perturbed call
        }
        for cond, lists in conditions.items():
            s, n = sums_counts(lists)
            point, lo, hi, se = _ratio_bootstrap(s, n, n_boot, _rng(seed, "exec_len", cond, *key), confidence)
            rows.append([*key, cond, point, lo, hi, se, int(n.sum()), sum(1 for x in lists if x)])
    return pd.DataFrame(rows, columns=cols)


COST_QUANTITIES = {
    "inferences_per_episode": "policy inference calls per episode",
    "policy_time_per_chunk_s": "policy_time_s / n_inferences per episode (s per generated chunk incl. selection)",
    "policy_time_per_success_s": "total policy_time_s of a successful episode",
}


@register_metric(
    "cost_summary",
    higher_is_better=False,
    aggregation="mean over episodes; normal-approximation interval",
    description="Inferences per episode, policy time per chunk, cumulative policy time per successful episode.",
)
def cost_summary(
    records: Records, perturbation: str | None = CLEAN, confidence: float = 0.95
) -> pd.DataFrame:
    """Per (model, method, suite) and quantity (``COST_QUANTITIES``), over the episodes of
    ``perturbation`` (clean by default, as in the paper's cost comparison; None: all episodes)."""
    z = _z(confidence)
    df = to_frame(records)
    if perturbation is not None:
        df = df[df["perturbation"] == perturbation]
    cols = [*CLEAN_GROUP, "quantity", "value", "ci_low", "ci_high", "stderr", "halfwidth", "n"]
    rows = []
    for key, g in df.groupby(list(CLEAN_GROUP), sort=True):
        n_inf = g["n_inferences"].to_numpy(float)
        t = g["policy_time_s"].to_numpy(float)
        samples = {
            "inferences_per_episode": n_inf,
            "policy_time_per_chunk_s": t[n_inf > 0] / n_inf[n_inf > 0],
            "policy_time_per_success_s": t[g["success"].to_numpy(bool)],
        }
        for q, x in samples.items():
            n = x.size
            mean = float(x.mean()) if n else math.nan
            se = float(x.std(ddof=1) / math.sqrt(n)) if n >= 2 else math.nan
            rows.append([*key, q, mean, mean - z * se, mean + z * se, se, z * se, n])
    return pd.DataFrame(rows, columns=cols)


# --------------------------------------------------------------------------------------------
# Relative timing (paper Fig. "Perturbation timing", Appendix "Perturbation Timing Analysis")
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RelativeTiming:
    """Heatmap data for one (model, method, suite, perturbation); rows are tasks, columns bins.

    ``sr[i, b]``: SR of task i's episodes whose relative timing falls in bin b (NaN: no episode);
    ``relative = sr / clean_sr`` per task (NaN where clean SR is 0 -- ``clean_zero`` -- or
    missing -- ``clean_missing``); ``argmin_bin[i]``: the bin with the lowest relative SR (earliest
    on ties), None where no bin is finite. ``horizon`` is the step count that maps to 1.0.
    """

    model: str
    method: str
    suite: str
    perturbation: str
    tasks: tuple[str, ...]
    bin_edges: np.ndarray
    sr: np.ndarray
    n_episodes: np.ndarray
    clean_sr: np.ndarray
    clean_zero: np.ndarray
    clean_missing: np.ndarray
    relative: np.ndarray
    argmin_bin: tuple[int | None, ...]
    horizons: dict[str, int]
    horizon_source: dict[str, str]

    def to_frame(self) -> pd.DataFrame:
        rows = []
        for i, task in enumerate(self.tasks):
            for b in range(self.sr.shape[1]):
                rows.append([task, b, self.bin_edges[b], self.bin_edges[b + 1], self.sr[i, b],
                             int(self.n_episodes[i, b]), self.clean_sr[i], self.relative[i, b],
                             bool(self.clean_zero[i]), self.argmin_bin[i] == b])
        return pd.DataFrame(rows, columns=["task", "bin", "lo", "hi", "sr", "n_episodes", "clean_sr",
                                           "relative", "clean_zero", "is_argmin"])


def _horizons(df: pd.DataFrame, max_steps: Mapping[str, int] | None) -> tuple[dict[str, int], dict[str, str]]:
    """Steps that map to relative time 1.0, per origin suite: the ``max_steps`` argument, else the
    largest ``max_episode_steps`` recorded in that suite's rows, else (largest armed step seen) + 1."""
    horizons, source = {}, {}
    for suite, g in df.groupby("origin_suite"):
        if max_steps and suite in max_steps:
            horizons[suite], source[suite] = int(max_steps[suite]), "argument"
        elif "max_episode_steps" in g and g["max_episode_steps"].notna().any():
            horizons[suite], source[suite] = int(g["max_episode_steps"].max()), "records"
        else:
            armed = g["armed_step"].dropna()
            horizons[suite], source[suite] = int(armed.max()) + 1 if len(armed) else 1, "max armed step + 1"
        if horizons[suite] <= 0:
            raise ValueError(f"horizon for suite {suite!r} must be > 0, got {horizons[suite]!r}")
    return horizons, source


@register_metric(
    "relative_timing",
    higher_is_better=True,
    aggregation="per task and relative-timing bin: pooled SR / task clean SR",
    description="Success relative to clean SR across relative perturbation timing (heatmaps).",
)
def relative_timing(
    records: Records,
    n_bins: int = 10,
    perturbation: str = "data_loss",
    max_steps: Mapping[str, int] | None = None,
) -> dict[tuple[str, str, str], RelativeTiming]:
    """{(model, method, suite): RelativeTiming}. Relative timing = armed_step / horizon, binned as
    bin = floor(armed_step * n_bins / horizon) (integer arithmetic), clipped to the last bin.
    Horizons are per suite (see ``_horizons``) and shared by every model and method of the suite."""
    if n_bins < 1:
        raise ValueError(f"n_bins must be >= 1, got {n_bins!r}")
    df = to_frame(records)
    if "origin_suite" not in df:
        df = df.assign(origin_suite=df["suite"])
    horizons, source = _horizons(df, max_steps)
    clean, sub = _clean(df), _perturbed(df)
    sub = sub[sub["perturbation"] == perturbation]
    out = {}
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    for key, g in sub.groupby(["model", "method", "suite"], sort=True):
        c = clean[(clean["model"] == key[0]) & (clean["method"] == key[1]) & (clean["suite"] == key[2])]
        h = g["origin_suite"].map(horizons).to_numpy(np.int64)
        bins = np.minimum(g["armed_step"].to_numpy(np.int64) * n_bins // h, n_bins - 1)
        g = g.assign(_bin=bins)
        order = g.groupby("task")["task_id"].min().reset_index().sort_values(["task_id", "task"])["task"]
        tasks = tuple(order)
        sr = np.full((len(tasks), n_bins), np.nan)
        n_ep = np.zeros((len(tasks), n_bins), dtype=np.int64)
        cells = g.groupby(["task", "_bin"])["success"].agg(["mean", "count"])
        index = {t: i for i, t in enumerate(tasks)}
        for (task, b), row in cells.iterrows():
            sr[index[task], int(b)] = row["mean"]
            n_ep[index[task], int(b)] = row["count"]
        c_sr = c.groupby("task")["success"].mean()
        clean_sr_arr = np.array([c_sr.get(t, np.nan) for t in tasks], dtype=float)
        missing = np.isnan(clean_sr_arr)
        zero = clean_sr_arr == 0.0
        with np.errstate(invalid="ignore", divide="ignore"):
            rel = np.where((zero | missing)[:, None], np.nan, sr / clean_sr_arr[:, None])
        argmin = tuple(int(np.nanargmin(r)) if np.isfinite(r).any() else None for r in rel)
        suites = sorted(set(g["origin_suite"]))
        out[tuple(key)] = RelativeTiming(
            *key, perturbation, tasks, edges, sr, n_ep, clean_sr_arr, zero, missing, rel, argmin,
            {s: horizons[s] for s in suites}, {s: source[s] for s in suites},
        )
    return out
