"""``lerobot-care-record-demos``: Meta-World scripted-expert demonstrations as a LeRobotDataset.

Metaworld ships one scripted expert per task (``metaworld.policies.Sawyer<Task>V3Policy``; LeRobot's
env holds it as ``expert_policy``). It reads the raw 39-dim observation. This command steps LeRobot's
own Meta-World env (through ``CareMetaworldGymEnv``, at the resolution and shadow setting the policy
will be evaluated with), and records per step what a LeRobot policy sees and does:

* ``observation.image``: the ``corner2`` frame exactly as the env renders it for ``lerobot-eval``;
* ``observation.state``: LeRobot's 4-dim agent state (hand xyz, gripper);
* ``action``: the expert's action, clipped to the action space [-1, 1];
* ``task``: the task description.

DART-style noise (Laskey et al., 2017): in a fraction ``noise_fraction`` of the episodes, the action
*executed* is the expert's plus N(0, noise_std^2) per dimension (clipped), while the *recorded* label
stays the expert's clean action. The policy thus sees off-nominal states with corrective labels.
Only successful episodes are kept. Demo seeds start at ``seed`` (default 0); the evaluation
protocols use seeds from 1000 on, so they are held out.

    lerobot-care-record-demos --task=push-v3 --episodes=60 --image_size=128 --shadows=false \
        --root=outputs/demos/push-v3
"""

from __future__ import annotations

import json
import logging
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

logger = logging.getLogger(__name__)

FPS = 80  # LeRobot's Meta-World env config


@dataclass
class RecordDemosConfig:
    task: str = "push-v3"  # Meta-World task name (with or without the "metaworld-" prefix)
    episodes: int = 50  # successful episodes to keep
    root: str = "outputs/demos/push-v3"
    repo_id: str | None = None  # defaults to local/metaworld_<task>
    image_size: int = 128
    shadows: bool = False
    max_steps: int = 300
    seed: int = 0  # first demo seed; seeds seed, seed+1, ... (attempts, including discarded ones)
    noise_fraction: float = 0.5  # share of episodes executed with DART noise
    noise_std: float = 0.1
    overwrite: bool = False

    def __post_init__(self) -> None:
        self.task = self.task.removeprefix("metaworld-")
        if self.episodes < 1:
            raise ValueError(f"episodes must be >= 1, got {self.episodes!r}")
        if not 0.0 <= self.noise_fraction <= 1.0:
            raise ValueError(f"noise_fraction must lie in [0, 1], got {self.noise_fraction!r}")
        if self.noise_std < 0:
            raise ValueError(f"noise_std must be >= 0, got {self.noise_std!r}")
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {self.max_steps!r}")
        if self.repo_id is None:
            self.repo_id = f"local/metaworld_{self.task}"


def dataset_features(image_size: int) -> dict:
    return {
        "observation.image": {
            "dtype": "image", "shape": (image_size, image_size, 3), "names": ["height", "width", "channels"],
        },
        "observation.state": {"dtype": "float32", "shape": (4,), "names": ["x", "y", "z", "gripper"]},
        "action": {"dtype": "float32", "shape": (4,), "names": ["dx", "dy", "dz", "gripper"]},
    }


def record_episode(env, seed: int, max_steps: int, noise_std: float, rng: np.random.Generator):
    """One expert episode. Returns (frames, success); frames hold uint8 image, state, action."""
    obs, _ = env.reset(seed=seed)
    frames = []
    for _ in range(max_steps):
        action = np.clip(env.expert_policy.get_action(env.last_raw_obs), -1.0, 1.0).astype(np.float32)
        frames.append({"image": obs["pixels"], "state": np.asarray(obs["agent_pos"], np.float32), "action": action})
        executed = action
        if noise_std > 0:
            executed = np.clip(action + rng.normal(0.0, noise_std, size=action.shape), -1.0, 1.0).astype(np.float32)
        obs, _, terminated, truncated, info = env.step(executed)
        if info.get("is_success"):
            return frames, True
        if terminated or truncated:
            break
    return frames, False


def record(cfg: RecordDemosConfig, progress: bool = True) -> dict:
    from lerobot.datasets import LeRobotDataset
    from tqdm import tqdm

    from lerobot_care.envs.metaworld import CareMetaworldGymEnv

    root = Path(cfg.root)
    if root.exists():
        if not cfg.overwrite:
            raise FileExistsError(f"root {str(root)!r} exists; pass --overwrite=true to replace it")
        shutil.rmtree(root)
    env = CareMetaworldGymEnv(
        task=cfg.task, obs_type="pixels_agent_pos", image_size=cfg.image_size, shadows=cfg.shadows
    )
    ds = LeRobotDataset.create(
        repo_id=cfg.repo_id, fps=FPS, features=dataset_features(cfg.image_size), root=root, use_videos=False,
        robot_type="sawyer",
    )
    rng = np.random.default_rng(cfg.seed)
    kept, attempts, noisy_kept, lengths = 0, 0, 0, []
    bar = tqdm(total=cfg.episodes, desc=f"demos {cfg.task}", disable=not progress)
    try:
        while kept < cfg.episodes:
            if attempts >= 4 * cfg.episodes:
                raise RuntimeError(
                    f"the {cfg.task} expert succeeded in only {kept} of {attempts} episodes; "
                    f"lower noise_std (now {cfg.noise_std}) or raise max_steps (now {cfg.max_steps})"
                )
            noisy = rng.random() < cfg.noise_fraction
            frames, ok = record_episode(
                env, cfg.seed + attempts, cfg.max_steps, cfg.noise_std if noisy else 0.0, rng
            )
            attempts += 1
            if not ok:
                continue
            for f in frames:
                ds.add_frame(
                    {
                        "observation.image": f["image"], "observation.state": f["state"],
                        "action": f["action"], "task": env.task_description,
                    }
                )
            ds.save_episode()
            kept += 1
            noisy_kept += int(noisy)
            lengths.append(len(frames))
            bar.update(1)
    finally:
        bar.close()
        ds.finalize()
        env.close()
    summary = {
        "task": cfg.task, "episodes": kept, "attempts": attempts, "noisy_episodes": noisy_kept,
        "frames": int(sum(lengths)), "mean_length": float(np.mean(lengths)), "seeds": [cfg.seed, cfg.seed + attempts - 1],
        "image_size": cfg.image_size, "shadows": cfg.shadows, "noise_fraction": cfg.noise_fraction,
        "noise_std": cfg.noise_std,
    }
    (root / "meta" / "care_demos.json").write_text(json.dumps(summary, indent=2))
    return summary


def main(argv: list[str] | None = None) -> None:
    import draccus

    logging.basicConfig(level=logging.INFO)
    cfg = draccus.parse(RecordDemosConfig, args=list(sys.argv[1:] if argv is None else argv))
    summary = record(cfg)
    print(f"lerobot-care-record-demos: {summary}")


if __name__ == "__main__":
    main()
