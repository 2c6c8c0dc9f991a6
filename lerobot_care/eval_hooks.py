"""Adds CARE telemetry to the stock ``lerobot-eval``: a ``care`` block per task in eval_info.json.

Two thin wrappers around functions of ``lerobot.scripts.lerobot_eval``:
- ``rollout``: after each batched rollout, asks the policy for per-episode summaries cut at each
  env's first ``done`` (LeRobot keeps stepping finished envs until the whole batch is done);
- ``run_one``: attaches the task's episodes to its metrics, i.e. ``per_task[i]["metrics"]["care"]``.
Policies without CARE enabled are left alone, so eval_info.json is unchanged for them.

``LEROBOT_CARE_MAX_EPISODE_STEPS=N`` (opt-in) caps every rollout at N env steps, for smoke runs and
for protocols with a shorter horizon than LeRobot's env wrapper hard-codes (Meta-World: 500 steps).
"""

from __future__ import annotations

import contextlib
import functools
import logging
import os
import threading
from dataclasses import dataclass

import torch

from lerobot_care.perturbations.bounds import StateBounds
from lerobot_care.perturbations.registry import Perturbation
from lerobot_care.perturbations.schedule import ObservationCorruptor

_state = threading.local()  # per thread: the episode sink of run_one and the last rollout's corruptor
_PLAN: "PerturbationPlan | None" = None  # process-wide: lerobot-eval may run tasks in worker threads
_INSTALLED = False


@dataclass
class PerturbationPlan:
    """What to corrupt and when, for every rollout run while the plan is active (see ``perturbing``)."""

    perturbation: Perturbation
    armed_steps: list[int | None] | int  # one armed step per env, or one for all envs
    duration: int = 1
    bounds: StateBounds | None = None
    seed: int = 0  # env i's generator is seeded seed + i, unless ``seeds`` is given
    seeds: list[int] | None = None  # one generator seed per env (the sweep derives them from episode keys)

    def corruptor(self, num_envs: int) -> ObservationCorruptor:
        steps = self.armed_steps if isinstance(self.armed_steps, list) else [self.armed_steps] * num_envs
        if len(steps) != num_envs:
            raise ValueError(f"{len(steps)} armed steps for a batch of {num_envs} envs")
        corruptor = ObservationCorruptor(
            self.perturbation, steps, duration=self.duration, bounds=self.bounds, seed=self.seed
        )
        if self.seeds is not None:
            if len(self.seeds) != num_envs:
                raise ValueError(f"{len(self.seeds)} generator seeds for a batch of {num_envs} envs")
            corruptor.generators = [torch.Generator().manual_seed(int(s)) for s in self.seeds]
        return corruptor


@contextlib.contextmanager
def perturbing(plan: PerturbationPlan | None):
    """Corrupt observations in every lerobot-eval rollout inside the block (None: clean)."""
    global _PLAN
    previous, _PLAN = _PLAN, plan
    try:
        yield
    finally:
        _PLAN = previous


def last_corruptor() -> ObservationCorruptor | None:
    """The corruptor of the most recent rollout in this thread (None if it ran clean)."""
    return getattr(_state, "last_corruptor", None)


class PerturbedEnvProcessor:
    """Env preprocessor followed by the corruptor, which asks the policy which envs infer next."""

    def __init__(self, inner, corruptor: ObservationCorruptor, policy) -> None:
        self.inner, self.corruptor, self.policy = inner, corruptor, policy

    def __call__(self, observation):
        observation = self.inner(observation)
        n = len(self.corruptor.schedules)
        return self.corruptor(observation, self.policy.care_will_infer(n))


def _care_enabled(policy) -> bool:
    """Report telemetry for a CARE-class policy with CARE on, or with any policy under a perturbation."""
    care = getattr(getattr(policy, "config", None), "care", None)
    if care is None or not hasattr(policy, "care_episode_summaries"):
        return False
    return bool(care.enabled or _PLAN is not None)


