"""Coverage by simulation: nominal 95% intervals for clean SR, Bottom10%-SR and paired differences
hold the truth at least 90% of the time, on tasks with cells near and at 0 and 1.

Runs a small version of ``benchmarks/interval_coverage.py`` (the README table is its full run); the
"before" intervals (the Binomial(n, s/n) bootstrap) are checked to fail here, so these scenarios
do catch an interval that collapses at 0/n or ignores the selection bias of the lowest steps.
"""

import importlib.util
from pathlib import Path

import pytest

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "interval_coverage.py"
_spec = importlib.util.spec_from_file_location("interval_coverage", _PATH)
cov = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(cov)

SIMS, BOOT = 200, 300  # coverage estimates to about +-0.015 at 95%; deterministic (seeded)


@pytest.mark.parametrize(
    "scenario,n_tasks",
    [("separated", 1), ("separated", 8), ("one_vulnerable", 8), ("zero_one", 8), ("near_zero_0.02", 8),
     ("equal_0.98", 8), ("mixture", 8)],
)
def test_clean_and_bottom10_intervals_cover_the_truth(scenario, n_tasks):
    r = cov.coverage(scenario, n_tasks, SIMS, BOOT, seed=1)
    assert r["cov_clean"] >= 0.90, r
    assert r["cov_b10"] >= 0.90, r
    assert r["width_b10"] > 0.0 and r["width_clean"] > 0.0  # never collapses


def test_the_former_bootstrap_fails_these_scenarios():
    # 0/10 vulnerable cells: zero width; a plateau of near-ties: the lowest is biased low.
    near_zero = cov.coverage("near_zero_0.02", 8, 100, BOOT, seed=1)
    plateau = cov.coverage("one_vulnerable", 8, 100, BOOT, seed=1)
    assert near_zero["cov_b10_before"] < 0.5 and near_zero["width_b10_before"] == 0.0
    assert plateau["cov_b10_before"] < 0.5


@pytest.mark.parametrize("a,b", [("one_vulnerable", "one_vulnerable"), ("separated", "equal_0.5")])
def test_paired_differences_cover_the_truth(a, b):
    r = cov.paired_coverage(a, b, 8, 100, BOOT, seed=1)
    assert r["cov_clean"] >= 0.90, r
    assert r["cov_b10"] >= 0.90, r


def test_truth_is_the_mean_of_the_lowest_true_probabilities():
    import numpy as np

    p = np.array([[0.9] * 13 + [0.2, 0.4], [0.5] * 10 + [0.1] * 5])  # lowest 2 of 15 each
    assert cov.truth_bottom10(p) == pytest.approx(((0.2 + 0.4) / 2 + 0.1) / 2)
