"""Builds small real LeRobot checkpoints on disk (random weights, synthetic stats), fully offline.

Used by the tests: they stand in for a checkpoint directory with the layout lerobot-eval expects.
The project's trained policy ships in ``lerobot_care.assets``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.factory import get_policy_class, make_policy_config, make_pre_post_processors

# LeRobot's Meta-World wrapper: one 480x480 camera, 4-dim agent_pos, 4-dim action.
METAWORLD_FEATURES = {
    "observation.image": PolicyFeature(FeatureType.VISUAL, (3, 480, 480)),
    "observation.state": PolicyFeature(FeatureType.STATE, (4,)),
}
METAWORLD_ACTION = {"action": PolicyFeature(FeatureType.ACTION, (4,))}
# LeRobot's LIBERO wrapper (after its env processor): two cameras and the 8-dim eef state.
LIBERO_FEATURES = {
    "observation.images.image": PolicyFeature(FeatureType.VISUAL, (3, 360, 360)),
    "observation.images.image2": PolicyFeature(FeatureType.VISUAL, (3, 360, 360)),
    "observation.state": PolicyFeature(FeatureType.STATE, (8,)),
}
LIBERO_ACTION = {"action": PolicyFeature(FeatureType.ACTION, (7,))}

TINY_ACT = dict(
    chunk_size=20,
    n_action_steps=10,
    dim_model=32,
    n_heads=2,
    dim_feedforward=64,
    n_encoder_layers=1,
    n_decoder_layers=1,
    use_vae=False,
    vision_backbone="resnet18",
    pretrained_backbone_weights=None,
)

# A stochastic policy for tests: LeRobot's Diffusion at its smallest practical size (DDPM sampling
# draws its noise from the global torch RNG).
TINY_DIFFUSION = dict(
    n_obs_steps=2,
    horizon=16,
    n_action_steps=8,
    vision_backbone="resnet18",
    pretrained_backbone_weights=None,
    crop_shape=None,
    use_group_norm=True,
    spatial_softmax_num_keypoints=4,
    down_dims=(16, 32),
    kernel_size=3,
    n_groups=4,
    diffusion_step_embed_dim=16,
    num_train_timesteps=100,
    num_inference_steps=3,
)


def synthetic_stats(features: dict[str, PolicyFeature], action: dict[str, PolicyFeature], seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    stats = {}
    for key, ft in {**features, **action}.items():
        shape = (ft.shape[0], 1, 1) if ft.type is FeatureType.VISUAL else ft.shape
        stats[key] = {
            "mean": 0.1 * torch.randn(shape, generator=g),
            "std": 0.5 + torch.rand(shape, generator=g),
            "min": -torch.ones(shape),
            "max": torch.ones(shape),
        }
    return stats


def build_policy(policy_type: str, features, action, seed: int = 0, **overrides):
    cfg = make_policy_config(policy_type, device="cpu", **overrides)
    cfg.input_features = dict(features)
    cfg.output_features = dict(action)
    torch.manual_seed(seed)
    policy = get_policy_class(policy_type)(cfg).eval()
    pre, post = make_pre_post_processors(cfg, dataset_stats=synthetic_stats(features, action, seed))
    return policy, pre, post


def save_checkpoint(directory: Path, policy_type: str, features, action, seed: int = 0, **overrides) -> Path:
    """A LeRobot-format pretrained_model dir: config.json, model.safetensors and both processors."""
    policy, pre, post = build_policy(policy_type, features, action, seed, **overrides)
    directory = Path(directory)
    policy.save_pretrained(directory)
    pre.save_pretrained(directory)
    post.save_pretrained(directory)
    return directory


@dataclass
class RandomCheckpointConfig:
    output_dir: str = "outputs/random_act"  # where to save the checkpoint
    env: str = "metaworld"  # metaworld | libero: which env's features the policy takes
    seed: int = 0

    def __post_init__(self) -> None:
        if self.env not in ("metaworld", "libero"):
            raise ValueError(f"env must be 'metaworld' or 'libero', got {self.env!r}")


def main(argv: list[str] | None = None) -> None:
    """``python -m lerobot_care.checkpoints --output_dir=DIR --env=metaworld``: a random-weight tiny ACT."""
    import sys

    import draccus

    cfg = draccus.parse(RandomCheckpointConfig, args=list(sys.argv[1:] if argv is None else argv))
    features, action = (
        (METAWORLD_FEATURES, METAWORLD_ACTION) if cfg.env == "metaworld" else (LIBERO_FEATURES, LIBERO_ACTION)
    )
    save_checkpoint(Path(cfg.output_dir), "act", features, action, seed=cfg.seed, **TINY_ACT)
    print(f"saved random-weight ACT checkpoint for {cfg.env} to {cfg.output_dir}")


if __name__ == "__main__":
    main()
