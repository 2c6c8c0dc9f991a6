"""CARE through lerobot-train (subprocess), lerobot-rollout's inference engine, and the presets."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from conftest import make_random_dataset
from lerobot.configs import parser
from lerobot.configs.eval import EvalPipelineConfig
from lerobot.configs.policies import PreTrainedConfig
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.factory import make_pre_post_processors
from lerobot.rollout.context import _load_pretrained_policy
from lerobot.rollout.inference.sync import SyncInferenceEngine

import lerobot_care  # noqa: F401
from lerobot_care.care.config import PAPER_TAU, CareConfig
from lerobot_care.checkpoints import TINY_ACT, save_checkpoint

ROOT = Path(__file__).resolve().parents[1]
ROBOT_FEATURES = {
    "observation.state": PolicyFeature(FeatureType.STATE, (6,)),
    "observation.images.front": PolicyFeature(FeatureType.VISUAL, (3, 48, 64)),
}
ROBOT_ACTION = {"action": PolicyFeature(FeatureType.ACTION, (6,))}
JOINTS = [f"joint_{i}.pos" for i in range(6)]


def test_rollout_sync_engine_runs_care_per_tick(tmp_path):
    """lerobot-rollout's path: PreTrainedConfig.from_pretrained(path, cli_overrides) -> the rollout
    context's policy loader -> SyncInferenceEngine.get_action (select_action once per control tick)."""
    ckpt = save_checkpoint(tmp_path / "ckpt", "act", ROBOT_FEATURES, ROBOT_ACTION, **TINY_ACT)
    cfg = PreTrainedConfig.from_pretrained(ckpt, cli_overrides=["--care.tau=1.0"])
    cfg.pretrained_path = ckpt
    policy = _load_pretrained_policy(cfg)
    assert type(policy).__name__ == "CareACTPolicy" and policy.config.care == CareConfig(tau=1.0)
    pre, post = make_pre_post_processors(cfg, pretrained_path=str(ckpt))
    features = {"action": {"dtype": "float32", "shape": (6,), "names": JOINTS}}
    engine = SyncInferenceEngine(policy, pre, post, features, JOINTS, "pick", "cpu", "so_follower")
    engine.reset()
    rng = np.random.default_rng(0)
    for _ in range(12):
        frame = {
            "observation.state": rng.normal(size=6).astype(np.float32),
            "observation.images.front": rng.integers(0, 255, size=(48, 64, 3), dtype=np.uint8),
        }
        action = engine.get_action(frame)
        assert action.shape == (6,) and torch.isfinite(action).all()
    records = policy.care_telemetry
    assert records[0].cold_start and records[0].length == 1
    assert sum(r.length for r in records[:-1]) < 12 <= sum(r.length for r in records)


def _make_dataset(root: Path):
    make_random_dataset(root, "local/care_train", dim=6, image_key="observation.images.front", image_shape=(48, 64, 3),
                        frames=30, names=JOINTS, task="pick")


@pytest.mark.slow
def test_lerobot_train_with_care_flag_saves_a_care_checkpoint(tmp_path):
    _make_dataset(tmp_path / "data")
    out = tmp_path / "train"
    tiny = [f"--policy.{k}={v}" for k, v in TINY_ACT.items() if k != "pretrained_backbone_weights"]
    cmd = [
        str(Path(sys.executable).with_name("lerobot-train")), "--dataset.repo_id=local/care_train",
        f"--dataset.root={tmp_path / 'data'}", "--policy.type=act", "--policy.care.tau=1.0",
        "--policy.care.gamma=0.9", "--policy.device=cpu", "--policy.push_to_hub=false",
        "--policy.pretrained_backbone_weights=null", *tiny, "--steps=2", "--batch_size=2", "--save_freq=2",
        "--log_freq=1", "--num_workers=0", "--wandb.enable=false", f"--output_dir={out}",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env={**os.environ, "HF_HUB_OFFLINE": "1"})
    assert proc.returncode == 0, proc.stderr[-4000:]
    model_dir = out / "checkpoints" / "000002" / "pretrained_model"
    assert "care" not in json.loads((model_dir / "config.json").read_text())
    assert json.loads((model_dir / "care_config.json").read_text())["gamma"] == 0.9
    assert PreTrainedConfig.from_pretrained(model_dir).care == CareConfig(tau=1.0, gamma=0.9)


@pytest.mark.parametrize("preset", sorted((ROOT / "configs" / "policy").glob("care_*.yaml")), ids=lambda p: p.stem)
def test_presets_parse_through_the_stock_eval_parser(preset, tmp_path, monkeypatch):
    ckpt = save_checkpoint(tmp_path / "ckpt", "act", ROBOT_FEATURES, ROBOT_ACTION, **TINY_ACT)
    model = preset.stem.removeprefix("care_")
    expected_tau = 1.5 if model == "metaworld" else PAPER_TAU[model]
    assert yaml.safe_load(preset.read_text())["policy"]["care"]["tau"] == expected_tau
    seen = {}

    @parser.wrap()
    def main(cfg: EvalPipelineConfig):
        seen["cfg"] = cfg

    argv = [f"--config_path={preset}", f"--policy.path={ckpt}", "--env.type=metaworld", "--policy.care.gamma=0.9"]
    monkeypatch.setattr(sys, "argv", ["lerobot-eval", *argv])
    monkeypatch.setattr(parser, "_config_path_args", {})
    monkeypatch.setattr(parser, "_config_yaml_overrides", {})
    main()
    assert seen["cfg"].policy.care == CareConfig(tau=expected_tau, gamma=0.9)
    assert str(seen["cfg"].policy.pretrained_path) == str(ckpt)


def _parse_eval(argv, monkeypatch):
    seen = {}

    @parser.wrap()
    def main(cfg: EvalPipelineConfig):
        seen["cfg"] = cfg

    monkeypatch.setattr(sys, "argv", ["lerobot-eval", *argv])
    monkeypatch.setattr(parser, "_config_path_args", {})
    monkeypatch.setattr(parser, "_config_yaml_overrides", {})
    main()
    return seen["cfg"]


def test_policy_type_path_parses_care_and_lists_valid_flags(monkeypatch, capsys):
    cfg = _parse_eval(["--policy.type=act", "--env.type=metaworld", "--policy.care.tau=1.0"], monkeypatch)
    assert type(cfg.policy).__name__ == "CareACTConfig" and cfg.policy.care == CareConfig(tau=1.0)
    assert _parse_eval(["--policy.type=act", "--env.type=metaworld"], monkeypatch).policy.care.enabled is False
    with pytest.raises(SystemExit):
        _parse_eval(["--policy.type=act", "--env.type=metaworld", "--policy.care.tua=1.0"], monkeypatch)
    err = capsys.readouterr().err
    assert "unrecognized arguments: --policy.care.tua=1.0" in err
    for name in CareConfig.field_names():
        assert f"--policy.care.{name}" in err
