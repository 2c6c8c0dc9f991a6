"""CareXVLAConfig: LeRobot's XVLAConfig plus nested ``care`` and ``robustvla``, registered as type "xvla"."""

from dataclasses import dataclass, field

from lerobot.policies.xvla.configuration_xvla import XVLAConfig

from lerobot_care.care.config import CareConfig
from lerobot_care.care.policy_config import CarePolicyConfigMixin
from lerobot_care.robustvla.config import RobustVLAConfig
from lerobot_care.robustvla.policy_config import RobustVLAConfigMixin


@dataclass
class CareXVLAConfig(RobustVLAConfigMixin, CarePolicyConfigMixin, XVLAConfig):
    care: CareConfig = field(default_factory=CareConfig)
    robustvla: RobustVLAConfig = field(default_factory=RobustVLAConfig)
