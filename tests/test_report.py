"""report.md and figures rendered from a hand-made table of episode records."""

import json
import re
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
from test_metrics import K_A, K_B, cell, clean_cell

from lerobot_care.evaluation import metrics as M
from lerobot_care.evaluation.records import append_jsonl
from lerobot_care.evaluation.report import (
    ReportConfig,
    heatmap_panels,
    main,
    normalize_flags,
    relative_heatmaps,
    render_report,
)

PNG = b"\x89PNG\r\n\x1a\n"
IV = r"\[-?\d+\.\d, -?\d+\.\d\]"  # an interval "[lo, hi]"


def table(suite="libero_goal", **extra):
    rows = []
    kw = dict(suite=suite, **extra)
    # vanilla (H = 10): clean 16/20 = 80.0; Bottom10%-SR 25.0 (task A 0.4, task B 0.1).
    rows += clean_cell("A", 8, 10, task_id=0, lengths=(10, 10), policy_time_s=0.5, **kw)
    rows += clean_cell("B", 8, 10, task_id=1, lengths=(10, 10), policy_time_s=0.5, **kw)
    for s, k in enumerate(K_A):
        rows += cell("A", 10 * s, k, 10, task_id=0, lengths=(10, 10), perturbed=(10,), **kw)
    for s, k in enumerate(K_B):
        rows += cell("B", 15 * s, k, 10, task_id=1, lengths=(10, 10), perturbed=(10,), **kw)
    # care: clean 14/20 = 70.0; every step at 5/10 -> Bottom10%-SR 50.0; H = 1 at the hit call.
    care = dict(method="care", **kw)
    rows += clean_cell("A", 7, 10, task_id=0, lengths=(12, 8), **care)
    rows += clean_cell("B", 7, 10, task_id=1, lengths=(12, 8), **care)
    for task, tid in (("A", 0), ("B", 1)):
        for s in range(10):
            rows += cell(task, 10 * s, 5, 10, task_id=tid, lengths=(10, 1), perturbed=(1,), **care)
    # fixed_h1 / fixed_h5 for the SR-vs-H plot.
    for h, k in ((1, 9), (5, 6)):
        fx = dict(method=f"fixed_h{h}", **kw)
        rows += clean_cell("A", k, 10, task_id=0, lengths=(h,), **fx)
        for s in range(10):
            rows += cell("A", 10 * s, k - 1, 10, task_id=0, lengths=(h,), perturbed=(h,), **fx)
    return rows


def section(md: str, title: str) -> str:
    start = md.index(title)
    nxt = md.find("\n### ", start + 1)
    return md[start: nxt if nxt >= 0 else len(md)]


def row(md: str, prefix: str) -> str:
    lines = [ln for ln in md.splitlines() if ln.startswith(prefix)]
    assert len(lines) == 1, (prefix, lines)
    return lines[0]


def pct(frame: pd.DataFrame, signed=False, **match) -> str:
    """The "v [lo, hi]" text a metrics row renders to."""
    sel = frame
    for k, v in match.items():
        sel = sel[sel[k] == v]
    r = sel.iloc[0]
    v = f"{r['value'] * 100:+.1f}" if signed else f"{r['value'] * 100:.1f}"
    return f"{v} [{r['ci_low'] * 100:.1f}, {r['ci_high'] * 100:.1f}]"


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    rows = table()
    rows.append(rows[0])  # one duplicated key
    path = render_report(rows, out, command="make report", n_boot=100, max_steps={"libero_goal": 150})
    return out, path.read_text(), len(rows) - 1


def test_header_states_count_schema_and_command(rendered):
    _, md, n = rendered
    assert f"records: {n} episodes (schema version 2); 1 duplicated keys dropped" in md
    assert "- command: `make report`" in md
    assert "- intervals (95%): `value [low, high]` from 100 replicates" in md
    assert "use complete grids only" in md


