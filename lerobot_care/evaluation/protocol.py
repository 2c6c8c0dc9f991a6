"""Protocol files: versioned YAML under configs/eval/, layered with ``include:``, parsed by draccus.

A protocol says which env and checkpoint, which methods (policy flag sets), which perturbations,
the intervention grid, and how many episodes per grid step. ``include:`` (a path or a list of
paths, relative to the including file) is merged first; the including file's keys win, nested
mappings merge key by key.

Every bad value is a ``ConfigError`` whose message names the field and the value, raised when the
protocol is parsed (before any env or policy is built), including the ``--care.*`` flags of each
method and a fixed-H method's grid.
"""

import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import draccus
import yaml
from lerobot.envs.configs import EnvConfig

from lerobot_care.care.config import CareConfig, ConfigError, config_error_message
from lerobot_care.perturbations import available
from lerobot_care.perturbations.schedule import check_duration_unit

PROTOCOL_VERSION = 1


@dataclass
class RayOptions:
    address: str | None = None  # "auto" or host:port of a running cluster; unset: start a local one
    num_cpus: int | None = None  # CPUs of the local cluster started without an address (default: workers)


@dataclass
class SweepConfig:
    env: EnvConfig  # LeRobot env config, e.g. {type: libero, task: libero_goal}
    policy_path: str | None = None  # checkpoint dir or Hub id (--policy_path=...)
    model: str = "model"  # the model's name in the rows, e.g. pi05
    suite: str | None = None  # the suite's name in the rows; defaults to env.task
    # vanilla's H: the grid of every method that is not fixed-H (CARE, a method without
    # --n_action_steps) is {0, H, 2H, ...} below the episode length
    execution_length: int = 15
    # method name -> policy flags (as for --policy.*, without the "policy." prefix)
    methods: dict[str, list[str]] = field(
        default_factory=lambda: {"vanilla": [], "care": ["--care.tau=1.5"]}
    )
    perturbations: list[str] = field(default_factory=available)
    duration: int = 1  # d: inference calls during env steps [s, s + d) are corrupted (see duration_unit)
    # what d counts: env_steps (the paper's "5 and 10 consecutive steps") or inferences (the next d
    # calls, wherever they fall); lerobot_care.perturbations.schedule explains the choice
    duration_unit: str = "env_steps"
    episodes_per_step: int = 10  # per (task, perturbation, method, grid step)
    clean_episodes: int = 10  # per (task, method)
    # explicit intervention steps for every method; default {0, H, 2H, ...}, and {0, N, 2N, ...} for a
    # fixed-H method (--n_action_steps=N with no care rule, or --care.strategy=fixed --care.length=N),
    # whose inferences fall on those steps
    grid: list[int] | None = None
    max_episode_steps: int | None = None  # cap on the env's own episode length (Meta-World: 300)
    batch_size: int = 10  # envs stepped in lockstep
    max_tasks: int | None = None  # only the first N tasks (smoke runs)
    seed: int = 1000  # episode k of every grid cell uses seed + k (paired across methods and steps)
    policy_device: str = "cpu"
    output_dir: str = "outputs/sweep"
    # Render a sub-env's cameras only at steps where its policy will read them (Meta-World, LIBERO). Rows are
    # identical to eager rendering (tested); false renders every step as LeRobot's env does.
    lazy_render: bool = True
    # Run each (perturbation, episodes) group's clean episodes once and continue every grid cell from
    # a snapshot taken at its armed step, instead of replaying the clean prefix from reset (rows are
    # identical, tested; lerobot_care.evaluation.forking). false replays, as stock lerobot-eval would.
    fork: bool = True
    # where the work runs (lerobot_care.evaluation.executors): local with N worker processes (1: this
    # process), or ray, over a Ray cluster's actors; rows are the same either way
    executor: str = "local"
    workers: int = 1
    ray: RayOptions = field(default_factory=lambda: RayOptions())
    version: int = PROTOCOL_VERSION

    def __post_init__(self) -> None:
        unknown = [p for p in self.perturbations if p not in available()]
        if unknown:
            raise ConfigError(f"perturbations: unknown id {unknown[0]!r}; valid: {', '.join(available())}")
        for name, value, low in (
            ("execution_length", self.execution_length, 1),
            ("duration", self.duration, 1),
            ("episodes_per_step", self.episodes_per_step, 1),
            ("clean_episodes", self.clean_episodes, 0),
            ("batch_size", self.batch_size, 1),
            ("seed", self.seed, 0),
        ):
            if not _is_int(value) or value < low:
                raise ConfigError(f"{name} must be an integer >= {low}, got {value!r}")
        check_duration_unit(self.duration_unit, "duration_unit")
        for name, value in (("max_episode_steps", self.max_episode_steps), ("max_tasks", self.max_tasks)):
            if value is not None and (not _is_int(value) or value < 1):
                raise ConfigError(f"{name} must be an integer >= 1 (or unset), got {value!r}")
        if self.grid is not None:
            bad = [t for t in self.grid if not _is_int(t) or t < 0]
            if bad:
                raise ConfigError(f"grid: intervention step must be >= 0, got {bad[0]!r}")
        if not self.methods:
            raise ConfigError("methods must name at least one method")
        fixed = {name: _fixed(name, flags) for name, flags in self.methods.items()}
        if self.grid is not None:
            for name, hit in fixed.items():
                if hit is None:
                    continue
                n, flag = hit
                off = [t for t in self.grid if t % n]
                if off:
                    raise ConfigError(
                        f"grid step {off[0]} is not an inference step of method {name!r}: it executes "
                        f"{flag}, so it infers only at multiples of {n}; drop the explicit "
                        f"grid (that method then gets {{0, {n}, {2 * n}, ...}}) or use multiples of {n}"
                    )
        from lerobot_care.evaluation.executors import check_executor

        check_executor(self.executor, self.workers)
        if not isinstance(self.fork, bool):
            raise ConfigError(f"fork must be true or false, got {self.fork!r}")
        if self.fork and self.perturbations:
            from lerobot_care.evaluation.forking import check_forkable_env

            check_forkable_env(self.env)
        if self.version != PROTOCOL_VERSION:
            raise ConfigError(f"protocol version {self.version!r} is not supported (expected {PROTOCOL_VERSION})")

    @property
    def suite_name(self) -> str:
        return self.suite or str(getattr(self.env, "task", self.env.type))

    def fixed_length(self, method: str) -> int | None:
        """N for a fixed-H method, else None: vanilla with --n_action_steps=N (no care strategy on), or
        --care.strategy=fixed with --care.length=N."""
        if method not in self.methods:
            raise ConfigError(f"unknown method {method!r}; the protocol's methods are {list(self.methods)}")
        return _fixed_length(method, self.methods[method])

    def grid_for(self, max_steps: int, method: str | None = None) -> list[int]:
        """The intervention grid for an env of ``max_steps`` steps; a step beyond it is an error.

        An explicit ``grid`` holds for every method. Otherwise a fixed-H method (``fixed_length``) of
        H = N gets {0, N, 2N, ...}, the steps where it infers, so that every grid step
        hits an inference of its own; any other method (and ``method=None``) gets vanilla's
        {0, H, 2H, ...} with H = ``execution_length``, the paper's intervention steps.
        """
        fixed = self.fixed_length(method) if method is not None else None
        step = fixed or self.execution_length
        grid = list(range(0, max_steps, step)) if self.grid is None else list(self.grid)
        beyond = [t for t in grid if t >= max_steps]
        if beyond:
            raise ConfigError(f"grid step {beyond[0]} is beyond the episode length ({max_steps} steps)")
        return grid


