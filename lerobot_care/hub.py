"""``lerobot-care-push``: a checkpoint, its CARE sidecar, the protocols and the results, Hub-ready.

It prepares a folder that holds
* the checkpoint's files (config, weights, processors), with ``care_config.json`` written from
  ``--care.*`` (or the checkpoint's own sidecar when no ``--care.tau`` is given);
* the protocol files the results were produced with, under ``protocols/``;
* the rows and the rendered report, under ``results/<name>/``;
* a model card (``README.md``) whose ``model-index`` metadata carries clean SR and Bottom10%-SR per
  perturbation and method (huggingface_hub's ``ModelCard`` / ``EvalResult``), and the reproduce command;

then uploads it with huggingface_hub's ``upload_folder`` (``--push=false`` stops after the folder).
A failed upload (no network, no token, no such namespace) ends with one line naming the repo id; the
prepared folder and the inputs are left as they are.

    lerobot-care-push --policy_path=lerobot_care/assets/act_metaworld_push-v3 --repo_id=<user>/care-act-push \
        --results=results/metaworld_act/protocol/push-v3/rows.jsonl \
        --protocols=configs/eval/ours/metaworld_act.yaml,configs/eval/ours/metaworld_act_base.yaml \
        --care.tau=1.5 --command="bash scripts/run_metaworld_experiment.sh push-v3 <ckpt>"
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path

from lerobot_care.care.config import CareConfig, ConfigError
from lerobot_care.care.policy_config import CARE_CONFIG_NAME

CHECKPOINT_FILES = ("config.json", "model.safetensors", "policy_preprocessor.json", "policy_postprocessor.json")


@dataclass
class PushConfig:
    policy_path: str = ""  # checkpoint directory (LeRobot pretrained_model layout)
    repo_id: str = ""  # <namespace>/<name> on the Hub
    results: str = ""  # comma-separated rows.jsonl files
    protocols: str = ""  # comma-separated protocol YAML files
    command: str = ""  # the command that reproduces the results (goes in the card)
    out: str | None = None  # prepared folder; default outputs/hub/<name>
    care: CareConfig = field(default_factory=CareConfig)
    push: bool = True
    private: bool = False
    n_boot: int = 1000

    def __post_init__(self) -> None:
        if not self.policy_path or not (Path(self.policy_path) / "config.json").is_file():
            raise ConfigError(f"policy_path must be a checkpoint directory with a config.json, got {self.policy_path!r}")
        if self.repo_id.count("/") != 1 or not all(self.repo_id.split("/")):
            raise ConfigError(f"repo_id must look like <namespace>/<name>, got {self.repo_id!r}")
        for name in ("results", "protocols"):
            for p in _split(getattr(self, name)):
                if not Path(p).is_file():
                    raise ConfigError(f"{name}: no such file {p!r}")
        if not _split(self.results):
            raise ConfigError("results must name at least one rows.jsonl file")


def _split(value: str) -> list[str]:
    return [v.strip() for v in value.split(",") if v.strip()]


def results_table(rows, n_boot: int = 1000) -> list[dict]:
    """One entry per (suite, method, perturbation or "clean", metric): the numbers the card carries."""
    from lerobot_care.evaluation import metrics as M

    out = []
    for _, r in M.clean_sr(rows, n_boot=n_boot).iterrows():
        out.append(dict(suite=r.suite, model=r.model, method=r.method, perturbation="clean", metric="clean_sr",
                        value=float(r.value), ci_low=float(r.ci_low), ci_high=float(r.ci_high)))
    for _, r in M.bottom10_sr(rows, n_boot=n_boot).iterrows():
        if math.isnan(r.value):
            continue
        out.append(dict(suite=r.suite, model=r.model, method=r.method, perturbation=r.perturbation,
                        metric="bottom10_sr", value=float(r.value), ci_low=float(r.ci_low), ci_high=float(r.ci_high)))
    return out


def model_card(cfg: PushConfig, table: list[dict]):
    from huggingface_hub import EvalResult, ModelCard, ModelCardData

    evals = []
    for t in table:
        label = "clean SR" if t["metric"] == "clean_sr" else f"Bottom10%-SR ({t['perturbation']})"
        evals.append(
            EvalResult(
                task_type="robotics", task_name="one-step observation perturbations",
                dataset_type=t["suite"], dataset_name=t["suite"], dataset_config=t["perturbation"],
                metric_type=t["metric"], metric_name=f"{label}, {t['method']}",
                metric_value=round(100 * t["value"], 1), metric_config=t["method"],
                metric_args={"ci95": [round(100 * t["ci_low"], 1), round(100 * t["ci_high"], 1)]},
            )
        )
    data = ModelCardData(
        model_name=cfg.repo_id.split("/")[1], library_name="lerobot", license="apache-2.0",
        tags=["lerobot", "robotics", "care", "lerobot-care"], eval_results=evals,
    )
    lines = [
        f"# {cfg.repo_id.split('/')[1]}",
        "",
        "A LeRobot checkpoint evaluated with lerobot-care's one-step perturbation protocol. With the plugin",
        "installed, `care_config.json` turns CARE (consistency-aware execution-length selection) on; without",
        "it, this is a plain LeRobot checkpoint.",
        "",
        "```bash",
        "pip install lerobot_policy_care",
        f"lerobot-eval --policy.path={cfg.repo_id} ...  # CARE settings come from care_config.json",
        "```",
        "",
        "## Results (success rate in %, 95% intervals)",
        "",
        "| suite | method | condition | metric | value |",
        "|---|---|---|---|---|",
    ]
    for t in table:
        v = f"{100 * t['value']:.1f} [{100 * t['ci_low']:.1f}, {100 * t['ci_high']:.1f}]"
        lines.append(f"| {t['suite']} | {t['method']} | {t['perturbation']} | {t['metric']} | {v} |")
    lines += ["", "Reproduce:", "", "```bash", cfg.command or "(no command given)", "```", ""]
    return ModelCard(f"---\n{data.to_yaml()}\n---\n\n" + "\n".join(lines))


def prepare(cfg: PushConfig) -> Path:
    from lerobot_care.evaluation.records import read_jsonl
    from lerobot_care.evaluation.report import render_report

    src = Path(cfg.policy_path)
    out = Path(cfg.out or Path("outputs/hub") / cfg.repo_id.split("/")[1])
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    for p in src.iterdir():
        if p.name in CHECKPOINT_FILES or (p.name.startswith("policy_") and p.suffix == ".safetensors"):
            shutil.copy2(p, out / p.name)
    if cfg.care.enabled:
        (out / CARE_CONFIG_NAME).write_text(json.dumps(dataclasses.asdict(cfg.care), indent=4))
    elif (src / CARE_CONFIG_NAME).is_file():
        shutil.copy2(src / CARE_CONFIG_NAME, out / CARE_CONFIG_NAME)
    for p in _split(cfg.protocols):
        (out / "protocols").mkdir(exist_ok=True)
        shutil.copy2(p, out / "protocols" / Path(p).name)
    rows = []
    for i, p in enumerate(_split(cfg.results)):
        dst = out / "results" / (Path(p).parent.name or f"rows{i}")
        dst.mkdir(parents=True, exist_ok=True)
        shutil.copy2(p, dst / "rows.jsonl")
        mine = read_jsonl(p)
        render_report(mine, dst / "report", command=cfg.command or None, n_boot=cfg.n_boot,
                      reference=_reference(mine))
        rows += mine
    model_card(cfg, results_table(rows, cfg.n_boot)).save(out / "README.md")
    return out


def _reference(rows) -> str:
    methods = {r.method for r in rows}
    for name in ("vanilla", "vanilla_h15"):
        if name in methods:
            return name
    return sorted(methods)[0]


def push(cfg: PushConfig, folder: Path) -> str:
    from huggingface_hub import HfApi

    api = HfApi()
    try:
        api.create_repo(cfg.repo_id, private=cfg.private, exist_ok=True)
        info = api.upload_folder(repo_id=cfg.repo_id, folder_path=str(folder),
                                 commit_message="lerobot-care: checkpoint, care_config.json, protocols, results")
    except Exception as exc:  # offline, no token, no permission
        raise RuntimeError(
            f"could not push to the Hub repo {cfg.repo_id!r} ({type(exc).__name__}: {str(exc).splitlines()[0]}); "
            f"the prepared folder {str(folder)!r} is unchanged"
        ) from exc
    return str(getattr(info, "commit_url", info))


def main(argv: list[str] | None = None) -> None:
    import draccus

    from lerobot_care.registry import exit_on_config_error

    with exit_on_config_error("lerobot-care-push"):
        cfg = draccus.parse(PushConfig, args=list(sys.argv[1:] if argv is None else argv))
    folder = prepare(cfg)
    print(f"lerobot-care-push: prepared {folder}")
    if cfg.push:
        try:
            url = push(cfg, folder)
        except RuntimeError as err:
            print(f"lerobot-care-push: error: {err}", file=sys.stderr)
            raise SystemExit(1) from None
        print(f"lerobot-care-push: pushed {url}")


if __name__ == "__main__":
    main()
