"""LeRobot's own pi0_fast processors: CARE changes no pre- or post-processing."""

from lerobot.policies.pi0_fast.processor_pi0_fast import make_pi0_fast_pre_post_processors

__all__ = ["make_pi0_fast_pre_post_processors"]
