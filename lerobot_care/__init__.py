"""lerobot-care: Consistency-Aware Robust Execution (CARE) for LeRobot chunking policies."""

from lerobot_care.care.config import PAPER_TAU, CareConfig
from lerobot_care.care.selection import select_execution_length

__version__ = "0.1.0"
__all__ = ["CareConfig", "PAPER_TAU", "select_execution_length", "install"]


def install() -> None:
    """Register CARE with LeRobot (policy types and lerobot-eval telemetry). Runs on import."""
    from lerobot_care import registry, robustvla
    from lerobot_care.envs import install_libero, metaworld

    registry.install()
    robustvla.install()  # robustvla_config.json -> --policy.robustvla.* when a checkpoint loads
    metaworld.install()
    install_libero()  # LIBERO envs built by LeRobot's `libero` config get lazy rendering
    from lerobot_care.evaluation import lerobot_eval_hooks

    lerobot_eval_hooks.install()


install()