def test_table1_reference_clean_bottom10_and_drop(rendered):
    _, md, _ = rendered
    t1 = section(md, "### Table 1")
    r = row(t1, "| pi0 |")
    clean = M.clean_sr(table(), n_boot=100)
    assert f"| {pct(clean, method='vanilla')} |" in r
    assert r.startswith("| pi0 | 80.0 [")
    assert re.search(rf"\| 25\.0 {IV} \(drop 55\.0 {IV}\) \|", r)
    assert "care" not in t1


def test_table2_rows_model_by_method_with_paired_differences(rendered):
    _, md, _ = rendered
    t2 = section(md, "### Table 2")
    assert row(t2, "| Model |") == "| Model | Method | Clean | Δ clean vs vanilla | data_loss | Δ data_loss |"
    vanilla = row(t2, "| pi0 | vanilla |")
    assert re.fullmatch(rf"\| pi0 \| vanilla \| 80\.0 {IV} \| ref \| 25\.0 {IV} \| ref \|", vanilla)
    # care - vanilla: clean 14/20 vs 16/20 over the same 20 episode keys; Bottom10%-SR over the 4
    # step cells of task B both grids have (0, 30, 60, 90) and task A's 10.
    care = row(t2, "| pi0 | care |")
    pattern = rf"\| pi0 \| care \| 70\.0 {IV} \| -10\.0 {IV} \| 50\.0 {IV} \| \+\d+\.\d {IV} \(170 unpaired\) \|"
    assert re.fullmatch(pattern, care), care
    diffs = M.paired_difference(table(), n_boot=100)
    assert pct(diffs, signed=True, method="care", perturbation="clean") in care
    order = [ln.split("|")[2].strip() for ln in t2.splitlines() if ln.startswith("| pi0 |")]
    assert order == ["vanilla", "fixed_h1", "fixed_h5", "care"]
    s1 = section(md, "### Table S1")
    assert "| pi0 | vanilla | 85.2 [" in s1  # (128/150 + 85/100) / 2


def test_table3_and_cost(rendered):
    _, md, _ = rendered
    t3 = section(md, "### Table 3")
    assert row(t3, "| pi0 | care | data_loss |") == (
        "| pi0 | care | data_loss | 10.00 [10.00, 10.00] | 1.00 [1.00, 1.00] | 200 |"
    )
    assert "| pi0 | vanilla | data_loss | 10.00 [10.00, 10.00] | 10.00 [10.00, 10.00] | 250 |" in t3
    cost = section(md, "### Cost")
    assert row(cost, "| pi0 | vanilla |") == "| pi0 | vanilla | 2.00 ± 0.00 | 250.0 ± 0.0 | 0.50 ± 0.00 | 20 |"


def test_coverage_table_all_complete(rendered):
    _, md, _ = rendered
    cov = section(md, "### Coverage")
    assert row(cov, "| pi0 | vanilla |") == "| pi0 | vanilla | data_loss | 25/25 | 2/2 | 250/250 | — |"
    assert row(cov, "| pi0 | care |") == "| pi0 | care | data_loss | 20/20 | 2/2 | 200/200 | — |"


def test_figures_exist_and_are_linked(rendered):
    out, md, _ = rendered
    figs = [out / "figures" / name for name in
            ("timing_libero_goal_data_loss.png", "sr_vs_h_libero_goal.png", "sr_by_step_libero_goal.png")]
    for png in figs:
        assert png.read_bytes()[:8] == PNG and png.stat().st_size > 5000
        assert f"(figures/{png.name})" in md
    assert "step hit / 150 (horizon from argument)" in md
    assert "binned at its armed step (0 such episodes)" in md
    assert "Values are raw SR (LIBERO convention)." in md


