"""Bad arguments through the real CLIs: the last line of stderr names the field and the value.

``lerobot-eval`` (stock, the plugin loaded by LeRobot's discovery) and ``lerobot-care-eval`` end with
one line ``<prog>: error: <message>`` and exit status 2; ``lerobot-care-sweep``'s last line ends with
the message. Every case fails while the config is parsed, before any env or policy is built.
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from lerobot_care.checkpoints import METAWORLD_ACTION, METAWORLD_FEATURES, TINY_ACT, save_checkpoint

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "HF_HUB_OFFLINE": "1"}
METAWORLD = ["--env.type=metaworld", "--env.task=metaworld-push-v3", "--policy.device=cpu"]


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    # TINY_ACT: chunk_size 20, so H_max = min(15, 20 // 2) = 10.
    return save_checkpoint(tmp_path_factory.mktemp("ckpt"), "act", METAWORLD_FEATURES, METAWORLD_ACTION, **TINY_ACT)


def _run(prog: str, args: list[str], tmp_path) -> tuple[int, str]:
    proc = subprocess.run(
        [str(BIN / prog), *args], env=ENV, capture_output=True, text=True, timeout=300, cwd=tmp_path
    )
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    return proc.returncode, lines[-1] if lines else ""


@pytest.mark.parametrize(
    "args, message",
    [
        (["--policy.care.tau=-1.0"], "care.tau must be a finite number > 0, got -1.0"),
        (["--policy.care.tau=abc"], "care.tau must be a finite number > 0, got 'abc'"),
        (
            ["--policy.care.tau=1.0", "--policy.care.init_length=12"],
            "care.init_length must lie in [1, H_max=10] (H_max = min(care.max_length, K // 2), K=20 for "
            "policy type 'act'), got 12",
        ),
    ],
    ids=["tau-negative", "tau-not-a-number", "init_length-above-H_max"],
)
def test_stock_lerobot_eval_ends_with_one_line_naming_the_care_field(ckpt, tmp_path, args, message):
    rc, last = _run("lerobot-eval", [f"--policy.path={ckpt}", *args, *METAWORLD], tmp_path)
    assert (rc, last) == (2, f"lerobot-eval: error: {message}")


@pytest.mark.parametrize(
    "args, message",
    [
        (["--perturbation.type=data_loss", "--perturbation.step=abc"],
         "perturbation.step must be an integer >= 0, got 'abc'"),
        (["--perturbation.type=data_loss", "--perturbation.duration=0"],
         "perturbation.duration must be an integer >= 1, got 0"),
    ],
    ids=["step-not-an-integer", "duration-zero"],
)
def test_lerobot_care_eval_ends_with_one_line_naming_the_perturbation_field(ckpt, tmp_path, args, message):
    care = [f"--policy.path={ckpt}", "--policy.care.tau=1.5"]
    rc, last = _run("lerobot-care-eval", [*care, *args, *METAWORLD], tmp_path)
    assert (rc, last) == (2, f"lerobot-care-eval: error: {message}")


def _protocol(tmp_path, **over) -> Path:
    proto = {
        "include": str(ROOT / "configs" / "eval" / "base.yaml"),
        "env": {"type": "metaworld", "task": "metaworld-push-v3"}, "execution_length": 8,
        "methods": {"vanilla": ["--n_action_steps=8"], "care": ["--care.tau=0.3"]}, **over,
    }
    path = tmp_path / "protocol.yaml"
    path.write_text(yaml.safe_dump(proto))
    return path


@pytest.mark.parametrize(
    "over, args, message",
    [
        ({}, ["--duration=0"], "duration must be an integer >= 1, got 0"),
        (
            {"methods": {"fixed_h20": ["--n_action_steps=20"]}, "grid": [0, 15]}, [],
            "grid step 15 is not an inference step of method 'fixed_h20': it executes --n_action_steps=20, "
            "so it infers only at multiples of 20; drop the explicit grid (that method then gets "
            "{0, 20, 40, ...}) or use multiples of 20",
        ),
    ],
    ids=["duration-zero", "fixed-h-off-grid"],
)
def test_lerobot_care_sweep_last_line_names_the_protocol_field(ckpt, tmp_path, over, args, message):
    protocol = _protocol(tmp_path, **over)
    rc, last = _run(
        "lerobot-care-sweep", [f"--config_path={protocol}", f"--policy_path={ckpt}", *args], tmp_path
    )
    assert rc != 0 and last.endswith(message), last
