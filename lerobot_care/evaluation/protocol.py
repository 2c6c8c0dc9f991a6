"""Protocol files: versioned YAML under configs/eval/, layered with ``include:``, parsed by draccus.

A protocol says which env and checkpoint, which methods (policy flag sets), which perturbations,
the intervention grid, and how many episodes per grid step. ``include:`` (a path or a list of
paths, relative to the including file) is merged first; the including file's keys win, nested
mappings merge key by key.
"""

import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import draccus
import yaml
from lerobot.envs.configs import EnvConfig

from lerobot_care.perturbations import available

PROTOCOL_VERSION = 1


@dataclass
class SweepConfig:
    env: EnvConfig  # LeRobot env config, e.g. {type: libero, task: libero_goal}
    policy_path: str | None = None  # checkpoint dir or Hub id (--policy_path=...)
    model: str = "model"  # the model's name in the rows, e.g. pi05
    suite: str | None = None  # the suite's name in the rows; defaults to env.task
    execution_length: int = 15  # vanilla's H: the grid is {0, H, 2H, ...} below the episode length
    # method name -> policy flags (as for --policy.*, without the "policy." prefix)
    methods: dict[str, list[str]] = field(
        default_factory=lambda: {"vanilla": [], "care": ["--care.tau=1.5"]}
    )
    perturbations: list[str] = field(default_factory=available)
    duration: int = 1  # d: inference calls during [s, s + d) are corrupted
    episodes_per_step: int = 10  # per (task, perturbation, method, grid step)
    clean_episodes: int = 10  # per (task, method)
    grid: list[int] | None = None  # explicit intervention steps; default {0, H, 2H, ...}
    max_episode_steps: int | None = None  # cap on the env's own episode length (Meta-World: 300)
    batch_size: int = 10  # envs stepped in lockstep
    max_tasks: int | None = None  # only the first N tasks (smoke runs)
    seed: int = 1000  # episode k of every grid cell uses seed + k (paired across methods and steps)
    policy_device: str = "cpu"
    output_dir: str = "outputs/sweep"
    version: int = PROTOCOL_VERSION

    def __post_init__(self) -> None:
        unknown = [p for p in self.perturbations if p not in available()]
        if unknown:
            raise ValueError(f"perturbations: unknown id {unknown[0]!r}; valid: {', '.join(available())}")
        for name, value, low in (
            ("execution_length", self.execution_length, 1),
            ("duration", self.duration, 1),
            ("episodes_per_step", self.episodes_per_step, 1),
            ("clean_episodes", self.clean_episodes, 0),
            ("batch_size", self.batch_size, 1),
        ):
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
        if self.grid is not None:
            bad = [t for t in self.grid if t < 0]
            if bad:
                raise ValueError(f"grid: intervention step must be >= 0, got {bad[0]!r}")
        if self.max_episode_steps is not None and self.max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be >= 1, got {self.max_episode_steps!r}")
        if not self.methods:
            raise ValueError("methods must name at least one method")
        if self.version != PROTOCOL_VERSION:
            raise ValueError(f"protocol version {self.version!r} is not supported (expected {PROTOCOL_VERSION})")

    @property
    def suite_name(self) -> str:
        return self.suite or str(getattr(self.env, "task", self.env.type))

    def grid_for(self, max_steps: int) -> list[int]:
        """The intervention grid for an env of ``max_steps`` steps; a step beyond it is an error."""
        grid = list(range(0, max_steps, self.execution_length)) if self.grid is None else list(self.grid)
        beyond = [t for t in grid if t >= max_steps]
        if beyond:
            raise ValueError(f"grid step {beyond[0]} is beyond the episode length ({max_steps} steps)")
        return grid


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
        raise ValueError(f"include cycle: {' -> '.join(map(str, (*_seen, path)))}")
    with open(path) as f:
        data = yaml.safe_load(f) or {}
    if not isinstance(data, dict):
        raise ValueError(f"protocol file {path} must hold a mapping, got {type(data).__name__}")
    includes = data.pop("include", [])
    includes = [includes] if isinstance(includes, str) else includes
    merged: dict = {}
    for inc in includes:
        merged = _merge(merged, load_protocol_dict(path.parent / inc, (*_seen, path)))
    return _merge(merged, data)


def parse_sweep_config(config_path: str | Path | None, args: list[str]) -> SweepConfig:
    """Parse a protocol file (with includes) plus dotted CLI overrides into a SweepConfig."""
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