def test_summary_json_matches_tables(rendered):
    out, _, n = rendered
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_records"] == n and summary["schema_version"] == 2
    scope = summary["scopes"]["libero_goal"]
    b10 = {r["method"]: r["value"] for r in scope["bottom10_sr"]}
    assert b10["vanilla"] == pytest.approx(0.25) and b10["care"] == pytest.approx(0.5)
    assert {r["metric"] for r in scope["paired_difference"]} == {"clean_sr", "bottom10_sr"}
    assert {r["cells_planned"] for r in scope["grid_coverage"] if r["method"] == "vanilla"} == {25}
    assert summary["settings"]["reference"] == "vanilla" and summary["settings"]["allow_partial"] is False


def test_suites_sharing_a_prefix_get_a_pooled_section(tmp_path):
    rows = [r for r in table("libero_goal") if r.method == "vanilla"]
    rows += [r for r in table("libero_object") if r.method == "vanilla"]
    md = render_report(rows, tmp_path, n_boot=20, timing_perturbations=[]).read_text()
    pooled = md[md.index("## libero (pooled: libero_goal, libero_object)"):]
    assert pooled.startswith("## libero (pooled: libero_goal, libero_object)\n\n4 tasks;")
    assert "| pi0 | vanilla | 80.0 [" in pooled and "| 25.0 [" in pooled
    assert not list((tmp_path / "figures").glob("timing_*"))


# ---------------------------------------------------------------------------- protocol integrity


def test_mixed_fingerprints_are_refused_unless_allowed(tmp_path):
    rows = [r for r in table(fingerprint="0123456789abcdef") if r.method in ("vanilla", "care")]
    rows = [r if not (r.method == "care" and r.task == "B") else
            replace(r, fingerprint="fedcba9876543210") for r in rows]
    with pytest.raises(ValueError) as err:
        render_report(rows, tmp_path / "a", n_boot=20)
    msg = str(err.value)
    assert "('pi0', 'care')" in msg and "'libero_goal'" in msg
    assert "0123456789abcdef (110 rows)" in msg and "fedcba9876543210 (110 rows)" in msg
    assert "vanilla" not in msg.split("\n")[1]  # only the offending (model, method) is named
    assert not (tmp_path / "a" / "report.md").exists()
    md = render_report(rows, tmp_path / "b", n_boot=20, allow_mixed_fingerprints=True).read_text()
    assert "**mixed fingerprints pooled** (allow_mixed_fingerprints)" in md and "fedcba9876543210 (110 rows)" in md
    summary = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert summary["mixed_fingerprints"][0]["method"] == "care"


def test_incomplete_cells_are_marked_and_excluded_unless_allow_partial(tmp_path):
    plan_a = dict(planned_grid=[10 * s for s in range(15)], episodes_per_step=10)
    rows = [r for r in table() if r.method == "vanilla"]
    rows = [replace(r, **plan_a) if r.task == "A" else r for r in rows]
    # Task A: one episode of step 30 is missing.
    rows = [r for r in rows if not (r.task == "A" and r.armed_step == 30 and r.episode_index == 9)]
    md = render_report(rows, tmp_path / "strict", n_boot=50).read_text()
    cov = section(md, "### Coverage")
    assert row(cov, "| pi0 | vanilla |") == "| pi0 | vanilla | data_loss | 24/25 | 1/2 | 249/250 | A@30: 9/10 |"
    t2 = row(section(md, "### Table 2"), "| pi0 | vanilla |")
    assert re.search(rf"\| 10\.0 {IV} †\(1/2\) \|", t2), t2  # task B only: its minimum 0.1
    assert "† over the tasks with a complete grid" in section(md, "### Table 2")
    md = render_report(rows, tmp_path / "partial", n_boot=50, allow_partial=True).read_text()
    assert "**allow_partial**: grid metrics also use incomplete grids" in md
    t2 = row(section(md, "### Table 2"), "| pi0 | vanilla |")
    # Task A with 3/9 at step 80: still the lowest two 0.3 and 0.5 -> (0.4 + 0.1) / 2.
    assert re.search(rf"\| 25\.0 {IV} ‡\(1 partial\) \|", t2), t2
    assert "‡ includes incomplete grids" in md


