"""Records (schema, crash-safe JSONL) and metrics on hand-made episode tables."""

import json
import math

import numpy as np
import pytest

from lerobot_care.evaluation import metrics as M
from lerobot_care.evaluation.records import (
    KEY_FIELDS,
    SCHEMA_VERSION,
    EpisodeRecord,
    append_jsonl,
    completed_keys,
    deduplicate,
    read_jsonl,
)


def rec(task="t0", perturbation="data_loss", armed_step=0, episode_index=0, success=True, *, model="pi0",
        method="vanilla", suite="libero_goal", task_id=0, lengths=(10,), perturbed=(), hit="armed",
        policy_time_s=1.0, max_episode_steps=None, seed=None, **schema_v2):
    """One episode; ``schema_v2``: fingerprint, planned_grid, episodes_per_step."""
    clean = perturbation == "clean"
    return EpisodeRecord(
        model=model, method=method, suite=suite, task=task, task_id=task_id, perturbation=perturbation,
        armed_step=None if clean else armed_step,
        hit_step=None if clean else (armed_step if hit == "armed" else hit),
        episode_index=episode_index, seed=1000 + episode_index if seed is None else seed,
        init_state_index=episode_index, success=success, steps=100, n_inferences=len(lengths),
        execution_lengths=list(lengths), policy_time_s=policy_time_s, perturbed_lengths=list(perturbed),
        max_episode_steps=max_episode_steps, **schema_v2,
    )


def cell(task, step, k, n, perturbation="data_loss", successes=None, **kw):
    """n episodes of one grid cell, the first k successful (or those whose index is in ``successes``)."""
    won = set(range(k)) if successes is None else set(successes)
    return [rec(task, perturbation, step, i, i in won, **kw) for i in range(n)]


def clean_cell(task, k, n, successes=None, **kw):
    won = set(range(k)) if successes is None else set(successes)
    return [rec(task, "clean", None, i, i in won, **kw) for i in range(n)]


# Task A: 15 intervention steps; the lowest two step SRs are 0.3 and 0.5 -> 0.4.
K_A = [10, 9, 8, 7, 6, 10, 10, 10, 3, 10, 10, 5, 10, 10, 10]
# Task B: 10 intervention steps; the minimum is 0.1.
K_B = [10, 10, 1, 10, 4, 10, 10, 10, 10, 10]


def grid_table(**kw):
    rows = []
    for s, k in enumerate(K_A):
        rows += cell("A", 10 * s, k, 10, task_id=0, **kw)
    for s, k in enumerate(K_B):
        rows += cell("B", 15 * s, k, 10, task_id=1, **kw)
    return rows


# ---------------------------------------------------------------------------- primitives


def test_bottom_k_counts_ceil_of_ten_percent_at_least_one():
    rates15 = [0.9] * 13 + [0.2, 0.4]
    assert M.bottom_k_sr(rates15) == pytest.approx(0.3)  # lowest 2 of 15
    rates10 = [0.9] * 8 + [0.2, 0.4]
    assert M.bottom_k_sr(rates10) == pytest.approx(0.2)  # lowest 1 of 10: the minimum
    rates11 = [0.9] * 9 + [0.2, 0.4]
    assert M.bottom_k_sr(rates11) == pytest.approx(0.3)  # ceil(1.1) = 2
    assert M.bottom_k_sr([0.7, 0.5, 0.6]) == pytest.approx(0.5)  # < 10 steps: still one
    # 0.28 * 25 == 7.000000000000001 in floats: must be 7 rates, not 8.
    assert M.bottom_k_sr([0.0] * 7 + [0.8] + [1.0] * 17, fraction=0.28) == pytest.approx(0.0)
    assert M.bottom_k_sr([0.4, 0.2], fraction=1e-12) == pytest.approx(0.2)  # never zero rates


def test_bottom_k_with_ties_and_bad_input():
    assert M.bottom_k_sr([0.5, 0.2, 0.2, 0.2, 0.9], fraction=0.4) == pytest.approx(0.2)
    assert M.bottom_k_sr([0.5, 0.2, 0.5, 0.9], fraction=0.5) == pytest.approx(0.35)
    with pytest.raises(ValueError, match="empty"):
        M.bottom_k_sr([])
    with pytest.raises(ValueError, match="fraction"):
        M.bottom_k_sr([0.5], fraction=0.0)
    with pytest.raises(ValueError, match="finite"):
        M.bottom_k_sr([0.5, float("nan")])


@pytest.mark.parametrize(
    "k,n,expected",
    [(5, 10, (0.2366, 0.7634)), (0, 10, (0.0, 0.2775)), (1, 10, (0.0179, 0.4042)), (10, 10, (0.7225, 1.0))],
)
def test_wilson_interval_hand_values(k, n, expected):
    # 5/10: centre 0.5, half = 1.96/1.38416 * sqrt(0.025 + 3.8416/400) = 0.26341.
    assert M.wilson_interval(k, n) == pytest.approx(expected, abs=1e-4)


