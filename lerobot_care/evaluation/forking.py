"""Fork a batched rollout at the grid steps instead of replaying its clean prefix.

Every grid step t of one (task, episodes, method) shares the clean prefix up to t. Replaying it from
reset for each t makes a task cost O(L^2 / H) env steps. A forked sweep runs the clean episodes once,
takes a ``Snapshot`` when they reach each grid step, and runs each perturbed continuation from its
snapshot.

``SteppedRollout`` is LeRobot 0.6.1's ``lerobot_eval.rollout`` as a loop that can stop at a step and
be resumed: the same calls on the env, processors and policy, in the same order (recording, render
callbacks and returned observations, which a sweep does not use, are left out).

A ``Snapshot`` holds everything that decides the rest of an episode:
- the vector env's Python side, deep-copied: sub-envs and their wrappers, step counters, the env's
  own RNGs, Gymnasium's autoreset flags, the last observation and rendered frame. Renderers, GL
  contexts and MuJoCo's other structs are shared, not copied (they hold no episode state);
- the physics: every ``mujoco.MjData`` and ``mujoco.MjModel`` reached from the env, copied whole; a
  restore sets the data's integration state (``mj_setState``) and every array of both in place, so the
  state, its derived quantities and the model an env edits on reset are restored bit for bit;
- the policy's Python state (CARE buffer and logs, LeRobot's action queues, Diffusion's observation
  history, strategy state), with its modules and config shared;
- the torch, numpy and Python RNG states, and the rollout loop's own state.

Restoring writes copies of it back, so one snapshot serves every continuation. Forked rows equal
independently replayed rows bit for bit (tests/test_fork.py).
"""

from __future__ import annotations

import collections
import copy
import enum
import random
import types
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from lerobot_care.care.config import ConfigError

# Envs whose sub-envs keep their whole state in Python objects plus MuJoCo data (tested).
FORKABLE_ENV_TYPES = ("metaworld", "libero")

_ATOMIC = (
    str, bytes, int, float, complex, bool, type(None), type, range, slice,
    np.ndarray, np.generic, torch.Tensor, torch.dtype, torch.device,
    types.FunctionType, types.BuiltinFunctionType, types.ModuleType, enum.Enum,
)  # fmt: skip
_SHARED_NAME_PARTS = ("Renderer", "RenderContext", "GLContext", "Viewer")


class ForkError(ConfigError):
    """An env or policy whose state cannot be snapshotted (the message says which object)."""


def check_forkable_env(env_cfg) -> None:
    """``--fork=true`` needs an env type whose state ``Snapshot`` covers (refused at parse time)."""
    if env_cfg.type not in FORKABLE_ENV_TYPES:
        raise ForkError(
            f"fork=true: env {env_cfg.type!r} cannot be snapshotted (forking supports "
            f"{', '.join(FORKABLE_ENV_TYPES)}: MuJoCo state plus Python objects); pass --fork=false"
        )


def _is_mujoco(obj) -> bool:
    return type(obj).__module__.split(".")[0] in ("mujoco", "OpenGL")


def _env_shared(obj) -> bool:
    """Objects that hold no episode state and must not be copied: MuJoCo structs (models, render
    options) and anything that owns a GL context."""
    name = type(obj).__name__
    return _is_mujoco(obj) or any(part in name for part in _SHARED_NAME_PARTS)


def _views_native_memory(array: np.ndarray) -> bool:
    base = array.base
    while isinstance(base, np.ndarray):
        base = base.base
    return base is not None and type(base).__name__ == "PyCapsule"


def _custom_pickling(obj) -> bool:
    """Whether ``obj``'s class pickles itself its own way (metaworld's envs rebuild a new MuJoCo model in
    ``__setstate__``): a snapshot copies such an object's attributes instead."""
    cls = type(obj)
    return any(
        isinstance(getattr(cls, name, None), types.FunctionType)  # overridden in Python code
        for name in ("__getstate__", "__setstate__", "__reduce__", "__reduce_ex__", "__deepcopy__")
    )


