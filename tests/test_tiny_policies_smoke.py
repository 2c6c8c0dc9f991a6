"""Smoke tests for tests/tiny_policies.py: real LeRobot policies, tiny random weights, offline.

Run: HF_HUB_OFFLINE=1 .venv/bin/python -m pytest tests/test_tiny_policies_smoke.py -x -q
"""

from __future__ import annotations

import importlib.util
import inspect
import time
from dataclasses import dataclass

import pytest
import torch

try:  # works both with and without a tests/__init__.py
    from tests import tiny_policies as tp
except ImportError:  # pragma: no cover
    import tiny_policies as tp

from lerobot.utils.constants import ACTION, ACTION_TOKENS, OBS_STATE

_HAS_DIFFUSERS = importlib.util.find_spec("diffusers") is not None
_needs_diffusers = pytest.mark.skipif(
    not _HAS_DIFFUSERS, reason="DiffusionPolicy needs `diffusers` (pip install 'lerobot[diffusion]')"
)


def _param(policy_type: str):
    marks = [_needs_diffusers] if policy_type == "diffusion" else []
    return pytest.param(policy_type, marks=marks, id=policy_type)


ALL_TYPES = [_param(t) for t in tp.SUPPORTED_POLICY_TYPES]
B = 2

# predict_action_chunk length: chunk_size, except pi0_fast (decodes n_action_steps,
# modeling_pi0_fast.py:1244) and diffusion (slices n_action_steps, modeling_diffusion.py:328-331).
EXPECTED_CHUNK_LEN = {
    "pi0": tp.CHUNK_SIZE,
    "pi05": tp.CHUNK_SIZE,
    "pi0_fast": tp.N_ACTION_STEPS,
    "smolvla": tp.CHUNK_SIZE,
    "xvla": tp.CHUNK_SIZE,
    "act": tp.CHUNK_SIZE,
    "diffusion": tp.N_ACTION_STEPS,
}

_CACHE: dict[str, tuple] = {}


def _build(policy_type: str):
    if policy_type not in _CACHE:
        t0 = time.perf_counter()
        built = tp.make_tiny_policy(policy_type)
        _CACHE[policy_type] = (*built, time.perf_counter() - t0)
    return _CACHE[policy_type]


def _assert_finite(x: torch.Tensor):
    assert torch.isfinite(x).all(), x


@pytest.mark.parametrize("policy_type", ALL_TYPES)
def test_build_predict_select(policy_type, capsys):
    t0 = time.perf_counter()
    policy, pre, post, build_s = _build(policy_type)
    assert type(policy).__name__ == {
        "pi0": "PI0Policy",
        "pi05": "PI05Policy",
        "pi0_fast": "PI0FastPolicy",
        "smolvla": "SmolVLAPolicy",
        "xvla": "XVLAPolicy",
        "act": "ACTPolicy",
        "diffusion": "DiffusionPolicy",
    }[policy_type]
    assert not policy.training
    assert sum(p.numel() for p in policy.parameters()) < 15_000_000

    batch = tp.make_tiny_batch(policy.config, B)
    assert batch[OBS_STATE].shape == (B, tp.STATE_DIM) and batch[OBS_STATE].dtype == torch.float32
    assert len(batch["task"]) == B
    obs = pre(batch)

    policy.reset()
    chunk = tp.predict_action_chunk_online(policy, obs)
    assert chunk.shape == (B, EXPECTED_CHUNK_LEN[policy_type], tp.ACTION_DIM)
    _assert_finite(chunk)
    # The postprocessor (unnormalize -> cpu) also accepts whole chunks.
    un = post(chunk)
    assert un.shape == chunk.shape
    _assert_finite(un)

    # select_action: one action per call, queue of n_action_steps; go one past a refill.
    policy.reset()
    for _ in range(policy.config.n_action_steps + 1):
        action = policy.select_action(pre(batch))
        assert action.shape == (B, tp.ACTION_DIM)
        _assert_finite(action)
        assert post(action).shape == (B, tp.ACTION_DIM)
    total_s = time.perf_counter() - t0
    with capsys.disabled():
        print(f"\n[tiny {policy_type}] build {build_s:.2f}s (incl. first imports), build+run {total_s:.2f}s")


