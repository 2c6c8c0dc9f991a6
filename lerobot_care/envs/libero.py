"""LIBERO through LeRobot's own env wrapper, with lazy rendering.

LeRobot 0.6.1's ``LiberoEnv`` renders both cameras at every step: robosuite's camera observables
(modality ``image``) call ``MjSim.render`` from inside the env's physics loop (``_update_observables``
after each substep, at the observables' sampling rate). ``CareLiberoGymEnv`` adds the per-step render
switch that a sweep drives (``LazyRender`` in ``lerobot_care.evaluation.runner``), with the semantics
of ``CareMetaworldGymEnv``:

* ``render_next``: a sweep may clear it before ``step``; during that step every camera observable
  keeps its previous frame instead of rendering. The sweep clears it only when the policy will not
  read the observation. It is set again after every step and at every reset, and a reset always
  renders (LIBERO's reset, init state and settle steps included).
* ``n_renders``: the number of steps and resets that rendered.
* ``freeze_after_end``: once an episode has ended, replay its terminal transition (no physics, no
  rendering) until a reset with LeRobot's ``NEW_ROLLOUT_OPTION``.

The seam is the sensor of each camera observable, wrapped after every reset (a hard reset gives the
observables new sensors): while the switch is off the wrapper returns the sensor's previous frame
instead of calling it. It is exact: the observables stay enabled and their sampling timers,
the physics and every other sensor run unchanged (rendering only reads the sim state), so a step that
skips rendering returns a well-formed observation (same keys, shapes and dtypes; stale pixels) and
every later render sees what it would have seen. (Disabling the camera observables instead would drop
their keys and reset their timers.) With ``render_next`` always set the env is LeRobot's, pixel for
pixel. The wrappers are plain objects under the robosuite env, so a fork's deep copy of the env
(``lerobot_care.evaluation.forking``) copies them consistently with the env's switch.

Importing this module imports LIBERO and robosuite; ``lerobot_care.envs.install_libero`` defers that
to the first time LeRobot's ``libero`` env config builds envs, then calls ``install()`` here.
"""

from __future__ import annotations

from lerobot.envs import libero as _lerobot_libero
from lerobot.envs.utils import NEW_ROLLOUT_OPTION

_VanillaLiberoGymEnv = _lerobot_libero.LiberoEnv


class _RenderSwitch:
    """Whether the current step may render, and whether it did (one per env, shared by its sensors)."""

    def __init__(self) -> None:
        self.skip = False  # True only inside a step that must not render
        self.rendered = False


class _LazySensor:
    """A camera observable's sensor that returns its previous frame while the switch skips."""

    def __init__(self, switch: _RenderSwitch, sensor, last) -> None:
        self.switch, self.sensor, self.last = switch, sensor, last
        self.__modality__ = sensor.__modality__  # what robosuite's @sensor decorator sets

    def __call__(self, obs_cache):
        if self.switch.skip:
            return self.last
        self.switch.rendered = True
        self.last = self.sensor(obs_cache)
        return self.last


class CareLiberoGymEnv(_VanillaLiberoGymEnv):
    """LeRobot's LIBERO gym env with a per-step render switch (see the module doc)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.render_next = True  # cleared by a lazy sweep for one step at a time
        self.n_renders = 0
        # Set by a sweep for deterministic policies: once the episode has ended, replay its terminal
        # transition until the next rollout, as LeRobot's FreezeAfterEpisodeEnd does for async envs.
        self.freeze_after_end = False
        self._frozen: tuple | None = None
        self._switch = _RenderSwitch()

    def _wrap_camera_sensors(self) -> None:
        """Put a ``_LazySensor`` on every camera observable of the robosuite env (LIBERO's ``env.env``)."""
        for observable in self._env.env._observables.values():
            if observable.modality == "image":
                sensor = observable._sensor
                if not isinstance(sensor, _LazySensor):  # a soft reset keeps the wrapped ones
                    # the frame this reset rendered (the observable's value) is the previous frame
                    observable._sensor = _LazySensor(self._switch, sensor, observable.obs)

    def reset(self, seed=None, **kwargs):
        if self._frozen is not None and not (kwargs.get("options") or {}).get(NEW_ROLLOUT_OPTION):
            obs, _, _, _, info = self._frozen
            return obs, info
        self._frozen = None
        self._switch.skip = False  # a policy always reads the first observation of an episode
        out = super().reset(seed=seed, **kwargs)
        self._wrap_camera_sensors()
        self.n_renders += 1
        self.render_next = True
        return out

    def step(self, action):
        if self._frozen is not None:
            return self._frozen
        switch = self._switch
        switch.skip, switch.rendered = not self.render_next, False
        try:
            obs, reward, terminated, truncated, info = super().step(action)
        finally:
            self.n_renders += switch.rendered
            switch.skip, self.render_next = False, True
        if self.freeze_after_end and (terminated or truncated):
            self._frozen = (obs, 0.0, terminated, truncated, info)
        return obs, reward, terminated, truncated, info


def install() -> None:
    """Wire LIBERO's scene assets in and make ``create_libero_envs`` build ``CareLiberoGymEnv``."""
    from lerobot_care.libero_assets import ensure_libero_assets

    ensure_libero_assets()
    # create_libero_envs builds `LiberoEnv(task_suite=..., **gym_kwargs)` from its module global (also
    # inside async workers). With `render_next` always set the subclass renders as LeRobot's class.
    _lerobot_libero.LiberoEnv = CareLiberoGymEnv
