"""Protocol integrity: row fingerprints, episode-keyed randomness, resume logic, lazy rendering.

The fast tests check the runner's key and fingerprint logic on their own; the ``sim`` tests run
``lerobot-care-sweep`` on real Meta-World (64x64 renders) with a real tiny ACT."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from lerobot.configs.types import FeatureType, PolicyFeature

from lerobot_care.checkpoints import METAWORLD_ACTION, TINY_ACT, TINY_DIFFUSION, save_checkpoint
from lerobot_care.evaluation.fingerprint import (
    FingerprintMismatchError,
    check_rows_match,
    checkpoint_identity,
    diff_components,
    digest,
    save_fingerprint,
)
from lerobot_care.evaluation.protocol import SweepConfig
from lerobot_care.evaluation.records import EpisodeRecord, append_jsonl, read_jsonl
from lerobot_care.evaluation.runner import batches, key_seed, pending_batches, plan_episodes
from lerobot_care.perturbations import get as get_perturbation

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "HF_HUB_OFFLINE": "1"}
SIZE = 64
FEATURES_64 = {
    "observation.image": PolicyFeature(FeatureType.VISUAL, (3, SIZE, SIZE)),
    "observation.state": PolicyFeature(FeatureType.STATE, (4,)),
}
DETERMINISTIC = ("success", "steps", "n_inferences", "execution_lengths", "hit_step", "perturbed_lengths",
                 "seed", "init_state_index", "fingerprint", "planned_grid")


# ---- key logic, no simulator ---------------------------------------------------------------------
def _cfg(**over):
    from lerobot_care.envs.metaworld import CareMetaworldEnvConfig

    base = dict(env=CareMetaworldEnvConfig(task="push-v3"), perturbations=["data_loss"], episodes_per_step=2,
                clean_episodes=2, batch_size=3)
    return SweepConfig(**{**base, **over})


def test_key_seed_depends_on_every_key_part_and_nothing_else():
    a = key_seed(1000, "mw/0", "motion_blur", 15, 3)
    assert a == key_seed(1000, "mw/0", "motion_blur", 15, 3)  # stable across calls (and processes: sha256)
    others = {key_seed(1000, "mw/0", "motion_blur", 15, 4), key_seed(1000, "mw/0", "motion_blur", 30, 3),
              key_seed(1000, "mw/1", "motion_blur", 15, 3), key_seed(1000, "mw/0", "blackout", 15, 3),
              key_seed(1001, "mw/0", "motion_blur", 15, 3)}
    assert a not in others and len(others) == 5
    assert 0 <= a < 2**31


def test_batches_are_formed_over_the_plan_so_a_resume_reforms_them():
    cfg = _cfg()
    plan = plan_episodes(cfg, [0, 15])
    assert len(plan) == 2 + 2 * 2
    full = batches(plan, 3)
    assert [len(b) for b in full] == [2, 2, 2]  # clean (2), then data_loss at 0 and at 15: one cell per batch
    assert all(len({(e.perturbation, e.armed_step) for e in b}) == 1 for b in full)
    done = {plan[0], plan[2], plan[3], plan[5]}  # batch 2 done; batches 1 and 3 each miss an episode
    todo = pending_batches(plan, 3, lambda e: e in done)
    assert todo == [full[0], full[2]]  # the same batches as uninterrupted, not a re-packing of the rest
    all_done = set(plan)
    assert pending_batches(plan, 3, lambda e: e in all_done) == []
    assert pending_batches(plan, 3, lambda e: e in set(plan) - {plan[-1]}) == [full[2]]


def test_fingerprint_mismatch_names_the_fields_and_touches_nothing(tmp_path):
    old = {"method": {"name": "care", "policy_config": {"care": {"tau": 1.5, "gamma": 0.85}}}, "protocol": {"seed": 1000}}
    new = json.loads(json.dumps(old))
    new["method"]["policy_config"]["care"]["tau"] = 1.0
    new["protocol"]["seed"] = 7
    fp_old, fp_new = digest(old), digest(new)
    assert fp_old != fp_new and digest(json.loads(json.dumps(old))) == fp_old
    save_fingerprint(tmp_path, fp_old, old)
    row = EpisodeRecord(model="m", method="care", suite="s", task="t", task_id=0, perturbation="clean",
                        armed_step=None, hit_step=None, episode_index=0, seed=0, init_state_index=None,
                        success=True, steps=3, n_inferences=1, execution_lengths=[1], policy_time_s=0.1,
                        fingerprint=fp_old)
    append_jsonl(tmp_path / "rows.jsonl", [row])
    before = (tmp_path / "rows.jsonl").read_bytes()
    with pytest.raises(FingerprintMismatchError) as err:
        check_rows_match([row], "care", "m", fp_new, new, tmp_path)
    msg = str(err.value)
    assert "method.policy_config.care.tau: 1.5 -> 1.0" in msg and "protocol.seed: 1000 -> 7" in msg
    assert "gamma" not in msg and fp_old in msg and fp_new in msg
    assert (tmp_path / "rows.jsonl").read_bytes() == before
    check_rows_match([row], "care", "m", fp_old, old, tmp_path)  # same fingerprint: fine
    check_rows_match([row], "vanilla", "m", fp_new, new, tmp_path)  # another method's rows: fine
    assert diff_components({"a": 1}, {"a": 1, "b": 2}) == ["b: '<absent>' -> 2"]


def test_checkpoint_identity_changes_with_the_weights(tmp_path):
    ckpt = save_checkpoint(tmp_path / "a", "act", FEATURES_64, METAWORLD_ACTION, **TINY_ACT)
    ident = checkpoint_identity(ckpt)
    assert ident["kind"] == "local" and {"config.json", "model.safetensors"} <= set(ident["files"])
    assert checkpoint_identity(ckpt) == ident
    other = save_checkpoint(tmp_path / "b", "act", FEATURES_64, METAWORLD_ACTION, seed=1, **TINY_ACT)
    assert checkpoint_identity(other)["files"]["model.safetensors"] != ident["files"]["model.safetensors"]
    with pytest.raises(ValueError, match="policy_path 'no/such-repo-here' is neither"):
        checkpoint_identity("no/such-repo-here")


# ---- real sweeps on Meta-World -------------------------------------------------------------------
def _protocol(tmp_path, name="protocol.yaml", **over):
    proto = {
        "include": str(ROOT / "configs" / "eval" / "base.yaml"),
        "suite": "integrity", "model": "act_tiny",
        "env": {"type": "metaworld", "task": "metaworld-push-v3", "image_size": SIZE, "shadows": False},
        "execution_length": 8,
        "methods": {"vanilla": ["--n_action_steps=8"], "care": ["--care.tau=0.3"]},
        "perturbations": ["random_state", "packet_loss"], "grid": [0, 8], "episodes_per_step": 2,
        "clean_episodes": 1, "max_episode_steps": 20, "batch_size": 3, **over,
    }
    path = tmp_path / name
    path.write_text(yaml.safe_dump(proto))
    return path


def _sweep(protocol, ckpt, out, *extra):
    cmd = [str(BIN / "lerobot-care-sweep"), f"--config_path={protocol}", f"--policy_path={ckpt}",
           f"--output_dir={out}", *extra]
    return subprocess.run(cmd, env=ENV, capture_output=True, text=True, timeout=900)


def _table(path):
    return {r.key: tuple(json.dumps(getattr(r, f)) for f in DETERMINISTIC) for r in read_jsonl(path)}


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    return save_checkpoint(tmp_path_factory.mktemp("ckpt"), "act", FEATURES_64, METAWORLD_ACTION, **TINY_ACT)


@pytest.fixture(scope="module")
def reference(tmp_path_factory, ckpt):
    """One sweep at batch size 3, lazy rendering (the defaults)."""
    tmp = tmp_path_factory.mktemp("ref")
    proc = _sweep(_protocol(tmp, batch_size=5), ckpt, tmp / "out")
    assert proc.returncode == 0, proc.stderr[-3000:]
    return tmp, tmp / "out" / "rows.jsonl"


@pytest.mark.sim
@pytest.mark.slow
def test_rows_do_not_depend_on_batch_size_or_lazy_rendering(tmp_path, ckpt, reference):
    _, rows_ref = reference
    ref = _table(rows_ref)
    assert len(ref) == 2 * (1 + 2 * 2 * 2)
    rows = read_jsonl(rows_ref)
    assert all(r.fingerprint and r.planned_grid == [0, 8] and r.episodes_per_step == 2 for r in rows)
    assert (rows_ref.parent / "rows.parquet").exists() and (rows_ref.parent / "fingerprints.json").exists()
    # episode-keyed perturbation draws: two episodes of one cell got different random states
    proc = _sweep(_protocol(tmp_path, batch_size=1), ckpt, tmp_path / "b1")  # reference: batch size 5
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert _table(tmp_path / "b1" / "rows.jsonl") == ref
    proc = _sweep(_protocol(tmp_path, lazy_render=False), ckpt, tmp_path / "eager")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert _table(tmp_path / "eager" / "rows.jsonl") == ref
    lazy_renders = sum(r.extra["batch_renders"] for r in rows if r.episode_index == 0)
    assert lazy_renders > 0
    eager = read_jsonl(tmp_path / "eager" / "rows.jsonl")
    assert all(r.extra["lazy_render"] is False for r in eager) and all(r.extra["lazy_render"] for r in rows)


@pytest.mark.sim
def test_a_changed_protocol_refuses_to_resume_into_old_rows(tmp_path, ckpt, reference):
    tmp, rows_ref = reference
    out = tmp_path / "out"
    out.mkdir()
    for name in ("rows.jsonl", "fingerprints.json"):
        (out / name).write_bytes((rows_ref.parent / name).read_bytes())
    before = (out / "rows.jsonl").read_bytes()
    proto = _protocol(tmp_path, methods={"vanilla": ["--n_action_steps=8"], "care": ["--care.tau=0.5"]})
    proc = _sweep(proto, ckpt, out)
    assert proc.returncode != 0
    assert "method='care'" in proc.stderr and "care.tau: 0.3 -> 0.5" in proc.stderr
    assert (out / "rows.jsonl").read_bytes() == before
    # the same protocol resumes (nothing left to do) and writes nothing
    proc = _sweep(_protocol(tmp_path, name="same.yaml"), ckpt, out)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (out / "rows.jsonl").read_bytes() == before


@pytest.mark.sim
@pytest.mark.slow
def test_a_killed_stochastic_sweep_resumes_to_identical_rows(tmp_path):
    """Diffusion samples its noise from the global RNG for the whole batch: batches are re-formed
    exactly on resume and the RNG is keyed by the batch's first episode, so rows are identical."""
    ckpt = save_checkpoint(tmp_path / "ckpt", "diffusion", FEATURES_64, METAWORLD_ACTION, **TINY_DIFFUSION)
    proto = _protocol(
        tmp_path, methods={"vanilla": ["--n_action_steps=8"]}, perturbations=["random_state"],
        episodes_per_step=2, batch_size=2, max_episode_steps=16,
    )
    proc = _sweep(proto, ckpt, tmp_path / "a")
    assert proc.returncode == 0, proc.stderr[-3000:]
    ref = _table(tmp_path / "a" / "rows.jsonl")
    assert len(ref) == 1 + 2 * 2
    cmd = [str(BIN / "lerobot-care-sweep"), f"--config_path={proto}", f"--policy_path={ckpt}",
           f"--output_dir={tmp_path / 'b'}"]
    killed = subprocess.Popen(cmd, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rows_b = tmp_path / "b" / "rows.jsonl"
    deadline = time.time() + 600
    while time.time() < deadline and killed.poll() is None:
        if rows_b.exists() and len(rows_b.read_text().splitlines()) >= 1:
            break
        time.sleep(0.1)
    assert killed.poll() is None, "the sweep finished before it could be killed"
    killed.send_signal(signal.SIGKILL)
    killed.wait()
    assert 1 <= len(read_jsonl(rows_b)) < len(ref)
    proc = subprocess.run(cmd, env=ENV, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert _table(rows_b) == ref


def test_each_env_gets_its_own_draw_and_keeps_it_at_any_batch_size():
    import torch

    from lerobot_care.evaluation.perturbing import PerturbationPlan
    from lerobot_care.perturbations import metaworld_state_bounds

    obs = lambda n: {"observation.state": torch.zeros(n, 4)}  # noqa: E731
    keys = [key_seed(1000, "mw/0", "random_state", 15, k) for k in (0, 1, 2)]
    plan = PerturbationPlan(get_perturbation("random_state"), [0, 0, 0], bounds=metaworld_state_bounds(), seeds=keys)
    batch3 = plan.corruptor(3)(obs(3), torch.ones(3, dtype=torch.bool))["observation.state"]
    assert not torch.equal(batch3[0], batch3[1]) and not torch.equal(batch3[1], batch3[2])
    alone = PerturbationPlan(get_perturbation("random_state"), [0], bounds=metaworld_state_bounds(), seeds=keys[2:])
    single = alone.corruptor(1)(obs(1), torch.ones(1, dtype=torch.bool))["observation.state"]
    torch.testing.assert_close(single[0], batch3[2], rtol=0, atol=0)  # episode 2: same draw in slot 2 and alone


def test_two_sweeps_cannot_run_the_same_method_into_one_output_dir(tmp_path):
    from lerobot_care.care.config import ConfigError
    from lerobot_care.evaluation.runner import lock_methods

    held = lock_methods(tmp_path, ["care", "vanilla"])
    with pytest.raises(ConfigError, match=r"method 'care' of output_dir=.* is being run by another lerobot-care-sweep"):
        lock_methods(tmp_path, ["initial_1", "care"])
    other = lock_methods(tmp_path, ["initial_1"])  # another method into the same dir is fine
    for h in held + other:
        h.close()
    lock_methods(tmp_path, ["care"])  # released with its holder


def test_fields_added_later_enter_the_fingerprint_only_away_from_their_default():
    """Rows written before care.strategy / care.length / care.aac / care.corrector / duration_unit
    existed keep resuming: at their defaults those fields are left out of the digest."""
    import dataclasses

    from lerobot_care.care.config import AacConfig, CorrectorConfig
    from lerobot_care.evaluation.fingerprint import drop_later_defaults

    care = {"tau": 1.5, "strategy": "care", "length": 15, "aac": dataclasses.asdict(AacConfig()),
            "corrector": dataclasses.asdict(CorrectorConfig())}
    protocol, policy = {"duration": 1, "duration_unit": "env_steps"}, {"type": "act", "care": dict(care)}
    drop_later_defaults(protocol, policy)
    assert protocol == {"duration": 1} and policy == {"type": "act", "care": {"tau": 1.5}}
    protocol = {"duration": 5, "duration_unit": "inferences"}
    policy = {"care": {**care, "tau": None, "strategy": "aac", "aac": {**care["aac"], "num_samples": 8}}}
    drop_later_defaults(protocol, policy)
    assert protocol["duration_unit"] == "inferences"
    assert policy["care"]["strategy"] == "aac" and policy["care"]["aac"]["num_samples"] == 8
    assert "length" not in policy["care"] and "corrector" not in policy["care"]
