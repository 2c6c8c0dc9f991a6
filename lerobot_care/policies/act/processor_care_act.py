"""LeRobot's own act processors: CARE changes no pre- or post-processing."""

from lerobot.policies.act.processor_act import make_act_pre_post_processors

__all__ = ["make_act_pre_post_processors"]
