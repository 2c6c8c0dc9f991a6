"""LeRobot's own diffusion processors: CARE changes no pre- or post-processing."""

from lerobot.policies.diffusion.processor_diffusion import make_diffusion_pre_post_processors

__all__ = ["make_diffusion_pre_post_processors"]
