"""Render ``report.md`` (+ ``summary.json`` and PNG figures) from episode records alone.

Tables mirror the paper (care_paper.tex):
- Table 1 (``tab:natural_perturbation_robustness``): the vanilla method of each model, clean SR and
  Bottom10%-SR per perturbation with the drop from clean;
- Table 2 (``tab:main_result_robustness``; Table ``tab:metaworld_robustness`` has the same shape):
  rows model x method, clean SR and Bottom10%-SR per perturbation;
- Table 3 (``tab:execution_length_quantitative``): mean selected execution length at clean vs.
  corrupted inference calls;
- supplementary: mean SR over intervention steps, and the clean-run cost comparison (the paper's
  Figure "Computational cost comparison" as a table).
Figures: relative-timing heatmaps (Appendix "Perturbation Timing Analysis", Meta-World figure:
SR relative to clean, task-wise minimum boxed, zero-clean tasks hatched) and clean SR /
Bottom10%-SR against H for ``fixed_h<N>`` methods (Figure "Execution Length Amplifies ...").

Scopes: every suite gets its own section; suites sharing a prefix before the first "_" (e.g.
libero_goal, libero_object) also get a pooled section, as the paper averages over 40 LIBERO tasks.

    python -m lerobot_care.evaluation.report --rows rows.jsonl --out report_dir
"""

from __future__ import annotations

import argparse
import json
import math
import re
import shlex
import sys
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from lerobot_care.evaluation import metrics as M  # noqa: E402
from lerobot_care.evaluation.records import CLEAN, SCHEMA_VERSION, EpisodeRecord, deduplicate, read_jsonl  # noqa: E402

_MODEL_ORDER = ["pi0", "pi0_fast", "pi05", "smolvla", "xvla"]
_PERTURBATION_ORDER = [
    "overexposure", "blackout", "motion_blur", "blur", "packet_loss",
    "zero_fill", "state_spike", "spike", "random_state", "data_loss",
]
_FIXED_H = re.compile(r"^fixed_h(\d+)$")


def _order(values: Iterable[str], preferred: Sequence[str]) -> list[str]:
    rank = {v: i for i, v in enumerate(preferred)}
    return sorted(set(values), key=lambda v: (rank.get(v, len(rank)), v))


def _method_key(m: str):
    fixed = _FIXED_H.match(m)
    if m == "vanilla":
        return (0, 0, m)
    if fixed:
        return (1, int(fixed.group(1)), m)
    if m.startswith("care"):
        return (3, 0, m)
    return (2, 0, m)


def _finite(x) -> bool:
    return x is not None and bool(np.isfinite(x))


def _fmt(row: pd.Series, scale: float = 100.0, digits: int = 1) -> str:
    """"v ± hw" for symmetric (normal) intervals, "v [lo, hi]" otherwise, "v" when none exists."""
    v = row["value"]
    if not _finite(v):
        return "–"
    s = f"{v * scale:.{digits}f}"
    if "halfwidth" in row and _finite(row["halfwidth"]):
        return s + f" ± {row['halfwidth'] * scale:.{digits}f}"
    if _finite(row["ci_low"]) and _finite(row["ci_high"]):
        return s + f" [{row['ci_low'] * scale:.{digits}f}, {row['ci_high'] * scale:.{digits}f}]"
    return s


def _cell(frame: pd.DataFrame, scale=100.0, digits=1, **match) -> str:
    sel = frame
    for col, val in match.items():
        sel = sel[sel[col] == val]
    if sel.empty:
        return "–"
    return _fmt(sel.iloc[0], scale, digits)


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return out