def test_wilson_rejects_bad_counts():
    with pytest.raises(ValueError, match="n must be"):
        M.wilson_interval(0, 0)
    with pytest.raises(ValueError, match="k must be"):
        M.wilson_interval(11, 10)


# ---------------------------------------------------------------------------- success rates


def test_success_rate_by_step_maps_armed_step_to_rate():
    rows = cell("A", 0, 3, 4) + cell("A", 10, 1, 4) + clean_cell("A", 4, 4)
    out = M.success_rate_by_step(rows)
    assert out == {("pi0", "vanilla", "libero_goal", "A", "data_loss"): {0: 0.75, 10: 0.25}}


def test_bottom10_is_per_task_then_averaged_over_tasks():
    out = M.bottom10_sr(grid_table(), n_boot=200)
    assert len(out) == 1
    row = out.iloc[0]
    # A: mean(0.3, 0.5) = 0.4 (15 steps -> 2); B: min = 0.1 (10 steps -> 1); mean over tasks 0.25.
    assert row["value"] == pytest.approx(0.25)
    assert (row["n_tasks"], row["n_cells"], row["min_steps"], row["max_steps"]) == (2, 25, 10, 15)
    assert (row["n_tasks_planned"], row["n_tasks_excluded"], row["n_tasks_partial"]) == (2, 0, 0)
    assert (row["n_cells_complete"], row["n_cells_planned"], row["n_episodes"]) == (25, 25, 250)
    assert row["ci_low"] < row["value"] < row["ci_high"]
    assert row["stderr"] > 0 and row["selection_bias"] >= 0
    # The upper bound carries the selection-bias allowance on top of the value.
    assert row["ci_high"] >= row["value"] + row["selection_bias"]


def test_bottom10_mean_over_three_tasks():
    rows = grid_table() + cell("C", 0, 10, 10, task_id=2)  # C: one step at SR 1.0
    assert M.bottom10_sr(rows, n_boot=20).iloc[0]["value"] == pytest.approx((0.4 + 0.1 + 1.0) / 3)


def test_bottom10_groups_by_model_method_suite_perturbation():
    rows = grid_table() + grid_table(method="care", perturbation="blackout")
    rows += cell("A", 0, 2, 10, method="care")  # care / data_loss: a single cell at SR 0.2
    # care / data_loss covers 1 of the 25 cells that care's blackout grid shows were planned:
    # both tasks' grids are incomplete, so by default it has no Bottom10%-SR ...
    out = M.bottom10_sr(rows, n_boot=50).set_index(["method", "perturbation"])
    values = out["value"].dropna().to_dict()
    assert values == pytest.approx({("care", "blackout"): 0.25, ("vanilla", "data_loss"): 0.25})
    assert math.isnan(out.loc[("care", "data_loss"), "value"])
    counts = ["n_tasks", "n_tasks_excluded", "n_cells_complete", "n_cells_planned"]
    assert out.loc[("care", "data_loss"), counts].tolist() == [0, 2, 1, 25]
    # ... and with allow_partial it is the mean over the one cell it has, marked partial.
    part = M.bottom10_sr(rows, n_boot=50, allow_partial=True).set_index(["method", "perturbation"])
    assert part["value"].to_dict() == pytest.approx(
        {("care", "blackout"): 0.25, ("care", "data_loss"): 0.2, ("vanilla", "data_loss"): 0.25}
    )
    assert part.loc[("care", "data_loss"), ["n_tasks", "n_tasks_partial", "n_tasks_excluded"]].tolist() == [1, 1, 1]


def test_draws_are_seeded_and_variance_matched():
    a = M.bottom10_sr(grid_table(), n_boot=200, seed=3)
    b = M.bottom10_sr(grid_table(), n_boot=200, seed=3)
    assert a.equals(b)
    assert a.iloc[0]["stderr"] != M.bottom10_sr(grid_table(), n_boot=200, seed=4).iloc[0]["stderr"]
    # One cell, 5/10: Beta(4, 4) has sd sqrt(0.25 / 9) = 0.167, the unbiased binomial-rate estimate.
    one = M.mean_sr_over_steps(cell("A", 0, 5, 10), n_boot=20_000)
    assert one.iloc[0]["stderr"] == pytest.approx(math.sqrt(0.25 / 9), abs=0.003)


