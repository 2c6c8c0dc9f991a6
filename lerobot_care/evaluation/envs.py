"""What a perturbation needs to know about a LeRobot env config (and the policy that reads it): its state
bounds, its modalities, and the env settings a policy needs."""

from __future__ import annotations

from lerobot.configs.types import FeatureType

from lerobot_care.care.config import ConfigError
from lerobot_care.perturbations.bounds import (
    StateBounds,
    libero_state_bounds,
    metaworld_state_bounds,
    xvla_libero_state_bounds,
)


def env_modalities(env_cfg) -> set[str]:
    """{"image", "state"} subset that the env's observations provide."""
    types = {ft.type for ft in env_cfg.features.values()}
    out = set()
    if FeatureType.VISUAL in types:
        out.add("image")
    if FeatureType.STATE in types or FeatureType.ENV in types:
        out.add("state")
    return out


def _is_xvla(policy_cfg) -> bool:
    from lerobot.policies.xvla.configuration_xvla import XVLAConfig

    return isinstance(policy_cfg, XVLAConfig)


def state_bounds_for(env_cfg, policy_cfg=None) -> StateBounds:
    """Bounds of the state the perturbation sees, i.e. after the env preprocessor that LeRobot picks for
    this env *and policy*: real bounds where they exist, otherwise the paper's fallbacks (the source
    is recorded).

    X-VLA on LIBERO gets its own 20-dim state (``xvla_libero_state_bounds``); every other policy on
    LIBERO gets LeRobot's 8-dim one (eef position, axis-angle, gripper qpos). With ``policy_cfg=None``
    the non-X-VLA space is assumed.
    """
    if env_cfg.type == "metaworld":
        return metaworld_state_bounds()
    if env_cfg.type == "libero":
        return xvla_libero_state_bounds() if _is_xvla(policy_cfg) else libero_state_bounds(8)
    dims = [ft.shape[0] for ft in env_cfg.features.values() if ft.type is FeatureType.STATE]
    return StateBounds.unknown(dims[0] if dims else 1)


def check_perturbation_fits_env(perturbation, env_cfg) -> None:
    missing = set(perturbation.modalities) - env_modalities(env_cfg)
    if missing:
        raise ConfigError(
            f"perturbation {perturbation.id!r} corrupts {sorted(perturbation.modalities)} but env "
            f"{env_cfg.type!r} provides no {sorted(missing)[0]} observation"
        )


def check_policy_fits_env(policy_cfg, env_cfg) -> None:
    """Env settings that a policy's LeRobot pipeline needs, refused at parse time when they are wrong.

    X-VLA on LIBERO: LeRobot 0.6.1 post-processes every X-VLA action with
    ``XVLARotation6DToAxisAngleProcessorStep`` (lerobot/policies/xvla/processor_xvla.py), which emits
    the end-effector *target* (position, axis-angle, gripper), and its X-VLA docs evaluate with
    ``--env.control_mode=absolute``. LeRobot's LIBERO default is "relative" (lerobot/envs/configs.py),
    where the robot would read those targets as deltas (lerobot/envs/libero.py sets
    ``controller.use_delta`` from the mode).
    """
    if env_cfg is None or policy_cfg is None:
        return
    mode = getattr(env_cfg, "control_mode", None)
    if env_cfg.type == "libero" and _is_xvla(policy_cfg) and mode != "absolute":
        raise ConfigError(
            f"env.control_mode must be 'absolute' for X-VLA on LIBERO (its postprocessor outputs absolute "
            f"end-effector targets), got {mode!r}; pass --env.control_mode=absolute"
        )


def image_normalization_for(policy_cfg):
    """X-VLA's env preprocessor ImageNet-normalizes images *before* the policy preprocessor (LeRobot's
    make_env_pre_post_processors picks it for any XVLAConfig), so image perturbations must
    un-normalize, corrupt in [0, 1] and re-normalize. Every other policy sees [0, 1] floats."""
    from lerobot_care.perturbations.image import IMAGENET_NORMALIZATION

    return IMAGENET_NORMALIZATION if _is_xvla(policy_cfg) else None


def make_perturbation(perturbation_id: str, policy_cfg=None):
    """The transform for ``perturbation_id``, set up for the value range the policy's env processor
    delivers."""
    from lerobot_care.perturbations import get, perturbation_class

    norm = image_normalization_for(policy_cfg) if policy_cfg is not None else None
    if norm is not None and "image" in perturbation_class(perturbation_id).modalities:
        return get(perturbation_id, image_normalization=norm)
    return get(perturbation_id)
