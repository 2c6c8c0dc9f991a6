"""CarePI0FastConfig: LeRobot's PI0FastConfig plus the nested ``care`` block, registered as type "pi0_fast"."""

from dataclasses import dataclass, field

from lerobot.policies.pi0_fast.configuration_pi0_fast import PI0FastConfig

from lerobot_care.care.config import CareConfig
from lerobot_care.care.policy_config import CarePolicyConfigMixin


@dataclass
class CarePI0FastConfig(CarePolicyConfigMixin, PI0FastConfig):
    care: CareConfig = field(default_factory=CareConfig)
