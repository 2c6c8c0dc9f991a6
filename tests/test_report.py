"""report.md and figures rendered from a hand-made table of episode records."""

import json
import re

import pytest

from lerobot_care.evaluation.records import append_jsonl
from lerobot_care.evaluation.report import main, render_report
from test_metrics import K_A, K_B, cell, clean_cell

PNG = b"\x89PNG\r\n\x1a\n"


def table(suite="libero_goal"):
    rows = []
    kw = dict(suite=suite)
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


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    rows = table()
    rows.append(rows[0])  # one duplicated key
    path = render_report(rows, out, command="make report", n_boot=100, max_steps={"libero_goal": 150})
    return out, path.read_text(), len(rows) - 1


def test_header_states_count_schema_and_command(rendered):
    _, md, n = rendered
    assert f"records: {n} episodes (schema version 1); 1 duplicated keys dropped" in md
    assert "- command: `make report`" in md


def test_table1_vanilla_clean_bottom10_and_drop(rendered):
    _, md, _ = rendered
    t1 = section(md, "### Table 1")
    r = row(t1, "| pi0 |")
    assert "| 80.0 [58.4, 91.9] |" in r  # Wilson 16/20
    assert re.search(r"\| 25\.0 ± \d+\.\d \(drop 55\.0 ± \d+\.\d\) \|", r)
    assert "care" not in t1


def test_table2_rows_model_by_method(rendered):
    _, md, _ = rendered
    t2 = section(md, "### Table 2")
    assert row(t2, "| Model |") == "| Model | Method | Clean | data_loss |"
    vanilla = row(t2, "| pi0 | vanilla |")
    assert re.fullmatch(r"\| pi0 \| vanilla \| 80\.0 \[58\.4, 91\.9\] \| 25\.0 ± \d+\.\d \|", vanilla)
    assert re.fullmatch(r"\| pi0 \| care \| 70\.0 \[48\.1, 85\.5\] \| 50\.0 ± \d+\.\d \|", row(t2, "| pi0 | care |"))
    order = [ln.split("|")[2].strip() for ln in t2.splitlines() if ln.startswith("| pi0 |")]
    assert order == ["vanilla", "fixed_h1", "fixed_h5", "care"]
    s1 = section(md, "### Table S1")
    assert "| pi0 | vanilla | 85.2 ±" in s1  # (128/150 + 85/100) / 2


def test_table3_and_cost(rendered):
    _, md, _ = rendered
    t3 = section(md, "### Table 3")
    assert row(t3, "| pi0 | care | data_loss |") == (
        "| pi0 | care | data_loss | 10.00 [10.00, 10.00] | 1.00 [1.00, 1.00] | 200 |"
    )
    assert "| pi0 | vanilla | data_loss | 10.00 [10.00, 10.00] | 10.00 [10.00, 10.00] | 250 |" in t3
    cost = section(md, "### Cost")
    assert row(cost, "| pi0 | vanilla |") == "| pi0 | vanilla | 2.00 ± 0.00 | 250.0 ± 0.0 | 0.50 ± 0.00 | 20 |"


def test_figures_exist_and_are_linked(rendered):
    out, md, _ = rendered
    heat = out / "figures" / "timing_libero_goal_data_loss.png"
    sr_h = out / "figures" / "sr_vs_h_libero_goal.png"
    for png in (heat, sr_h):
        assert png.read_bytes()[:8] == PNG and png.stat().st_size > 5000
        assert f"(figures/{png.name})" in md
    assert "armed step / 150 (horizon from argument)" in md


def test_summary_json_matches_tables(rendered):
    out, _, n = rendered
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_records"] == n and summary["schema_version"] == 2
    b10 = {r["method"]: r["value"] for r in summary["scopes"]["libero_goal"]["bottom10_sr"]}
    assert b10["vanilla"] == pytest.approx(0.25) and b10["care"] == pytest.approx(0.5)


def test_suites_sharing_a_prefix_get_a_pooled_section(tmp_path):
    rows = [r for r in table("libero_goal") if r.method == "vanilla"]
    rows += [r for r in table("libero_object") if r.method == "vanilla"]
    md = render_report(rows, tmp_path, n_boot=20, timing_perturbations=[]).read_text()
    pooled = md[md.index("## libero (pooled: libero_goal, libero_object)"):]
    assert pooled.startswith("## libero (pooled: libero_goal, libero_object)\n\n4 tasks;")
    assert "| pi0 | vanilla | 80.0 [" in pooled and "| 25.0 ±" in pooled
    assert not list((tmp_path / "figures").glob("timing_*"))


def test_cli_reads_rows_and_records_its_command(tmp_path, capsys):
    rows_path = tmp_path / "rows.jsonl"
    append_jsonl(rows_path, [r for r in table() if r.method in ("vanilla", "care")])
    out = tmp_path / "out"
    argv = ["--rows", str(rows_path), "--out", str(out), "--n-boot", "20", "--max-steps", "libero_goal=300"]
    assert main(argv) == 0
    md = (out / "report.md").read_text()
    assert f"python -m lerobot_care.evaluation.report --rows {rows_path}" in md
    assert "armed step / 300 (horizon from argument)" in md
    assert "sr_vs_h" not in md  # no fixed_h<N> methods in these rows
    assert str(out / "report.md") in capsys.readouterr().out
    with pytest.raises(ValueError, match="SUITE=N"):
        main(["--rows", str(rows_path), "--out", str(out), "--max-steps", "libero_goal"])


def test_empty_records_render_a_stub(tmp_path):
    md = render_report([], tmp_path).read_text()
    assert "records: 0 episodes" in md and "No records." in md


def test_known_effects_are_stated_for_the_models_they_concern():
    import pandas as pd

    from lerobot_care.evaluation.report import known_effects

    df = pd.DataFrame({"model": ["pi05", "xvla"], "perturbation": ["state_spike", "blackout"]})
    text = "\n".join(known_effects(df))
    assert "256 bins" in text and "ImageNet-normalizes" in text
    assert known_effects(pd.DataFrame({"model": ["act"], "perturbation": ["blackout"]})) == []
    assert "256 bins" not in "\n".join(known_effects(pd.DataFrame({"model": ["pi05"], "perturbation": ["blackout"]})))
