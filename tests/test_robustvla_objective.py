"""RobustVLA's update on the real LeRobot classes: raw-pixel codec, PGD, the objective, LoRA.

Tiny random-weight policies from tests/tiny_policies.py and LeRobot's real preprocessors.
"""

import dataclasses

import pytest
import torch
from lerobot.configs.default import PeftConfig
from lerobot.configs.types import FeatureType, NormalizationMode, PolicyFeature
from lerobot.policies.act.modeling_act import ACTPolicy
from lerobot.policies.factory import get_policy_class, make_pre_post_processors
from lerobot.policies.xvla.processor_xvla import XVLAImageNetNormalizeProcessorStep
from lerobot.processor import NormalizerProcessorStep, TransitionKey, create_transition
from lerobot.utils.constants import ACTION

import lerobot_care  # noqa: F401
from lerobot_care.policies.xvla.modeling_care_xvla import CareXVLAPolicy
from lerobot_care.registry import care_config_class
from lerobot_care.robustvla import RobustVLAConfig
from lerobot_care.robustvla.mixin import RobustVLAPolicyMixin
from lerobot_care.robustvla.pgd import linf_pgd
from lerobot_care.robustvla.pixels import PixelCodec
from lerobot_care.robustvla.sidecar import ROBUSTVLA_STATE_NAME, read_sidecar

try:
    from tests import tiny_policies as tp
except ImportError:  # pragma: no cover
    import tiny_policies as tp

TYPES = ["pi0", "pi05", "pi0_fast", "smolvla", "xvla", "act", "diffusion"]
CAM = "observation.images.image"
EPS = 8 / 255


@pytest.fixture(autouse=True)
def _one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the tiny models gain nothing from threads on a shared 2-core box
    yield
    torch.set_num_threads(threads)


def _build(policy_type, robustvla=None):
    robustvla = robustvla or RobustVLAConfig(enabled=True)
    extra = {}
    if policy_type == "diffusion":
        # ResNet-18 maps 32x32 frames to a single cell, where Diffusion's spatial softmax is constant
        # (no gradient reaches the pixels); 64x64 gives it a 2x2 map.
        inputs = dict(tp.make_tiny_config("diffusion").input_features)
        inputs[CAM] = PolicyFeature(FeatureType.VISUAL, (3, 64, 64))
        extra["input_features"] = inputs
    cfg = tp.make_tiny_config(policy_type, care_config_class(policy_type), robustvla=robustvla, **extra)
    stats = tp.make_tiny_dataset_stats(cfg)
    with tp.tiny_construction_env(policy_type, cfg):
        torch.manual_seed(0)
        policy = get_policy_class(policy_type)(cfg, dataset_stats=stats)  # as make_policy(ds_meta=...) does
        pre, _ = make_pre_post_processors(cfg, dataset_stats=stats)
    return policy, pre


def _train_batch(cfg, b=2, seed=0):
    batch = tp.make_tiny_batch(cfg, b, seed=seed)
    g = torch.Generator().manual_seed(seed + 1)
    horizon = cfg.horizon if cfg.type == "diffusion" else cfg.chunk_size
    batch[ACTION] = 2 * torch.rand(b, horizon, tp.ACTION_DIM, generator=g) - 1
    batch["action_is_pad"] = torch.zeros(b, horizon, dtype=torch.bool)
    if cfg.type == "diffusion":  # an observation history of n_obs_steps frames, as the dataset gives
        for key in [k for k in batch if k.startswith("observation.")]:
            batch[key] = torch.stack([batch[key]] * cfg.n_obs_steps, dim=1)
    return batch


# ---- raw pixels ------------------------------------------------------------------------------
IMAGE_STATS = {
    "mean": [0.4, 0.5, 0.6], "std": [0.2, 0.25, 0.3], "min": [0.0, 0.1, 0.0], "max": [1.0, 0.9, 0.8],
    "q01": [0.02, 0.05, 0.0], "q99": [0.97, 0.9, 0.95], "q10": [0.1, 0.2, 0.1], "q90": [0.9, 0.8, 0.85],
}


