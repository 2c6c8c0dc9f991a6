"""What a perturbation needs to know about a LeRobot env config: its state bounds and modalities."""

from __future__ import annotations

from lerobot.configs.types import FeatureType

from lerobot_care.perturbations.bounds import StateBounds, libero_state_bounds, metaworld_state_bounds


def env_modalities(env_cfg) -> set[str]:
    """{"image", "state"} subset that the env's observations provide."""
    types = {ft.type for ft in env_cfg.features.values()}
    out = set()
    if FeatureType.VISUAL in types:
        out.add("image")
    if FeatureType.STATE in types or FeatureType.ENV in types:
        out.add("state")
    return out


def state_bounds_for(env_cfg) -> StateBounds:
    """Real bounds where they exist, otherwise the paper's fallbacks (the source is recorded)."""
    if env_cfg.type == "metaworld":
        return metaworld_state_bounds()
    if env_cfg.type == "libero":
        return libero_state_bounds(8)
    dims = [ft.shape[0] for ft in env_cfg.features.values() if ft.type is FeatureType.STATE]
    return StateBounds.unknown(dims[0] if dims else 1)


def check_perturbation_fits_env(perturbation, env_cfg) -> None:
    missing = set(perturbation.modalities) - env_modalities(env_cfg)
    if missing:
        raise ValueError(
            f"perturbation {perturbation.id!r} corrupts {sorted(perturbation.modalities)} but env "
            f"{env_cfg.type!r} provides no {sorted(missing)[0]} observation"
        )


def image_normalization_for(policy_cfg):
    """X-VLA's env preprocessor ImageNet-normalizes images *before* the policy preprocessor (LeRobot's
    make_env_pre_post_processors picks it for any XVLAConfig), so image perturbations must
    un-normalize, corrupt in [0, 1] and re-normalize. Every other policy sees [0, 1] floats."""
    from lerobot.policies.xvla.configuration_xvla import XVLAConfig

    from lerobot_care.perturbations.image import IMAGENET_NORMALIZATION

    return IMAGENET_NORMALIZATION if isinstance(policy_cfg, XVLAConfig) else None


def make_perturbation(perturbation_id: str, policy_cfg=None):
    """The transform for ``perturbation_id``, set up for the value range the policy's env processor
    delivers."""
    from lerobot_care.perturbations import get

    probe = get(perturbation_id)
    norm = image_normalization_for(policy_cfg) if policy_cfg is not None else None
    if norm is not None and "image" in probe.modalities:
        return get(perturbation_id, image_normalization=norm)
    return probe