def annotate_perturbation(summaries: list[dict], corruptor: ObservationCorruptor | None, plan) -> list[dict]:
    """Adds, per episode, the perturbation, its armed step, the inference step(s) hit and the
    execution length chosen at each hit inference (the paper's Table 3 'perturbed' lengths)."""
    for i, ep in enumerate(summaries):
        if corruptor is None:
            ep.update(perturbation="clean", armed_step=None, hit_step=None, perturbed_lengths=[])
            continue
        sched = corruptor.schedules[i]
        hits = [s for s in sched.hit_steps if s < ep["n_steps"]]
        ep.update(
            perturbation=plan.perturbation.id,
            armed_step=sched.armed_step,
            hit_step=hits[0] if hits else None,
            hit_steps=hits,
            perturbed_lengths=[h for s, h in zip(ep["inference_steps"], ep["execution_lengths"], strict=False) if s in hits],
        )
    return summaries


def episode_lengths(done: torch.Tensor) -> list[int]:
    """Steps each env really ran: index of its first ``done`` + 1 (the rollout's length if never)."""
    done = done.to(torch.bool)
    first = torch.argmax(done.to(torch.int64), dim=1)
    never = ~done.any(dim=1)
    first = torch.where(never, torch.full_like(first, done.shape[1] - 1), first)
    return (first + 1).tolist()


def summarize_task(episodes: list[dict], n_episodes: int) -> dict:
    episodes = episodes[:n_episodes]
    lengths = [h for ep in episodes for h in ep["execution_lengths"]]
    return {
        "episodes": episodes,
        "n_episodes": len(episodes),
        "mean_inferences_per_episode": _mean([ep["n_inferences"] for ep in episodes]),
        "mean_execution_length": _mean(lengths),
        "mean_policy_time_s": _mean([ep["mean_policy_time_s"] for ep in episodes if ep["mean_policy_time_s"]]),
    }


def _mean(xs):
    return float(sum(xs) / len(xs)) if xs else None


def max_episode_steps_override() -> int | None:
    raw = os.environ.get("LEROBOT_CARE_MAX_EPISODE_STEPS")
    if raw in (None, ""):
        return None
    try:
        value = int(raw)
    except ValueError:
        value = 0
    if value < 1:
        raise ValueError(f"LEROBOT_CARE_MAX_EPISODE_STEPS must be a positive integer, got {raw!r}")
    return value


def install() -> None:
    global _INSTALLED
    if _INSTALLED:
        return
    from lerobot.scripts import lerobot_eval

    original_rollout = lerobot_eval.rollout
    original_run_one = lerobot_eval.run_one

    @functools.wraps(original_rollout)
    def rollout(env, policy, *args, **kwargs):
        cap = max_episode_steps_override()
        if cap is not None:
            limit = min(cap, env.call("_max_episode_steps")[0])
            env.call("set_wrapper_attr", "_max_episode_steps", limit)
        plan = _PLAN
        corruptor = None
        if plan is not None:
            corruptor = plan.corruptor(env.num_envs)
            if args:
                args = (PerturbedEnvProcessor(args[0], corruptor, policy), *args[1:])
            else:
                kwargs["env_preprocessor"] = PerturbedEnvProcessor(kwargs["env_preprocessor"], corruptor, policy)
        out = original_rollout(env, policy, *args, **kwargs)
        _state.last_corruptor = corruptor
        sink = getattr(_state, "episodes", None)
        if sink is not None and _care_enabled(policy):
            summaries = policy.care_episode_summaries(episode_lengths(out["done"]))
            sink.extend(annotate_perturbation(summaries, corruptor, plan) if plan is not None else summaries)
        return out

    @functools.wraps(original_run_one)
    def run_one(task_group, task_id, env, **kwargs):
        _state.episodes = []
        try:
            tg, tid, metrics = original_run_one(task_group, task_id, env, **kwargs)
            if _care_enabled(kwargs.get("policy")):
                metrics["care"] = summarize_task(_state.episodes, kwargs["n_episodes"])
                summary = {k: v for k, v in metrics["care"].items() if k != "episodes"}
                logging.info("CARE telemetry %s/%s: %s", tg, tid, summary)
                for i, ep in enumerate(metrics["care"]["episodes"]):
                    logging.info("CARE episode %d: execution lengths %s", i, ep["execution_lengths"])
        finally:
            _state.episodes = None
        return tg, tid, metrics

    lerobot_eval.rollout = rollout
    lerobot_eval.run_one = run_one
    _INSTALLED = True
