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


def make_random_dataset(root, repo_id: str, *, dim: int, image_key: str, image_shape: tuple, frames: int,
                        names: list[str], task: str, episodes: int = 2) -> None:
    """A real LeRobotDataset on disk with random states, images and actions (for lerobot-train tests)."""
    import numpy as np
    from lerobot.datasets import LeRobotDataset

    features = {
        "observation.state": {"dtype": "float32", "shape": (dim,), "names": names},
        image_key: {"dtype": "image", "shape": image_shape, "names": ["height", "width", "channels"]},
        "action": {"dtype": "float32", "shape": (dim,), "names": names},
    }
    ds = LeRobotDataset.create(repo_id=repo_id, fps=10, features=features, root=root, use_videos=False)
    rng = np.random.default_rng(0)
    for _ in range(episodes):
        for _ in range(frames):
            ds.add_frame(
                {
                    "observation.state": rng.normal(size=dim).astype(np.float32),
                    image_key: rng.integers(0, 255, size=image_shape, dtype=np.uint8),
                    "action": rng.normal(size=dim).astype(np.float32),
                    "task": task,
                }
            )
        ds.save_episode()
    ds.finalize()
