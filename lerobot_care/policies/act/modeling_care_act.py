"""CareACTPolicy: LeRobot's ACTPolicy executing the CARE-selected prefix of each chunk, per env."""

from lerobot.policies.act.modeling_act import ACTPolicy

from lerobot_care.care.mixin import CarePolicyMixin

from .configuration_care_act import CareACTConfig


class CareACTPolicy(CarePolicyMixin, ACTPolicy):
    config_class = CareACTConfig
    name = "act"
