"""Meta-World through LeRobot's own env wrapper, with two render options and lazy rendering.

LeRobot 0.6.1's ``MetaworldEnv`` renders every step at a hard-coded 480x480 with shadows. This
module subclasses both the env config (registered under LeRobot's own type name ``metaworld``, so
``--env.type=metaworld`` keeps working and gains the fields below) and the gym env:

* ``--env.image_size=N`` renders the ``corner2`` camera at N x N (metaworld's own ``width``/``height``);
* ``--env.shadows=false`` turns shadow casting off for every light (about 3x faster here);
* lazy rendering: a sweep may clear ``render_next`` on an env before ``step``; that step then
  returns the previous frame instead of rendering. The sweep clears it only when the policy will not
  read the observation (no inference at the coming call), so the frames a policy reads are rendered
  exactly as they would be eagerly.

With the defaults (480, shadows on) the env is LeRobot's, pixel for pixel. Training data and
evaluation must use the same options: they are part of every sweep row's fingerprint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig, MetaworldEnv as _VanillaMetaworldConfig
from lerobot.envs.metaworld import MetaworldEnv as _VanillaMetaworldGymEnv

DEFAULT_IMAGE_SIZE = 480


class CareMetaworldGymEnv(_VanillaMetaworldGymEnv):
    """LeRobot's Meta-World gym env with ``image_size``, ``shadows`` and a per-step render switch."""

    def __init__(self, task, image_size: int = DEFAULT_IMAGE_SIZE, shadows: bool = True, **kwargs):
        kwargs.setdefault("observation_width", image_size)
        kwargs.setdefault("observation_height", image_size)
        super().__init__(task, **kwargs)
        self.image_size = int(image_size)
        self.shadows = bool(shadows)
        self.render_next = True  # cleared by a lazy sweep for one step at a time
        self.last_raw_obs: np.ndarray | None = None  # metaworld's 39-dim observation (for experts)
        self.n_renders = 0
        self._last_image: np.ndarray | None = None
        # Set by a sweep for deterministic policies: once the episode has ended, replay its terminal
        # transition (no physics, no rendering) until the next rollout, as LeRobot's own
        # FreezeAfterEpisodeEnd does for async envs. LeRobot's rollout discards those steps.
        self.freeze_after_end = False
        self._frozen: tuple | None = None

    def _ensure_env(self) -> None:
        if self._env is not None:
            return
        import metaworld

        mt1 = metaworld.MT1(self._env_name, seed=42)
        env = mt1.train_classes[self._env_name](
            render_mode="rgb_array", camera_name=self.camera_name, width=self.image_size, height=self.image_size
        )
        env.set_task(mt1.train_tasks[0])
        if self.camera_name == "corner2":
            env.model.cam_pos[2] = [0.75, 0.075, 0.7]
        if not self.shadows:
            env.model.light_castshadow[:] = 0
        env.reset()
        env._freeze_rand_vec = False
        env.seeded_rand_vec = True
        self._env = env

    def reset(self, seed=None, **kwargs):
        from lerobot.envs.utils import NEW_ROLLOUT_OPTION

        if self._frozen is not None and not (kwargs.get("options") or {}).get(NEW_ROLLOUT_OPTION):
            obs, _, _, _, info = self._frozen
            return obs, info
        self._frozen = None
        self.render_next = True  # a policy always reads the first observation of an episode
        return super().reset(seed=seed, **kwargs)

    def step(self, action):
        if self._frozen is not None:
            return self._frozen
        obs, reward, terminated, truncated, info = super().step(action)
        if self.freeze_after_end and (terminated or truncated):
            self._frozen = (obs, 0.0, terminated, truncated, info)
        return obs, reward, terminated, truncated, info

    def _format_raw_obs(self, raw_obs: np.ndarray):
        self.last_raw_obs = np.asarray(raw_obs).copy()
        if self.render_next or self._last_image is None:
            image = self._env.render()
            if self.camera_name == "corner2":
                image = np.flip(image, (0, 1))
            self._last_image = image
            self.n_renders += 1
        self.render_next = True
        agent_pos = raw_obs[:4]
        obs = {"pixels": self._last_image.copy()}
        if self.obs_type == "pixels_agent_pos":
            obs["agent_pos"] = agent_pos
        elif self.obs_type != "pixels":
            raise ValueError(f"env.obs_type must be 'pixels' or 'pixels_agent_pos', got {self.obs_type!r}")
        return obs


@dataclass
class CareMetaworldEnvConfig(_VanillaMetaworldConfig):
    """LeRobot's ``metaworld`` env config plus ``image_size`` and ``shadows`` (see the module doc)."""

    image_size: int = DEFAULT_IMAGE_SIZE
    shadows: bool = True

    def __post_init__(self):
        if isinstance(self.image_size, bool) or not isinstance(self.image_size, int) or self.image_size < 16:
            raise ValueError(f"env.image_size must be an integer >= 16, got {self.image_size!r}")
        super().__post_init__()
        shape = (self.image_size, self.image_size, 3)
        for key in ("top", "pixels/top"):
            if key in self.features:
                self.features[key] = PolicyFeature(type=FeatureType.VISUAL, shape=shape)

    @property
    def gym_kwargs(self) -> dict:
        return {**super().gym_kwargs, "image_size": self.image_size, "shadows": self.shadows}

    @property
    def render_options(self) -> dict:
        """What a policy's training data must have been rendered with (part of row fingerprints)."""
        return {"image_size": self.image_size, "shadows": self.shadows, "camera": "corner2"}

_INSTALLED = False


def install() -> None:
    """Register the subclass under ``metaworld``; vanilla config instances keep their name."""
    global _INSTALLED
    if _INSTALLED:
        return
    from lerobot.envs import metaworld as lerobot_metaworld

    EnvConfig._choice_registry["metaworld"] = CareMetaworldEnvConfig
    # create_metaworld_envs builds `MetaworldEnv(task=..., **gym_kwargs)` from its module global (also
    # inside async workers). With default options the subclass renders exactly as LeRobot's class.
    lerobot_metaworld.MetaworldEnv = CareMetaworldGymEnv
    original = EnvConfig.get_choice_name.__func__

    def get_choice_name(cls, subcls):
        if subcls is _VanillaMetaworldConfig:
            return "metaworld"
        return original(cls, subcls)

    EnvConfig.get_choice_name = classmethod(get_choice_name)
    _INSTALLED = True