def test_reference_method_is_selectable(tmp_path):
    md = render_report(table(), tmp_path, n_boot=20, reference="fixed_h5", timing_perturbations=[]).read_text()
    assert "### Table 1 — fixed_h5:" in md
    t2 = section(md, "### Table 2")
    assert row(t2, "| Model |").startswith("| Model | Method | Clean | Δ clean vs fixed_h5 |")
    assert re.search(rf"\| pi0 \| fixed_h5 \| 60\.0 {IV} \| ref \|", t2)
    assert re.search(rf"\| pi0 \| fixed_h1 \| 90\.0 {IV} \| \+30\.0 {IV} \|", t2)  # 9/10 vs 6/10, paired


# ---------------------------------------------------------------------------- heatmaps


def _timing(model, method, sr, clean_sr, suite="metaworld_mt50", tasks=("t0", "t1")):
    sr = np.asarray(sr, dtype=float)
    clean = np.asarray(clean_sr, dtype=float)
    with np.errstate(all="ignore"):
        rel = np.where((clean == 0)[:, None], np.nan, sr / clean[:, None])
    return M.RelativeTiming(model, method, suite, "data_loss", tasks, np.linspace(0, 1, sr.shape[1] + 1), sr,
                            np.ones(sr.shape, int), clean, clean == 0, np.isnan(clean), rel, (None,) * len(tasks),
                            {suite: 100}, {suite: "argument"})


def test_heatmap_conventions_and_equal_weight_average():
    assert relative_heatmaps("metaworld_mt50") and not relative_heatmaps("libero_goal")
    a = _timing("pi0", "vanilla", [[0.2, 0.4], [0.5, 1.0]], [0.8, 0.0])
    b = _timing("pi05", "vanilla", [[0.6, 0.2], [0.5, 0.5]], [0.4, 0.0])
    raw = heatmap_panels([a, b], relative=False)
    assert [p.model for p in raw] == ["pi0", "pi05", "average"]
    np.testing.assert_allclose(raw[2].values, [[0.4, 0.3], [0.5, 0.75]])  # mean over the two models
    assert raw[2].box == (1, 0) and raw[0].box == (0, 0)  # task-wise minimum, earliest on ties
    assert set(raw[0].hatch) == {""}  # raw SR: no hatching
    rel = heatmap_panels([a, b], relative=True)
    np.testing.assert_allclose(rel[0].values[0], [0.25, 0.5])
    np.testing.assert_allclose(rel[2].values[0], [(0.25 + 1.5) / 2, (0.5 + 0.5) / 2])
    assert rel[0].hatch == ("", "///") and rel[2].hatch == ("", "///")  # zero clean SR in every model
    assert np.isnan(rel[2].values[1]).all() and rel[2].box == (1, None)
    assert len(heatmap_panels([a], relative=True)) == 1  # one model: no average panel


def test_metaworld_heatmap_is_relative_with_zero_clean_tasks_hatched(tmp_path):
    rows = []
    for model in ("pi0", "pi05"):
        rows += clean_cell("push", 2, 2, suite="metaworld_mt50", model=model)
        rows += clean_cell("reach", 0, 2, suite="metaworld_mt50", model=model, task_id=1)
        for task, tid in (("push", 0), ("reach", 1)):
            for s in (0, 150):
                rows += cell(task, s, 1, 2, suite="metaworld_mt50", model=model, task_id=tid, max_episode_steps=300)
    md = render_report(rows, tmp_path, n_boot=20).read_text()
    assert "Values are SR relative to the task's clean SR (Meta-World convention)." in md
    assert "The last row is the equal-weight average over models." in md
    assert "Zero clean SR (excluded, hatched): reach." in md
    assert (tmp_path / "figures" / "timing_metaworld_mt50_data_loss.png").read_bytes()[:8] == PNG


# ---------------------------------------------------------------------------- confidence


