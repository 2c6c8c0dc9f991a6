"""``lerobot-care-demo``: the main command. A reduced one-step perturbation comparison, Vanilla vs
CARE, with the embedded ACT on real Meta-World push-v3, ending with the table on screen.

It runs ``lerobot-care-sweep`` on ``configs/eval/ours/demo.yaml`` (resumable: a second run reuses the
rows), renders the full report (tables, heatmap, per-step success plot) and prints clean SR and
Bottom10%-SR with 95% intervals, and CARE - Vanilla from the paired episodes.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FULL_COMMAND = (
    "bash scripts/run_metaworld_experiment.sh push-v3 lerobot_care/assets/act_metaworld_push-v3   "
    "# full protocol: 3 perturbations, 20 steps, 10 episodes each"
)


@dataclass
class DemoConfig:
    output_dir: str = "outputs/demo"
    protocol: str = str(ROOT / "configs" / "eval" / "ours" / "demo.yaml")
    policy_path: str | None = None  # default: the embedded checkpoint
    n_boot: int = 1000


def _quiet() -> None:
    """Keep the screen to progress and results: LeRobot's per-rollout bars and chatty loggers off."""
    warnings.filterwarnings("ignore")
    os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")
    for name in ("lerobot", "root", "draccus", "lerobot_care"):
        logging.getLogger(name).setLevel(logging.WARNING)
    logging.getLogger().setLevel(logging.WARNING)
    from lerobot.scripts import lerobot_eval

    lerobot_eval.inside_slurm = lambda: True  # disables only the inner per-rollout progress bar


def _fmt(v, lo, hi) -> str:
    return f"{100 * v:5.1f} [{100 * lo:5.1f}, {100 * hi:5.1f}]"


def comparison_table(rows, reference: str = "vanilla_h15", n_boot: int = 1000) -> str:
    from lerobot_care.evaluation import metrics as M

    clean = M.clean_sr(rows, n_boot=n_boot)
    b10 = M.bottom10_sr(rows, n_boot=n_boot)
    diff = M.paired_difference(rows, reference=reference, n_boot=n_boot)
    lengths = M.execution_length_clean_vs_perturbed(rows, n_boot=n_boot)
    out = ["| method | clean SR | Bottom10%-SR (data loss) | mean H clean / perturbed |", "|---|---|---|---|"]
    for method in [reference, *sorted(set(clean["method"]) - {reference})]:
        c = clean[clean["method"] == method].iloc[0]
        b = b10[b10["method"] == method].iloc[0]
        ln = lengths[lengths["method"] == method]
        h = "/".join(f"{ln[ln['condition'] == cond]['value'].iloc[0]:.1f}" for cond in ("clean", "perturbed"))
        out.append(f"| {method} | {_fmt(c.value, c.ci_low, c.ci_high)} | {_fmt(b.value, b.ci_low, b.ci_high)} | {h} |")
    for _, d in diff.iterrows():
        what = "clean SR" if d.metric == "clean_sr" else f"Bottom10%-SR ({d.perturbation})"
        out.append(f"| Δ {d.method} − {reference}, {what} | {_fmt(d.value, d.ci_low, d.ci_high)} (paired) | | |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> None:
    import draccus

    cfg = draccus.parse(DemoConfig, args=list(sys.argv[1:] if argv is None else argv))
    _quiet()
    from lerobot.utils.import_utils import register_third_party_plugins

    register_third_party_plugins()
    from lerobot_care import assets
    from lerobot_care.evaluation.protocol import parse_sweep_config
    from lerobot_care.evaluation.records import read_jsonl
    from lerobot_care.evaluation.report import render_report
    from lerobot_care.evaluation.runner import SweepRunner
    from lerobot_care.registry import exit_on_config_error

    policy = cfg.policy_path or str(assets.path())
    print(f"[lerobot-care-demo] REDUCED protocol ({cfg.protocol}): Vanilla H=15 vs CARE (tau 1.5) on Meta-World "
          f"push-v3, data loss at steps 0-75, 10 episodes per step + 10 clean; policy: {policy}", flush=True)
    start = time.perf_counter()
    with exit_on_config_error("lerobot-care-demo"):
        sweep = parse_sweep_config(cfg.protocol, [f"--policy_path={policy}", f"--output_dir={cfg.output_dir}"])
        # LeRobot print()s its env and weight loading to stdout; the progress bar is on stderr.
        with open(os.devnull, "w") as devnull, contextlib.redirect_stdout(devnull):
            SweepRunner(sweep).run()
    rows = read_jsonl(Path(cfg.output_dir) / "rows.jsonl")
    report = render_report(rows, Path(cfg.output_dir) / "report", reference="vanilla_h15", n_boot=cfg.n_boot,
                           command="lerobot-care-demo")
    print(f"\n[lerobot-care-demo] {len(rows)} episodes in {time.perf_counter() - start:.0f} s. Success rates in %, "
          "95% intervals:\n")
    print(comparison_table(rows, n_boot=cfg.n_boot))
    print(f"\n[lerobot-care-demo] report: {report} (tables, heatmap, per-step success plot)")
    print("[lerobot-care-demo] this is a reduced grid; the full protocol is:\n  " + FULL_COMMAND)


if __name__ == "__main__":
    main()
