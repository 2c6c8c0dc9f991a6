"""Executors: a sweep's rows are the same in this process, in N local processes and on Ray, and a
worker that dies mid-sweep loses and duplicates nothing.

The ``sim`` tests run real Meta-World sweeps with a real tiny ACT; the Ray ones start a real local
Ray cluster (``ray.init(num_cpus=2)``) from ``lerobot-care-sweep --executor=ray``."""

import os
import signal
import subprocess
import threading

import pytest
from test_fork import _rows
from test_sweep_integrity import BIN, ENV, FEATURES_64, _protocol

from lerobot_care.care.config import ConfigError
from lerobot_care.checkpoints import METAWORLD_ACTION, TINY_ACT, save_checkpoint
from lerobot_care.evaluation.executors import Unit, threads_per_worker
from lerobot_care.evaluation.protocol import parse_sweep_config
from lerobot_care.evaluation.records import read_jsonl
from lerobot_care.evaluation.runner import Episode, _slices, unit_slices

MW = ["--env.type=metaworld", "--env.task=push-v3"]
# One torch thread everywhere: the in-process sweep and every worker. Rows are compared bit for bit
# (action digests), and float reductions can differ with the number of intra-op threads.
ENV1 = {**ENV, "OMP_NUM_THREADS": "1"}


def _sweep(protocol, ckpt, out, *extra):
    cmd = [str(BIN / "lerobot-care-sweep"), f"--config_path={protocol}", f"--policy_path={ckpt}",
           f"--output_dir={out}", *extra]  # fmt: skip
    return subprocess.run(cmd, env=ENV1, capture_output=True, text=True, timeout=900)


# ---- parse time ---------------------------------------------------------------------------------
def test_an_unknown_executor_or_worker_count_is_named():
    with pytest.raises(ConfigError, match="executor must be one of local, ray, got 'slurm'"):
        parse_sweep_config(None, [*MW, "--executor=slurm"])
    with pytest.raises(ConfigError, match="workers must be an integer >= 1, got 0"):
        parse_sweep_config(None, [*MW, "--workers=0"])
    cfg = parse_sweep_config(None, [*MW, "--executor=ray", "--workers=4", "--ray.address=auto"])
    assert (cfg.executor, cfg.workers, cfg.ray.address) == ("ray", 4, "auto")


def test_an_unreachable_ray_address_is_named():
    from lerobot_care.evaluation.executors import _ray_init

    cfg = parse_sweep_config(None, [*MW, "--executor=ray", "--ray.address=127.0.0.1:1"])
    with pytest.raises(ConfigError, match=r"ray.address='127.0.0.1:1': cannot reach a Ray cluster there"):
        _ray_init(cfg)


def test_units_are_cut_so_that_each_worker_gets_several():
    one = parse_sweep_config(None, MW)
    four = parse_sweep_config(None, [*MW, "--workers=4"])
    assert unit_slices(one, 2, 20) == 1  # in one process a group stays whole (its prefix runs once)
    assert unit_slices(four, 2, 20) == 8 and unit_slices(four, 100, 20) == 1 and unit_slices(four, 1, 3) == 3
    parts = _slices(list(range(20)), 8)
    assert sum(parts, []) == list(range(20)) and len(parts) == 7  # ceil(20/8) = 3 per slice
    unit = Unit("care", 0, ((Episode("data_loss", 15, 0), Episode("data_loss", 15, 1)), (Episode("data_loss", 30, 0),)), True)
    assert unit.n_episodes == 3 and unit.label() == "care task 0 data_loss steps 15-30"


def test_threads_per_worker(monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    assert threads_per_worker(2) == 3
    monkeypatch.delenv("OMP_NUM_THREADS")
    assert threads_per_worker(os.cpu_count() * 2) == 1


# ---- real sweeps --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("exec")
    ckpt = save_checkpoint(tmp / "ckpt", "act", FEATURES_64, METAWORLD_ACTION, **TINY_ACT)
    proto = _protocol(tmp, batch_size=2, perturbations=["random_state"], grid=[0, 8, 16], max_episode_steps=24)
    proc = _sweep(proto, ckpt, tmp / "local")
    assert proc.returncode == 0, proc.stderr[-3000:]
    return ckpt, proto, _rows(tmp / "local" / "rows.jsonl")


def _no_duplicates(path):
    keys = [r.key for r in read_jsonl(path)]
    assert len(keys) == len(set(keys))


@pytest.mark.sim
@pytest.mark.slow
def test_local_worker_processes_write_the_same_rows(tmp_path, setup):
    ckpt, proto, ref = setup
    proc = _sweep(proto, ckpt, tmp_path / "pool", "--workers=2")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "2 local worker processes" in proc.stderr
    assert _rows(tmp_path / "pool" / "rows.jsonl") == ref
    _no_duplicates(tmp_path / "pool" / "rows.jsonl")


@pytest.mark.sim
@pytest.mark.slow
def test_ray_rows_equal_local_rows_and_a_killed_worker_loses_nothing(tmp_path, setup):
    ckpt, proto, ref = setup
    out = tmp_path / "ray"
    cmd = [str(BIN / "lerobot-care-sweep"), f"--config_path={proto}", f"--policy_path={ckpt}", f"--output_dir={out}",
           "--executor=ray", "--workers=2", "--ray.num_cpus=2"]
    proc = subprocess.Popen(cmd, env=ENV1, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    lines, killed = [], []

    def read():
        pids = []
        for line in proc.stderr:
            lines.append(line)
            if "ray worker pid" in line and not killed:
                pids.append(int(line.rsplit(" ", 1)[1]))
            if "unit done in worker pid" in line and not killed and len(pids) >= 2:
                done_by = int(line.split("unit done in worker pid ")[1].split(":")[0])
                victim = next(p for p in pids if p != done_by)  # busy with a unit right now
                os.kill(victim, signal.SIGKILL)
                killed.append(victim)

    reader = threading.Thread(target=read)
    reader.start()
    proc.wait(timeout=900)
    reader.join()
    log = "".join(lines)
    assert proc.returncode == 0, log[-3000:]
    assert killed, log[-3000:]
    assert "ray worker died" in log  # its unit ran again on a new worker
    assert _rows(out / "rows.jsonl") == ref
    _no_duplicates(out / "rows.jsonl")
