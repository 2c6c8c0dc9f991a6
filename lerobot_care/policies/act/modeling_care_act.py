"""CareACTPolicy: LeRobot's ACTPolicy executing the CARE-selected prefix of each chunk, per env.

With ``robustvla.enabled`` its training ``forward`` is RobustVLA's objective (lerobot_care.robustvla).
"""

from lerobot.policies.act.modeling_act import ACTPolicy

from lerobot_care.care.mixin import CarePolicyMixin
from lerobot_care.robustvla.mixin import RobustVLAPolicyMixin

from .configuration_care_act import CareACTConfig


class CareACTPolicy(RobustVLAPolicyMixin, CarePolicyMixin, ACTPolicy):
    config_class = CareACTConfig
    name = "act"
