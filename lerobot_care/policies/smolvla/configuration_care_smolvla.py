"""CareSmolVLAConfig: LeRobot's SmolVLAConfig plus nested ``care`` and ``robustvla``, registered as type "smolvla"."""

from dataclasses import dataclass, field

from lerobot.policies.smolvla.configuration_smolvla import SmolVLAConfig

from lerobot_care.care.config import CareConfig
from lerobot_care.care.policy_config import CarePolicyConfigMixin
from lerobot_care.robustvla.config import RobustVLAConfig
from lerobot_care.robustvla.policy_config import RobustVLAConfigMixin


@dataclass
class CareSmolVLAConfig(RobustVLAConfigMixin, CarePolicyConfigMixin, SmolVLAConfig):
    care: CareConfig = field(default_factory=CareConfig)
    robustvla: RobustVLAConfig = field(default_factory=RobustVLAConfig)