def _scan(root, is_shared) -> tuple[dict[int, Any], list, list]:
    """What a deep copy of ``root`` needs: a memo mapping every shared object reachable from it to
    itself, the ``mujoco.MjData`` objects among them, and the objects with their own pickling."""
    import mujoco

    memo: dict[int, Any] = {}
    datas: list = []
    customs: list = []
    seen: set[int] = set()
    stack = [root]
    while stack:
        obj = stack.pop()
        if isinstance(obj, np.ndarray) and _views_native_memory(obj):
            memo[id(obj)] = obj  # e.g. a cached ``data.qpos``: must stay a view of the live MjData
            continue
        if isinstance(obj, _ATOMIC) or id(obj) in seen:
            continue
        seen.add(id(obj))
        if isinstance(obj, (mujoco.MjData, mujoco.MjModel)):
            memo[id(obj)] = obj  # shared, and copied whole into the snapshot (an env's reset edits its model)
            datas.append(obj)
        elif is_shared(obj):
            memo[id(obj)] = obj
        elif isinstance(obj, dict):
            stack.extend(obj.values())
        elif isinstance(obj, (list, tuple, set, frozenset, collections.deque)):
            stack.extend(obj)
        elif isinstance(obj, types.MethodType):
            stack.append(obj.__self__)
        else:
            state = getattr(obj, "__dict__", None)
            if isinstance(state, dict):
                if _custom_pickling(obj):
                    customs.append(obj)
                stack.extend(state.values())
            for slot in getattr(type(obj), "__slots__", ()):
                if isinstance(slot, str) and hasattr(obj, slot):
                    stack.append(getattr(obj, slot))
    return memo, datas, customs


def _deepcopy(value, memo: dict[int, Any], customs: list, what: str):
    """``copy.deepcopy(value)`` with the shared objects of ``memo`` kept, and each object of
    ``customs`` copied attribute by attribute (bypassing its own pickling)."""
    memo = dict(memo)
    try:
        clones = []
        for obj in customs:
            clone = type(obj).__new__(type(obj))
            memo[id(obj)] = clone
            clones.append((obj, clone))
        out = copy.deepcopy(value, memo)
        for obj, clone in clones:
            clone.__dict__.update(copy.deepcopy(vars(obj), memo))
        return out
    except Exception as e:  # an object with native state that deepcopy cannot handle
        raise ForkError(f"fork=true: cannot snapshot {what} ({type(e).__name__}: {e}); pass --fork=false") from None


_MODULE_INTERNALS = frozenset(vars(torch.nn.Module()))


def _policy_state(policy) -> dict[str, Any]:
    """The policy's per-rollout attributes (everything but its modules, parameters, hooks and config)."""
    return {k: v for k, v in vars(policy).items() if k not in _MODULE_INTERNALS and k != "config"}


def _policy_memo(policy) -> dict[int, Any]:
    config = policy.config
    pinned = [config, *vars(config).values()]  # e.g. config.care: strategies check it by identity

    def shared(obj) -> bool:
        return isinstance(obj, torch.nn.Module) or any(obj is p for p in pinned)

    memo, _, customs = _scan(_policy_state(policy), shared)
    for p in pinned:
        memo[id(p)] = p
    return memo, customs


def _rng_state() -> dict[str, Any]:
    state = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])
    if "cuda" in state:
        torch.cuda.set_rng_state_all(state["cuda"])


@dataclass
class _Copied:
    """A deep copy of some state, with what it takes to copy it again."""

    value: Any
    memo: dict[int, Any]  # shared objects (kept, not copied)
    customs: list  # objects in ``value`` with their own pickling

    @classmethod
    def of(cls, value, memo, customs, is_shared, what: str) -> _Copied:
        copied = _deepcopy(value, memo, customs, what)
        return cls(copied, memo, _scan(copied, is_shared)[2])

    def fresh(self, what: str):
        return _deepcopy(self.value, self.memo, self.customs, what)


