"""CareDiffusionConfig: LeRobot's DiffusionConfig plus nested ``care`` and ``robustvla``, type "diffusion"."""

from dataclasses import dataclass, field

from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig

from lerobot_care.care.config import CareConfig
from lerobot_care.care.policy_config import CarePolicyConfigMixin
from lerobot_care.robustvla.config import RobustVLAConfig
from lerobot_care.robustvla.policy_config import RobustVLAConfigMixin


@dataclass
class CareDiffusionConfig(RobustVLAConfigMixin, CarePolicyConfigMixin, DiffusionConfig):
    care: CareConfig = field(default_factory=CareConfig)
    robustvla: RobustVLAConfig = field(default_factory=RobustVLAConfig)

    @property
    def care_chunk_length(self) -> int:
        # DiffusionPolicy.predict_action_chunk returns horizon[n_obs_steps-1 : +n_action_steps].
        return self.n_action_steps
