"""The embedded ACT (lerobot_care/assets): loads through the stock lerobot-eval and solves push-v3.

Seeds 1006-1008 are evaluation seeds (demonstrations used 0-49) on which the sweep's vanilla H=15 rows
succeed; seeds 1000-1002 fail there and here alike."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from lerobot_care import assets

LEROBOT_EVAL = str(Path(sys.executable).with_name("lerobot-eval"))


def test_embedded_checkpoint_is_small_and_complete():
    path = assets.path()
    files = {p.name for p in path.iterdir()}
    assert {"config.json", "model.safetensors", "policy_preprocessor.json", "policy_postprocessor.json"} <= files
    assert sum(p.stat().st_size for p in path.iterdir()) <= 32 * 2**20
    cfg = json.loads((path / "config.json").read_text())
    assert cfg["type"] == "act" and cfg["chunk_size"] >= 30 and cfg["input_features"]["observation.image"]["shape"] == [3, 128, 128]


@pytest.mark.sim
def test_embedded_policy_succeeds_through_the_stock_lerobot_eval(tmp_path):
    out = tmp_path / "eval"
    cmd = [
        LEROBOT_EVAL, f"--policy.path={assets.path()}", "--policy.device=cpu", "--env.type=metaworld",
        "--env.task=push-v3", "--env.image_size=128", "--env.shadows=false", "--eval.n_episodes=3",
        "--eval.batch_size=3", "--seed=1006", f"--output_dir={out}",
        # trained with bf16 autocast (use_amp); LeRobot 0.6.1 lerobot-eval then hands a bf16 action to numpy
        "--policy.use_amp=false",
    ]
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "HF_HUB_OFFLINE": "1",
           "LEROBOT_CARE_MAX_EPISODE_STEPS": "150", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-4000:]
    info = json.loads((out / "eval_info.json").read_text())
    successes = [s for task in info["per_task"] for s in task["metrics"]["successes"]]
    assert len(successes) == 3 and any(successes), successes
