"""Lazy rendering on LIBERO (lerobot_care.envs.libero): exact against LeRobot's eager env.

The env test steps one ``libero_goal`` env with fixed actions, rendering only every 4th step, next to
LeRobot's own ``LiberoEnv``; the sweep test runs ``lerobot-care-sweep`` with a random-weight ACT with
``lazy_render`` on and off. Images are 128x128 to keep the (slow) CPU renders short."""

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from lerobot.configs.types import FeatureType, PolicyFeature

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "HF_HUB_OFFLINE": "1"}
SIZE = 128
STEPS = 12
RENDERED = (3, 7, 11)  # steps whose observation the lazy env renders


def _vec_env():
    from lerobot.envs.configs import LiberoEnv
    from lerobot.envs.factory import make_env

    from lerobot_care.libero_assets import ensure_libero_assets

    ensure_libero_assets()
    cfg = LiberoEnv(task="libero_goal", task_ids=[0], observation_height=SIZE, observation_width=SIZE)
    return make_env(cfg, n_envs=1, use_async_envs=False)["libero_goal"][0]


def _flat(tree, prefix=""):
    """``{"robot_state/eef/pos": array, ...}`` for a nested observation dict (copied)."""
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}/"))
        else:
            out[f"{prefix}{key}"] = np.array(value)
    return out


def _images(obs) -> dict:
    return {k: v for k, v in _flat(obs).items() if k.startswith("pixels/")}


def _run(vec, actions, render_pattern=None) -> list[dict]:
    """Reset (seed 0, init state 0) and step; one record per returned observation. ``render_pattern``:
    the steps whose observation the env renders (None: do not touch the switch)."""
    env = vec.envs[0].unwrapped
    env.init_state_id = 0
    obs, _ = vec.reset(seed=[0])
    records = []

    def record(obs, **transition):
        flat = _flat(obs)
        images = {k: v for k, v in flat.items() if k.startswith("pixels/")}
        rest = {k: v for k, v in flat.items() if k not in images}
        rest.update({k: np.array(v) for k, v in transition.items()})
        records.append({"images": images, "rest": rest, "n_renders": getattr(env, "n_renders", None)})

    record(obs)
    for i, action in enumerate(actions):
        if render_pattern is not None:
            env.render_next = i in render_pattern
        obs, reward, terminated, truncated, _ = vec.step(action)
        record(obs, reward=reward, terminated=terminated, truncated=truncated)
        if render_pattern is not None:
            assert env.render_next is True  # set again after every step
    return records


def test_importing_lerobot_care_does_not_import_libero():
    code = "import sys, lerobot_care; assert not {'libero', 'lerobot.envs.libero'} & set(sys.modules)"
    proc = subprocess.run([sys.executable, "-c", code], env=ENV, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]