def _slug(s: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", s).strip("_")


def _span(series: pd.Series) -> str:
    if series.empty:
        return "–"
    lo, hi = int(series.min()), int(series.max())
    return str(lo) if lo == hi else f"{lo}–{hi}"


# --------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------


def _heatmap_figure(timings: Sequence[M.RelativeTiming], path: Path, title: str) -> None:
    n = len(timings)
    cols = min(n, 3)
    rows = math.ceil(n / cols)
    n_tasks = max(len(t.tasks) for t in timings)
    fig, axes = plt.subplots(
        rows, cols, figsize=(4.6 * cols + 1.0, 0.8 + rows * (1.2 + 0.3 * n_tasks)), squeeze=False,
        layout="constrained",
    )
    cmap = plt.get_cmap("viridis").copy()
    cmap.set_bad("#dddddd")
    im = None
    for ax, t in zip(axes.flat, timings):
        n_bins = t.relative.shape[1]
        im = ax.imshow(np.ma.masked_invalid(t.relative), cmap=cmap, vmin=0.0, vmax=1.0, aspect="auto",
                       interpolation="nearest")
        for i in range(len(t.tasks)):
            if t.clean_zero[i] or t.clean_missing[i]:
                ax.add_patch(Rectangle((-0.5, i - 0.5), n_bins, 1, fill=False, hatch="///" if t.clean_zero[i] else "xx",
                                       edgecolor="#555555", linewidth=0))
            if t.argmin_bin[i] is not None:
                ax.add_patch(Rectangle((t.argmin_bin[i] - 0.5, i - 0.5), 1, 1, fill=False, edgecolor="black",
                                       linewidth=2.0))
        ax.set_title(f"{t.model} · {t.method}", fontsize=9)
        ax.set_xticks(range(n_bins))
        ax.set_xticklabels([f"{int(round(100 * t.bin_edges[b]))}" for b in range(n_bins)], fontsize=7)
        ax.set_xlabel("relative timing (% of horizon, bin start)", fontsize=7)
        ax.set_yticks(range(len(t.tasks)))
        ax.set_yticklabels([s if len(s) <= 32 else s[:29] + "..." for s in t.tasks], fontsize=6)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.suptitle(title + "\n(SR / clean SR; box: task-wise minimum; /// zero clean SR; xx no clean runs)", fontsize=9)
    if im is not None:
        fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.8, extend="max", label="SR / clean SR")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _sr_vs_h_figure(clean: pd.DataFrame, b10: pd.DataFrame, models: Sequence[str], path: Path, title: str) -> bool:
    def fixed(frame):
        frame = frame[frame["method"].str.match(_FIXED_H.pattern)].copy()
        frame["H"] = frame["method"].str.extract(_FIXED_H.pattern)[0].astype(int)
        return frame.sort_values("H")

    clean, b10 = fixed(clean), fixed(b10)
    models = [m for m in models if (clean["model"] == m).any() or (b10["model"] == m).any()]
    if not models:
        return False
    fig, axes = plt.subplots(1, len(models), figsize=(3.6 * len(models), 3.2), squeeze=False, sharey=True)

    def plot(ax, frame, label, **kw):
        if frame.empty:
            return
        v = frame["value"].to_numpy() * 100
        lo = np.clip(v - frame["ci_low"].to_numpy() * 100, 0, None)
        hi = np.clip(frame["ci_high"].to_numpy() * 100 - v, 0, None)
        yerr = [np.nan_to_num(lo), np.nan_to_num(hi)]
        ax.errorbar(frame["H"], v, yerr=yerr, marker="o", capsize=3, label=label, **kw)

    for ax, model in zip(axes.flat, models):
        plot(ax, clean[clean["model"] == model], "clean SR", color="black")
        mb = b10[b10["model"] == model]
        for pert in _order(mb["perturbation"], _PERTURBATION_ORDER):
            plot(ax, mb[mb["perturbation"] == pert], f"Bottom10%-SR ({pert})", linestyle="--")
        ax.set_title(model, fontsize=9)
        ax.set_xlabel("execution length H")
        ax.set_ylim(-2, 102)
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("success rate (%)")
    axes[0, -1].legend(fontsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


# --------------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------------


def _scopes(df: pd.DataFrame) -> list[tuple[str, pd.DataFrame, bool]]:
    """(label, frame, is_single_suite) for every suite, then pooled prefix groups of >= 2 suites."""
    suites = sorted(df["suite"].unique())
    out = [(s, df[df["suite"] == s], True) for s in suites]
    prefixes: dict[str, list[str]] = {}
    for s in suites:
        prefixes.setdefault(s.split("_")[0], []).append(s)
    for prefix, members in sorted(prefixes.items()):
        if len(members) >= 2:
            label = f"{prefix} (pooled: {', '.join(members)})"
            out.append((label, M.pool_suites(df, {s: label for s in members}), False))
    return out


def _json_frame(frame: pd.DataFrame) -> list[dict]:
    return json.loads(frame.to_json(orient="records"))


_STATE_AS_TOKENS = ("pi05", "pi0_fast")
_STATE_PERTURBATIONS = ("zero_fill", "state_spike", "random_state", "data_loss")
_IMAGE_PERTURBATIONS = ("blackout", "overexposure", "motion_blur", "packet_loss", "data_loss")


def known_effects(df) -> list[str]:
    """Two effects that change what a perturbation means for some models; stated, not hidden."""
    models = {str(m).lower() for m in df["model"].unique()}
    perts = set(df["perturbation"].unique())
    notes = []
    if any(any(m.startswith(t) for t in _STATE_AS_TOKENS) for m in models) and perts & set(_STATE_PERTURBATIONS):
        notes.append(
            "- **pi0.5 and pi0-FAST see the state only as text tokens**: they bin the normalized state "
            "into 256 bins, so state perturbations beyond the normalization bounds saturate at the edge "
            "bins (a spike to 10x the bound reads the same as one to the bound)."
        )
    if any(m.startswith("xvla") for m in models) and perts & set(_IMAGE_PERTURBATIONS):
        notes.append(
            "- **X-VLA's env preprocessor ImageNet-normalizes images** before the policy preprocessor; "
            "image perturbations are applied after un-normalizing to [0, 1] and re-normalized "
            "(lerobot_care.evaluation.envs.image_normalization_for)."
        )
    return ["## Known effects", "", *notes, ""] if notes else []


def render_report(
    records: Iterable[EpisodeRecord],
    out_dir: str | Path,
    *,
    command: str | None = None,
    n_boot: int = 1000,
    seed: int = 0,
    confidence: float = 0.95,
    fraction: float = 0.10,
    n_bins: int = 10,
    max_steps: Mapping[str, int] | None = None,
    timing_perturbations: Sequence[str] | None = None,
) -> Path:
    """Write ``out_dir/report.md``, ``out_dir/summary.json`` and ``out_dir/figures/*.png``.

    Duplicated keys are resolved by keeping the last record (and counted in the report).
    ``timing_perturbations``: perturbations to draw heatmaps for; default "data_loss" when present
    (the paper's choice), else every perturbation; ``["all"]`` forces every perturbation.
    """
    out_dir = Path(out_dir)
    fig_dir = out_dir / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    records, n_dup = deduplicate(records)
    df = M.to_frame(records)
    ci = f"{round(confidence * 100)}%"
    lines = ["# lerobot-care evaluation report", ""]
    lines += [
        f"- records: {len(df)} episodes (schema version {SCHEMA_VERSION})"
        + (f"; {n_dup} duplicated keys dropped, last record kept" if n_dup else ""),
        f"- command: `{command}`" if command else "- command: (not given)",
        f"- intervals ({ci}): clean SR `value [low, high]` Wilson; Bottom10%-SR, mean SR and drops "
        f"`value ± z·se`, se from a bootstrap over episodes within each (task, step) cell ({n_boot} "
        f"resamples, seed {seed}); execution lengths `value [low, high]` percentile bootstrap over "
        "episodes; costs `value ± z·se` over episodes. SRs in %.",
        f"- Bottom10%-SR: per task, mean of the lowest ceil({fraction:g} x n) step SRs (at least one), "
        "then mean over tasks.",
        "",
    ]
    summary: dict = {
        "schema_version": SCHEMA_VERSION, "n_records": len(df), "n_duplicates_dropped": n_dup,
        "command": command,
        "settings": {"n_boot": n_boot, "seed": seed, "confidence": confidence, "fraction": fraction,
                     "n_bins": n_bins, "max_steps": dict(max_steps or {})},
        "scopes": {},
    }
    if df.empty:
        lines.append("No records.")
        path = out_dir / "report.md"
        path.write_text("\n".join(lines) + "\n")
        (out_dir / "summary.json").write_text(json.dumps(summary, indent=2))
        return path

    lines += known_effects(df)
    lines += ["## Metrics", ""]
    lines += _table(
        ["name", "direction", "aggregation", "description"],
        [[s.name, {True: "↑", False: "↓", None: "–"}[s.higher_is_better], s.aggregation, s.description]
         for s in M.METRICS.values()],
    )
    lines.append("")

    perts_all = _order(df.loc[df["perturbation"] != CLEAN, "perturbation"], _PERTURBATION_ORDER)
    if timing_perturbations is None:
        timing_perturbations = ["data_loss"] if "data_loss" in perts_all else perts_all
    elif list(timing_perturbations) == ["all"]:
        timing_perturbations = perts_all

    for label, frame, single in _scopes(df):
        models = _order(frame["model"], _MODEL_ORDER)
        methods = sorted(frame["method"].unique(), key=_method_key)
        perts = _order(frame.loc[frame["perturbation"] != CLEAN, "perturbation"], _PERTURBATION_ORDER)
        clean = M.clean_sr(frame, confidence=confidence)
        b10 = M.bottom10_sr(frame, fraction=fraction, n_boot=n_boot, seed=seed, confidence=confidence)
        mean = M.mean_sr_over_steps(frame, n_boot=n_boot, seed=seed, confidence=confidence)
        drop = M.robustness_drop(frame, fraction=fraction, n_boot=n_boot, seed=seed, confidence=confidence)
        lengths = M.execution_length_clean_vs_perturbed(frame, n_boot=n_boot, seed=seed, confidence=confidence)
        cost = M.cost_summary(frame, confidence=confidence)
        summary["scopes"][label] = {
            name: _json_frame(f) for name, f in
            [("clean_sr", clean), ("bottom10_sr", b10), ("mean_sr_over_steps", mean),
             ("robustness_drop", drop), ("execution_length_clean_vs_perturbed", lengths), ("cost_summary", cost)]
        }
        pairs = [(m, me) for m in models for me in methods if ((frame["model"] == m) & (frame["method"] == me)).any()]

        lines += [f"## {label}", ""]
        lines.append(
            f"{frame['task'].nunique()} tasks; clean episodes per (model, method): "
            f"{_span(clean['n_episodes'])}; intervention steps per task: "
            f"{_span(pd.concat([b10['min_steps'], b10['max_steps']]))}; "
            f"tasks per Bottom10%-SR cell: {_span(b10['n_tasks'])}."
        )
        lines.append("")

        # Table 1: vanilla only, with the drop from clean.
        lines += ["### Table 1 — vanilla: clean SR and Bottom10%-SR (drop from clean, points)", ""]
        vanilla = [m for m in models if (m, "vanilla") in pairs]
        if vanilla:
            rows = []
            for m in vanilla:
                row = [m, _cell(clean, model=m, method="vanilla")]
                for p in perts:
                    b = _cell(b10, model=m, method="vanilla", perturbation=p)
                    d = _cell(drop, model=m, method="vanilla", perturbation=p)
                    row.append(b if d == "–" else f"{b} (drop {d})")
                rows.append(row)
            lines += _table(["Model", "Clean", *perts], rows)
        else:
            lines.append("No `vanilla` rows in this scope.")
        lines.append("")

        # Table 2: model x method.
        lines += ["### Table 2 — clean SR and Bottom10%-SR (%, ↑)", ""]
        lines += _table(
            ["Model", "Method", "Clean", *perts],
            [[m, me, _cell(clean, model=m, method=me),
              *[_cell(b10, model=m, method=me, perturbation=p) for p in perts]] for m, me in pairs],
        )
        lines += ["", "### Table S1 — mean SR over intervention steps (%, ↑)", ""]
        lines += _table(
            ["Model", "Method", *perts],
            [[m, me, *[_cell(mean, model=m, method=me, perturbation=p) for p in perts]] for m, me in pairs],
        )

        # Table 3: execution lengths.
        lines += ["", "### Table 3 — mean selected execution length at clean vs. perturbed inference calls", ""]
        rows = []
        for m, me in pairs:
            for p in perts:
                sel = lengths[(lengths["model"] == m) & (lengths["method"] == me) & (lengths["perturbation"] == p)]
                if sel.empty:
                    continue
                pert_row = sel[sel["condition"] == "perturbed"]
                rows.append([m, me, p, _cell(sel, 1.0, 2, condition="clean"), _cell(sel, 1.0, 2, condition="perturbed"),
                             int(pert_row["n_calls"].iloc[0]) if len(pert_row) else 0])
        header = ["Model", "Method", "Perturbation", "Clean calls", "Perturbed calls", "n perturbed calls"]
        lines += _table(header, rows)

        # Cost.
        lines += ["", "### Cost — clean episodes (↓)", ""]
        rows = []
        for m, me in pairs:
            sel = cost[(cost["model"] == m) & (cost["method"] == me)]
            if sel.empty:
                continue
            n = sel.loc[sel["quantity"] == "inferences_per_episode", "n"]
            rows.append([m, me, _cell(sel, 1.0, 2, quantity="inferences_per_episode"),
                         _cell(sel, 1000.0, 1, quantity="policy_time_per_chunk_s"),
                         _cell(sel, 1.0, 2, quantity="policy_time_per_success_s"), int(n.iloc[0]) if len(n) else 0])
        lines += _table(["Model", "Method", "Inferences / episode", "Policy time / chunk (ms)",
                         "Policy time / successful episode (s)", "Episodes"], rows)
        lines.append("")

        # Figures.
        sr_h = fig_dir / f"sr_vs_h_{_slug(label)}.png"
        if _sr_vs_h_figure(clean, b10, models, sr_h, f"{label}: clean SR and Bottom10%-SR vs. H (fixed_h<N>)"):
            lines += [f"![SR vs H, {label}](figures/{sr_h.name})", ""]
        if single:
            for p in timing_perturbations:
                if p not in perts:
                    continue
                timing = M.relative_timing(frame, n_bins=n_bins, perturbation=p, max_steps=max_steps)
                panels = [timing[(m, me, label)] for m, me in pairs if (m, me, label) in timing]
                if not panels:
                    continue
                hm = fig_dir / f"timing_{_slug(label)}_{_slug(p)}.png"
                _heatmap_figure(panels, hm, f"{label}, {p}: relative timing")
                horizon = panels[0].horizons.get(label), panels[0].horizon_source.get(label)
                lines += [f"![relative timing, {label}, {p}](figures/{hm.name})", "",
                          f"Relative timing = armed step / {horizon[0]} (horizon from {horizon[1]}), {n_bins} bins.",
                          ""]
                flagged = sorted({t for pnl in panels for i, t in enumerate(pnl.tasks) if pnl.clean_zero[i]})
                if flagged:
                    lines += [f"Zero clean SR (excluded, hatched): {', '.join(flagged)}.", ""]

    path = out_dir / "report.md"
    path.write_text("\n".join(lines) + "\n")
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=1, allow_nan=False, default=str))
    return path


