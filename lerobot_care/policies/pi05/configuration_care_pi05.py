"""CarePI05Config: LeRobot's PI05Config plus nested ``care`` and ``robustvla``, registered as type "pi05"."""

from dataclasses import dataclass, field

from lerobot.policies.pi05.configuration_pi05 import PI05Config

from lerobot_care.care.config import CareConfig
from lerobot_care.care.policy_config import CarePolicyConfigMixin
from lerobot_care.robustvla.config import RobustVLAConfig
from lerobot_care.robustvla.policy_config import RobustVLAConfigMixin


@dataclass
class CarePI05Config(RobustVLAConfigMixin, CarePolicyConfigMixin, PI05Config):
    care: CareConfig = field(default_factory=CareConfig)
    robustvla: RobustVLAConfig = field(default_factory=RobustVLAConfig)
