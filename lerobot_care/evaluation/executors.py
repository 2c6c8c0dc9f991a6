"""Where a sweep's work runs: in this process, in N local processes, or across a Ray cluster.

The sweep (``runner.SweepRunner``) plans ``Unit``s: one method on one task, a list of batches, and
whether those batches share a clean prefix (a fork group, or a slice of one). A ``UnitWorker`` runs
units; it builds the envs and each method's policy once and reuses them for every unit it gets. An
executor hands units to workers and passes each finished unit's rows to the driver's one writer,
which appends them to the rows file and skips keys it already holds. So:

- ``local`` with ``workers=1``: one worker in this process; rows are written a batch at a time.
- ``local`` with ``workers=N``: N worker processes on this machine (spawned, one torch thread each
  unless ``OMP_NUM_THREADS`` says otherwise). A worker that dies has its unit run again.
- ``ray``: N Ray actors (``--ray.address=auto`` joins a running cluster; without an address a local
  one is started). An actor that dies is replaced and its unit run again.

Rows are identical whichever executor runs them: a unit's rows depend only on the unit (tested).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from lerobot_care.care.config import ConfigError

logger = logging.getLogger(__name__)

EXECUTORS = ("local", "ray")
MAX_ATTEMPTS = 3  # a unit whose worker died this many times stops the sweep
# what a Ray worker on another machine must see as the driver does
_FORWARDED_ENV = ("MUJOCO_GL", "HF_HUB_OFFLINE", "HF_HOME", "OMP_NUM_THREADS", "LEROBOT_CARE_MAX_EPISODE_STEPS")


@dataclass(frozen=True)
class Unit:
    method: str
    task: int  # position in the sweep's task list
    batches: tuple  # of tuples of runner.Episode
    forked: bool  # the batches share one clean prefix (same perturbation and episode indices)

    @property
    def n_episodes(self) -> int:
        return sum(len(b) for b in self.batches)

    def label(self) -> str:
        first = self.batches[0][0]
        steps = sorted({b[0].armed_step for b in self.batches if b[0].armed_step is not None})
        span = f" steps {steps[0]}-{steps[-1]}" if steps else ""
        return f"{self.method} task {self.task} {first.perturbation}{span}"


def check_executor(name: str, workers: int) -> None:
    if name not in EXECUTORS:
        raise ConfigError(f"executor must be one of {', '.join(EXECUTORS)}, got {name!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"workers must be an integer >= 1, got {workers!r}")


def threads_per_worker(workers: int) -> int:
    """Torch threads for each of ``workers`` processes: OMP_NUM_THREADS if set, else an equal share."""
    raw = os.environ.get("OMP_NUM_THREADS")
    if raw and raw.isdigit() and int(raw) > 0:
        return int(raw)
    return max(1, (os.cpu_count() or 1) // workers)


# ---- worker side ---------------------------------------------------------------------------------
_WORKER = None  # the UnitWorker of a worker process


def _init_process_worker(cfg, fingerprints, threads: int) -> None:
    global _WORKER
    import torch

    torch.set_num_threads(threads)
    from lerobot.utils.import_utils import register_third_party_plugins

    register_third_party_plugins()
    from lerobot_care.evaluation.runner import UnitWorker

    _WORKER = UnitWorker(cfg, fingerprints)


def _run_in_process_worker(unit: Unit) -> tuple[list[dict], int]:
    rows: list = []
    _WORKER.run(unit, rows.extend)
    return [r.to_dict() for r in rows], os.getpid()


def _worker_pid() -> int:
    return os.getpid()


class RayUnitWorker:
    """A Ray actor around one UnitWorker (built in the actor's process)."""

    def __init__(self, cfg, fingerprints, threads: int) -> None:
        _init_process_worker(cfg, fingerprints, threads)

    def pid(self) -> int:
        return os.getpid()

    def run(self, unit: Unit) -> tuple[list[dict], int]:
        return _run_in_process_worker(unit)


# ---- driver side ---------------------------------------------------------------------------------
Emit = Callable[[list], None]  # takes EpisodeRecords


def run_units(cfg, fingerprints: dict[str, str], units: list[Unit], emit: Emit, make_local_worker) -> None:
    """Run ``units`` with the executor ``cfg.executor`` says; ``emit`` gets each finished unit's rows
    (a batch at a time in this process). ``make_local_worker()`` builds this process's UnitWorker."""
    if not units:
        return
    if cfg.executor == "local" and cfg.workers == 1:
        worker = make_local_worker()
        try:
            for unit in units:
                worker.run(unit, emit)
        finally:
            worker.close()
    elif cfg.executor == "local":
        _run_process_pool(cfg, fingerprints, units, emit)
    else:
        _run_ray(cfg, fingerprints, units, emit)


def _records(rows: Iterable[dict]) -> list:
    from lerobot_care.evaluation.records import EpisodeRecord

    return [EpisodeRecord.from_dict(r) for r in rows]


def _run_process_pool(cfg, fingerprints, units: list[Unit], emit: Emit) -> None:
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    threads = threads_per_worker(cfg.workers)
    attempts = dict.fromkeys(range(len(units)), 0)
    todo = list(range(len(units)))
    while todo:
        pool = ProcessPoolExecutor(
            max_workers=cfg.workers, mp_context=multiprocessing.get_context("spawn"),
            initializer=_init_process_worker, initargs=(cfg, fingerprints, threads),
        )
        logger.info("lerobot-care-sweep: %d local worker processes, %d torch threads each", cfg.workers, threads)
        futures = {pool.submit(_run_in_process_worker, units[i]): i for i in todo}
        broken = False
        try:
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in finished:
                    i = futures[fut]
                    try:
                        rows, pid = fut.result()
                    except BrokenProcessPool:
                        broken = True
                        continue
                    emit(_records(rows))
                    todo.remove(i)
                    logger.info("unit done in worker pid %d: %s", pid, units[i].label())
                if broken:
                    break
        finally:
            pool.shutdown(wait=not broken, cancel_futures=True)
        if broken:  # a worker process died: every unit not yet finished runs again in a new pool
            for i in todo:
                attempts[i] += 1
                if attempts[i] >= MAX_ATTEMPTS:
                    raise RuntimeError(f"unit {units[i].label()!r} lost its worker {MAX_ATTEMPTS} times; stopping")
            logger.warning("a worker process died; re-running %d unfinished units in a new pool", len(todo))


def _ray_init(cfg):
    try:
        import ray
    except ImportError:
        raise ConfigError(
            "executor=ray needs Ray: pip install 'lerobot-policy-care[ray]' (or pip install ray)"
        ) from None
    if ray.is_initialized():
        return ray
    address = cfg.ray.address
    if address and address != "auto":
        _check_reachable(address)
    try:
        if address:
            ray.init(address=address, log_to_driver=False, include_dashboard=False)
        else:
            ray.init(num_cpus=cfg.ray.num_cpus or cfg.workers, log_to_driver=False, include_dashboard=False)
    except Exception as e:  # ConnectionError, AuthenticationError, a timeout ...
        where = f"ray.address={address!r}: cannot reach a Ray cluster there" if address else "cannot start a local Ray"
        raise ConfigError(f"{where} ({type(e).__name__}: {' '.join(str(e).split())[:300]})") from None
    return ray


def _check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """Fail fast on a host:port nobody answers on (Ray itself retries a dead address for minutes)."""
    import socket

    host, _, port = address.removeprefix("ray://").rpartition(":")
    try:
        with socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout_s):
            return
    except ValueError:
        raise ConfigError(f"ray.address={address!r} must be 'auto' or host:port") from None
    except OSError as e:
        raise ConfigError(
            f"ray.address={address!r}: cannot reach a Ray cluster there ({type(e).__name__}: {e}); start one with "
            "`ray start --head` or leave ray.address unset to start a local one"
        ) from None