@pytest.mark.parametrize("policy_type", [t for t in ALL_TYPES if t.values[0] != "diffusion"])
def test_raw_predict_action_chunk_accepts_preprocessed_batch(policy_type):
    policy, pre, _, _ = _build(policy_type)
    policy.reset()
    chunk = policy.predict_action_chunk(pre(tp.make_tiny_batch(policy.config, B)))
    assert chunk.shape == (B, EXPECTED_CHUNK_LEN[policy_type], tp.ACTION_DIM)


@_needs_diffusers
def test_diffusion_raw_predict_action_chunk_needs_populated_queues():
    """Documents a LeRobot behaviour a chunk-level wrapper must handle (see predict_action_chunk_online)."""
    policy, pre, _, _ = _build("diffusion")
    policy.reset()
    with pytest.raises(AssertionError):
        policy.predict_action_chunk(pre(tp.make_tiny_batch(policy.config, B)))


@pytest.mark.parametrize("policy_type", ALL_TYPES)
def test_predict_action_chunk_is_deterministic_given_manual_seed(policy_type):
    policy, pre, _, _ = _build(policy_type)
    obs = pre(tp.make_tiny_batch(policy.config, B))
    outs = []
    for _ in range(2):
        policy.reset()
        torch.manual_seed(123)
        outs.append(tp.predict_action_chunk_online(policy, obs))
    assert torch.equal(outs[0], outs[1])


def _noise_shape(policy_type, cfg):
    if policy_type == "diffusion":
        return (B, cfg.horizon, tp.ACTION_DIM)  # unpadded action dim
    return (B, cfg.chunk_size, cfg.max_action_dim)  # padded to max_action_dim


@pytest.mark.parametrize(
    ("policy_type", "overrides", "noise_fixes_output"),
    [
        ("pi0", {}, True),  # forwarded via **kwargs to PI0Pytorch.sample_actions(noise=...)
        ("pi05", {}, True),
        ("smolvla", {}, True),
        ("xvla", {}, False),  # `noise` accepted but unused (modeling_xvla.py:407, randn at :256)
        pytest.param("diffusion", {}, False, marks=_needs_diffusers),  # DDPM step adds fresh noise
        pytest.param("diffusion", {"noise_scheduler_type": "DDIM"}, True, marks=_needs_diffusers),
    ],
    ids=["pi0", "pi05", "smolvla", "xvla", "diffusion-ddpm", "diffusion-ddim"],
)
def test_explicit_noise(policy_type, overrides, noise_fixes_output):
    if overrides:
        policy, pre, _ = tp.make_tiny_policy(policy_type, **overrides)
    else:
        policy, pre, _, _ = _build(policy_type)
    obs = pre(tp.make_tiny_batch(policy.config, B))
    noise = torch.randn(_noise_shape(policy_type, policy.config), generator=torch.Generator().manual_seed(7))
    outs = []
    for seed in (1, 2):  # different global RNG state each time
        policy.reset()
        torch.manual_seed(seed)
        outs.append(tp.predict_action_chunk_online(policy, obs, noise=noise.clone()))
    assert torch.equal(outs[0], outs[1]) is noise_fixes_output


def test_pi0_fast_fast_tokenizer_round_trip():
    """Local FAST tokenizer + tiny PaliGemma tokenizer are consistent with pi0_fast's own decoding."""
    policy, pre, _, _ = _build("pi0_fast")
    cfg = policy.config
    batch = tp.make_tiny_batch(cfg, B)
    g = torch.Generator().manual_seed(0)
    w = torch.linspace(0, 1, cfg.n_action_steps)[None, :, None]
    batch[ACTION] = 0.8 * (torch.randn(B, 1, tp.ACTION_DIM, generator=g) * (1 - w) + torch.randn(B, 1, tp.ACTION_DIM, generator=g) * w)
    obs = pre(batch)  # relative -> normalize -> prompt -> text tokens -> FAST action tokens
    tokens = obs[ACTION_TOKENS]
    assert tokens.shape == (B, cfg.max_action_tokens)
    # tokens = [BOS, "Action", ":", <FAST...>, "|", EOS, pad...]; the model generates after BOS.
    decoded = policy.detokenize_actions(tokens[:, 1:], action_horizon=cfg.n_action_steps, action_dim=tp.ACTION_DIM)
    assert decoded.shape == (B, cfg.n_action_steps, tp.ACTION_DIM)
    assert (decoded - obs[ACTION]).abs().max() < 0.15  # DCT quantisation (scale=10)


@dataclass
class _PI0ConfigWithExtra(tp.vanilla_config_cls("pi0")):
    care_extra: float = 0.25


