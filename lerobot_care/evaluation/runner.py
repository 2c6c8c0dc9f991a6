"""``lerobot-care-sweep``: runs a whole protocol with LeRobot's own rollout loop, resumably.

For each method, task, perturbation and intervention step it runs ``episodes_per_step`` episodes
(plus ``clean_episodes`` per task and method) and appends one ``EpisodeRecord`` per episode to
``<output_dir>/rows.jsonl`` as soon as its batch finishes. A killed and restarted sweep skips every
episode whose key is already in the table, so no row is lost or duplicated.

Batches: the envs of one batch share a perturbation but each has its own armed step, so one batched
rollout covers several intervention steps. Episode k of every grid cell uses seed ``seed + k`` and,
on LIBERO, initial state k: comparisons across methods and steps are paired (and the init-state
index actually used is read back from the env and logged, not assumed).

    lerobot-care-sweep --config_path=configs/eval/metaworld_mt50.yaml --policy_path=<ckpt> --model=pi05
"""

import hashlib
import json
import logging
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import draccus
import torch
from tqdm import tqdm

from lerobot_care.care.config import ConfigError
from lerobot_care.evaluation.envs import (
    check_perturbation_fits_env,
    check_policy_fits_env,
    make_perturbation,
    state_bounds_for,
)
from lerobot_care.evaluation.fingerprint import (
    NOT_IN_FINGERPRINT,
    check_rows_match,
    checkpoint_identity,
    digest,
    drop_later_defaults,
    save_fingerprint,
    versions,
)
from lerobot_care.evaluation.perturbing import (
    PerturbationPlan,
    annotate_perturbation,
    episode_lengths,
    last_corruptor,
    perturbing,
)
from lerobot_care.evaluation.protocol import SweepConfig, parse_sweep_config
from lerobot_care.evaluation.records import CLEAN, EpisodeRecord, append_jsonl, read_jsonl, write_parquet
from lerobot_care.perturbations import get

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Episode:
    perturbation: str  # id or "clean"
    armed_step: int | None
    index: int  # episode index within its grid cell


def plan_episodes(cfg: SweepConfig, grid: list[int]) -> list[Episode]:
    eps = [Episode(CLEAN, None, k) for k in range(cfg.clean_episodes)]
    for p in cfg.perturbations:
        eps += [Episode(p, t, k) for t in grid for k in range(cfg.episodes_per_step)]
    return eps


def _key(cfg: SweepConfig, method: str, task: str, ep: Episode) -> tuple:
    return (cfg.model, method, cfg.suite_name, task, ep.perturbation, ep.armed_step, ep.index)


def key_seed(*parts) -> int:
    """A 31-bit seed derived from an episode's key: the same episode gets the same draws whatever
    its batch, its slot in the batch, or the order in which a resumed sweep reaches it."""
    blob = json.dumps([str(p) for p in parts]).encode()
    return int.from_bytes(hashlib.sha256(blob).digest()[:4], "big") & 0x7FFFFFFF


def batches(episodes: list[Episode], size: int) -> list[list[Episode]]:
    """Group the *planned* episodes by grid cell (perturbation and armed step) into batches of <= size.

    A batch never spans two cells: a forked batch holds episodes k..k+n of one cell, and a replayed
    batch must hold the same ones, because a policy's float arithmetic (and through it a CARE
    decision) can depend on its batch mates, even for a deterministic policy.

    Batches are formed over the whole plan, not over what is pending, so a resumed sweep re-forms
    exactly the batches of an uninterrupted one (rows are appended a whole batch at a time)."""
    out = []
    for cell in dict.fromkeys((e.perturbation, e.armed_step) for e in episodes):
        same = [e for e in episodes if (e.perturbation, e.armed_step) == cell]
        out += [same[i : i + size] for i in range(0, len(same), size)]
    return out


def pending_batches(episodes: list[Episode], size: int, is_done) -> list[list[Episode]]:
    """The planned batches that still hold an episode not done (``is_done(episode) -> bool``)."""
    return [b for b in batches(episodes, size) if not all(is_done(e) for e in b)]


