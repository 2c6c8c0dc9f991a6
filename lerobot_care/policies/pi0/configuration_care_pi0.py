"""CarePI0Config: LeRobot's PI0Config plus the nested ``care`` block, registered as type "pi0"."""

from dataclasses import dataclass, field

from lerobot.policies.pi0.configuration_pi0 import PI0Config

from lerobot_care.care.config import CareConfig
from lerobot_care.care.policy_config import CarePolicyConfigMixin


@dataclass
class CarePI0Config(CarePolicyConfigMixin, PI0Config):
    care: CareConfig = field(default_factory=CareConfig)
