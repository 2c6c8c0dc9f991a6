"""Forked sweeps: rows from snapshots taken on the clean run equal rows replayed from reset.

``sim`` tests run real Meta-World with real tiny LeRobot policies (ACT, deterministic; Diffusion,
stochastic) through ``lerobot-care-sweep``; the snapshot tests step LeRobot's Meta-World vec env
directly."""

import json

import numpy as np
import pytest
import torch
from test_sweep_integrity import DETERMINISTIC, FEATURES_64, SIZE, _protocol, _sweep

from lerobot_care.care.config import ConfigError
from lerobot_care.checkpoints import METAWORLD_ACTION, TINY_ACT, TINY_DIFFUSION, save_checkpoint
from lerobot_care.evaluation.records import read_jsonl

EXACT = (*DETERMINISTIC, "armed_step", "episode_index", "perturbation")


def _rows(path):
    """Every field that a row's episode determines, including the digest of its executed actions."""
    return {
        r.key: (*(json.dumps(getattr(r, f)) for f in EXACT), r.extra["action_digest"], r.extra["inference_steps"])
        for r in read_jsonl(path)
    }


# ---- parse-time errors -----------------------------------------------------------------------------
def test_fork_on_an_env_without_snapshots_is_refused_at_parse_time():
    from lerobot_care.evaluation.protocol import parse_sweep_config

    args = ["--env.type=pusht", "--perturbations=[data_loss]"]
    with pytest.raises(ConfigError, match=r"fork=true: env 'pusht' cannot be snapshotted.*--fork=false"):
        parse_sweep_config(None, args)
    assert parse_sweep_config(None, [*args, "--fork=false"]).fork is False


# ---- snapshots on LeRobot's Meta-World vec env ------------------------------------------------------
class _Loop:
    """The part of a SteppedRollout that a Snapshot touches, around a bare vec env and a stub policy."""

    def __init__(self, env):
        self.env, self.policy = env, torch.nn.Linear(1, 1)
        self.policy.config = type("Cfg", (), {})()
        self.policy.queue = []
        self.policy.eval()
        self.state = {"step": 0}

    def loop_state(self):
        return dict(self.state)

    def set_loop_state(self, state):
        self.state = dict(state)


def _vec_env(task="metaworld-button-press-topdown-v3", n=2):
    from lerobot.envs.factory import make_env

    from lerobot_care.envs.metaworld import CareMetaworldEnvConfig

    cfg = CareMetaworldEnvConfig(task=task, image_size=SIZE, shadows=False)
    return next(iter(make_env(cfg, n_envs=n, use_async_envs=False).values()))[0]


def _trajectory(env, actions):
    out = []
    for a in actions:
        obs, reward, term, trunc, _ = env.step(a)
        out.append((obs["pixels"].copy(), obs["agent_pos"].copy(), reward.copy(), term.copy(), trunc.copy()))
    return out


def _same(a, b) -> bool:
    return all(np.array_equal(x, y) for s, t in zip(a, b, strict=True) for x, y in zip(s, t, strict=True))