def _is_int(x: object) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _flag_items(method: str, flags: list[str]) -> list[tuple[str, str]]:
    """(name, value) of each ``--name=value`` (or ``--name value``) policy flag, in order."""
    items, i = [], 0
    while i < len(flags):
        flag = flags[i]
        if not isinstance(flag, str) or not flag.startswith("--") or len(flag) == 2:
            raise ConfigError(f"methods.{method}: a policy flag must look like --<field>=<value>, got {flag!r}")
        if "=" in flag:
            name, value = flag[2:].split("=", 1)
        elif i + 1 < len(flags) and not str(flags[i + 1]).startswith("--"):
            name, value = flag[2:], str(flags[i + 1])
            i += 1
        else:
            name, value = flag[2:], ""
        items.append((name.removeprefix("policy."), value))
        i += 1
    return items


def _fixed_length(method: str, flags: list[str]) -> int | None:
    """Checks a method's ``--care.*`` flags as CareConfig would (so a bad one fails at parse time, not
    when its policy is built mid-sweep) and returns N for a fixed-H method, else None. The last
    occurrence of a flag wins, as on a command line."""
    hit = _fixed(method, flags)
    return None if hit is None else hit[0]


def _fixed(method: str, flags: list[str]) -> tuple[int, str] | None:
    """(N, the flags that set it) for a fixed-H method, else None. Fixed H = N is either

    * vanilla LeRobot with ``--n_action_steps=N`` (no care strategy on), or
    * ``--care.strategy=fixed --care.length=N``: the plugin's per-env fixed H.

    CARE (``care.tau`` set), ``initial_1``, ``aac`` and ``corrector`` choose other lengths, so they
    are not fixed-H whatever their ``--n_action_steps``; vanilla without the flag runs the
    checkpoint's own H, unknown here."""
    from lerobot_care.registry import check_care_flags

    items = _flag_items(method, flags)
    care_args = [f"--{name.removeprefix('care.')}={value}" for name, value in items if name.startswith("care.")]
    try:
        check_care_flags([f"--{name}={value}" for name, value in items if name.startswith("care.")])
        care = draccus.parse(CareConfig, args=care_args)
    except Exception as e:
        message = CareConfig.decoding_message(e, care_args) or config_error_message(e)
        if message is None:
            raise
        raise ConfigError(f"methods.{method}: {message}") from None
    strategy = getattr(care, "strategy", "care")
    if strategy == "fixed":
        return care.length, f"--care.strategy=fixed --care.length={care.length}"
    steps = [value for name, value in items if name == "n_action_steps"]
    if not steps or care.enabled:
        return None  # another rule decides the lengths; without the flag H is the checkpoint's own
    try:
        n = int(steps[-1])
    except ValueError:
        n = None
    if n is None or n < 1:
        raise ConfigError(f"methods.{method}: n_action_steps must be an integer >= 1, got {steps[-1]!r}")
    return n, f"--n_action_steps={n}"


