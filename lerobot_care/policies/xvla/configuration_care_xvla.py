"""CareXVLAConfig: LeRobot's XVLAConfig plus the nested ``care`` block, registered as type "xvla"."""

from dataclasses import dataclass, field

from lerobot.policies.xvla.configuration_xvla import XVLAConfig

from lerobot_care.care.config import CareConfig
from lerobot_care.care.policy_config import CarePolicyConfigMixin


@dataclass
class CareXVLAConfig(CarePolicyConfigMixin, XVLAConfig):
    care: CareConfig = field(default_factory=CareConfig)