def _parse_max_steps(items: Sequence[str]) -> dict[str, int]:
    out = {}
    for item in items:
        suite, sep, n = item.partition("=")
        if not sep or not n.isdigit() or int(n) <= 0:
            raise ValueError(f"--max-steps takes SUITE=N with N > 0, got {item!r}")
        out[suite] = int(n)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(prog="python -m lerobot_care.evaluation.report", description=__doc__.split("\n")[0])
    ap.add_argument("--rows", nargs="+", required=True, help="episode-record JSONL file(s)")
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--n-boot", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--confidence", type=float, default=0.95)
    ap.add_argument("--n-bins", type=int, default=10)
    ap.add_argument("--max-steps", action="append", default=[], metavar="SUITE=N",
                    help="episode horizon per suite for relative timing (repeatable)")
    ap.add_argument("--timing-perturbation", action="append", default=None,
                    help="perturbation(s) to draw timing heatmaps for; 'all' for every one")
    args = ap.parse_args(argv)
    records = [r for path in args.rows for r in read_jsonl(path)]
    path = render_report(
        records, args.out, command=shlex.join(["python", "-m", "lerobot_care.evaluation.report", *argv]),
        n_boot=args.n_boot, seed=args.seed, confidence=args.confidence, n_bins=args.n_bins,
        max_steps=_parse_max_steps(args.max_steps), timing_perturbations=args.timing_perturbation,
    )
    print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
