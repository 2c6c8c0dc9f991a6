"""LeRobot's own pi05 processors: CARE changes no pre- or post-processing."""

from lerobot.policies.pi05.processor_pi05 import make_pi05_pre_post_processors

__all__ = ["make_pi05_pre_post_processors"]