def test_confidence_is_used_and_labelled(tmp_path):
    rows = [r for r in table() if r.method in ("vanilla", "care")]
    md = render_report(rows, tmp_path, n_boot=200, confidence=0.90, timing_perturbations=[]).read_text()
    assert "- intervals (90%)" in md and "95%" not in md
    t2 = row(section(md, "### Table 2"), "| pi0 | vanilla |")
    c90 = M.clean_sr(rows, n_boot=200, confidence=0.90)
    c95 = M.clean_sr(rows, n_boot=200, confidence=0.95)
    assert f"| {pct(c90, method='vanilla')} |" in t2 and pct(c95, method="vanilla") not in t2


# ---------------------------------------------------------------------------- CLI


def test_cli_reads_rows_and_records_its_command(tmp_path, capsys):
    rows = [r for r in table() if r.method in ("vanilla", "care")]
    a, b = tmp_path / "a.jsonl", tmp_path / "b.jsonl"
    append_jsonl(a, [r for r in rows if r.method == "vanilla"])
    append_jsonl(b, [r for r in rows if r.method == "care"])
    out = tmp_path / "out"
    argv = [f"--rows={a},{b}", f"--out={out}", "--n_boot=20", "--max_steps={libero_goal: 300}"]
    assert main(argv) == 0
    md = (out / "report.md").read_text()
    assert f"- command: `lerobot-care-report --rows={a},{b} --out={out}" in md
    assert "step hit / 300 (horizon from argument)" in md
    assert "| pi0 | care |" in md  # both files read
    assert "sr_vs_h" not in md  # no fixed_h<N> methods in these rows
    assert str(out / "report.md") in capsys.readouterr().out
    # The space-separated form still works; a bare boolean flag means true.
    assert main(["--rows", str(a), "--out", str(tmp_path / "o2"), "--n_boot=20", "--allow_partial"]) == 0
    assert "**allow_partial**" in (tmp_path / "o2" / "report.md").read_text()


def test_cli_help_lists_the_flags(capsys):
    with pytest.raises(SystemExit) as done:
        main(["--help"])
    assert done.value.code == 0
    text = capsys.readouterr().out
    for flag in ("--rows", "--out", "--allow_partial", "--allow_mixed_fingerprints", "--reference", "--confidence"):
        assert flag in text


def test_cli_names_the_underscore_spelling_of_hyphenated_flags(tmp_path):
    with pytest.raises(SystemExit, match=r"unknown flag --allow-partial: .*underscores.* --allow_partial=true"):
        main(["--rows=x.jsonl", "--out=o", "--allow-partial"])
    with pytest.raises(SystemExit, match=r"--n_boot=20"):
        normalize_flags(["--n-boot=20"])
    assert normalize_flags(["--allow_mixed_fingerprints", "--reference=fixed_h5"]) == [
        "--allow_mixed_fingerprints=true", "--reference=fixed_h5"]
    with pytest.raises(ValueError, match="--rows is required"):
        ReportConfig(out="o")
    with pytest.raises(ValueError, match=r"max_steps takes \{SUITE: N\}"):
        ReportConfig(rows="r.jsonl", out="o", max_steps={"libero_goal": 0})


def test_empty_records_render_a_stub(tmp_path):
    md = render_report([], tmp_path).read_text()
    assert "records: 0 episodes" in md and "No records." in md


def test_known_effects_are_stated_for_the_models_they_concern():
    from lerobot_care.evaluation.report import known_effects

    df = pd.DataFrame({"model": ["pi05", "xvla"], "perturbation": ["state_spike", "blackout"]})
    text = "\n".join(known_effects(df))
    assert "256 bins" in text and "ImageNet-normalizes" in text
    assert known_effects(pd.DataFrame({"model": ["act"], "perturbation": ["blackout"]})) == []
    assert "256 bins" not in "\n".join(known_effects(pd.DataFrame({"model": ["pi05"], "perturbation": ["blackout"]})))