@dataclass
class Snapshot:
    env: _Copied  # the vector env's __dict__
    physics: list[tuple[Any, Any]]  # (live MjModel or MjData, its copy at the snapshot)
    policy: _Copied  # the policy's per-rollout attributes
    rng: dict[str, Any]
    loop: dict[str, Any]

    @classmethod
    def take(cls, rollout: SteppedRollout) -> Snapshot:
        env, policy = rollout.env, rollout.policy
        env_memo, datas, env_customs = _scan(vars(env), _env_shared)
        if not datas:
            raise ForkError(
                f"fork=true: env {type(env.unwrapped).__name__} holds no MuJoCo data to snapshot; pass --fork=false"
            )
        policy_memo, policy_customs = _policy_memo(policy)
        return cls(
            env=_Copied.of(vars(env), env_memo, env_customs, _env_shared, f"env {type(env).__name__}"),
            physics=[(d, copy.copy(d)) for d in datas],
            policy=_Copied.of(
                _policy_state(policy), policy_memo, policy_customs, lambda o: id(o) in policy_memo,
                f"policy {type(policy).__name__}",
            ),
            rng=_rng_state(),
            loop=rollout.loop_state(),
        )

    def restore(self, rollout: SteppedRollout) -> None:
        """Put ``rollout`` (its env, policy and loop) back where it was when the snapshot was taken."""
        env_state = self.env.fresh("env")
        vars(rollout.env).clear()
        vars(rollout.env).update(env_state)
        for live, saved in self.physics:
            _restore_physics(live, saved)
        policy = rollout.policy
        for key in list(_policy_state(policy)):
            del policy.__dict__[key]
        policy.__dict__.update(self.policy.fresh("policy"))
        _set_rng_state(self.rng)
        rollout.set_loop_state(self.loop)


def _arrays(obj) -> list[str]:
    """Names of the fields of a MuJoCo struct that are writable numpy arrays."""
    names = []
    for name in dir(type(obj)):
        if name.startswith("_"):
            continue
        value = getattr(obj, name, None)
        if isinstance(value, np.ndarray) and value.flags.writeable:
            names.append(name)
    return names


def _copy_arrays(live, saved) -> None:
    for name in _arrays(live):
        src, dst = getattr(saved, name), getattr(live, name)
        if dst.shape == src.shape:
            dst[...] = src


def _restore_physics(live, saved) -> None:
    """Make ``live`` equal to ``saved``.

    An ``MjModel``: every array in place. Envs edit their model between episodes (Meta-World moves
    the task's objects through ``model.body_pos`` on reset), and Gymnasium's autoreset of an env that
    finished during the clean run would otherwise leave the next episode's layout in the model.

    An ``MjData``: the integration state through MuJoCo's own state API (time, qpos, qvel, act, warm
    start, controls, applied forces, mocap, user data), then every derived array (kinematics,
    inertia, contact forces ...) in place, which an env may read before its next ``mj_step``."""
    import mujoco

    if isinstance(live, mujoco.MjModel):
        _copy_arrays(live, saved)
        _copy_arrays(live.opt, saved.opt)
        return
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.empty(mujoco.mj_stateSize(saved.model, spec))
    mujoco.mj_getState(saved.model, saved, state, spec)
    mujoco.mj_setState(live.model, live, state, spec)
    _copy_arrays(live, saved)


def _successes(info: dict, n: int) -> list[bool]:
    """Per-env success of one vector step, read from ``info`` as LeRobot 0.6.1's rollout reads it."""
    if "final_info" in info:
        final_info = info["final_info"]
        if isinstance(final_info, dict):
            is_success = final_info.get("is_success", [False] * n)
            return is_success.tolist() if hasattr(is_success, "tolist") else [bool(is_success)] * n
        return [bool(item["is_success"]) if isinstance(item, dict) and "is_success" in item else False for item in final_info]
    if "is_success" in info:
        is_success = info["is_success"]
        return is_success.tolist() if hasattr(is_success, "tolist") else [bool(is_success)] * n
    return [False] * n


