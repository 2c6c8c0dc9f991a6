"""CareDiffusionConfig: LeRobot's DiffusionConfig plus the nested ``care`` block, type "diffusion"."""

from dataclasses import dataclass, field

from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig

from lerobot_care.care.config import CareConfig
from lerobot_care.care.policy_config import CarePolicyConfigMixin


@dataclass
class CareDiffusionConfig(CarePolicyConfigMixin, DiffusionConfig):
    care: CareConfig = field(default_factory=CareConfig)

    @property
    def care_chunk_length(self) -> int:
        # DiffusionPolicy.predict_action_chunk returns horizon[n_obs_steps-1 : +n_action_steps].
        return self.n_action_steps
