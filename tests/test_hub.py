"""lerobot-care-push: the folder it would upload, the model card parsed back with huggingface_hub, and
a push with no network that fails naming the repo id and changes nothing."""

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from test_metrics import cell, clean_cell

from lerobot_care.checkpoints import METAWORLD_ACTION, METAWORLD_FEATURES, TINY_ACT, save_checkpoint
from lerobot_care.evaluation.records import append_jsonl
from lerobot_care.hub import PushConfig, prepare, results_table

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[1]


def _rows(tmp_path):
    rows = []
    for method, k_clean, k_step in (("vanilla_h15", 8, 3), ("care", 9, 6)):
        rows += clean_cell("mw/0", k_clean, 10, method=method, suite="metaworld_ours")
        for s in range(4):
            rows += cell("mw/0", 15 * s, k_step + (s % 2), 10, method=method, suite="metaworld_ours")
    path = tmp_path / "run" / "rows.jsonl"
    append_jsonl(path, rows)
    return path


def _digest(folder: Path) -> dict:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture
def prepared(tmp_path):
    ckpt = save_checkpoint(tmp_path / "ckpt", "act", METAWORLD_FEATURES, METAWORLD_ACTION, **TINY_ACT)
    rows = _rows(tmp_path)
    cfg = PushConfig(policy_path=str(ckpt), repo_id="someone/care-act", results=str(rows),
                     protocols=str(ROOT / "configs/eval/ours/metaworld_act.yaml"), command="make it",
                     out=str(tmp_path / "hub"), n_boot=200)
    cfg.care.tau = 1.5
    cfg.care.__post_init__()
    return cfg, prepare(cfg), rows, ckpt


def test_prepared_folder_and_model_card_parse_back(prepared):
    from huggingface_hub import ModelCard

    cfg, folder, rows, ckpt = prepared
    names = {p.name for p in folder.iterdir()}
    assert {"config.json", "model.safetensors", "care_config.json", "README.md", "protocols", "results"} <= names
    assert json.loads((folder / "care_config.json").read_text())["tau"] == 1.5
    assert "care" not in json.loads((folder / "config.json").read_text())  # vanilla LeRobot still loads it
    assert (folder / "protocols" / "metaworld_act.yaml").is_file()
    assert (folder / "results" / "run" / "rows.jsonl").read_bytes() == rows.read_bytes()
    assert (folder / "results" / "run" / "report" / "report.md").is_file()
    card = ModelCard.load(folder / "README.md")
    evals = card.data.eval_results
    from lerobot_care.evaluation.records import read_jsonl

    table = results_table(read_jsonl(rows), n_boot=200)
    assert len(evals) == len(table) == 4  # clean SR and Bottom10%-SR for two methods
    got = {(e.metric_config, e.metric_type, e.dataset_config): e.metric_value for e in evals}
    assert got[("vanilla_h15", "clean_sr", "clean")] == 80.0 and got[("care", "clean_sr", "clean")] == 90.0
    # Bottom10%-SR over 4 steps = the lowest step: vanilla 3/10, care 6/10
    assert got[("vanilla_h15", "bottom10_sr", "data_loss")] == 30.0
    assert got[("care", "bottom10_sr", "data_loss")] == 60.0
    assert all(len(e.metric_args["ci95"]) == 2 for e in evals)
    assert "make it" in card.text and "lerobot-eval --policy.path=someone/care-act" in card.text


def test_push_without_network_fails_naming_the_repo_and_changes_nothing(prepared):
    cfg, folder, rows, ckpt = prepared
    before, inputs = _digest(folder), (_digest(ckpt), rows.read_bytes())
    cmd = [str(BIN / "lerobot-care-push"), f"--policy_path={cfg.policy_path}", f"--repo_id={cfg.repo_id}",
           f"--results={rows}", f"--out={folder}", "--care.tau=1.5", "--n_boot=200", f"--protocols={cfg.protocols}",
           "--command=make it"]
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_TOKEN": "hf_test_not_a_token"}
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 1
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("lerobot-care-push: error: could not push to the Hub repo 'someone/care-act'")
    assert (_digest(ckpt), rows.read_bytes()) == inputs
    # the folder is rebuilt from the same inputs, byte for byte (the report is seeded), then left as is
    assert _digest(folder).keys() == before.keys()
    assert {k: v for k, v in _digest(folder).items() if not k.endswith(".png")} == {
        k: v for k, v in before.items() if not k.endswith(".png")}


def test_bad_repo_id_is_named(tmp_path):
    ckpt = save_checkpoint(tmp_path / "ckpt", "act", METAWORLD_FEATURES, METAWORLD_ACTION, **TINY_ACT)
    with pytest.raises(ValueError, match="repo_id must look like <namespace>/<name>, got 'nope'"):
        PushConfig(policy_path=str(ckpt), repo_id="nope", results=str(_rows(tmp_path)))