@pytest.mark.sim
@pytest.mark.slow
def test_lazy_libero_env_renders_only_when_asked_and_matches_lerobot_bit_for_bit(monkeypatch):
    import lerobot.envs.libero as lerobot_libero
    from lerobot.envs.utils import NEW_ROLLOUT_OPTION

    from lerobot_care.envs import libero as care_libero

    rng = np.random.default_rng(0)
    actions = [rng.uniform(-1.0, 1.0, size=(1, 7)).astype(np.float32) for _ in range(STEPS)]

    # Reference: LeRobot's own LiberoEnv (the install is held off for this build only).
    with monkeypatch.context() as m:
        m.setattr(care_libero, "install", lambda: None)
        m.setattr(lerobot_libero, "LiberoEnv", care_libero._VanillaLiberoGymEnv)
        vec = _vec_env()
        try:
            assert type(vec.envs[0].unwrapped) is care_libero._VanillaLiberoGymEnv
            eager = _run(vec, actions)
        finally:
            vec.close()

    vec = _vec_env()  # a default LeRobot config builds the subclass
    try:
        env = vec.envs[0].unwrapped
        assert type(env) is care_libero.CareLiberoGymEnv
        lazy = _run(vec, actions, RENDERED)

        # the reset renders; later observations only when asked, and each rendering step counts once
        rendered = {0} | {i + 1 for i in RENDERED}  # record indices (record i follows step i - 1)
        assert [r["n_renders"] for r in lazy] == [len(rendered & set(range(i + 1))) for i in range(STEPS + 1)]
        stale_differs = False
        for i, (e, z) in enumerate(zip(eager, lazy, strict=True)):
            # agent state, rewards and dones: identical at every step
            assert e["rest"].keys() == z["rest"].keys() and len(e["rest"]) > 3
            assert all(np.array_equal(e["rest"][k], z["rest"][k]) for k in e["rest"]), i
            assert e["images"].keys() == z["images"].keys() == {"pixels/image", "pixels/image2"}
            for k, image in z["images"].items():
                assert image.shape == e["images"][k].shape == (1, SIZE, SIZE, 3) and image.dtype == np.uint8
                if i in rendered:
                    assert np.array_equal(image, e["images"][k]), (i, k)
                    assert image.std() > 0  # a real frame
                else:  # the previous frame, which no policy reads
                    assert np.array_equal(image, lazy[i - 1]["images"][k]), (i, k)
                    stale_differs |= not np.array_equal(image, e["images"][k])
        assert stale_differs  # the scene moved, so the comparisons above can tell frames apart

        # freeze_after_end: once the episode ended, no physics and no rendering until a new rollout
        env.freeze_after_end = True
        with monkeypatch.context() as m:
            m.setattr(env._env, "check_success", lambda: True)
            _, _, terminated, _, _ = vec.step(actions[0])
        assert terminated.tolist() == [True]
        sim_time, renders = env._env.env.sim.data.time, env.n_renders
        vec.step(actions[1])  # the vector env's autoreset: replayed, not run
        _, reward, terminated, _, _ = vec.step(actions[2])
        assert reward.tolist() == [0.0] and terminated.tolist() == [True]
        assert env._env.env.sim.data.time == sim_time and env.n_renders == renders

        # a (hard) reset always renders, even when told not to
        env.render_next = False
        env.init_state_id = 0
        obs, _ = vec.reset(seed=[0], options={NEW_ROLLOUT_OPTION: True})
        assert env.n_renders == renders + 1 and env.render_next is True
        assert all(np.array_equal(image, eager[0]["images"][k]) for k, image in _images(obs).items())
        _, _, terminated, _, _ = vec.step(actions[0])  # thawed: a real, rendered step
        assert terminated.tolist() == [False] and env.n_renders == renders + 2

        # so does a soft reset, which keeps robosuite's (wrapped) sensors
        before = _images(vec.step(actions[1])[0])
        env._env.env.hard_reset = False
        env.render_next = False
        obs, _ = vec.reset(seed=[0], options={NEW_ROLLOUT_OPTION: True})
        assert not any(np.array_equal(image, before[k]) for k, image in _images(obs).items())
    finally:
        vec.close()


# ---- lerobot-care-sweep --------------------------------------------------------------------------
FEATURES = {
    "observation.images.image": PolicyFeature(FeatureType.VISUAL, (3, SIZE, SIZE)),
    "observation.images.image2": PolicyFeature(FeatureType.VISUAL, (3, SIZE, SIZE)),
    "observation.state": PolicyFeature(FeatureType.STATE, (8,)),
}
# accounting, not science: what a batch cost and how it rendered
TIMING = ("policy_time_s",)


def _science(row) -> dict:
    out = {k: v for k, v in dataclasses.asdict(row).items() if k not in TIMING}
    out["extra"] = {
        k: v for k, v in row.extra.items() if not k.endswith(("_wall_s", "_renders")) and k not in ("lazy_render", "forked")
    }
    return out


