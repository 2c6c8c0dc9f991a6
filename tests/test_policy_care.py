"""CARE inside real LeRobot ACT and Diffusion policies: parity, telemetry, per-env batching."""

import pytest
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.act.configuration_act import ACTConfig
from lerobot.policies.act.modeling_act import ACTPolicy
from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy
from lerobot.policies.factory import get_policy_class, make_policy_config

import lerobot_care  # noqa: F401
from lerobot_care.care.config import CareConfig
from lerobot_care.care.selection import select_execution_length

FEATURES = {
    "observation.state": PolicyFeature(FeatureType.STATE, (6,)),
    "observation.image": PolicyFeature(FeatureType.VISUAL, (3, 32, 32)),
}
ACTION = {"action": PolicyFeature(FeatureType.ACTION, (3,))}
ACT_KW = dict(
    chunk_size=16, n_action_steps=8, dim_model=32, n_heads=2, dim_feedforward=64, n_encoder_layers=1,
    n_decoder_layers=1, use_vae=False, vision_backbone="resnet18", pretrained_backbone_weights=None,
)
DIFF_KW = dict(
    n_obs_steps=2, horizon=16, n_action_steps=8, down_dims=(16, 32), kernel_size=3, n_groups=4,
    diffusion_step_embed_dim=16, num_inference_steps=3, crop_shape=None, vision_backbone="resnet18",
    pretrained_backbone_weights=None, use_group_norm=True, spatial_softmax_num_keypoints=4,
)
VANILLA = {"act": (ACTConfig, ACTPolicy, ACT_KW), "diffusion": (DiffusionConfig, DiffusionPolicy, DIFF_KW)}


def _make(policy_type, *, vanilla=False, care=None, seed=0, **over):
    cfg_cls, pol_cls, kw = VANILLA[policy_type]
    kw = {**kw, **over}
    if vanilla:
        cfg = cfg_cls(device="cpu", **kw)
    else:
        cfg = make_policy_config(policy_type, device="cpu", care=care or CareConfig(), **kw)
        pol_cls = get_policy_class(policy_type)
    cfg.input_features, cfg.output_features = dict(FEATURES), dict(ACTION)
    torch.manual_seed(seed)
    return pol_cls(cfg).eval()


def _observations(n_steps, batch, seed=1):
    g = torch.Generator().manual_seed(seed)
    return [
        {"observation.state": torch.randn(batch, 6, generator=g), "observation.image": torch.rand(batch, 3, 32, 32, generator=g)}
        for _ in range(n_steps)
    ]


def _rollout(policy, observations, seed=123):
    policy.reset()
    torch.manual_seed(seed)
    return torch.stack([policy.select_action(dict(o)) for o in observations])


@pytest.mark.parametrize("policy_type", ["act", "diffusion"])
def test_care_off_is_vanilla_action_for_action(policy_type):
    vanilla = _make(policy_type, vanilla=True)
    care = _make(policy_type)
    assert type(care).__name__.startswith("Care") and not care.config.care.enabled
    care.load_state_dict(vanilla.state_dict())
    obs = _observations(20, 3)
    torch.testing.assert_close(_rollout(care, obs), _rollout(vanilla, obs), rtol=0, atol=0)


@pytest.mark.parametrize("policy_type", ["act", "diffusion"])
def test_always_consistent_care_equals_vanilla_fixed_length(policy_type):
    """tau=huge, init_length=H_max=4: CARE must execute exactly vanilla's n_action_steps=4 schedule,
    which also checks that Diffusion's observation history is kept up to date between inferences."""
    vanilla = _make(policy_type, vanilla=True, n_action_steps=4)
    care = _make(policy_type, care=CareConfig(tau=1e9, max_length=4, init_length=4))
    care.load_state_dict(vanilla.state_dict())
    obs = _observations(14, 2)
    torch.testing.assert_close(_rollout(care, obs), _rollout(vanilla, obs), rtol=0, atol=1e-6)
    assert [r.length for r in care.care_telemetry] == [4] * 8  # 4 inferences x 2 envs
    assert [r.step for r in care.care_telemetry[::2]] == [0, 4, 8, 12]


def test_telemetry_and_actions_follow_algorithm_1():
    policy = _make("act", care=CareConfig(tau=0.6, gamma=0.85, max_length=6))
    obs = _observations(30, 1, seed=5)
    policy.reset()
    actions = [policy.select_action(dict(o)) for o in obs]
    records = policy.care_telemetry
    assert records[0].cold_start and records[0].length == 1 and records[0].step == 0
    assert not any(r.cold_start for r in records[1:])
    prev_chunk, prev_len = None, None
    for rec, nxt in zip(records, records[1:] + [None], strict=False):
        chunk = policy.predict_action_chunk(dict(obs[rec.step]))  # ACT is deterministic in eval mode
        if prev_chunk is not None:
            ref = prev_chunk[:, prev_len : prev_len + 6]
            h, curve = select_execution_length(chunk, ref, tau=0.6, gamma=0.85, max_length=6)
            assert rec.length == h.item()
            assert rec.curve == pytest.approx(curve[0].tolist(), abs=1e-5)
        end = nxt.step if nxt else len(obs)
        assert end - rec.step == rec.length or nxt is None
        for t in range(rec.step, end):  # the executed actions are the chunk's prefix
            torch.testing.assert_close(actions[t][0], chunk[0, t - rec.step])
        prev_chunk, prev_len = chunk, rec.length
        assert rec.policy_time_s > 0 and rec.batch_size == 1


def _spiked_observations(n_steps, batch):
    obs = _observations(n_steps, batch, seed=7)
    for t in (6, 11, 19):  # corrupt env (t % batch) at a few steps so execution lengths diverge
        obs[t]["observation.state"][t % batch] = 50.0
    return obs


def test_each_env_is_independent_of_its_batch_mates():
    policy = _make("act", care=CareConfig(tau=0.5, max_length=6))
    obs = _spiked_observations(40, 4)
    batched = _rollout(policy, obs)
    batched_records = policy.care_telemetry
    assert len({r.batch_size for r in batched_records}) > 1, "sub-batch inference was never exercised"
    for env in range(4):
        single = _rollout(policy, [{k: v[env : env + 1] for k, v in o.items()} for o in obs])
        torch.testing.assert_close(single[:, 0], batched[:, env], rtol=1e-5, atol=1e-5)
        lengths_single = [r.length for r in policy.care_telemetry]
        assert lengths_single == [r.length for r in batched_records if r.env == env]


def test_batch_size_change_without_reset_is_an_error():
    policy = _make("act", care=CareConfig(tau=1.0))
    policy.reset()
    policy.select_action(_observations(1, 2)[0])
    with pytest.raises(ValueError, match="batch size changed from 2 to 3"):
        policy.select_action(_observations(1, 3)[0])
