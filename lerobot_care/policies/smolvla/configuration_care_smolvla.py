"""CareSmolVLAConfig: LeRobot's SmolVLAConfig plus the nested ``care`` block, registered as type "smolvla"."""

from dataclasses import dataclass, field

from lerobot.policies.smolvla.configuration_smolvla import SmolVLAConfig

from lerobot_care.care.config import CareConfig
from lerobot_care.care.policy_config import CarePolicyConfigMixin


@dataclass
class CareSmolVLAConfig(CarePolicyConfigMixin, SmolVLAConfig):
    care: CareConfig = field(default_factory=CareConfig)