@dataclass
class _XVLAConfigWithExtra(tp.vanilla_config_cls("xvla")):
    care_extra: float = 0.25


@pytest.mark.parametrize("config_cls", [_PI0ConfigWithExtra, _XVLAConfigWithExtra], ids=["pi0", "xvla"])
def test_config_and_policy_subclasses(config_cls):
    policy_type = "pi0" if config_cls is _PI0ConfigWithExtra else "xvla"
    policy_cls = type("SubPolicy", (tp.vanilla_policy_cls(policy_type),), {})
    policy, pre, post = tp.make_tiny_policy(policy_type, config_cls=config_cls, policy_cls=policy_cls, care_extra=0.5)
    assert type(policy) is policy_cls and type(policy.config) is config_cls
    assert policy.config.care_extra == 0.5
    chunk = policy.predict_action_chunk(pre(tp.make_tiny_batch(policy.config, B)))
    assert chunk.shape == (B, tp.CHUNK_SIZE, tp.ACTION_DIM)
    _assert_finite(post(chunk))


def test_seed_controls_weights():
    a, _, _ = tp.make_tiny_policy("xvla", seed=0)
    b, _, _ = tp.make_tiny_policy("xvla", seed=0)
    c, _, _ = tp.make_tiny_policy("xvla", seed=1)
    sa, sb, sc = a.state_dict(), b.state_dict(), c.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert any(not torch.equal(sa[k], sc[k]) for k in sa)


def test_patches_are_restored_after_construction():
    import lerobot.policies.pi0.modeling_pi0 as m0
    import lerobot.policies.pi0_fast.modeling_pi0_fast as mf
    from lerobot.policies.pi_gemma import PaliGemmaForConditionalGenerationWithPiGemma, PiGemmaForCausalLM
    from transformers import AutoProcessor, AutoTokenizer

    _build("pi0")
    _build("pi0_fast")
    assert isinstance(inspect.getattr_static(AutoTokenizer, "from_pretrained"), classmethod)
    assert isinstance(inspect.getattr_static(AutoProcessor, "from_pretrained"), classmethod)
    for mod in (m0, mf):
        assert mod.PaliGemmaForConditionalGenerationWithPiGemma is PaliGemmaForConditionalGenerationWithPiGemma
        assert mod.get_gemma_config("gemma_2b").width == 2048
    assert m0.PiGemmaForCausalLM is PiGemmaForCausalLM
    # ...while the built model really is the tiny one of the real classes.
    policy = _build("pi0")[0]
    pg = policy.model.paligemma_with_expert.paligemma
    assert type(pg) is PaliGemmaForConditionalGenerationWithPiGemma
    assert pg.config.text_config.hidden_size == tp.TINY_GEMMA["gemma_2b"]["width"]


@pytest.mark.parametrize("policy_type", ALL_TYPES)
def test_two_cameras_and_odd_tasks(policy_type):
    cfg = tp.make_tiny_config(policy_type, cameras=2)
    policy, pre, _ = tp.make_tiny_policy(policy_type, config=cfg)
    assert len([k for k in policy.config.image_features if "empty_camera" not in k]) == 2
    batch = tp.make_tiny_batch(policy.config, 3, task=["open the drawer", "Pick up the red cube", "xyzzy frobnicate"])
    chunk = tp.predict_action_chunk_online(policy, pre(batch))
    assert chunk.shape == (3, EXPECTED_CHUNK_LEN[policy_type], tp.ACTION_DIM)
    _assert_finite(chunk)


@pytest.mark.parametrize("policy_type", ["pi0", "pi0_fast"])
def test_save_and_reload_inside_tiny_construction_env(policy_type, tmp_path):
    from lerobot.policies.factory import make_pre_post_processors

    policy, pre, post = _build(policy_type)[:3]
    policy.save_pretrained(tmp_path)
    pre.save_pretrained(tmp_path)
    post.save_pretrained(tmp_path)
    with tp.tiny_construction_env(policy_type, policy.config):
        policy2 = tp.vanilla_policy_cls(policy_type).from_pretrained(tmp_path)
        pre2, _ = make_pre_post_processors(policy2.config, pretrained_path=str(tmp_path))
    batch = tp.make_tiny_batch(policy.config, B)
    torch.manual_seed(0)
    a = policy.predict_action_chunk(pre(batch))
    torch.manual_seed(0)
    b = policy2.predict_action_chunk(pre2(batch))
    assert torch.allclose(a, b)