def _merge(base: dict, top: dict) -> dict:
    out = dict(base)
    for key, value in top.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def load_protocol_dict(path: str | Path, _seen: tuple = ()) -> dict:
    """The YAML at ``path`` with its ``include:`` chain resolved (cycles are an error)."""
    path = Path(path).resolve()
    if path in _seen:
        raise ConfigError(f"include cycle: {' -> '.join(map(str, (*_seen, path)))}")
    if not path.is_file():
        where = f" (included from {_seen[-1]})" if _seen else ""
        raise ConfigError(f"protocol file {path} does not exist{where}")
    try:
        with open(path) as f:
            data = yaml.safe_load(f) or {}
    except yaml.YAMLError as e:
        raise ConfigError(f"protocol file {path} is not valid YAML: {' '.join(str(e).split())}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"protocol file {path} must hold a mapping, got {type(data).__name__}")
    includes = data.pop("include", [])
    includes = [includes] if isinstance(includes, str) else includes
    merged: dict = {}
    for inc in includes:
        merged = _merge(merged, load_protocol_dict(path.parent / inc, (*_seen, path)))
    return _merge(merged, data)


def parse_sweep_config(config_path: str | Path | None, args: list[str]) -> SweepConfig:
    """Parse a protocol file (with includes) plus dotted CLI overrides into a SweepConfig.

    A bad value raises ``ConfigError`` with draccus' wrapping stripped: its message alone names the
    field and the value (``duration must be an integer >= 1, got 0``).
    """
    try:
        if config_path is None:
            return draccus.parse(SweepConfig, args=args)
        merged = load_protocol_dict(config_path)
        fd, tmp = tempfile.mkstemp(suffix=".yaml")
        try:
            with os.fdopen(fd, "w") as f:
                yaml.safe_dump(merged, f)
            return draccus.parse(SweepConfig, config_path=tmp, args=args)
        finally:
            os.unlink(tmp)
    except ConfigError:
        raise
    except Exception as e:
        message = config_error_message(e)
        if message is None:
            raise
        raise ConfigError(message) from None
