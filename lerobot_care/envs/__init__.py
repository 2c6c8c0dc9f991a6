"""Env-side extensions registered under LeRobot's own env type names (see ``metaworld``, ``libero``)."""

import functools

_LIBERO_INSTALLED = False


def install_libero() -> None:
    """Make LeRobot's ``libero`` env config build ``libero.CareLiberoGymEnv``, without importing LIBERO
    now: ``libero.install()`` runs when the config first builds envs (``make_env`` calls
    ``create_envs``), so default configs get the subclass too. Idempotent."""
    global _LIBERO_INSTALLED
    if _LIBERO_INSTALLED:
        return
    from lerobot.envs.configs import LiberoEnv

    create_envs = LiberoEnv.create_envs

    @functools.wraps(create_envs)
    def create_care_envs(self, *args, **kwargs):
        from lerobot_care.libero_assets import ensure_libero_assets

        ensure_libero_assets()  # first: it may point LIBERO_CONFIG_PATH elsewhere, read on LIBERO's import
        from lerobot_care.envs import libero

        libero.install()
        return create_envs(self, *args, **kwargs)

    LiberoEnv.create_envs = create_care_envs
    _LIBERO_INSTALLED = True
