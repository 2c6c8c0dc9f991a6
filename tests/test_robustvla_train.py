"""RobustVLA through the real ``lerobot-train``: a few updates, a checkpoint, a resume, vanilla loading.

Tiny ACT on a dataset built here; everything else (optimizer, scheduler, checkpointing, resume,
accelerate, logging) is LeRobot's own loop.
"""

import json
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import make_random_dataset
from lerobot.configs.policies import PreTrainedConfig
from lerobot.policies.factory import get_policy_class

import lerobot_care  # noqa: F401
from lerobot_care.checkpoints import TINY_ACT
from lerobot_care.robustvla import RobustVLAConfig
from lerobot_care.robustvla.sidecar import ROBUSTVLA_CONFIG_NAME, ROBUSTVLA_STATE_NAME

pytestmark = pytest.mark.slow
JOINTS = [f"j{i}" for i in range(4)]
LERO_TRAIN = str(Path(sys.executable).with_name("lerobot-train"))
ENV = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}


def _make_dataset(root: Path) -> None:
    make_random_dataset(root, "local/robustvla", dim=4, image_key="observation.images.top", image_shape=(32, 40, 3),
                        frames=24, names=JOINTS, task="push")


def _train(*args, timeout=300):
    proc = subprocess.run([LERO_TRAIN, *args], capture_output=True, text=True, timeout=timeout, env=ENV)
    assert proc.returncode == 0, proc.stderr[-4000:]
    return proc.stdout + proc.stderr


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """Four updates with RobustVLA on, a checkpoint every two (the checkpoint after the 4th is kept)."""
    tmp = tmp_path_factory.mktemp("robustvla")
    _make_dataset(tmp / "data")
    out = tmp / "train"
    tiny = [f"--policy.{k}={v}" for k, v in TINY_ACT.items() if k != "pretrained_backbone_weights"]
    log = _train(
        "--dataset.repo_id=local/robustvla", f"--dataset.root={tmp / 'data'}", "--policy.type=act",
        "--policy.device=cpu", "--policy.push_to_hub=false", "--policy.pretrained_backbone_weights=null", *tiny,
        "--policy.robustvla.enabled=true", "--policy.robustvla.ucb_window=50",
        "--steps=4", "--batch_size=2", "--save_freq=2", "--log_freq=1", "--num_workers=0", "--seed=1",
        "--wandb.enable=false", f"--output_dir={out}",
    )
    straight = tmp / "straight_000004"
    shutil.copytree(out / "checkpoints" / "000004" / "pretrained_model", straight)
    return out, straight, log


def _state(model_dir: Path) -> dict:
    return json.loads((model_dir / ROBUSTVLA_STATE_NAME).read_text())["bandit"]


def test_training_logs_finite_losses_and_moves_the_bandit(run):
    out, straight, log = run
    losses = [float(v) for v in re.findall(r"\bloss:([-\d.naif]+)", log)]
    adv = [float(v) for v in re.findall(r"robustvla_adv_loss:([-\d.naif]+)", log)]
    assert len(losses) == 4 and len(adv) == 4 and all(math.isfinite(v) for v in losses + adv)
    first = _state(out / "checkpoints" / "000002" / "pretrained_model")
    assert first["updates"] == 2 and first["total_pulls"] == [1, 1, 0, 0, 0, 0, 0, 0]
    last = _state(straight)
    assert last["updates"] == 4 and last["total_pulls"] == [1, 1, 1, 1, 0, 0, 0, 0]
    assert all(math.isfinite(v) and v > 0 for v in last["mu"][:4])


def test_the_checkpoint_keeps_the_recipe_in_sidecars(run):
    _, straight, _ = run
    assert "robustvla" not in json.loads((straight / "config.json").read_text())
    saved = json.loads((straight / ROBUSTVLA_CONFIG_NAME).read_text())
    assert saved == RobustVLAConfig(enabled=True, ucb_window=50).to_dict()
    cfg = PreTrainedConfig.from_pretrained(straight, cli_overrides=["--care.tau=1.0"])  # lerobot-eval with CARE
    assert cfg.robustvla == RobustVLAConfig(enabled=True, ucb_window=50) and cfg.care.tau == 1.0
    cfg.pretrained_path = straight
    policy = get_policy_class("act").from_pretrained(straight, config=cfg)
    assert type(policy).__name__ == "CareACTPolicy" and policy.robustvla_objective.bandit.updates == 4


def test_a_vanilla_interpreter_loads_the_checkpoint(run):
    _, straight, _ = run
    code = (
        "import sys, torch; from lerobot.configs.policies import PreTrainedConfig;"
        "from lerobot.policies.act.modeling_act import ACTPolicy;"
        f"c = PreTrainedConfig.from_pretrained({str(straight)!r}); p = ACTPolicy.from_pretrained({str(straight)!r});"
        "assert 'lerobot_care' not in sys.modules;"
        "print(type(c).__name__, hasattr(c, 'robustvla'), type(p).__name__)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=ENV, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.split()[-3:] == ["ACTConfig", "False", "ACTPolicy"]


def test_resume_continues_the_bandit(run):
    out, straight, _ = run
    resume_from = out / "checkpoints" / "000002" / "pretrained_model"
    _train(f"--config_path={resume_from / 'train_config.json'}", "--resume=true", "--steps=4")
    resumed = _state(out / "checkpoints" / "000004" / "pretrained_model")
    expected = _state(straight)
    # a fresh bandit would have pulled arms 0 and 1 again
    assert resumed["updates"] == 4 and resumed["total_pulls"] == expected["total_pulls"] == [1, 1, 1, 1, 0, 0, 0, 0]
    assert [a for a, _ in resumed["history"]] == [a for a, _ in expected["history"]]
    # the statistics saved at step 2 carried over exactly; steps 3 and 4 are new losses (LeRobot's own
    # resume is not bit-exact on this CPU, with RobustVLA off too, so those are only checked finite)
    saved = _state(resume_from)
    assert resumed["mu"][:2] == saved["mu"][:2] and resumed["sigma"][:2] == saved["sigma"][:2]
    assert resumed["history"][:2] == saved["history"]
    assert all(math.isfinite(v) and v > 0 for v in resumed["mu"][2:4])


def test_a_bad_value_stops_lerobot_train_with_a_message_naming_it(run):
    _, straight, _ = run
    proc = subprocess.run(
        [LERO_TRAIN, f"--policy.path={straight}", "--dataset.repo_id=local/robustvla", "--policy.robustvla.epsilon=0"],
        capture_output=True, text=True, timeout=300, env=ENV,
    )
    assert proc.returncode == 2
    assert "lerobot-train: error: robustvla.epsilon (l_inf radius in [0, 1] pixels) must lie in (0, 1], got 0" in proc.stderr
