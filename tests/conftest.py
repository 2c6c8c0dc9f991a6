"""Shared test settings: headless MuJoCo, no Hub access, and one tiny-policy factory."""

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")


@pytest.fixture
def tiny_policy():
    """``tiny_policy(policy_type, features, action, seed=0, **config)`` -> (policy, pre, post): a real
    LeRobot policy class at a tiny size with synthetic normalization stats (offline)."""
    from lerobot_care.checkpoints import build_policy

    def make(policy_type, features, action, seed=0, **overrides):
        return build_policy(policy_type, features, action, seed, **overrides)

    return make
