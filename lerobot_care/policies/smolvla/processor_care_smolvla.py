"""LeRobot's own smolvla processors: CARE changes no pre- or post-processing."""

from lerobot.policies.smolvla.processor_smolvla import make_smolvla_pre_post_processors

__all__ = ["make_smolvla_pre_post_processors"]