def _protocol(path, **over):
    proto = {
        "include": str(ROOT / "configs" / "eval" / "base.yaml"),
        "suite": "libero_lazy", "model": "act_tiny",
        "env": {"type": "libero", "task": "libero_goal", "task_ids": [0],
                "observation_height": SIZE, "observation_width": SIZE},
        "execution_length": 8,
        "methods": {"vanilla": ["--n_action_steps=8"], "care": ["--care.tau=0.3"]},
        "perturbations": ["data_loss"], "grid": [0, 8], "episodes_per_step": 1,
        "clean_episodes": 1, "max_episode_steps": 15, "batch_size": 2, **over,
    }  # fmt: skip
    path.write_text(yaml.safe_dump(proto))
    return path


def _sweep(protocol, ckpt, out):
    cmd = [str(BIN / "lerobot-care-sweep"), f"--config_path={protocol}", f"--policy_path={ckpt}",
           f"--output_dir={out}"]  # fmt: skip
    proc = subprocess.run(cmd, env=ENV, capture_output=True, text=True, timeout=1200)
    assert proc.returncode == 0, proc.stderr[-3000:]
    from lerobot_care.evaluation.records import read_jsonl

    return read_jsonl(Path(out) / "rows.jsonl")


@pytest.mark.sim
@pytest.mark.slow
def test_lazy_libero_sweep_rows_equal_eager_rows_and_forked_rows_equal_replayed_rows(tmp_path):
    from lerobot_care.checkpoints import LIBERO_ACTION, TINY_ACT, save_checkpoint

    ckpt = save_checkpoint(tmp_path / "ckpt", "act", FEATURES, LIBERO_ACTION, **TINY_ACT)
    lazy = _sweep(_protocol(tmp_path / "lazy.yaml"), ckpt, tmp_path / "lazy")
    eager = _sweep(_protocol(tmp_path / "eager.yaml", lazy_render=False), ckpt, tmp_path / "eager")
    # LIBERO snapshots (robosuite's Python state, MuJoCo data, the init-state pairing): forked rows
    # equal rows replayed from reset, actions included
    replayed = _sweep(_protocol(tmp_path / "replayed.yaml", fork=False), ckpt, tmp_path / "replayed")
    science = [sorted(json.dumps(_science(r), sort_keys=True) for r in rows) for rows in (lazy, replayed)]
    assert science[0] == science[1]
    assert all(r.extra["forked"] for r in lazy if r.armed_step is not None)
    assert not any(r.extra["forked"] for r in replayed)

    assert len(lazy) == len(eager) == 2 * (1 + 2)  # methods x (clean + grid steps)
    assert sorted(json.dumps(_science(r), sort_keys=True) for r in lazy) == sorted(
        json.dumps(_science(r), sort_keys=True) for r in eager
    )
    assert all(r.extra["lazy_render"] for r in lazy) and not any(r.extra["lazy_render"] for r in eager)
    assert {r.method for r in lazy} == {"vanilla", "care"} and all(r.steps == 15 for r in lazy)
    # Every row is its own batch: a clean episode (LeRobot's rollout) or a grid step (forked from one
    # clean run per method). An eager batch renders every step, a lazy one only before inferences.
    lazy_b, eager_b = ([r.extra["batch_renders"] for r in sorted(rows, key=_key)] for rows in (lazy, eager))
    assert all(0 <= a <= b and b > 0 for a, b in zip(lazy_b, eager_b, strict=True)), (lazy_b, eager_b)
    assert sum(lazy_b) < sum(eager_b), (lazy_b, eager_b)
    prefix = [{r.method: r.extra.get("fork_prefix_renders", 0) for r in rows} for rows in (lazy, eager)]
    assert all(prefix[0][m] < prefix[1][m] for m in prefix[1] if prefix[1][m]), prefix


def _key(row):
    return row.method, -1 if row.armed_step is None else row.armed_step