def test_rate_draws_have_the_jeffreys_mean_and_a_binomial_variance():
    d = M.rate_draws([0, 5, 10, 1], [10, 10, 10, 1], 200_000, np.random.default_rng(0))
    m = np.array([0.5 / 11, 0.5, 10.5 / 11, 0.75])
    var = m * (1 - m) / np.array([9, 9, 9, 3])  # n = 1: Jeffreys' Beta(1.5, 0.5), variance m(1-m)/3
    np.testing.assert_allclose(d.mean(0), m, atol=2e-3)
    np.testing.assert_allclose(d.var(0), var, rtol=0.03)
    # A quarter of the pseudo-count (a statistic pooling four such cells): mean (s + 1/8) / (n + 1/4).
    q = M.rate_draws([0, 10], [10, 10], 200_000, np.random.default_rng(1), prior_share=0.25)
    np.testing.assert_allclose(q.mean(0), [0.125 / 10.25, 10.125 / 10.25], atol=1e-3)
    np.testing.assert_allclose(M.prior_shares([0.5, 0.25, 0.25], [10, 10, 20]), [0.4, 0.2, 0.4])
    with pytest.raises(ValueError, match="successes <= episodes"):
        M.rate_draws([3], [2], 10, np.random.default_rng(0))


def test_zero_and_full_cells_keep_their_uncertainty():
    # The old Binomial(n, s/n) bootstrap printed 0.0 [0.0, 0.0] here.
    zero = M.bottom10_sr(cell("A", 0, 0, 10) + cell("A", 5, 0, 10), n_boot=20_000).iloc[0]
    assert (zero["value"], zero["ci_low"]) == (0.0, 0.0)
    # One of the two 0/10 cells (2 steps -> lowest 1): the upper 97.5% point of Beta(8/22, 168/22),
    # scipy.stats.beta.ppf(0.975, 8 / 22, 168 / 22) = 0.2503; no selection bias (the halves are 0/5).
    assert zero["selection_bias"] == 0.0
    assert zero["ci_high"] == pytest.approx(0.2503, abs=0.01)
    full = M.bottom10_sr(cell("A", 0, 10, 10), n_boot=20_000).iloc[0]
    # beta.ppf(0.025, 168 / 22, 8 / 22) = 0.7497; the upper bound reaches 1 with the value.
    assert (full["value"], full["ci_high"]) == (1.0, 1.0)
    assert full["ci_low"] == pytest.approx(0.7497, abs=0.01)
    clean = M.clean_sr(clean_cell("A", 0, 10), n_boot=20_000).iloc[0]
    assert (clean["ci_low"], clean["ci_high"]) == pytest.approx((0.0, 0.2503), abs=0.01)
    # 40 tasks at 10/10 pool like 400/400 (one shared pseudo-count), not like 40 cells pulled to 10.5/11.
    many = M.clean_sr([r for t in range(40) for r in clean_cell(f"t{t}", 10, 10, task_id=t)], n_boot=4000).iloc[0]
    assert (many["ci_high"], many["n_episodes"]) == (1.0, 400) and 0.99 < many["ci_low"] < 1.0


def test_replicates_interval_hand_values():
    reps = np.array([0.0, 0.1, 0.2, 0.3, 0.4])  # quantiles 0.025 -> 0.01, 0.975 -> 0.39; mean 0.2
    # Point below the mean: the lower bound also holds the re-centred interval [-0.19, 0.19].
    assert M.Replicates(0.0, reps).interval(0.95) == pytest.approx((0.0, 0.39))
    assert M.Replicates(0.05, reps).interval(0.95, -1.0, 1.0) == pytest.approx((-0.14, 0.39))
    # Point above the mean: the upper bound moves up to 0.39 + 0.2.
    assert M.Replicates(0.4, reps).interval(0.95) == pytest.approx((0.01, 0.59))
    assert M.Replicates(0.4, reps, 0.0, 0.05).interval(0.95) == pytest.approx((0.01, 0.64))
    assert M.Replicates(0.4, reps, 0.05, 0.0).interval(0.95, -1.0, 1.0) == pytest.approx((-0.04, 0.59))
    # 90%: quantiles 0.05 -> 0.02 and 0.95 -> 0.38.
    assert M.Replicates(0.2, reps).interval(0.90) == pytest.approx((0.02, 0.38))
    # A difference takes the other statistic's shifts crosswise.
    d = M.Replicates(0.5, reps, 0.01, 0.02) - M.Replicates(0.2, reps / 2, 0.03, 0.04)
    assert (d.point, d.lo_shift, d.hi_shift) == pytest.approx((0.3, 0.05, 0.05))
    np.testing.assert_allclose(d.reps, reps / 2)


