"""CareXVLAPolicy: LeRobot's XVLAPolicy executing the CARE-selected prefix of each chunk, per env.

With ``robustvla.enabled`` its training ``forward`` is RobustVLA's objective (lerobot_care.robustvla).
"""

from lerobot.policies.xvla.modeling_xvla import XVLAPolicy
from lerobot.utils.constants import IMAGENET_STATS

from lerobot_care.care.mixin import CarePolicyMixin
from lerobot_care.robustvla.mixin import RobustVLAPolicyMixin
from lerobot_care.robustvla.pixels import ChannelAffine

from .configuration_care_xvla import CareXVLAConfig


class CareXVLAPolicy(RobustVLAPolicyMixin, CarePolicyMixin, XVLAPolicy):
    config_class = CareXVLAConfig
    name = "xvla"

    def _robustvla_before_normalizer(self) -> ChannelAffine:
        # make_xvla_pre_post_processors runs XVLAImageNetNormalizeProcessorStep on the [0, 1] frames
        # before the (IDENTITY for VISUAL) normalizer; RobustVLA undoes it to reach raw pixels.
        return ChannelAffine.standardize(IMAGENET_STATS["mean"], IMAGENET_STATS["std"])
