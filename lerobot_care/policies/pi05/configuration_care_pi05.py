"""CarePI05Config: LeRobot's PI05Config plus the nested ``care`` block, registered as type "pi05"."""

from dataclasses import dataclass, field

from lerobot.policies.pi05.configuration_pi05 import PI05Config

from lerobot_care.care.config import CareConfig
from lerobot_care.care.policy_config import CarePolicyConfigMixin


@dataclass
class CarePI05Config(CarePolicyConfigMixin, PI05Config):
    care: CareConfig = field(default_factory=CareConfig)