def test_selection_bias_is_cross_fitted():
    # One 0/10 step and fourteen 10/10 steps: both halves select the same steps -> no bias, value 0.5.
    sure = M.bottom10_sr(cell("A", 0, 0, 10) + [r for s in range(1, 15) for r in cell("A", s, 10, 10)], n_boot=50)
    assert (sure.iloc[0]["value"], sure.iloc[0]["selection_bias"]) == (0.5, 0.0)
    # A 0/10 step, one 6/10 step and thirteen 9/10 steps: the 6/10 step is picked partly because its
    # episodes were unlucky; half-splits read it (and the plateau steps) on episodes they did not
    # select on, so the cross-fit sits above the plug-in 0.3.
    rows = cell("A", 0, 0, 10) + cell("A", 1, 6, 10) + [r for s in range(2, 15) for r in cell("A", s, 9, 10)]
    out = M.bottom10_sr(rows, n_boot=500).iloc[0]
    assert out["value"] == pytest.approx(0.3)
    assert out["selection_bias"] > 0.02
    assert out["ci_high"] >= out["value"] + out["selection_bias"]


def test_confidence_changes_every_interval():
    # Mutant guard: a _z or quantile that ignores its confidence prints 95% intervals labelled 90%.
    assert M._z(0.90) == pytest.approx(1.644854, abs=1e-6)
    assert M._z(0.99) == pytest.approx(2.575829, abs=1e-6)
    # One clean task at 5/10 -> Beta(4, 4): scipy.stats.beta.ppf gives [0.1841, 0.8159] at 95%
    # and [0.2253, 0.7747] at 90%.
    rows = clean_cell("A", 5, 10)
    c95 = M.clean_sr(rows, n_boot=40_000).iloc[0]
    c90 = M.clean_sr(rows, n_boot=40_000, confidence=0.90).iloc[0]
    assert (c95["ci_low"], c95["ci_high"]) == pytest.approx((0.1841, 0.8159), abs=0.006)
    assert (c90["ci_low"], c90["ci_high"]) == pytest.approx((0.2253, 0.7747), abs=0.006)
    cost = M.cost_summary(clean_cell("A", 1, 2) + [rec("A", "clean", None, 2, lengths=(10, 10, 10))],
                          confidence=0.90).set_index("quantity").loc["inferences_per_episode"]
    assert cost["halfwidth"] == pytest.approx(1.644854 * cost["stderr"])
    # Grid metrics: the same replicates, so the 90% interval nests strictly inside the 95% one.
    for fn in (M.bottom10_sr, M.mean_sr_over_steps, M.robustness_drop):
        rows = grid_table() + clean_cell("A", 9, 10) + clean_cell("B", 7, 10, task_id=1)
        w95, w90 = (fn(rows, n_boot=300, confidence=c).iloc[0] for c in (0.95, 0.90))
        assert w95["ci_low"] < w90["ci_low"] and w90["ci_high"] < w95["ci_high"], fn.__name__
    with pytest.raises(ValueError, match="confidence"):
        M.clean_sr(rows, confidence=95)


def test_mean_sr_over_steps_weights_tasks_equally():
    out = M.mean_sr_over_steps(grid_table(), n_boot=50)
    # Task means 128/150 and 85/100; the pooled rate 213/250 = 0.852 would differ.
    assert out.iloc[0]["value"] == pytest.approx((128 / 150 + 85 / 100) / 2)
    assert out.iloc[0]["selection_bias"] == 0.0  # a mean over every step selects nothing


def test_clean_sr_pools_tasks():
    rows = clean_cell("A", 4, 5) + clean_cell("B", 1, 5, task_id=1) + clean_cell("A", 5, 5, method="care")
    rows += cell("A", 0, 0, 3)  # perturbed rows are not clean
    out = M.clean_sr(rows, n_boot=20_000).set_index("method")
    assert out.loc["vanilla", "value"] == pytest.approx(0.5)
    assert out.loc["vanilla", "n_tasks"] == 2 and out.loc["vanilla", "n_episodes"] == 10
    # Weights 1/2 each, half the pseudo-count each: m = (4 + 1/4) / 5.5 and (1 + 1/4) / 5.5, variance
    # m (1 - m) / 4 per task.
    m = np.array([4.25 / 5.5, 1.25 / 5.5])
    assert out.loc["vanilla", "stderr"] == pytest.approx(math.sqrt((m * (1 - m) / 4).sum() / 4), rel=0.03)
    assert out.loc["care", "value"] == 1.0 and out.loc["care", "ci_high"] == 1.0


