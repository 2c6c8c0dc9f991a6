"""CareXVLAPolicy: LeRobot's XVLAPolicy executing the CARE-selected prefix of each chunk, per env."""

from lerobot.policies.xvla.modeling_xvla import XVLAPolicy

from lerobot_care.care.mixin import CarePolicyMixin

from .configuration_care_xvla import CareXVLAConfig


class CareXVLAPolicy(CarePolicyMixin, XVLAPolicy):
    config_class = CareXVLAConfig
    name = "xvla"
