"""LeRobot's own xvla processors: CARE changes no pre- or post-processing."""

from lerobot.policies.xvla.processor_xvla import make_xvla_pre_post_processors

__all__ = ["make_xvla_pre_post_processors"]