def test_robustness_drop_is_clean_minus_bottom10():
    rows = grid_table() + clean_cell("A", 9, 10) + clean_cell("B", 7, 10, task_id=1)
    out = M.robustness_drop(rows, n_boot=3000).iloc[0]
    b10 = M.bottom10_sr(rows, n_boot=3000).iloc[0]
    assert out["value"] == pytest.approx(0.8 - 0.25)
    assert out["ci_low"] <= 0.55 <= out["ci_high"]
    # Independent draws: var(drop) = var(clean SR) + var(Bottom10%-SR), clean m = 9.25/10.5 and 7.25/10.5.
    m = np.array([9.25 / 10.5, 7.25 / 10.5])
    clean_var = (m * (1 - m) / 9).sum() / 4
    assert out["stderr"] == pytest.approx(math.sqrt(b10["stderr"] ** 2 + clean_var), rel=0.1)
    # Bottom10%-SR's selection-bias allowance widens the drop's *lower* bound.
    assert out["ci_low"] <= out["value"] - b10["selection_bias"]


def test_grid_cells_follow_the_planned_grid_and_episodes():
    plan = dict(planned_grid=[0, 10, 20], episodes_per_step=4)
    rows = cell("A", 0, 2, 4, **plan) + cell("A", 10, 1, 3, **plan)  # step 10: 3 of 4; step 20: never run
    rows += cell("B", 0, 4, 4, task_id=1, **plan) + cell("B", 10, 4, 4, task_id=1, **plan)
    rows += cell("B", 20, 0, 4, task_id=1, **plan) + clean_cell("C", 1, 2, task_id=2, **plan)  # C: clean only
    cells = M.grid_cells(rows).set_index(["task", "armed_step"])
    assert cells["n_episodes"].to_dict() == {("A", 0): 4, ("A", 10): 3, ("A", 20): 0, ("B", 0): 4, ("B", 10): 4,
                                             ("B", 20): 4, ("C", 0): 0, ("C", 10): 0, ("C", 20): 0}
    assert cells["complete"].sum() == 4 and set(cells["planned_episodes"]) == {4}
    cov = M.grid_coverage(rows).iloc[0]
    assert (cov["cells_done"], cov["cells_planned"], cov["tasks_complete"], cov["tasks_planned"]) == (4, 9, 1, 3)
    assert (cov["n_episodes"], cov["n_episodes_planned"]) == (19, 36)
    assert cov["incomplete"][:2] == [("A", 10, 3, 4), ("A", 20, 0, 4)]
    # Bottom10%-SR over B only (the one complete grid: min 0/4); allow_partial adds A's two cells.
    assert M.bottom10_sr(rows, n_boot=20).iloc[0][["value", "n_tasks", "n_tasks_excluded"]].tolist() == [0.0, 1, 2]
    part = M.bottom10_sr(rows, n_boot=20, allow_partial=True).iloc[0]
    assert (part["value"], part["n_tasks"], part["n_tasks_partial"]) == (pytest.approx((1 / 3 + 0) / 2), 2, 1)


def test_grid_cells_without_a_plan_use_the_steps_and_the_fullest_cell():
    # Built by hand (no planned_grid, no episodes_per_step): the task's steps over every
    # perturbation, and as many episodes as the fullest cell of (model, method, suite).
    rows = cell("A", 0, 1, 5) + cell("A", 10, 1, 4) + cell("A", 10, 1, 5, perturbation="blackout")
    cells = M.grid_cells(rows).set_index(["perturbation", "armed_step"])
    assert cells["n_episodes"].to_dict() == {("blackout", 0): 0, ("blackout", 10): 5, ("data_loss", 0): 5,
                                             ("data_loss", 10): 4}
    assert cells["complete"].tolist() == [False, True, True, False]


def test_fingerprint_conflicts_name_model_method_suite():
    rows = cell("A", 0, 1, 2, fingerprint="aa") + cell("A", 10, 1, 2, fingerprint="bb")
    rows += cell("A", 0, 1, 2, fingerprint="cc", method="care")
    rows += cell("A", 0, 1, 2, fingerprint="dd", suite="libero_10")  # another suite: its own protocol
    assert M.fingerprint_conflicts(rows) == {("pi0", "vanilla", "libero_goal"): {"aa": 2, "bb": 2}}
    assert M.fingerprint_conflicts(cell("A", 0, 1, 2)) == {}  # hand-built rows: one (empty) fingerprint