@pytest.mark.sim
def test_a_restored_snapshot_replays_the_same_future_bit_for_bit():
    """Between taking and restoring a snapshot the env runs on and is even reset to another episode
    (as Gymnasium's autoreset does to an env that finished during the clean run): button-press's reset
    moves the button through ``model.body_pos``, so the model must be restored as well as the data."""
    from lerobot_care.evaluation import forking

    env = _vec_env()
    try:
        rng = np.random.default_rng(0)
        env.reset(seed=[3, 4])
        _trajectory(env, rng.uniform(-1, 1, (7, 2, 4)))
        loop = _Loop(env)
        loop.policy.queue.append(torch.ones(2))
        torch.manual_seed(5)
        snap = forking.Snapshot.take(loop)
        actions = rng.uniform(-1, 1, (12, 2, 4))
        first = _trajectory(env, actions)
        noise = torch.rand(3)
        loop.policy.queue.append("later")
        for _ in range(2):  # one snapshot serves every continuation
            env.reset(seed=[11, 12])  # another layout in the model
            snap.restore(loop)
            assert len(loop.policy.queue) == 1 and torch.equal(loop.policy.queue[0], torch.ones(2))
            assert torch.equal(torch.rand(3), noise)
            assert _same(first, _trajectory(env, actions))
        # The test sees a broken restore: without the model, the pixels differ (the button is elsewhere) ...
        import mujoco

        snap.restore(loop)
        no_model = forking.Snapshot.take(loop)  # the same moment as ``snap``
        no_model.physics = [(a, b) for a, b in no_model.physics if not isinstance(a, mujoco.MjModel)]
        env.reset(seed=[11, 12])
        no_model.restore(loop)
        assert first[0][1].tolist() == _trajectory(env, actions[:1])[0][1].tolist()  # the arm did restore
        no_model.restore(loop)
        assert not all(np.array_equal(a[0], b[0]) for a, b in zip(first, _trajectory(env, actions), strict=True))
        # ... and without the physics at all, the state differs too.
        snap.restore(loop)
        no_physics = forking.Snapshot.take(loop)
        no_physics.physics = []
        env.reset(seed=[11, 12])
        no_physics.restore(loop)
        assert not _same(first, _trajectory(env, actions))
    finally:
        env.close()


# ---- whole sweeps: forked rows == replayed rows ----------------------------------------------------
@pytest.fixture(scope="module")
def act_ckpt(tmp_path_factory):
    return save_checkpoint(tmp_path_factory.mktemp("ckpt"), "act", FEATURES_64, METAWORLD_ACTION, **TINY_ACT)


def _compare(tmp_path, ckpt, **over):
    # batch size = episodes per step, so that a replayed batch holds the same episodes as a forked one
    # (a batch's float arithmetic, hence its action digests, can depend on its batch mates)
    proto = _protocol(tmp_path, batch_size=2, **over)
    runs = {}
    for fork in (True, False):
        out = tmp_path / f"fork_{fork}"
        proc = _sweep(proto, ckpt, out, f"--fork={str(fork).lower()}")
        assert proc.returncode == 0, proc.stderr[-3000:]
        runs[fork] = out / "rows.jsonl"
    forked, replayed = _rows(runs[True]), _rows(runs[False])
    assert forked == replayed and len(forked) > 0
    rows = read_jsonl(runs[True])
    perturbed = [r for r in rows if r.perturbation != "clean"]
    assert perturbed and all(r.extra["forked"] for r in perturbed)
    assert all(r.extra["forked"] is False for r in read_jsonl(runs[False]))
    # the perturbation really changed something, or equality would prove little
    clean = {(r.method, r.episode_index): r for r in rows if r.perturbation == "clean"}
    assert any(
        r.extra["action_digest"] != c.extra["action_digest"]
        for r in perturbed
        if (c := clean.get((r.method, r.episode_index)))
    )
    return rows


@pytest.mark.sim
@pytest.mark.slow
def test_forked_rows_equal_replayed_rows_for_vanilla_and_care(tmp_path, act_ckpt):
    rows = _compare(tmp_path, act_ckpt, grid=[0, 8, 16], max_episode_steps=24)
    assert {r.method for r in rows} == {"vanilla", "care"}
    assert {r.perturbation for r in rows} == {"clean", "random_state", "packet_loss"}


@pytest.mark.sim
@pytest.mark.slow
def test_forked_rows_equal_replayed_rows_for_a_stochastic_policy(tmp_path):
    """Diffusion draws its noise from the global RNG: the snapshot carries the RNG state, and every
    batch seeds it from its episodes alone, so the clean run and each replay draw the same prefix."""
    ckpt = save_checkpoint(tmp_path / "ckpt", "diffusion", FEATURES_64, METAWORLD_ACTION, **TINY_DIFFUSION)
    rows = _compare(
        tmp_path, ckpt, methods={"vanilla": ["--n_action_steps=8"], "care": ["--care.tau=0.3"]},
        perturbations=["data_loss"], grid=[0, 8], max_episode_steps=16,
    )
    assert {r.perturbation for r in rows} == {"clean", "data_loss"}