def fork_groups(batch_list: list[list[Episode]]) -> list[list[list[Episode]]]:
    """Batches that share a clean prefix (the same episode indices, in one perturbation), in order."""
    groups: dict[tuple, list] = {}
    for b in batch_list:
        groups.setdefault((b[0].perturbation, tuple(e.index for e in b)), []).append(b)
    return list(groups.values())


def _libero_envs(vec_env) -> list:
    envs = [e.unwrapped for e in getattr(vec_env, "envs", [])]
    return [e if hasattr(e, "init_state_id") and getattr(e, "_init_states", None) is not None else None for e in envs]


def _set_init_states(vec_env, indices: list[int]) -> list[int | None]:
    """Pin each LIBERO sub-env to initial state ``indices[i]`` (LeRobot's own sequence depends on when
    earlier episodes ended); returns the state index each env's next reset applies."""
    envs = _libero_envs(vec_env) or [None] * len(indices)
    used = []
    for inner, k in zip(envs, indices, strict=False):
        if inner is None:
            used.append(None)
            continue
        inner.init_state_id = k
        used.append(k % len(inner._init_states))
    return used


def _check_init_states(vec_env, indices: list[int]) -> None:
    """Read back that each env's first reset of the rollout consumed the pinned index (the counter
    advances by the env's stride per reset), so pairing is checked rather than assumed."""
    for inner, k in zip(_libero_envs(vec_env), indices, strict=False):
        if inner is None:
            continue
        advanced = inner.init_state_id - k
        if advanced <= 0 or advanced % inner._reset_stride:
            raise RuntimeError(
                f"LIBERO init-state pairing broken: pinned {k}, counter now {inner.init_state_id} "
                f"(stride {inner._reset_stride})"
            )


# Policies whose actions for one env do not depend on the other rows of the batch, nor on any RNG.
DETERMINISTIC_TYPES = ("act",)


class LazyRender:
    """Env postprocessor wrapper: after the policy acted, tells each sub-env whether to render the
    observation of the coming step. Only envs whose next ``select_action`` call infers a chunk
    render (``care_will_infer``); the others reuse their previous frame, which no policy reads."""

    def __init__(self, inner, policy, vec_env) -> None:
        self.inner, self.policy, self.vec_env = inner, policy, vec_env

    def __call__(self, transition):
        out = self.inner(transition)
        subs = lazy_render_envs(self.vec_env)  # looked up per step: restoring a fork replaces them
        will = self.policy.care_will_infer(len(subs)).tolist()
        for env, infers in zip(subs, will, strict=True):
            env.render_next = bool(infers)
        return out


def lazy_render_envs(vec_env) -> list | None:
    """The sub-envs of ``vec_env`` if all of them support the per-step render switch, else None."""
    subs = [e.unwrapped for e in getattr(vec_env, "envs", [])]
    if subs and all(hasattr(e, "render_next") for e in subs):
        return subs
    return None


