"""CARE on every supported real LeRobot class (pi0, pi05, pi0_fast, smolvla, xvla, act, diffusion).

Tiny random-weight models built offline by tests/tiny_policies.py run their real
predict_action_chunk; for each: parity with CARE off, CARE select_action, and its telemetry.
"""

import pytest
import torch

import lerobot_care  # noqa: F401
from lerobot_care.care.config import CareConfig
from lerobot_care.care.selection import select_execution_length
from lerobot_care.registry import care_config_class

try:
    from tests import tiny_policies as tp
except ImportError:  # pragma: no cover
    import tiny_policies as tp

from lerobot.policies.factory import get_policy_class

TYPES = ["pi0", "pi05", "pi0_fast", "smolvla", "xvla", "act", "diffusion"]
# K that CARE must see: the full chunk, also for pi0_fast whose predict_action_chunk returns only
# n_action_steps; diffusion's chunk is the n_action_steps window it returns.
CARE_K = dict.fromkeys(TYPES, tp.CHUNK_SIZE) | {"diffusion": tp.N_ACTION_STEPS}
B, STEPS = 2, 14


def _pair(policy_type, care: CareConfig):
    vanilla, pre, post = tp.make_tiny_policy(policy_type, seed=0)
    cfg = tp.make_tiny_config(policy_type, care_config_class(policy_type), care=care)
    policy, _, _ = tp.make_tiny_policy(policy_type, policy_cls=get_policy_class(policy_type), config=cfg, seed=0)
    policy.load_state_dict(vanilla.state_dict())
    return vanilla, policy, pre, post


def _batches(config, n, seed=0):
    return [tp.make_tiny_batch(config, B, seed=seed + i) for i in range(n)]


def _run(policy, pre, batches, seed=7):
    policy.reset()
    torch.manual_seed(seed)
    with torch.inference_mode():
        return torch.stack([policy.select_action(pre(b)) for b in batches])


@pytest.mark.parametrize("policy_type", TYPES)
def test_care_off_is_vanilla_and_care_on_runs_with_telemetry(policy_type):
    vanilla, policy, pre, post = _pair(policy_type, CareConfig())
    batches = _batches(vanilla.config, STEPS)
    torch.testing.assert_close(_run(policy, pre, batches), _run(vanilla, pre, batches), rtol=0, atol=0)

    policy.config.care = CareConfig(tau=1.0, max_length=15)
    seen = []  # (idx, chunk) of every inference, recorded around the real adapter hook
    real_hook = policy._care_predict_chunk

    def recording_hook(batch, idx):
        chunk = real_hook(batch, idx)
        seen.append((idx.tolist(), chunk.clone()))
        return chunk

    policy._care_predict_chunk = recording_hook
    actions = _run(policy, pre, batches)
    assert actions.shape == (STEPS, B, tp.ACTION_DIM) and torch.isfinite(actions).all()
    assert torch.isfinite(post(actions[0])).all()
    k = CARE_K[policy_type]
    assert policy._care_buffer.chunks.shape[1] == k
    h_max = min(15, k // 2)
    records = policy.care_telemetry
    assert [(r.env, r.step, r.cold_start, r.length) for r in records[:B]] == [(e, 0, True, 1) for e in range(B)]
    for env in range(B):
        mine = [r for r in records if r.env == env]
        assert all(1 <= r.length <= h_max and len(r.curve) == h_max for r in mine)
        assert all(not r.cold_start for r in mine[1:])
        assert all(b.step == a.step + a.length for a, b in zip(mine, mine[1:], strict=False))  # prefixes tile the run
        assert mine[-1].step + mine[-1].length >= STEPS > mine[-1].step
        assert all(r.policy_time_s > 0 for r in mine)
    # Each warm decision is the rule applied to this env's new chunk and its previous chunk's tail,
    # and each executed action is the chunk's prefix (in the normalized space of the chunk).
    chunks = [{env: chunk[j] for j, env in enumerate(idx)} for idx, chunk in seen]
    per_env_chunks = {env: [c[env] for c in chunks if env in c] for env in range(B)}
    for env in range(B):
        mine = [r for r in records if r.env == env]
        assert len(mine) == len(per_env_chunks[env])
        for i, rec in enumerate(mine):
            chunk = per_env_chunks[env][i]
            if i:
                prev, prev_h = per_env_chunks[env][i - 1], mine[i - 1].length
                h, curve = select_execution_length(
                    chunk[None], prev[None, prev_h : prev_h + h_max], tau=1.0, gamma=0.85, max_length=h_max
                )
                assert rec.length == h.item() and rec.curve == pytest.approx(curve[0].tolist(), abs=1e-6)
            for t in range(rec.step, min(rec.step + rec.length, STEPS)):
                torch.testing.assert_close(actions[t, env], chunk[t - rec.step])


@pytest.mark.parametrize("policy_type", ["pi0", "pi05", "pi0_fast", "smolvla", "xvla"])
def test_unmodified_vanilla_checkpoint_loads_as_care_policy(policy_type, tmp_path):
    """A checkpoint written by the vanilla LeRobot class (no care sidecar) goes through the same calls
    as `lerobot-eval --policy.path=... --policy.care.tau=1.0`: PreTrainedConfig.from_pretrained with the
    CLI overrides, then get_policy_class(type).from_pretrained(path, config=cfg)."""
    from lerobot.configs.policies import PreTrainedConfig

    vanilla, pre, _ = tp.make_tiny_policy(policy_type, seed=3)
    vanilla.save_pretrained(tmp_path)
    assert not (tmp_path / "care_config.json").exists()
    cfg = PreTrainedConfig.from_pretrained(tmp_path, cli_overrides=["--care.tau=1.0"])
    assert type(cfg) is care_config_class(policy_type) and cfg.care == CareConfig(tau=1.0)
    with tp.tiny_construction_env(policy_type, cfg):
        policy = get_policy_class(policy_type).from_pretrained(tmp_path, config=cfg)
    assert type(policy).__name__.startswith("Care")
    for (name, a), b in zip(vanilla.state_dict().items(), policy.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0, msg=name)
    actions = _run(policy, pre, _batches(vanilla.config, 3))
    assert torch.isfinite(actions).all() and policy.care_telemetry[0].cold_start