@pytest.mark.parametrize("mode", list(NormalizationMode), ids=lambda m: m.value)
def test_codec_is_lerobots_normalizer_and_its_inverse(mode):
    stats = {CAM: {k: torch.tensor(v).view(3, 1, 1) for k, v in IMAGE_STATS.items()}}
    step = NormalizerProcessorStep(
        features={CAM: PolicyFeature(FeatureType.VISUAL, (3, 8, 8))}, norm_map={FeatureType.VISUAL: mode}, stats=stats
    )
    raw = torch.rand(2, 3, 8, 8, generator=torch.Generator().manual_seed(0))
    z = step(create_transition(observation={CAM: raw}))[TransitionKey.OBSERVATION][CAM]
    codec = PixelCodec.for_policy([CAM], {"VISUAL": mode}, stats)
    torch.testing.assert_close(codec.to_model(CAM, raw), z, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(codec.to_raw(CAM, z), raw, rtol=1e-5, atol=1e-5)


def test_codec_undoes_xvlas_imagenet_step_before_the_normalizer():
    raw = torch.rand(2, 3, 8, 8, generator=torch.Generator().manual_seed(0))
    z = XVLAImageNetNormalizeProcessorStep()(create_transition(observation={CAM: raw}))[TransitionKey.OBSERVATION][CAM]
    codec = PixelCodec.for_policy(
        [CAM], {"VISUAL": NormalizationMode.IDENTITY}, None, CareXVLAPolicy._robustvla_before_normalizer(None)
    )
    torch.testing.assert_close(codec.to_raw(CAM, z), raw, rtol=1e-5, atol=1e-5)


def test_codec_without_stats_for_a_normalized_camera_says_what_is_missing():
    with pytest.raises(ValueError, match="built without dataset stats"):
        PixelCodec.for_policy([CAM], {"VISUAL": NormalizationMode.MEAN_STD}, None)
    with pytest.raises(ValueError, match="'std' stat of camera 'observation.images.image'"):
        PixelCodec.for_policy([CAM], {"VISUAL": NormalizationMode.MEAN_STD}, {CAM: {"mean": [0.5] * 3}})


# ---- PGD -------------------------------------------------------------------------------------
def test_pgd_stays_in_the_raw_pixel_ball_and_raises_the_loss():
    policy, pre = _build("act")
    policy.eval()  # deterministic loss: no dropout, no VAE sampling
    batch = pre(_train_batch(policy.config))
    codec = policy.robustvla_objective.codec

    def loss_fn(images):
        return policy.forward({**batch, CAM: codec.to_model(CAM, images[CAM])})[0]

    raw = {CAM: codec.to_raw(CAM, batch[CAM])}
    torch.manual_seed(0)
    adv = linf_pgd(loss_fn, raw, epsilon=EPS, step_size=2 / 255, steps=3)
    delta = adv[CAM] - raw[CAM]
    assert delta.abs().max() <= EPS + 1e-6 and delta.abs().max() > EPS - 1e-6  # 3 x 2/255 + init reach it
    assert adv[CAM].min() >= 0 and adv[CAM].max() <= 1
    with torch.no_grad():
        assert loss_fn(adv) > loss_fn(raw)
    # The ball is in raw pixels: after the ACT normalizer (std 0.25 in the tiny stats) the same
    # perturbation is 4x larger.
    normalized = (codec.to_model(CAM, adv[CAM]) - batch[CAM]).abs().max()
    assert normalized == pytest.approx(4 * EPS, rel=1e-3)
    assert all(p.grad is None for p in policy.parameters())  # the attack leaves .grad alone


# ---- the objective ---------------------------------------------------------------------------
def test_one_update_is_native_plus_adversarial_loss_and_touches_only_the_cameras():
    policy, pre = _build("act")
    policy.train()
    batch = pre(_train_batch(policy.config))
    native = super(RobustVLAPolicyMixin, policy).forward  # ACTPolicy.forward
    seen = []

    def recording(b):
        seen.append(b)
        return native(b)

    loss, info = policy.robustvla_objective(recording, batch)
    assert len(seen) == 1 + 3 + 1  # native, three PGD steps, adversarial
    for b in seen:
        assert b["observation.state"] is batch["observation.state"] and b[ACTION] is batch[ACTION]
    codec = policy.robustvla_objective.codec
    augmented = codec.to_raw(CAM, seen[0][CAM])  # arm 0 (light_intensity) is tried first
    assert not torch.allclose(augmented, codec.to_raw(CAM, batch[CAM]))
    for b in seen[1:]:
        assert (codec.to_raw(CAM, b[CAM]) - augmented).abs().max() <= EPS + 1e-5
    assert torch.isfinite(loss)
    assert loss.item() == pytest.approx(info["robustvla_native_loss"] + info["robustvla_adv_loss"], rel=1e-5)
    assert policy.robustvla_objective.bandit.total_pulls == [1, 0, 0, 0, 0, 0, 0, 0]
    loss.backward()
    grads = [p.grad for p in policy.parameters() if p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)


def test_forward_is_lerobots_when_off_in_eval_mode_or_without_grad():
    policy, pre = _build("act")
    batch = pre(_train_batch(policy.config))

    def both(p):
        torch.manual_seed(3)
        ours = p.forward(batch)[0]
        torch.manual_seed(3)
        return ours, ACTPolicy.forward(p, batch)[0]

    policy.eval()
    assert torch.equal(*both(policy))
    policy.train()
    with torch.no_grad():  # lerobot-train's held-out eval loss
        assert torch.equal(*both(policy))
    off, _ = _build("act", RobustVLAConfig())
    assert off.robustvla_objective is None
    off.train()
    assert torch.equal(*both(off))
    assert policy.robustvla_objective.bandit.updates == 0


@pytest.mark.parametrize("policy_type", TYPES)
def test_one_robustvla_update_on_every_supported_policy(policy_type):
    policy, pre = _build(policy_type)
    raw_batch = _train_batch(policy.config)
    batch = pre(raw_batch)
    codec = policy.robustvla_objective.codec
    # through LeRobot's real preprocessor and back: the raw frames
    torch.testing.assert_close(codec.to_raw(CAM, batch[CAM]), raw_batch[CAM], rtol=1e-5, atol=1e-5)
    policy.train()
    # the native loss has a gradient with respect to the raw frames, so PGD has something to climb
    raw = codec.to_raw(CAM, batch[CAM]).requires_grad_(True)
    native, _ = super(RobustVLAPolicyMixin, policy).forward({**batch, CAM: codec.to_model(CAM, raw)})
    assert torch.autograd.grad(native.mean(), raw)[0].abs().sum() > 0
    loss, info = policy.forward(batch)
    assert torch.isfinite(loss).all() and info["robustvla_adv_loss"] > 0
    loss.mean().backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in policy.parameters())
    assert policy.robustvla_objective.bandit.updates == 1


def test_lora_rank_32_through_peft_trains_only_the_adapters(tmp_path):
    policy, pre = _build("smolvla")
    policy.config.pretrained_path = tmp_path / "base"  # LeRobot's wrap_with_peft wants a base checkpoint
    # exactly what lerobot-train does with --peft.r=32
    peft_model = policy.wrap_with_peft(peft_cli_overrides=dataclasses.asdict(PeftConfig(r=32)))
    assert peft_model.peft_config["default"].r == 32
    peft_model.train()
    loss, info = peft_model(pre(_train_batch(policy.config)))
    loss.backward()
    trainable = [n for n, p in peft_model.named_parameters() if p.requires_grad]
    assert trainable and all("lora_" in n or "modules_to_save" in n for n in trainable)
    assert all(p.grad is None for n, p in peft_model.named_parameters() if n not in trainable)
    assert "robustvla_adv_loss" in info
    # lerobot-train's PEFT checkpoint: the adapter, then the policy config, which carries the bandit
    peft_model.save_pretrained(tmp_path / "ckpt")
    peft_model.config.save_pretrained(tmp_path / "ckpt")
    assert read_sidecar(tmp_path / "ckpt", ROBUSTVLA_STATE_NAME)["bandit"]["updates"] == 1
