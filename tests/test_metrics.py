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
        policy_time_s=1.0, max_episode_steps=None):
    clean = perturbation == "clean"
    return EpisodeRecord(
        model=model, method=method, suite=suite, task=task, task_id=task_id, perturbation=perturbation,
        armed_step=None if clean else armed_step,
        hit_step=None if clean else (armed_step if hit == "armed" else hit),
        episode_index=episode_index, seed=1000 + episode_index, init_state_index=episode_index,
        success=success, steps=100, n_inferences=len(lengths), execution_lengths=list(lengths),
        policy_time_s=policy_time_s, perturbed_lengths=list(perturbed), max_episode_steps=max_episode_steps,
    )


def cell(task, step, k, n, perturbation="data_loss", **kw):
    """n episodes of one grid cell, the first k successful."""
    return [rec(task, perturbation, step, i, i < k, **kw) for i in range(n)]


def clean_cell(task, k, n, **kw):
    return [rec(task, "clean", None, i, i < k, **kw) for i in range(n)]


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
    assert row["n_episodes"] == 250
    assert row["ci_low"] <= row["value"] <= row["ci_high"]
    assert row["stderr"] > 0
    assert row["halfwidth"] == pytest.approx(1.959964 * row["stderr"], rel=1e-5)


def test_bottom10_mean_over_three_tasks():
    rows = grid_table() + cell("C", 0, 10, 10, task_id=2)  # C: one step at SR 1.0
    assert M.bottom10_sr(rows, n_boot=20).iloc[0]["value"] == pytest.approx((0.4 + 0.1 + 1.0) / 3)


def test_bottom10_groups_by_model_method_suite_perturbation():
    rows = grid_table() + grid_table(method="care", perturbation="blackout")
    rows += cell("A", 0, 2, 10, method="care")  # care / data_loss: a single cell at SR 0.2
    out = M.bottom10_sr(rows, n_boot=50).set_index(["method", "perturbation"])["value"]
    assert out.to_dict() == pytest.approx(
        {("care", "blackout"): 0.25, ("care", "data_loss"): 0.2, ("vanilla", "data_loss"): 0.25}
    )


def test_bootstrap_is_seeded_and_resamples_episodes_within_cells():
    a = M.bottom10_sr(grid_table(), n_boot=200, seed=3)
    b = M.bottom10_sr(grid_table(), n_boot=200, seed=3)
    assert a.equals(b)
    assert a.iloc[0]["stderr"] != M.bottom10_sr(grid_table(), n_boot=200, seed=4).iloc[0]["stderr"]
    # One cell, 5/10: resampling 10 episodes gives sd sqrt(0.25 / 10) = 0.158.
    one = M.mean_sr_over_steps(cell("A", 0, 5, 10), n_boot=4000)
    assert one.iloc[0]["stderr"] == pytest.approx(math.sqrt(0.025), abs=0.01)
    # All-success cells carry no sampling noise.
    sure = M.bottom10_sr(cell("A", 0, 10, 10) + cell("A", 5, 10, 10), n_boot=100)
    assert sure.iloc[0]["stderr"] == 0.0


def test_mean_sr_over_steps_weights_tasks_equally():
    out = M.mean_sr_over_steps(grid_table(), n_boot=50)
    # Task means 128/150 and 85/100; the pooled rate 213/250 = 0.852 would differ.
    assert out.iloc[0]["value"] == pytest.approx((128 / 150 + 85 / 100) / 2)


def test_clean_sr_with_wilson_interval():
    rows = clean_cell("A", 4, 5) + clean_cell("B", 1, 5, task_id=1) + clean_cell("A", 5, 5, method="care")
    rows += cell("A", 0, 0, 3)  # perturbed rows are not clean
    out = M.clean_sr(rows).set_index("method")
    assert out.loc["vanilla", "value"] == pytest.approx(0.5)
    assert (out.loc["vanilla", "ci_low"], out.loc["vanilla", "ci_high"]) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert out.loc["vanilla", "n_tasks"] == 2 and out.loc["vanilla", "n_episodes"] == 10
    assert out.loc["care", "value"] == 1.0


def test_robustness_drop_is_clean_minus_bottom10():
    rows = grid_table() + clean_cell("A", 9, 10) + clean_cell("B", 7, 10, task_id=1)
    out = M.robustness_drop(rows, n_boot=3000).iloc[0]
    assert out["value"] == pytest.approx(0.8 - 0.25)
    assert out["ci_low"] <= 0.55 <= out["ci_high"]
    # Clean and perturbed noise add: var(drop) = var(clean SR) + var(Bottom10%-SR).
    b10_se = M.bottom10_sr(rows, n_boot=3000).iloc[0]["stderr"]
    assert out["stderr"] == pytest.approx(math.sqrt(b10_se**2 + 0.8 * 0.2 / 20), rel=0.1)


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


def test_registry_names_directions():
    assert M.METRICS["bottom10_sr"].higher_is_better is True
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