def test_paired_difference_uses_the_pairs():
    # Clean: care wins episodes 0-6, vanilla 0-3: joint counts (both 4, care only 3, vanilla only 0, neither 3).
    nested = clean_cell("A", 7, 10, method="care") + clean_cell("A", 4, 10)
    # Same marginals, crossed pairs: care 0-6, vanilla 6-9 -> (1, 6, 3, 0).
    crossed = clean_cell("A", 7, 10, method="care") + clean_cell("A", 0, 10, successes=range(6, 10))
    sd = {}
    for name, rows in (("nested", nested), ("crossed", crossed)):
        out = M.paired_difference(rows, n_boot=40_000).iloc[0]
        key = (out["method"], out["reference"], out["perturbation"], out["metric"])
        assert key == ("care", "vanilla", "clean", "clean_sr")
        assert (out["value"], out["method_value"], out["reference_value"]) == pytest.approx((0.3, 0.7, 0.4))
        assert (out["n_pairs"], out["n_unpaired"]) == (10, 0)
        sd[name] = out["stderr"]
    # Dirichlet with mean m = (c + 1/4) / 11, concentration 8: var(care - vanilla) =
    # (m10 + m01 - (m10 - m01)^2) / 9. Ignoring the pairs would give sqrt((m_c(1-m_c) + m_v(1-m_v)) / 9) = 0.226.
    for name, (m10, m01) in (("nested", (3.25 / 11, 0.25 / 11)), ("crossed", (6.25 / 11, 3.25 / 11))):
        assert sd[name] == pytest.approx(math.sqrt((m10 + m01 - (m10 - m01) ** 2) / 9), abs=0.006), name


def test_paired_difference_counts_unpaired_and_takes_a_reference():
    rows = clean_cell("A", 3, 5, method="care") + clean_cell("A", 2, 4)  # care's episode 4 has no pair
    rows += [rec("A", "clean", None, 9, True, method="care"), rec("A", "clean", None, 9, True, seed=7)]  # seeds differ
    rows += clean_cell("A", 5, 5, method="fixed_h5")
    out = M.paired_difference(rows, n_boot=100).set_index("method")
    assert out.loc["care", ["n_pairs", "n_unpaired"]].tolist() == [4, 3]
    assert out.loc["care", "value"] == pytest.approx(3 / 4 - 2 / 4)
    other = M.paired_difference(rows, reference="fixed_h5", n_boot=100).set_index("method")
    assert set(other.index) == {"care", "vanilla"} and set(other["reference"]) == {"fixed_h5"}
    assert other.loc["vanilla", "value"] == pytest.approx(2 / 4 - 1.0)
    assert M.paired_difference(rows, reference="aac").empty


def test_paired_bottom10_difference_of_identical_outcomes_is_centred_and_not_collapsed():
    rows = grid_table() + grid_table(method="care")
    out = M.paired_difference(rows, n_boot=500).set_index("metric").loc["bottom10_sr"]
    assert out["value"] == 0.0 and out["n_pairs"] == 250 and out["n_tasks"] == 2
    assert out["ci_low"] < 0.0 < out["ci_high"]
    # Only care's grid of task B is incomplete: the paired Bottom10%-SR uses task A alone.
    gone = ("care", "B", 0, 9)
    short = [r for r in rows if (r.method, r.task, r.armed_step, r.episode_index) != gone]
    out = M.paired_difference(short, n_boot=100).set_index("metric").loc["bottom10_sr"]
    assert (out["n_tasks"], out["method_value"]) == (1, pytest.approx(0.4))


def test_success_rate_curve_averages_tasks_at_each_step():
    rows = cell("A", 0, 2, 4) + cell("A", 10, 4, 4) + cell("B", 0, 1, 4, task_id=1)
    out = M.success_rate_curve(rows, n_boot=200).set_index("armed_step")
    assert out["value"].to_dict() == pytest.approx({0: (0.5 + 0.25) / 2, 10: 1.0})
    assert out["n_tasks"].to_dict() == {0: 2, 10: 1}
    assert (out["ci_low"] < out["value"]).all() and out.loc[10, "ci_high"] == 1.0


def test_duplicate_keys_are_refused():
    rows = cell("A", 0, 1, 2) + cell("A", 0, 1, 1)
    with pytest.raises(ValueError, match="share a key"):
        M.bottom10_sr(rows)


# ---------------------------------------------------------------------------- lengths, cost


def test_execution_length_clean_vs_perturbed_convention():
    rows = [
        rec("A", "data_loss", 10, 0, lengths=(10, 2, 10), perturbed=(2,)),
        rec("A", "data_loss", 20, 0, lengths=(10, 10, 1), perturbed=(1,)),
        rec("A", "data_loss", 90, 0, lengths=(10, 10), hit=None),  # ended before the armed step
        rec("A", "clean", None, 0, lengths=(10, 10, 5)),
    ]
    out = M.execution_length_clean_vs_perturbed(rows, n_boot=100).set_index("condition")
    # clean calls: 10,10 + 10,10 + 10,10 + 10,10,5 -> 85 / 9; perturbed calls: 2, 1 -> 1.5.
    assert out.loc["clean", "value"] == pytest.approx(85 / 9)
    assert out.loc["perturbed", "value"] == pytest.approx(1.5)
    assert (out.loc["clean", "n_calls"], out.loc["perturbed", "n_calls"]) == (9, 2)
    assert out.loc["perturbed", "n_episodes"] == 2
    assert out.loc["perturbed", "ci_low"] <= 1.5 <= out.loc["perturbed", "ci_high"]