def _run_ray(cfg, fingerprints, units: list[Unit], emit: Emit) -> None:
    ray = _ray_init(cfg)
    from ray.exceptions import RayError, RayTaskError

    threads = threads_per_worker(cfg.workers)
    env_vars = {k: os.environ[k] for k in _FORWARDED_ENV if k in os.environ}
    actor_cls = ray.remote(num_cpus=1, max_restarts=0, runtime_env={"env_vars": env_vars})(RayUnitWorker)

    def new_actor():
        actor = actor_cls.remote(cfg, fingerprints, threads)
        logger.info("ray worker pid %d", ray.get(actor.pid.remote()))
        return actor

    actors = [new_actor() for _ in range(cfg.workers)]
    queue = list(range(len(units)))
    attempts = dict.fromkeys(range(len(units)), 0)
    running: dict = {}  # future -> (unit index, actor)
    try:
        while queue or running:
            for actor in actors:
                if queue and not any(a is actor for _, a in running.values()):
                    i = queue.pop(0)
                    running[actor.run.remote(units[i])] = (i, actor)
            finished, _ = ray.wait(list(running), num_returns=1)
            fut = finished[0]
            i, actor = running.pop(fut)
            try:
                rows, pid = ray.get(fut)
            except RayTaskError:
                raise  # the unit itself failed (a bug or a bad setting): re-running it would fail again
            except RayError as e:  # the worker died: killed, crashed, or stopped by Ray's memory monitor
                attempts[i] += 1
                if attempts[i] >= MAX_ATTEMPTS:
                    raise RuntimeError(f"unit {units[i].label()!r} lost its worker {MAX_ATTEMPTS} times; stopping") from e
                logger.warning("ray worker died (%s); re-running %s on a new one", type(e).__name__, units[i].label())
                actors = [a for a in actors if a is not actor]
                actors.append(new_actor())
                queue.insert(0, i)
                continue
            emit(_records(rows))
            logger.info("unit done in worker pid %d: %s", pid, units[i].label())
    finally:
        for actor in actors:
            ray.kill(actor)