class SweepRunner:
    def __init__(self, cfg: SweepConfig) -> None:
        self.cfg = cfg
        self.rows_path = Path(cfg.output_dir) / "rows.jsonl"
        for p in cfg.perturbations:
            check_perturbation_fits_env(get(p), cfg.env)
        self._checkpoint_id = None

    def policy_config(self, method: str):
        """The method's resolved policy config (checkpoint config + sidecar + the method's flags)."""
        from lerobot.configs.policies import PreTrainedConfig

        if self.cfg.policy_path is None:
            raise ValueError("policy_path is not set (--policy_path=<checkpoint dir or Hub id>)")
        flags = [*self.cfg.methods[method], f"--device={self.cfg.policy_device}"]
        policy_cfg = PreTrainedConfig.from_pretrained(self.cfg.policy_path, cli_overrides=flags)
        policy_cfg.pretrained_path = Path(self.cfg.policy_path)
        check_render_matches_policy(self.cfg.env, policy_cfg)
        check_policy_fits_env(policy_cfg, self.cfg.env)
        n = self.cfg.fixed_length(method)
        care = getattr(policy_cfg, "care", None)
        if n is not None and care is not None and care.enabled and care.strategy != "fixed":
            raise ConfigError(
                f"method {method!r} sets --n_action_steps={n} (fixed H) but the checkpoint's care_config.json "
                f"turns CARE on (care.tau={policy_cfg.care.tau!r}); add --care.tau=null to its flags or drop "
                f"--n_action_steps"
            )
        return policy_cfg

    def fingerprint_components(self, method: str, policy_cfg) -> dict:
        from lerobot.configs.policies import PreTrainedConfig

        protocol = draccus.encode(self.cfg)
        for name in NOT_IN_FINGERPRINT:
            protocol.pop(name, None)
        resolved = draccus.encode(policy_cfg, PreTrainedConfig)
        resolved.pop("pretrained_path", None)  # the checkpoint's identity is hashed below
        drop_later_defaults(protocol, resolved)
        if self._checkpoint_id is None:
            self._checkpoint_id = checkpoint_identity(self.cfg.policy_path)
        comps = {
            "protocol": protocol,
            "method": {"name": method, "flags": list(self.cfg.methods[method]), "policy_config": resolved},
            "checkpoint": self._checkpoint_id,
            "env_render": getattr(self.cfg.env, "render_options", None),
            "versions": versions(),
        }
        if policy_cfg.type not in DETERMINISTIC_TYPES:
            # how a stochastic policy's noise is seeded (see UnitWorker._setup_batch); rows of the earlier
            # scheme (keyed by the batch's first grid cell) do not resume into this one
            comps["policy_noise"] = "task and first episode index of the batch"
        return comps

    def run(self, progress: bool = True) -> int:
        """Runs every pending episode; returns the number of rows written."""
        from lerobot.utils.utils import inside_slurm

        from lerobot_care.evaluation.executors import Unit, run_units

        cfg = self.cfg
        self._locks = lock_methods(cfg.output_dir, list(cfg.methods))
        existing = read_jsonl(self.rows_path) if self.rows_path.exists() else []
        done = {r.key for r in existing}
        # Fingerprint every method first: rows of a changed protocol are never resumed into.
        configs, fps = {}, {}
        for method in cfg.methods:
            configs[method] = self.policy_config(method)
            comps = self.fingerprint_components(method, configs[method])
            fps[method] = digest(comps)
            check_rows_match(existing, method, cfg.model, fps[method], comps, cfg.output_dir)
            save_fingerprint(cfg.output_dir, fps[method], comps)
        worker = UnitWorker(cfg, fps)
        tasks = worker.tasks
        groups: list[tuple[str, int, list]] = []  # (method, task position, batches sharing a unit)
        total = found = 0
        for i, (group, tid, _vec, max_steps) in enumerate(tasks):
            task = f"{group}/{tid}"
            # Perturbation-major: every method's clean episodes, then every method's first perturbation,
            # and so on, so that a sweep stopped part-way holds comparable rows for all methods.
            for block in [CLEAN, *cfg.perturbations]:
                for method in cfg.methods:
                    mine = [e for e in plan_episodes(cfg, cfg.grid_for(max_steps, method)) if e.perturbation == block]
                    total += len(mine)
                    found += sum(_key(cfg, method, task, e) in done for e in mine)
                    todo = pending_batches(
                        mine, cfg.batch_size, lambda e, m=method, t=task: _key(cfg, m, t, e) in done
                    )
                    if not todo:
                        continue
                    if cfg.fork and block != CLEAN:
                        groups += [(method, i, g, True) for g in fork_groups(todo)]
                    else:
                        groups.append((method, i, todo, False))
        units = [
            Unit(method, i, tuple(tuple(b) for b in part), forked)
            for method, i, batch_list, forked in groups
            for part in _slices(batch_list, unit_slices(cfg, len(groups), len(batch_list)))
        ]
        bar = tqdm(
            total=total, initial=found, desc=f"lerobot-care-sweep {cfg.model}", unit="ep",
            disable=not progress or inside_slurm(), dynamic_ncols=True,
        )
        if progress and found:
            logger.info("resuming: %d of %d planned episodes found in %s", found, total, self.rows_path)
        written = 0

        def emit(rows):
            nonlocal written
            rows = [r for r in rows if r.key not in done]  # one writer; a re-run unit adds nothing twice
            written += append_jsonl(self.rows_path, rows)
            done.update(r.key for r in rows)
            bar.update(len(rows))
            if rows:
                bar.set_postfix_str(f"{rows[-1].method} {rows[-1].task}")

        try:
            if cfg.executor == "local" and cfg.workers == 1:
                run_units(cfg, fps, units, emit, lambda: worker)
            else:
                worker.close()  # the workers build their own envs
                run_units(cfg, fps, units, emit, None)
        finally:
            bar.close()
            worker.close()
        if written:
            write_parquet(self.rows_path)
        return written