def test_cost_summary_over_clean_episodes():
    rows = [
        rec("A", "clean", None, 0, True, lengths=(5, 5), policy_time_s=0.4),
        rec("A", "clean", None, 1, False, lengths=(5, 5, 5, 5), policy_time_s=1.2),
        rec("A", "data_loss", 0, 0, True, lengths=(1,) * 9, policy_time_s=9.0),  # not clean: ignored
    ]
    out = M.cost_summary(rows).set_index("quantity")
    assert out.loc["inferences_per_episode", "value"] == pytest.approx(3.0)
    assert out.loc["inferences_per_episode", "stderr"] == pytest.approx(1.0)  # sd sqrt2 / sqrt2
    assert out.loc["policy_time_per_chunk_s", "value"] == pytest.approx((0.2 + 0.3) / 2)
    assert out.loc["policy_time_per_success_s", "value"] == pytest.approx(0.4)
    assert out.loc["policy_time_per_success_s", "n"] == 1
    assert math.isnan(out.loc["policy_time_per_success_s", "ci_low"])  # one sample: no interval


# ---------------------------------------------------------------------------- relative timing


def timing_table(**kw):
    rows = clean_cell("a", 2, 4, task_id=0, **kw) + clean_cell("b", 0, 2, task_id=1, **kw)
    rows += cell("a", 0, 1, 2, **kw) + cell("a", 5, 0, 2, **kw)  # bin 0: 1/4
    rows += cell("a", 10, 2, 2, **kw)  # bin 1 (10 * 10 // 100 = 1): 1.0
    rows += cell("a", 55, 0, 2, **kw) + cell("a", 80, 0, 2, **kw)  # bins 5 and 8: 0 (tie)
    rows += cell("a", 99, 1, 2, **kw)  # bin 9: 0.5
    rows += cell("b", 20, 1, 2, task_id=1, **kw)  # task b: zero clean SR
    rows += cell("a", 0, 0, 2, perturbation="blackout", **kw)  # another perturbation: ignored
    return rows


def test_relative_timing_bins_relative_sr_and_argmin():
    out = M.relative_timing(timing_table(), n_bins=10, perturbation="data_loss", max_steps={"libero_goal": 100})
    t = out[("pi0", "vanilla", "libero_goal")]
    assert t.tasks == ("a", "b")
    nan = np.nan
    np.testing.assert_allclose(t.sr[0], [0.25, 1.0, nan, nan, nan, 0.0, nan, nan, 0.0, 0.5])
    np.testing.assert_allclose(t.relative[0], [0.5, 2.0, nan, nan, nan, 0.0, nan, nan, 0.0, 1.0])
    assert t.n_episodes[0].tolist() == [4, 2, 0, 0, 0, 2, 0, 0, 2, 2]
    assert t.argmin_bin == (5, None)  # earliest of the tied minima; none for zero clean SR
    assert t.clean_sr.tolist() == [0.5, 0.0] and t.clean_zero.tolist() == [False, True]
    assert t.sr[1, 2] == 0.5 and np.isnan(t.relative[1]).all()
    assert t.horizons == {"libero_goal": 100} and t.horizon_source == {"libero_goal": "argument"}


def test_relative_timing_horizon_sources():
    derived = M.relative_timing(timing_table())[("pi0", "vanilla", "libero_goal")]
    assert derived.horizon_source == {"libero_goal": "max armed step + 1"}  # 99 + 1 = 100
    assert derived.argmin_bin == (5, None)
    recorded = M.relative_timing(timing_table(max_episode_steps=200))[("pi0", "vanilla", "libero_goal")]
    assert recorded.horizons == {"libero_goal": 200} and recorded.horizon_source == {"libero_goal": "records"}
    # Horizon 200: steps 0, 5, 10 -> bin 0; 55 -> 2; 80 -> 4; 99 -> 4.
    assert recorded.n_episodes[0].tolist() == [6, 0, 2, 0, 4, 0, 0, 0, 0, 0]
    assert recorded.argmin_bin[0] == 2


def test_relative_timing_bins_by_the_step_hit():
    rows = clean_cell("a", 2, 2)
    rows += [rec("a", "data_loss", 0, 0, False, hit=60), rec("a", "data_loss", 0, 1, True, hit=60)]  # hit later
    rows += [rec("a", "data_loss", 90, 0, True, hit=None)]  # never hit: binned at its armed step
    rows += [rec("a", "data_loss", 0, 2, True)]  # fixed H: hit at the armed step
    t = M.relative_timing(rows, max_steps={"libero_goal": 100})[("pi0", "vanilla", "libero_goal")]
    assert t.n_episodes[0].tolist() == [1, 0, 0, 0, 0, 0, 2, 0, 0, 1]
    np.testing.assert_allclose(t.sr[0], [1.0, *[np.nan] * 5, 0.5, np.nan, np.nan, 1.0])
    assert t.n_never_hit == 1


