"""CarePI0Config: LeRobot's PI0Config plus nested ``care`` and ``robustvla``, registered as type "pi0"."""

from dataclasses import dataclass, field

from lerobot.policies.pi0.configuration_pi0 import PI0Config

from lerobot_care.care.config import CareConfig
from lerobot_care.care.policy_config import CarePolicyConfigMixin
from lerobot_care.robustvla.config import RobustVLAConfig
from lerobot_care.robustvla.policy_config import RobustVLAConfigMixin


@dataclass
class CarePI0Config(RobustVLAConfigMixin, CarePolicyConfigMixin, PI0Config):
    care: CareConfig = field(default_factory=CareConfig)
    robustvla: RobustVLAConfig = field(default_factory=RobustVLAConfig)