def unit_slices(cfg: SweepConfig, n_groups: int, n_batches: int) -> int:
    """Into how many units one group of batches is cut: whole in one process; for N workers, so that
    there are about four units per worker (a forked slice replays its prefix up to its last step)."""
    if cfg.executor == "local" and cfg.workers == 1:
        return 1
    return max(1, min(n_batches, -(-4 * cfg.workers // max(1, n_groups))))


def _slices(items: list, n: int) -> list[list]:
    size = -(-len(items) // n)
    return [items[i : i + size] for i in range(0, len(items), size)]


class UnitWorker:
    """Runs units of one protocol (``executors.Unit``): builds the protocol's envs and each method's
    policy once and keeps them. The driver's planning and every executor's workers use this class."""

    def __init__(self, cfg: SweepConfig, fingerprints: dict[str, str]) -> None:
        self.cfg, self.fingerprints = cfg, fingerprints
        self.runner = SweepRunner(cfg)
        self._configs: dict[str, Any] = {}
        self._stacks: dict[str, tuple] = {}  # one policy per method, built on first use
        self._envs = None
        self._open: int | None = None  # the task whose simulators are open
        self._closed: set[int] = set()  # tasks whose simulators an earlier switch closed
        self.tasks = self._make_tasks()

    def _make_tasks(self) -> list[tuple]:
        from lerobot.envs.factory import make_env

        cfg = self.cfg
        self._envs = make_env(cfg.env, n_envs=cfg.batch_size, use_async_envs=False)
        tasks = [(g, tid, vec) for g, group in self._envs.items() for tid, vec in group.items()]
        if cfg.max_tasks is not None:
            tasks = tasks[: cfg.max_tasks]
        out = []
        for group, tid, vec_env in tasks:
            max_steps = int(vec_env.call("_max_episode_steps")[0])
            if cfg.max_episode_steps is not None:
                max_steps = min(max_steps, cfg.max_episode_steps)
            out.append((group, tid, vec_env, max_steps))
        return out

    def _task(self, i: int):
        """Task ``i``'s vec env, opened fresh if an earlier switch closed it; one task open at a time."""
        if self._open is not None and self._open != i:
            self.tasks[self._open][2].close()
            self._closed.add(self._open)
        if i in self._closed:
            self.close()
            self.tasks = self._make_tasks()
            self._closed = set()
        self._open = i
        return self.tasks[i]

    def close(self) -> None:
        from lerobot.envs.utils import close_envs

        if self._envs is not None:
            close_envs(self._envs)
            self._envs = None
            self._open = None

    def stack(self, method: str) -> tuple:
        if method not in self._stacks:
            policy_cfg = self.runner.policy_config(method)
            self._stacks[method] = (*self._policy(policy_cfg), self.fingerprints[method])
        return self._stacks[method]

    def run(self, unit, emit) -> None:
        group, tid, vec_env, max_steps = self._task(unit.task)
        vec_env.call("set_wrapper_attr", "_max_episode_steps", max_steps)
        task = f"{group}/{tid}"
        ctx = (self.stack(unit.method), unit.method, task, group, tid, vec_env, max_steps,
               self.cfg.grid_for(max_steps, unit.method))
        batches_ = [list(b) for b in unit.batches]
        if unit.forked:
            self._run_fork_group(*ctx, batches_, emit)
        else:
            for batch in batches_:
                emit(self._run_batch(*ctx, batch))

    def _policy(self, policy_cfg):
        from lerobot.envs.factory import make_env_pre_post_processors
        from lerobot.policies.factory import make_policy, make_pre_post_processors

        policy = make_policy(cfg=policy_cfg, env_cfg=self.cfg.env)
        policy.eval()
        pre, post = make_pre_post_processors(
            policy_cfg,
            pretrained_path=str(self.cfg.policy_path),
            preprocessor_overrides={"device_processor": {"device": self.cfg.policy_device}},
        )
        env_pre, env_post = make_env_pre_post_processors(env_cfg=self.cfg.env, policy_cfg=policy_cfg)
        bounds = state_bounds_for(self.cfg.env, policy_cfg)  # X-VLA perturbs its own 20-dim state
        return policy, pre, post, env_pre, env_post, policy_cfg, bounds

    def _setup_batch(self, stack, task, vec_env, batch):
        """Seeds, pinned init states, the policy-noise seed and the lazy-render wrapper of one batch."""
        policy, env_post, policy_cfg = stack[0], stack[4], stack[5]
        cfg, n = self.cfg, vec_env.num_envs
        # Pad to the batch size with copies of the first episode; their results are dropped.
        padded = batch + [batch[0]] * (n - len(batch))
        seeds = [cfg.seed + e.index for e in padded]
        init_states = _set_init_states(vec_env, [e.index for e in padded])
        # Policy noise (Diffusion, flow matching) comes from the global RNG, drawn for the whole batch.
        # It is keyed by the task and the batch's first episode index only, so that every grid cell of
        # those episodes draws the noise of their clean run up to its armed step (as a fork does), and
        # a resumed sweep redraws it exactly.
        torch.manual_seed(key_seed(cfg.seed, "policy", task, padded[0].index))
        subs = lazy_render_envs(vec_env) if cfg.lazy_render else None
        if subs is not None:
            env_post = LazyRender(env_post, policy, vec_env)
            # A finished env's later steps are discarded. Skipping them changes what that env's policy
            # row reads afterwards, which cannot affect the other rows of a deterministic policy only.
            for e in subs:
                e.freeze_after_end = policy_cfg.type in DETERMINISTIC_TYPES
        return padded, seeds, init_states, env_post

    def _render_extra(self, vec_env, before: int | None) -> dict:
        """Whether the batch rendered lazily, and how many frames it rendered."""
        after = _renders(vec_env)
        out = {"lazy_render": bool(self.cfg.lazy_render and after is not None)}
        if after is not None and before is not None:
            out["batch_renders"] = after - before
        return out

    def _plan(self, stack, task, padded) -> PerturbationPlan | None:
        policy_cfg, bounds = stack[5], stack[6]
        cfg, perturbation = self.cfg, padded[0].perturbation
        if perturbation == CLEAN:
            return None
        return PerturbationPlan(
            make_perturbation(perturbation, policy_cfg), [e.armed_step for e in padded], duration=cfg.duration,
            duration_unit=cfg.duration_unit,
            bounds=bounds, seed=cfg.seed,
            seeds=[key_seed(cfg.seed, task, e.perturbation, e.armed_step, e.index) for e in padded],
        )

    def _run_batch(self, stack, method, task, group, tid, vec_env, max_steps, grid, batch) -> list[EpisodeRecord]:
        """One batch replayed from reset through LeRobot's own rollout."""
        from lerobot.scripts import lerobot_eval

        policy, pre, post, env_pre = stack[:4]
        padded, seeds, init_states, env_post = self._setup_batch(stack, task, vec_env, batch)
        plan = self._plan(stack, task, padded)
        renders_before = _renders(vec_env)
        start = time.perf_counter()
        with perturbing(plan):
            out = lerobot_eval.rollout(
                env=vec_env, policy=policy, env_preprocessor=env_pre, env_postprocessor=env_post,
                preprocessor=pre, postprocessor=post, seeds=seeds,
            )
        wall = time.perf_counter() - start
        _check_init_states(vec_env, [e.index for e in padded])
        extra = {"batch_wall_s": wall, "forked": False, **self._render_extra(vec_env, renders_before)}
        return self._rows(stack, method, task, group, tid, max_steps, grid, batch, seeds, init_states,
                          out, last_corruptor(), plan, extra)

    def _run_fork_group(self, stack, method, task, group, tid, vec_env, max_steps, grid, same_prefix, emit) -> None:
        """Batches of one perturbation that share their episodes (one per armed step): the clean
        episodes run once, with a snapshot at each armed step, and each batch continues from its
        snapshot. Rows go to ``emit`` a batch at a time."""
        from lerobot_care.evaluation.forking import Snapshot, SteppedRollout
        from lerobot_care.evaluation.lerobot_eval_hooks import (
            attach_action_transform,
            max_episode_steps_override,
        )
        from lerobot_care.evaluation.perturbing import PerturbedEnvProcessor
        from lerobot_care.perturbations.schedule import ObservationCorruptor

        policy, pre, post, env_pre = stack[:4]
        first = same_prefix[0]
        padded, seeds, init_states, env_post = self._setup_batch(stack, task, vec_env, first)
        plans = [self._plan(stack, task, b + [b[0]] * (len(padded) - len(b))) for b in same_prefix]
        # The clean run carries a corruptor armed nowhere: it keeps the clean frames that packet loss
        # copies from, exactly as each continuation's own corruptor would have kept them.
        tracker = ObservationCorruptor(plans[0].perturbation, [None] * len(padded))
        cap = max_episode_steps_override()
        if cap is not None:  # as the lerobot-eval hook does for LeRobot's rollout
            vec_env.call("set_wrapper_attr", "_max_episode_steps", min(cap, vec_env.call("_max_episode_steps")[0]))
        wrapped = PerturbedEnvProcessor(env_pre, tracker, policy)
        roll = SteppedRollout(vec_env, policy, wrapped, env_post, pre, post)
        attach_action_transform(policy, wrapped, env_post, pre, post)
        renders_before = _renders(vec_env)
        start = time.perf_counter()
        roll.start(seeds)
        _check_init_states(vec_env, [e.index for e in padded])
        snaps = {}
        for t in sorted({b[0].armed_step for b in same_prefix}):
            roll.run(until=t)
            if roll.finished:
                break  # every env ended before t: the later cells never hit
            snaps[t] = (Snapshot.take(roll), tracker.clean_frames())
        clean_out = clean_log = None
        if len(snaps) < len(same_prefix):  # the loop stopped because the clean episodes all ended
            clean_out, clean_log = roll.result(), Snapshot.take(roll)
        prefix_wall = time.perf_counter() - start
        prefix_renders = (_renders(vec_env) or 0) - (renders_before or 0)
        for b, plan in zip(same_prefix, plans, strict=True):
            t = b[0].armed_step
            start = time.perf_counter()
            corruptor = plan.corruptor(len(padded))
            if t in snaps:
                snap, clean_frames = snaps[t]
                snap.restore(roll)
                at_restore = _renders(vec_env) or 0
                corruptor.resume_at(t, clean_frames)
                wrapped.corruptor = corruptor
                roll.run()
                out = roll.result()
                renders = (_renders(vec_env) or 0) - at_restore
            else:  # the whole batch ended before t: the clean episodes are these episodes
                clean_log.restore(roll)
                out, renders = clean_out, 0
            extra = {
                "batch_wall_s": time.perf_counter() - start, "forked": True, "fork_prefix_wall_s": prefix_wall,
                **self._render_extra(vec_env, None), "batch_renders": renders, "fork_prefix_renders": prefix_renders,
            }
            emit(self._rows(stack, method, task, group, tid, max_steps, grid, b, seeds, init_states, out,
                            corruptor, plan, extra))

    def _rows(self, stack, method, task, group, tid, max_steps, grid, batch, seeds, init_states, out,
              corruptor, plan, extra_batch) -> list[EpisodeRecord]:
        policy, bounds, fp = stack[0], stack[6], stack[7]
        cfg = self.cfg
        lengths = episode_lengths(out["done"])
        summaries = annotate_perturbation(policy.care_episode_summaries(lengths), corruptor, plan)
        extra_batch = {"batch_size": len(seeds), **extra_batch}
        rows = []
        for i, ep in enumerate(batch):
            s = summaries[i]
            success = bool(out["success"][i, : lengths[i]].any())
            rows.append(
                EpisodeRecord(
                    model=cfg.model, method=method, suite=cfg.suite_name, task=task, task_id=int(tid),
                    perturbation=ep.perturbation, armed_step=ep.armed_step, hit_step=s["hit_step"],
                    episode_index=ep.index, seed=seeds[i], init_state_index=init_states[i], success=success,
                    steps=int(lengths[i]), n_inferences=s["n_inferences"], execution_lengths=s["execution_lengths"],
                    policy_time_s=float((s["mean_policy_time_s"] or 0.0) * s["n_inferences"]),
                    perturbed_lengths=s["perturbed_lengths"], max_episode_steps=max_steps,
                    fingerprint=fp, planned_grid=list(grid), episodes_per_step=cfg.episodes_per_step,
                    extra={
                        "group": group,
                        "inference_steps": s["inference_steps"],
                        "action_digest": action_digest(out["action"][i, : lengths[i]]),
                        "strategy": s.get("strategy", {"name": "vanilla", "settings": {}, "batch": {}}),
                        "bounds_source": bounds.source_used_for(ep.perturbation)
                        if ep.perturbation != CLEAN else "unused",
                        **extra_batch,
                    },
                )
            )
        return rows


def action_digest(actions: torch.Tensor) -> str:
    """A short hash of the exact actions an episode executed (bitwise: equal digests, equal actions)."""
    return hashlib.sha256(actions.contiguous().numpy().tobytes()).hexdigest()[:16]


def _renders(vec_env) -> int | None:
    """Frames rendered so far by the sub-envs (None without the lazy-render switch)."""
    subs = lazy_render_envs(vec_env)
    return None if subs is None else sum(e.n_renders for e in subs)


def lock_methods(output_dir, methods: list[str]) -> list:
    """Hold an exclusive lock per (output_dir, method) for the life of the process. Two sweeps may
    share an output directory with different methods, but two sweeps running the same method there
    would plan the same episodes and write each row twice: the second one is refused."""
    import fcntl

    out = Path(output_dir)
    out.mkdir(parents=True, exist_ok=True)
    handles = []
    for method in methods:
        f = open(out / f".sweep-{method}.lock", "a+")  # noqa: SIM115 (held until the process ends)
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.close()
            for h in handles:
                h.close()
            raise ConfigError(
                f"method {method!r} of output_dir={str(out)!r} is being run by another lerobot-care-sweep; "
                "wait for it, or give this one another --output_dir or other methods"
            ) from None
        handles.append(f)
    return handles


def check_render_matches_policy(env_cfg, policy_cfg) -> None:
    """A Meta-World resolution must match the image shape the checkpoint was trained on."""
    size = getattr(env_cfg, "image_size", None)
    if size is None:
        return
    for key, ft in (policy_cfg.input_features or {}).items():
        if ft.type.name == "VISUAL" and tuple(ft.shape[-2:]) != (size, size):
            raise ConfigError(
                f"env.image_size={size} renders {size}x{size} images, but the checkpoint's input feature "
                f"{key!r} has shape {tuple(ft.shape)}; set --env.image_size={ft.shape[-1]}"
            )


def main(argv: list[str] | None = None) -> None:
    from lerobot.utils.import_utils import register_third_party_plugins
    from lerobot.utils.utils import init_logging

    from lerobot_care.registry import exit_on_config_error

    init_logging()
    register_third_party_plugins()
    args = list(sys.argv[1:] if argv is None else argv)
    config_path = None
    for a in list(args):
        if a.startswith("--config_path="):
            config_path = a.split("=", 1)[1]
            args.remove(a)
    with exit_on_config_error("lerobot-care-sweep"):
        cfg = parse_sweep_config(config_path, args)
        runner = SweepRunner(cfg)
        n = runner.run()
    print(f"lerobot-care-sweep: wrote {n} rows to {Path(cfg.output_dir) / 'rows.jsonl'}")


if __name__ == "__main__":
    main()