class SteppedRollout:
    """``lerobot_eval.rollout`` that can stop at a step (``run(until=t)``), be snapshotted, and go on."""

    def __init__(self, env, policy, env_preprocessor, env_postprocessor, preprocessor, postprocessor) -> None:
        self.env, self.policy = env, policy
        self.env_preprocessor, self.env_postprocessor = env_preprocessor, env_postprocessor
        self.preprocessor, self.postprocessor = preprocessor, postprocessor

    def start(self, seeds: list[int]) -> None:
        from lerobot.envs.utils import NEW_ROLLOUT_OPTION

        self.policy.reset()
        self.observation, _ = self.env.reset(seed=seeds, options={NEW_ROLLOUT_OPTION: True})
        self.step = 0
        self.done = np.array([False] * self.env.num_envs)
        self.max_steps = self.env.call("_max_episode_steps")[0]
        self.actions, self.rewards, self.successes, self.dones = [], [], [], []

    @property
    def finished(self) -> bool:
        return bool(np.all(self.done)) or self.step >= self.max_steps

    def run(self, until: int | None = None) -> None:
        """Step until the batch is done, or until ``step == until``."""
        while not self.finished and (until is None or self.step < until):
            self._one_step()

    def _one_step(self) -> None:
        from lerobot.envs.utils import preprocess_observation

        env = self.env
        observation = preprocess_observation(self.observation)
        try:
            observation["task"] = list(env.call("task_description"))
        except (AttributeError, NotImplementedError):
            try:
                observation["task"] = list(env.call("task"))
            except (AttributeError, NotImplementedError):
                observation["task"] = [""] * env.num_envs
        observation = self.env_preprocessor(observation)
        observation = self.preprocessor(observation)
        with torch.inference_mode():
            action = self.policy.select_action(observation)
        action = self.postprocessor(action)
        action = self.env_postprocessor({"action": action})["action"]
        action_numpy: np.ndarray = action.to("cpu").numpy()
        assert action_numpy.ndim == 2, "Action dimensions should be (batch, action_dim)"
        self.observation, reward, terminated, truncated, info = env.step(action_numpy)
        successes = _successes(info, env.num_envs)
        self.done = terminated | truncated | self.done
        if self.step + 1 == self.max_steps:
            self.done = np.ones_like(self.done, dtype=bool)
        self.actions.append(torch.from_numpy(action_numpy))
        self.rewards.append(torch.from_numpy(reward))
        self.dones.append(torch.from_numpy(self.done))
        self.successes.append(torch.tensor(successes))
        self.step += 1

    def result(self) -> dict[str, torch.Tensor]:
        """What ``lerobot_eval.rollout`` returns (without observations)."""
        return {
            "action": torch.stack(self.actions, dim=1),
            "reward": torch.stack(self.rewards, dim=1),
            "success": torch.stack(self.successes, dim=1),
            "done": torch.stack(self.dones, dim=1),
        }

    def loop_state(self) -> dict[str, Any]:
        return {
            "observation": copy.deepcopy(self.observation),
            "step": self.step,
            "done": self.done.copy(),
            "max_steps": self.max_steps,
            "lists": (list(self.actions), list(self.rewards), list(self.successes), list(self.dones)),
        }

    def set_loop_state(self, state: dict[str, Any]) -> None:
        self.observation = copy.deepcopy(state["observation"])
        self.step, self.done, self.max_steps = state["step"], state["done"].copy(), state["max_steps"]
        self.actions, self.rewards, self.successes, self.dones = (list(x) for x in state["lists"])