def test_registry_names_directions():
    assert M.METRICS["bottom10_sr"].higher_is_better is True
    assert M.METRICS["paired_difference"].higher_is_better is True
    assert M.METRICS["grid_coverage"].higher_is_better is None
    assert M.METRICS["clean_sr"].fn is M.clean_sr
    assert M.METRICS["cost_summary"].higher_is_better is False
    assert M.METRICS["robustness_drop"].higher_is_better is False
    with pytest.raises(ValueError, match="already registered"):
        M.register_metric("clean_sr", higher_is_better=True, aggregation="", description="")(lambda r: r)


# ---------------------------------------------------------------------------- records / JSONL


def test_record_round_trip_and_validation():
    r = rec("A", "data_loss", 10, 3, lengths=(10, 2, 10), perturbed=(2,))
    d = r.to_dict()
    assert d["schema_version"] == SCHEMA_VERSION
    assert EpisodeRecord.from_dict(json.loads(json.dumps(d))) == r
    assert r.key == ("pi0", "vanilla", "libero_goal", "A", "data_loss", 10, 3)
    assert r.clean_lengths == [10, 10]
    assert len(KEY_FIELDS) == len(r.key)
    with pytest.raises(ValueError, match="clean episodes"):
        EpisodeRecord.from_dict({**rec("A", "clean", None).to_dict(), "armed_step": 5})
    with pytest.raises(ValueError, match="sub-multiset"):
        rec("A", lengths=(10, 10), perturbed=(2,))
    with pytest.raises(ValueError, match="n_inferences"):
        EpisodeRecord.from_dict({**r.to_dict(), "n_inferences": 2})
    with pytest.raises(ValueError, match="schema_version"):
        EpisodeRecord.from_dict({**r.to_dict(), "schema_version": 99})
    with pytest.raises(ValueError, match="unknown"):
        EpisodeRecord.from_dict({**r.to_dict(), "sucess": True})


def test_truncated_last_line_is_ignored_then_repaired_on_append(tmp_path):
    path = tmp_path / "rows.jsonl"
    rows = [rec("A", "data_loss", 0, i) for i in range(3)]
    assert append_jsonl(path, rows) == 3
    data = path.read_bytes()
    path.write_bytes(data[: len(data) - 25])  # a writer killed mid-row
    assert [r.episode_index for r in read_jsonl(path)] == [0, 1]
    append_jsonl(path, [rec("A", "data_loss", 0, 7)])
    lines = path.read_bytes().split(b"\n")
    assert lines[-1] == b"" and all(json.loads(x)["schema_version"] == SCHEMA_VERSION for x in lines[:-1])
    assert [r.episode_index for r in read_jsonl(path)] == [0, 1, 7]


def test_complete_row_missing_only_its_newline_is_kept(tmp_path):
    path = tmp_path / "rows.jsonl"
    append_jsonl(path, [rec("A", "data_loss", 0, i) for i in range(2)])
    path.write_bytes(path.read_bytes()[:-1])
    assert len(read_jsonl(path)) == 2
    append_jsonl(path, [rec("A", "data_loss", 0, 5)])
    assert [r.episode_index for r in read_jsonl(path)] == [0, 1, 5]


def test_corrupt_inner_line_raises(tmp_path):
    path = tmp_path / "rows.jsonl"
    append_jsonl(path, [rec("A", "data_loss", 0, 0)])
    with open(path, "ab") as fh:
        fh.write(b"{not json\n")
    append_jsonl(path, [rec("A", "data_loss", 0, 1)])
    with pytest.raises(ValueError, match=":2: corrupt"):
        read_jsonl(path)


def test_completed_keys_and_deduplicate(tmp_path):
    path = tmp_path / "rows.jsonl"
    assert completed_keys(path) == set() and read_jsonl(path) == []
    append_jsonl(path, [rec("A", "data_loss", 0, 0, False), rec("A", "clean", None, 0)])
    append_jsonl(path, [rec("A", "data_loss", 0, 0, True)])  # a rerun of the same episode
    keys = completed_keys(path)
    assert keys == {("pi0", "vanilla", "libero_goal", "A", "data_loss", 0, 0),
                    ("pi0", "vanilla", "libero_goal", "A", "clean", None, 0)}
    kept, dropped = deduplicate(read_jsonl(path))
    assert dropped == 1 and len(kept) == 2
    assert [r.success for r in kept if r.perturbation == "data_loss"] == [True]  # last one wins
