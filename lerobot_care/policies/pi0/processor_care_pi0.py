"""LeRobot's own pi0 processors: CARE changes no pre- or post-processing."""

from lerobot.policies.pi0.processor_pi0 import make_pi0_pre_post_processors

__all__ = ["make_pi0_pre_post_processors"]
