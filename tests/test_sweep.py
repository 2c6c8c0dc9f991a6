"""The protocol end to end: lerobot-care-sweep on real Meta-World and LIBERO, resume after a kill,
and the report rendered from the rows alone."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from lerobot_care.checkpoints import (
    LIBERO_ACTION,
    LIBERO_FEATURES,
    METAWORLD_ACTION,
    METAWORLD_FEATURES,
    TINY_ACT,
    save_checkpoint,
)
from lerobot_care.evaluation.protocol import parse_sweep_config
from lerobot_care.evaluation.records import read_jsonl

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "HF_HUB_OFFLINE": "1"}
DETERMINISTIC = ("success", "steps", "n_inferences", "execution_lengths", "hit_step", "perturbed_lengths",
                 "seed", "init_state_index")


def _protocol(tmp_path, env, **over):
    proto = {
        "include": str(ROOT / "configs" / "eval" / "base.yaml"),
        "suite": "smoke", "model": "act_tiny", "env": env, "execution_length": 8,
        "methods": {"vanilla": ["--n_action_steps=8"], "care": ["--care.tau=0.3"]},
        "perturbations": ["data_loss"], "grid": [0, 8], "episodes_per_step": 1, "clean_episodes": 1,
        "max_episode_steps": 16, "batch_size": 3, **over,
    }
    path = tmp_path / "protocol.yaml"
    path.write_text(yaml.safe_dump(proto))
    return path


def _sweep(protocol, ckpt, out):
    return [str(BIN / "lerobot-care-sweep"), f"--config_path={protocol}", f"--policy_path={ckpt}", f"--output_dir={out}"]


def _table(rows_path):
    return {r.key: tuple(json.dumps(getattr(r, f)) for f in DETERMINISTIC) for r in read_jsonl(rows_path)}


def _check_rows(rows, n_methods=2):
    assert len(rows) == 3 * n_methods  # 1 clean + 2 grid steps x 1 episode, per method
    for r in rows:
        assert r.steps == 16 and r.n_inferences == len(r.execution_lengths) and r.policy_time_s > 0
        if r.perturbation == "clean":
            assert r.hit_step is None and r.perturbed_lengths == []
        else:
            assert r.hit_step is not None and r.hit_step >= r.armed_step and len(r.perturbed_lengths) == 1
            assert r.hit_step in r.extra["inference_steps"]
        if r.method == "vanilla":
            assert set(r.execution_lengths) == {8}
            assert r.perturbation == "clean" or r.hit_step == r.armed_step  # grid = vanilla's inference steps


@pytest.mark.sim
@pytest.mark.slow
def test_metaworld_sweep_resumes_after_kill_and_reports(tmp_path):
    ckpt = save_checkpoint(tmp_path / "ckpt", "act", METAWORLD_FEATURES, METAWORLD_ACTION, **TINY_ACT)
    proto = _protocol(tmp_path, {"type": "metaworld", "task": "metaworld-push-v3"}, batch_size=1)
    # uninterrupted
    subprocess.run(_sweep(proto, ckpt, tmp_path / "a"), env=ENV, check=True, capture_output=True, timeout=900)
    rows_a = tmp_path / "a" / "rows.jsonl"
    _check_rows(read_jsonl(rows_a))
    # killed (SIGKILL) once some rows are on disk, then restarted
    proc = subprocess.Popen(_sweep(proto, ckpt, tmp_path / "b"), env=ENV, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    rows_b = tmp_path / "b" / "rows.jsonl"
    deadline = time.time() + 600
    while time.time() < deadline and proc.poll() is None:
        if rows_b.exists() and len(rows_b.read_text().splitlines()) >= 2:
            break
        time.sleep(0.2)
    assert proc.poll() is None, "the sweep finished before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    n_before = len(read_jsonl(rows_b))
    assert 2 <= n_before < 6
    subprocess.run(_sweep(proto, ckpt, tmp_path / "b"), env=ENV, check=True, capture_output=True, timeout=900)
    assert len(rows_b.read_text().splitlines()) == 6  # no lost and no duplicated rows
    assert _table(rows_b) == _table(rows_a)
    # report from the rows alone
    out = subprocess.run([str(BIN / "lerobot-care-report"), "--rows", str(rows_a), "--out", str(tmp_path / "rep")],
                         env=ENV, check=True, capture_output=True, text=True, timeout=300)
    report = (tmp_path / "rep" / "report.md").read_text()
    assert "Table 2" in report and "Table 3" in report and "data_loss" in report
    assert list((tmp_path / "rep").rglob("*.png")), out.stdout


@pytest.mark.sim
def test_libero_sweep_logs_init_states(tmp_path):
    ckpt = save_checkpoint(tmp_path / "ckpt", "act", LIBERO_FEATURES, LIBERO_ACTION, **TINY_ACT)
    proto = _protocol(tmp_path, {"type": "libero", "task": "libero_goal", "task_ids": [0]})
    subprocess.run(_sweep(proto, ckpt, tmp_path / "o"), env=ENV, check=True, capture_output=True, timeout=900)
    rows = read_jsonl(tmp_path / "o" / "rows.jsonl")
    _check_rows(rows)
    assert {r.init_state_index for r in rows} == {0}  # episode 0 of every cell: paired initial state
    assert {r.extra["bounds_source"] for r in rows if r.perturbation != "clean"} == {"unused"}
    from lerobot_care.evaluation.report import render_report

    report = render_report(rows, tmp_path / "rep").read_text()
    assert "## smoke" in report and "Table 3" in report


def test_protocol_files_parse_and_bad_input_is_named(tmp_path):
    for path in sorted((ROOT / "configs" / "eval").glob("*.yaml")):
        if path.name == "base.yaml":
            continue
        cfg = parse_sweep_config(path, ["--policy_path=/ckpt"])
        expected = 3 if path.name.startswith("metaworld") else 8  # the paper's Meta-World table
        assert cfg.episodes_per_step == 10 and len(cfg.perturbations) == expected and cfg.duration == 1
        assert {"vanilla", "care"} <= set(cfg.methods)
    mt50 = parse_sweep_config(ROOT / "configs/eval/metaworld_mt50_pi05.yaml", [])
    assert mt50.max_episode_steps == 300 and mt50.grid_for(300) == list(range(0, 300, 15))
    smol = parse_sweep_config(ROOT / "configs/eval/libero_goal_smolvla.yaml", [])
    assert smol.execution_length == 10 and "--care.tau=1.5" in smol.methods["care"]
    with pytest.raises(ValueError, match="grid step 300 is beyond the episode length \\(300 steps\\)"):
        parse_sweep_config(ROOT / "configs/eval/metaworld_mt50_pi05.yaml", ["--grid=[0,300]"]).grid_for(300)
    for args, msg in [
        (["--perturbations=[blackout,nope]"], "unknown id 'nope'"),
        (["--duration=0"], "duration must be an integer >= 1, got 0"),
        (["--grid=[-1]"], "intervention step must be >= 0, got -1"),
    ]:
        with pytest.raises(Exception) as err:
            parse_sweep_config(ROOT / "configs/eval/libero_goal_pi05.yaml", args)
        assert msg in repr(err.value) + repr(err.value.__cause__)


def test_image_perturbation_on_a_state_only_env_is_an_error():
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.envs.configs import MetaworldEnv

    from lerobot_care.evaluation.envs import check_perturbation_fits_env
    from lerobot_care.perturbations import get

    env = MetaworldEnv()
    env.features = {"agent_pos": PolicyFeature(FeatureType.STATE, (4,)), "action": PolicyFeature(FeatureType.ACTION, (4,))}
    with pytest.raises(ValueError, match="'blackout' corrupts \\['image'\\] but env 'metaworld' provides no image"):
        check_perturbation_fits_env(get("blackout"), env)
    check_perturbation_fits_env(get("zero_fill"), env)


def test_xvla_image_perturbations_act_on_imagenet_normalized_values():
    import torch

    from lerobot_care.evaluation.envs import make_perturbation
    from lerobot_care.perturbations.image import IMAGENET_NORMALIZATION

    try:
        from tests import tiny_policies as tp
    except ImportError:  # pragma: no cover
        import tiny_policies as tp
    from lerobot_care.registry import care_config_class

    xvla_cfg = tp.make_tiny_config("xvla", care_config_class("xvla"))
    act_cfg = tp.make_tiny_config("act", care_config_class("act"))
    mean, std = (torch.tensor(v).view(1, 3, 1, 1) for v in IMAGENET_NORMALIZATION)
    normalized = {"observation.images.image": (torch.rand(1, 3, 8, 8) - mean) / std}
    out = make_perturbation("blackout", xvla_cfg)(normalized, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(out["observation.images.image"], ((0 - mean) / std).expand(1, 3, 8, 8))
    assert make_perturbation("blackout", act_cfg).image_normalization is None
    assert make_perturbation("zero_fill", xvla_cfg).id == "zero_fill"
