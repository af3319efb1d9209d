"""The installed `sweep --scheduler ADDRESS` on a real Dask cluster: a `dask scheduler` and two
`dask worker` processes (the `dask` CLI of the environment), as docs/sweep.md sets one up.

Oracles: the serial backend's CSV of the same grid, byte for byte (the rows are computed from
their parameters alone, so where they ran must not change a digit), and the workers' own record
of what they executed (``WorkerState.log``: every chunk task ran on one of the two workers, and
both did some). An unreachable scheduler is refused with exit 2 and one line naming it.
"""
import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ftrm_ros.testing import child_env, executable, kill_group, spawn

distributed = pytest.importorskip("dask.distributed", reason="--scheduler needs dask.distributed (optional)")

DASK = Path(sys.executable).with_name("dask")  # the environment's `dask` CLI, beside its python
GRID = ["--grid", "disturbance.frequency=5,15", "--grid", "gamma=0.001:0.003:2", "--set", "acceleration=0.5",
        "--duration", "1.5", "--dt", "0.001"]
CHUNKS = 4  # --chunk-size 1: one task per row


def wait_for_file(path: Path, procs: list, timeout: float = 60.0) -> dict:
    """The scheduler file's JSON once it is complete; fails early if a process of ``procs`` died."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        dead = [p.args for p in procs if p.poll() is not None]
        assert not dead, f"exited before {path.name} was written: {dead}"
        try:
            info = json.loads(path.read_text())
            if "address" in info:
                return info
        except (OSError, ValueError):  # not there yet, or half written
            pass
        time.sleep(0.05)
    raise AssertionError(f"{path} not written within {timeout} s")


@pytest.fixture
def cluster(tmp_path):
    """(address, client) of a scheduler on 127.0.0.1 (port 0: a free one) with two one-thread
    workers, all in their own process groups, killed with them at the end."""
    scheduler_file = tmp_path / "scheduler.json"
    env = child_env(0)
    procs = []
    logs = []
    try:
        def start(name, *args):
            log = open(tmp_path / f"{name}.log", "w")
            logs.append(log)
            procs.append(spawn([DASK, *args], env, stdout=log, stderr=subprocess.STDOUT, cwd=tmp_path))

        start("scheduler", "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
              "--scheduler-file", scheduler_file)
        for k in (1, 2):
            start(f"worker{k}", "worker", "--scheduler-file", scheduler_file, "--nworkers", "1", "--nthreads", "1",
                  "--no-dashboard", "--host", "127.0.0.1", "--name", f"w{k}")
        address = wait_for_file(scheduler_file, procs)["address"]
        assert address.startswith("tcp://127.0.0.1:")
        with distributed.Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=120)
            yield address, client
    finally:
        for proc in reversed(procs):
            kill_group(proc)
        for log in logs:
            log.close()


def executed_chunks(client) -> dict[str, set]:
    """Worker address → keys of the sweep's chunk tasks it executed (executing → memory)."""
    def executed(dask_worker):
        return sorted({str(entry[0]) for entry in dask_worker.state.log
                       if len(entry) > 2 and entry[1] == "executing" and entry[2] == "memory"
                       and str(entry[0]).startswith("_run_chunk")})
    return {worker: set(keys) for worker, keys in client.run(executed).items()}


def run_sweep(*args, timeout=180):
    return subprocess.run([str(executable("sweep")), *map(str, args)], env=child_env(0), capture_output=True,
                          text=True, timeout=timeout)


@pytest.mark.timeout(300)
def test_sweep_on_a_dask_scheduler_and_two_workers_equals_serial(cluster, tmp_path):
    address, client = cluster
    assert executed_chunks(client) == {w: set() for w in client.scheduler_info()["workers"]}  # nothing yet
    out = tmp_path / "cluster.csv"
    proc = run_sweep(*GRID, "--scheduler", address, "--chunk-size", "1", "--out", out)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "sweep: 4 runs in" in proc.stderr and f"(dask on {address}, {CHUNKS} chunks)" in proc.stderr
    serial = run_sweep(*GRID, "--backend", "serial", "--quiet", "--out", tmp_path / "serial.csv")
    assert serial.returncode == 0, serial.stderr
    text = out.read_text(encoding="utf-8")
    assert text == (tmp_path / "serial.csv").read_text(encoding="utf-8")  # every digit
    assert len(text.splitlines()) == 1 + 4 and ",disturbance.frequency," in text.splitlines()[0]
    # The cluster's workers did the runs: four distinct chunk tasks between them (the scheduler may
    # give all four to one worker, so how they are shared is not asserted).
    done = executed_chunks(client)
    assert len(done) == 2, done
    assert sum(len(keys) for keys in done.values()) == CHUNKS
    assert len(set().union(*done.values())) == CHUNKS


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_scheduler_exits_2_with_one_line_naming_it(tmp_path):
    address = f"tcp://127.0.0.1:{free_port()}"  # bound and released: nobody listens there
    out = tmp_path / "never.csv"
    proc = run_sweep(*GRID, "--scheduler", address, "--connect-timeout", "1", "--out", out, timeout=60)
    assert proc.returncode == 2 and proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"sweep: error: cannot reach the Dask scheduler at {address} within 1 s"), lines
    assert not out.exists()
