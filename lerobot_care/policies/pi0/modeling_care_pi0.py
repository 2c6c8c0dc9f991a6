"""CarePI0Policy: LeRobot's PI0Policy executing the CARE-selected prefix of each chunk, per env."""

from lerobot.policies.pi0.modeling_pi0 import PI0Policy

from lerobot_care.care.mixin import CarePolicyMixin

from .configuration_care_pi0 import CarePI0Config


class CarePI0Policy(CarePolicyMixin, PI0Policy):
    config_class = CarePI0Config
    name = "pi0"
