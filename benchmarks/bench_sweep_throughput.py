"""Sweep throughput on this machine (episodes per hour), where the time goes, and the cost of the
protocol five ways.

Default: runs a small real protocol through ``SweepRunner`` (LeRobot's rollout loop, real simulator, the
random-weight ACT checkpoint of ``lerobot_care.checkpoints``) and accounts wall time to:
- rendering: MuJoCo camera rendering (Meta-World: LeRobot's ``_format_raw_obs``, which renders the
  camera; LIBERO: robosuite ``MjSim.render``);
- physics: MuJoCo stepping (Meta-World: gymnasium ``MujocoEnv.do_simulation``; LIBERO: ``MjSim.step``);
- policy: ``select_action`` (chunk inference + CARE decision + queue pops);
- other: everything else (env resets, processors, Python glue).
Timers wrap the classes' methods, so the same code paths as a real sweep are measured.

    python benchmarks/bench_sweep_throughput.py --env metaworld --episodes 6 --steps 60 --batch 3
    python benchmarks/bench_sweep_throughput.py --env libero --episodes 6 --steps 60 --batch 3

``--compare``: the same small protocol (one task, vanilla H = 15 and CARE, data loss, the full grid
{0, 15, ...} below the episode length L, E episodes per grid step and E clean episodes per method) run
five ways, each a whole process (or series of processes) timed from launch to exit:

1. ``lerobot-care-eval`` once per (method, grid step), and once clean: stock lerobot-eval's own loop
   plus the perturbation, as a user would script the protocol without our sweep;
2. ``lerobot-care-sweep`` with eager rendering and no forks;
3. lazy rendering (no forks);
4. lazy rendering and forks (the sweep's defaults);
5. the Ray executor on 2 local workers (lazy rendering and forks).

It prints episodes per hour and each cost per episode relative to (1). ``--lengths 150 300`` also runs
(2) and (4) at two episode lengths, next to the L^2/H model of a replayed sweep. ``--ways`` picks ways;
``pool`` is 2 local worker processes with 1 thread each (against (4) in 1 process with ``--threads``).

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_sweep_throughput.py --compare --env metaworld --length 150
    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_sweep_throughput.py --compare --env libero --length 90 --episodes 1
"""

import argparse
import contextlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import yaml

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
    if "--compare" in sys.argv[1:]:
        compare_main([a for a in sys.argv[1:] if a != "--compare"])
        return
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


ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
EMBEDDED = ROOT / "lerobot_care" / "assets" / "act_metaworld_push-v3"
CARE = ["--care.tau=1.5", "--care.gamma=0.85", "--care.max_length=15", "--care.init_length=1"]


def env_settings(name: str, ckpt: Path) -> tuple[dict, list[str]]:
    """(protocol env block, lerobot-eval env flags)."""
    if name == "metaworld":
        size = json.loads((ckpt / "config.json").read_text())["input_features"]["observation.image"]["shape"][-1]
        env = {"type": "metaworld", "task": "push-v3", "image_size": size, "shadows": size == 480}
        flags = ["--env.type=metaworld", "--env.task=push-v3", f"--env.image_size={size}",
                 f"--env.shadows={str(env['shadows']).lower()}"]
        return env, flags
    env = {"type": "libero", "task": "libero_goal", "task_ids": [0]}
    return env, ["--env.type=libero", "--env.task=libero_goal", "--env.task_ids=[0]"]


def libero_checkpoint(tmp: Path) -> Path:
    from lerobot_care.checkpoints import LIBERO_ACTION, LIBERO_FEATURES, TINY_ACT, save_checkpoint

    return save_checkpoint(tmp / "libero_ckpt", "act", LIBERO_FEATURES, LIBERO_ACTION, **TINY_ACT)


def timed_process(cmd: list[str], env: dict, log: Path) -> float:
    t0 = time.perf_counter()
    with open(log, "a") as f:
        proc = subprocess.run(cmd, env=env, stdout=f, stderr=subprocess.STDOUT)
    if proc.returncode != 0:
        raise SystemExit(f"failed ({proc.returncode}): {' '.join(cmd)}\n  log: {log}")
    return time.perf_counter() - t0


def run_eval_per_step(ckpt, env_flags, grid, episodes, length, tmp, env, log) -> tuple[float, int]:
    """Way 1: one lerobot-care-eval process per (method, grid step), plus one clean run per method."""
    total, n = 0.0, 0
    methods = {"vanilla": ["--policy.n_action_steps=15"], "care": ["--policy.n_action_steps=15",
                                                                    *(f"--policy.{f[2:]}" for f in CARE)]}
    env = {**env, "LEROBOT_CARE_MAX_EPISODE_STEPS": str(length)}
    for name, flags in methods.items():
        for step in [None, *grid]:
            out = tmp / "eval" / f"{name}_{step}"
            cmd = [str(BIN / "lerobot-care-eval"), f"--policy.path={ckpt}", "--policy.device=cpu",
                   "--policy.use_amp=false", *flags, *env_flags, f"--eval.n_episodes={episodes}",
                   f"--eval.batch_size={episodes}", "--seed=1000", f"--output_dir={out}"]
            if step is not None:
                cmd += ["--perturbation.type=data_loss", f"--perturbation.step={step}"]
            total += timed_process(cmd, env, log)
            n += episodes
    return total, n


