"""Sweep throughput on this machine (episodes per hour), and where the time goes.

Runs a small real protocol through ``SweepRunner`` (LeRobot's rollout loop, real simulator, the
random-weight ACT checkpoint of ``lerobot_care.checkpoints``) and accounts wall time to:
- rendering: MuJoCo camera rendering (Meta-World: LeRobot's ``_format_raw_obs``, which renders the
  camera; LIBERO: robosuite ``MjSim.render``);
- physics: MuJoCo stepping (Meta-World: gymnasium ``MujocoEnv.do_simulation``; LIBERO: ``MjSim.step``);
- policy: ``select_action`` (chunk inference + CARE decision + queue pops);
- other: everything else (env resets, processors, Python glue).
Timers wrap the classes' methods, so the same code paths as a real sweep are measured.

    python benchmarks/bench_sweep_throughput.py --env metaworld --episodes 6 --steps 60 --batch 3
    python benchmarks/bench_sweep_throughput.py --env libero --episodes 6 --steps 60 --batch 3
"""

import argparse
import contextlib
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import lerobot_care  # noqa: F401
from lerobot_care.checkpoints import (
    LIBERO_ACTION,
    LIBERO_FEATURES,
    METAWORLD_ACTION,
    METAWORLD_FEATURES,
    TINY_ACT,
    save_checkpoint,
)
from lerobot_care.evaluation.protocol import parse_sweep_config
from lerobot_care.evaluation.runner import SweepRunner

TOTALS: dict[str, float] = defaultdict(float)
DEPTH: dict[str, int] = defaultdict(int)


@contextlib.contextmanager
def timed(cls, name: str, bucket: str):
    original = getattr(cls, name)

    def wrapper(*args, **kwargs):
        DEPTH[bucket] += 1
        t0 = time.perf_counter()
        try:
            return original(*args, **kwargs)
        finally:
            DEPTH[bucket] -= 1
            if DEPTH[bucket] == 0:  # count nested calls once
                TOTALS[bucket] += time.perf_counter() - t0

    setattr(cls, name, wrapper)
    try:
        yield
    finally:
        setattr(cls, name, original)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--env", choices=["metaworld", "libero"], default="metaworld")
    ap.add_argument("--episodes", type=int, default=6, help="perturbed episodes (plus one clean)")
    ap.add_argument("--steps", type=int, default=60, help="env steps per episode")
    ap.add_argument("--batch", type=int, default=3)
    ap.add_argument("--method", choices=["vanilla", "care"], default="care")
    args = ap.parse_args()

    tmp = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    if args.env == "metaworld":
        feats, act, env_args = METAWORLD_FEATURES, METAWORLD_ACTION, ["--env.type=metaworld", "--env.task=metaworld-push-v3"]
    else:
        feats, act = LIBERO_FEATURES, LIBERO_ACTION
        env_args = ["--env.type=libero", "--env.task=libero_goal", "--env.task_ids=[0]"]
    ckpt = save_checkpoint(tmp / "ckpt", "act", feats, act, **TINY_ACT)
    methods = "{vanilla: ['--n_action_steps=10'], care: ['--care.tau=1.5']}"
    cfg = parse_sweep_config(
        None,
        [
            *env_args, f"--policy_path={ckpt}", f"--output_dir={tmp / 'out'}", "--model=act_tiny",
            f"--methods={methods}", "--perturbations=[data_loss]", f"--grid={list(range(args.episodes))}",
            "--episodes_per_step=1", "--clean_episodes=1", f"--max_episode_steps={args.steps}",
            f"--batch_size={args.batch}", "--execution_length=10",
        ],
    )
    cfg.methods = {args.method: cfg.methods[args.method]}

    from lerobot.policies.act.modeling_act import ACTPolicy

    stack = contextlib.ExitStack()
    stack.enter_context(timed(ACTPolicy, "select_action", "policy"))
    if args.env == "metaworld":
        from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
        from lerobot.envs.metaworld import MetaworldEnv

        stack.enter_context(timed(MetaworldEnv, "_format_raw_obs", "rendering"))
        stack.enter_context(timed(MujocoEnv, "do_simulation", "physics"))
    else:
        from robosuite.utils.binding_utils import MjSim

        stack.enter_context(timed(MjSim, "render", "rendering"))
        stack.enter_context(timed(MjSim, "step", "physics"))
    # The CARE subclass's select_action is the one called; time it through the mixin's class too.
    from lerobot_care.policies.act.modeling_care_act import CareACTPolicy

    stack.enter_context(timed(CareACTPolicy, "select_action", "policy"))

    runner = SweepRunner(cfg)
    t0 = time.perf_counter()
    with stack:
        n = runner.run(progress=False)
    wall = time.perf_counter() - t0
    env_steps = n * args.steps
    print(f"env={args.env} method={args.method} episodes={n} steps/episode={args.steps} batch={args.batch}")
    print(f"wall {wall:.1f} s -> {n / wall * 3600:.0f} episodes/hour ({env_steps / wall:.1f} env steps/s, "
          f"{wall / env_steps * 1e3:.0f} ms per env step)")
    other = wall - sum(TOTALS.values())
    for bucket in ("rendering", "physics", "policy"):
        print(f"  {bucket:10s} {TOTALS[bucket]:7.1f} s  {TOTALS[bucket] / wall:6.1%}")
    print(f"  {'other':10s} {other:7.1f} s  {other / wall:6.1%}  (resets, processors, glue)")


if __name__ == "__main__":
    main()
