"""The stock `lerobot-eval` CLI with CARE, as a subprocess, on real Meta-World and LIBERO envs."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from lerobot_care.checkpoints import (
    LIBERO_ACTION,
    LIBERO_FEATURES,
    METAWORLD_ACTION,
    METAWORLD_FEATURES,
    TINY_ACT,
    save_checkpoint,
)

LEROBOT_EVAL = str(Path(sys.executable).with_name("lerobot-eval"))


def _eval(tmp_path, ckpt, env_args, extra_env=None, care_args=("--policy.care.tau=1.5",)):
    out = tmp_path / "eval"
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "HF_HUB_OFFLINE": "1", **(extra_env or {})}
    cmd = [
        LEROBOT_EVAL, f"--policy.path={ckpt}", "--policy.device=cpu", *care_args, *env_args,
        "--eval.n_episodes=2", "--eval.batch_size=2", f"--output_dir={out}",
    ]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-4000:]
    return json.loads((out / "eval_info.json").read_text()), proc.stderr


def _check_care_block(info, n_steps):
    (task,) = info["per_task"]
    care = task["metrics"]["care"]
    assert care["n_episodes"] == 2 and len(care["episodes"]) == 2
    for ep in care["episodes"]:
        assert ep["n_steps"] == n_steps
        lengths = ep["execution_lengths"]
        assert lengths[0] == 1  # cold start, H_init = 1
        assert sum(lengths[:-1]) < n_steps <= sum(lengths)  # the chosen prefixes tile the episode
        assert ep["n_inferences"] == len(lengths) and ep["mean_policy_time_s"] > 0
    all_lengths = [h for ep in care["episodes"] for h in ep["execution_lengths"]]
    assert len(set(all_lengths)) > 1
    assert care["mean_execution_length"] == pytest.approx(sum(all_lengths) / len(all_lengths))


@pytest.mark.sim
def test_lerobot_eval_metaworld_with_care(tmp_path):
    ckpt = save_checkpoint(tmp_path / "ckpt", "act", METAWORLD_FEATURES, METAWORLD_ACTION, **TINY_ACT)
    info, log = _eval(
        tmp_path, ckpt, ["--env.type=metaworld", "--env.task=metaworld-push-v3"],
        extra_env={"LEROBOT_CARE_MAX_EPISODE_STEPS": "25"},
    )
    _check_care_block(info, n_steps=25)
    assert "CARE telemetry" in log


@pytest.mark.sim
def test_lerobot_eval_libero_with_care(tmp_path):
    ckpt = save_checkpoint(tmp_path / "ckpt", "act", LIBERO_FEATURES, LIBERO_ACTION, **TINY_ACT)
    info, _ = _eval(
        tmp_path, ckpt,
        ["--env.type=libero", "--env.task=libero_goal", "--env.task_ids=[0]", "--env.episode_length=25"],
    )
    _check_care_block(info, n_steps=25)


@pytest.mark.sim
def test_lerobot_care_eval_metaworld_with_a_perturbation(tmp_path):
    """lerobot-care-eval runs LeRobot's own eval_main (undecorated, past the plugin's error guard) with
    the perturbation block, and reports the inference it hit."""
    ckpt = save_checkpoint(tmp_path / "ckpt", "act", METAWORLD_FEATURES, METAWORLD_ACTION, **TINY_ACT)
    out = tmp_path / "eval"
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "HF_HUB_OFFLINE": "1",
           "LEROBOT_CARE_MAX_EPISODE_STEPS": "25"}
    cmd = [
        str(Path(sys.executable).with_name("lerobot-care-eval")), f"--policy.path={ckpt}", "--policy.device=cpu",
        "--policy.care.tau=1.5", "--env.type=metaworld", "--env.task=metaworld-push-v3",
        "--perturbation.type=random_state", "--perturbation.step=5", "--eval.n_episodes=2",
        "--eval.batch_size=2", f"--output_dir={out}",
    ]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-4000:]
    (task,) = json.loads((out / "eval_info.json").read_text())["per_task"]
    for ep in task["metrics"]["care"]["episodes"]:
        assert ep["perturbation"] == "random_state" and ep["armed_step"] == 5
        assert ep["hit_step"] >= 5 and ep["hit_step"] in ep["inference_steps"] and len(ep["perturbed_lengths"]) == 1
