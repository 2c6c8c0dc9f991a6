"""CareSmolVLAPolicy: LeRobot's SmolVLAPolicy executing the CARE-selected prefix of each chunk, per env."""

from lerobot.policies.smolvla.modeling_smolvla import SmolVLAPolicy

from lerobot_care.care.mixin import CarePolicyMixin

from .configuration_care_smolvla import CareSmolVLAConfig


class CareSmolVLAPolicy(CarePolicyMixin, SmolVLAPolicy):
    config_class = CareSmolVLAConfig
    name = "smolvla"