def run_sweep(ckpt, env_block, grid, episodes, length, tmp, env, log, name, extra) -> tuple[float, int]:
    proto = {
        "include": str(ROOT / "configs" / "eval" / "base.yaml"), "suite": "bench", "model": "act",
        "env": env_block, "execution_length": 15, "perturbations": ["data_loss"], "grid": grid,
        "episodes_per_step": episodes, "clean_episodes": episodes, "max_episode_steps": length,
        "batch_size": episodes, "methods": {"vanilla": ["--n_action_steps=15"], "care": ["--n_action_steps=15", *CARE]},
    }
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(proto))
    out = tmp / name
    shutil.rmtree(out, ignore_errors=True)
    cmd = [str(BIN / "lerobot-care-sweep"), f"--config_path={path}", f"--policy_path={ckpt}", f"--output_dir={out}",
           *extra]
    wall = timed_process(cmd, env, log)
    rows = (out / "rows.jsonl").read_text().splitlines()
    return wall, len(rows)


WAYS = {
    "2": ("sweep, eager, no forks", ["--lazy_render=false", "--fork=false"], None),
    "3": ("sweep, lazy rendering", ["--fork=false"], None),
    "4": ("sweep, lazy + forks", [], None),
    "5": ("ray executor, 2 workers", ["--executor=ray", "--workers=2", "--ray.num_cpus=2"], "1"),
    "pool": ("2 local processes x 1 thread", ["--workers=2"], "1"),
}


def compare_main(argv: list[str]) -> None:
    """The five-way comparison (see the module docstring)."""
    ap = argparse.ArgumentParser(prog="bench_sweep_throughput.py --compare")
    ap.add_argument("--env", choices=["metaworld", "libero"], default="metaworld")
    ap.add_argument("--policy_path", default=None, help="default: the embedded ACT (Meta-World), a tiny ACT (LIBERO)")
    ap.add_argument("--length", type=int, default=150, help="episode length L (env steps)")
    ap.add_argument("--lengths", type=int, nargs=2, default=None, help="two L for the scaling table")
    ap.add_argument("--episodes", type=int, default=2, help="episodes per grid step")
    ap.add_argument("--ways", default="1,2,3,4,5")
    ap.add_argument("--threads", type=int, default=2, help="torch threads of the one-process ways (1-4)")
    args = ap.parse_args(argv)

    tmp = Path(tempfile.mkdtemp(prefix="bench_cost_"))
    log = tmp / "log.txt"
    ckpt = Path(args.policy_path) if args.policy_path else (EMBEDDED if args.env == "metaworld" else libero_checkpoint(tmp))
    env_block, env_flags = env_settings(args.env, ckpt)
    base_env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "HF_HUB_OFFLINE": "1",
                "PYTHONWARNINGS": "ignore"}
    ways = args.ways.split(",")
    print(f"env={args.env} policy={ckpt} L={args.length} episodes/step={args.episodes} (log: {log})", flush=True)

    cache: dict = {}

    def one(way: str, length: int) -> tuple[float, int]:
        if (way, length) not in cache:
            cache[way, length] = measure(way, length)
        return cache[way, length]

    def measure(way: str, length: int) -> tuple[float, int]:
        grid = list(range(0, length, 15))
        if way == "1":
            env = {**base_env, "OMP_NUM_THREADS": str(args.threads)}
            return run_eval_per_step(ckpt, env_flags, grid, args.episodes, length, tmp, env, log)
        label, extra, threads = WAYS[way]
        env = {**base_env, "OMP_NUM_THREADS": threads or str(args.threads)}
        return run_sweep(ckpt, env_block, grid, args.episodes, length, tmp, env, log, f"way{way}_L{length}", extra)

    results = {}
    for way in ways:
        wall, n = one(way, args.length)
        results[way] = (wall, n)
        print(f"  ({way}) {WAYS.get(way, ('lerobot-care-eval per grid step',))[0]:34s} {n:4d} episodes "
              f"{wall:7.1f} s", flush=True)
    ref = results.get("1") or next(iter(results.values()))
    ref_per_ep = ref[0] / ref[1]
    print(f"\n| way | episodes | wall (s) | episodes / hour | cost per episode vs ({ways[0]}) |")
    print("|---|---|---|---|---|")
    for way, (wall, n) in results.items():
        name = WAYS.get(way, ("lerobot-care-eval per grid step",))[0]
        print(f"| ({way}) {name} | {n} | {wall:.1f} | {n / wall * 3600:.0f} | {wall / n / ref_per_ep:.2f}x |")

    if args.lengths:
        print(f"\nScaling with L (H = 15, {args.episodes} episodes per step, both methods):")
        print("| way | L | episodes | wall (s) | wall ratio L2/L1 | L^2/H model ratio |")
        print("|---|---|---|---|---|---|")
        l1, l2 = args.lengths
        for way in ("2", "4"):
            (w1, n1), (w2, n2) = one(way, l1), one(way, l2)
            model = (l2 ** 2) / (l1 ** 2)
            print(f"| ({way}) | {l1} | {n1} | {w1:.1f} | | |")
            print(f"| ({way}) | {l2} | {n2} | {w2:.1f} | {w2 / w1:.2f} | {model:.2f} |")



if __name__ == "__main__":
    main()
