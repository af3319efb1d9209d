"""Shared test set-up. Every ROS test runs in its own domain, with localhost discovery only."""
import fcntl
import json
import os
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from hypothesis import settings

from ftrm_ros.testing import MAX_DOMAIN_ID, reserve_domain_id  # noqa: F401 - MAX_DOMAIN_ID for tests

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

# CI (CI=true) runs the property tests derandomised, so a submission's result is reproducible;
# developers' runs keep exploring new examples (and the failures they find go in as tests).
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")

# Domain ids 1..101 (above 101 a domain's DDS ports can fall in the kernel's ephemeral range),
# each reserved for this process's lifetime with a lock file, so that concurrent test runs and
# bench scripts on one machine never share a domain: ``ftrm_ros.testing.reserve_domain_id``.
next_domain_id = reserve_domain_id


class RosHarness:
    """A private rclpy context and domain, an executor thread, and helpers that wait on events."""

    def __init__(self):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        self.domain_id = next_domain_id()
        self.context = Context()
        rclpy.init(context=self.context, domain_id=self.domain_id)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.nodes = []
        self._stop = threading.Event()
        self.error = None
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while not self._stop.is_set() and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception as exc:  # noqa: BLE001 - shutdown races end the loop
                if not self._stop.is_set():
                    self.error = exc
                return

    def add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def probe(self, name="probe"):
        from rclpy.node import Node
        return self.add(Node(name, context=self.context))

    def wait_for(self, predicate, timeout=10.0, event=None, what="condition"):
        """Wait until predicate() is true, woken by ``event`` (set by callbacks) or every 20 ms."""
        deadline = time.monotonic() + timeout
        while not predicate():
            if self.error is not None:
                raise AssertionError(f"the executor thread failed: {self.error!r}") from self.error
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}")
            if event is not None:
                event.wait(min(remaining, 0.02))
                event.clear()
            else:
                time.sleep(0.02)

    def close(self):
        self._stop.set()
        self._thread.join(timeout=5)
        for node in self.nodes:
            close = getattr(node, "close", None)
            if close:
                close()
            node.destroy_node()
        self.executor.shutdown()
        self.context.try_shutdown()


def call_service(client, request, timeout=10.0, idempotent=False):
    """Call a service from the test thread while the harness's executor spins; return the reply.

    ``wait_for_service`` sees the server's request reader only: a reply sent before the server
    has matched this client's reply reader is lost (DDS discovery of a fresh client). So an
    ``idempotent`` call (a query) is repeated every 3 s until a reply comes, within ``timeout``;
    any other is sent once."""
    assert client.wait_for_service(timeout_sec=timeout), f"service {client.srv_name} not available"
    deadline = time.monotonic() + timeout
    while True:
        future = client.call_async(request)
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        remaining = deadline - time.monotonic()
        if done.wait(min(3.0, remaining) if idempotent else remaining):
            return future.result()
        client.remove_pending_request(future)
        assert idempotent and time.monotonic() < deadline, f"no reply from {client.srv_name}"


def start_sim(ros, **params):
    """A ``SimNode`` with ``params`` (name: value) in the harness's context, spun by its executor."""
    from rclpy.parameter import Parameter

    from ftrm_ros.ros.node import SimNode
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return ros.add(SimNode(context=ros.context, parameter_overrides=overrides))


def record_short_run(path):
    """Record 1 s of the default scenario with the installed ``sim`` (100 Hz streams, 0.4 × real
    time, so that the recorder's ``record.flush_period`` writes several chunks) to ``path``."""
    import subprocess

    from ftrm_ros.testing import child_env, executable
    proc = subprocess.run([str(executable("sim")), "--ros-args", "-p", "sim.duration:=1.0", "-p",
                           "sim.realtime_factor:=0.4", "-p", "sim.publish_rate:=100.0", "-p", f"record.path:={path}"],
                          env=child_env(next_domain_id()), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return path


class Collector:
    """Subscribes to a topic and keeps every message; ``event`` wakes waiters."""

    def __init__(self, node, msg_type, topic, qos=100):
        self.messages = []
        self.event = threading.Event()
        node.create_subscription(msg_type, topic, self._on, qos)

    def _on(self, msg):
        self.messages.append(msg)
        self.event.set()


@pytest.fixture
def ros():
    harness = RosHarness()
    yield harness
    harness.close()


@dataclass(frozen=True)
class FiguresRun:
    """One run of the installed ``figures`` executable: its ``--out`` folder (nothing else in
    it), its exit status and its stderr."""
    out: Path
    returncode: int
    stderr: str

    def imported_modules(self) -> set[str]:
        """The modules the run imported (its processes' ``PYTHONPROFILEIMPORTTIME`` lines on
        stderr, ``import time: self | cumulative | module``); empty without that log."""
        return {line.rsplit("|", 1)[1].strip() for line in self.stderr.splitlines()
                if line.startswith("import time:") and "|" in line}


def run_figures_once(tmp_path_factory, name, *args, env=None, timeout=300.0) -> FiguresRun:
    """``figures --out <run>/<name>/figs ARGS`` (the installed launcher, a subprocess with
    ``child_env`` and ``env`` on top), once per pytest run: the first caller runs it under an
    exclusive lock on ``<run>/<name>.lock`` and stores the exit status and stderr beside the
    folder; every later caller, in this process or another pytest-xdist worker of the same run
    (``<run>`` is then the workers' common base temp folder), waits for the lock and reads them.
    A run that raised (a timeout) stores nothing, so the next caller runs it again."""
    from ftrm_ros.testing import child_env, executable
    base = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        base = base.parent  # <run>/popen-gwN -> <run>, shared by the workers
    out, result = base / name / "figs", base / f"{name}.json"
    with open(base / f"{name}.lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file is closed
        if not result.exists():
            done = subprocess.run([str(executable("figures")), "--out", str(out), *map(str, args)],
                                  env={**child_env(), **(env or {})}, capture_output=True, text=True,
                                  timeout=timeout)
            result.write_text(json.dumps({"returncode": done.returncode, "stderr": done.stderr}))
        stored = json.loads(result.read_text())
    return FiguresRun(out, stored["returncode"], stored["stderr"])


@pytest.fixture(scope="session")
def figures_run(tmp_path_factory):
    """The installed ``figures`` with its defaults (both forcings, worker processes), ``--quiet``,
    logging every import (``PYTHONPROFILEIMPORTTIME``): test_figures.py checks the numbers in its
    files and that it never imported ROS. One run per pytest run, shared by the xdist workers."""
    return run_figures_once(tmp_path_factory, "figures_default", "--quiet",
                            env={"PYTHONPROFILEIMPORTTIME": "1"}, timeout=300)


@pytest.fixture(scope="session")
def figures_serial_run(tmp_path_factory):
    """The installed ``figures --forcing corrected --serial`` (no worker processes), with its
    messages: test_tools_cli.py checks what it says and writes, test_figures.py that its Fig. 8
    equals the worker processes' (``figures_run``) byte for byte. One run per pytest run."""
    return run_figures_once(tmp_path_factory, "figures_corrected_serial", "--forcing", "corrected", "--serial",
                            timeout=200)


def xdist_run_dir(config) -> Path | None:
    """The base temp folder of this pytest run that its pytest-xdist workers share (each worker's
    own is ``<run>/popen-gwN``); None outside a worker."""
    if not os.environ.get("PYTEST_XDIST_WORKER") or not config.option.basetemp:
        return None
    return Path(config.option.basetemp).parent


def runs_alone(item) -> bool:
    """Whether ``item`` runs rclpy nodes in the test process (it uses the ``ros`` fixture): under
    pytest-xdist such a test runs while no test of the other worker does."""
    return "ros" in getattr(item, "fixturenames", ())


class _Turn:
    """This worker's hold on the run's test lock (``<run>/xdist-tests.lock``): shared by the
    tests that may run beside another, exclusive for those that run alone. A gate lock gives an
    exclusive request priority (while one waits or holds, no new shared holder starts). Closing
    the files releases both, also when the worker dies."""

    def __init__(self, run_dir: Path, alone: bool):
        self.alone = alone
        self._gate = open(run_dir / "xdist-gate.lock", "a")  # noqa: SIM115 - held until release()
        self._tests = open(run_dir / "xdist-tests.lock", "a")  # noqa: SIM115
        fcntl.flock(self._gate, fcntl.LOCK_EX)
        fcntl.flock(self._tests, fcntl.LOCK_EX if alone else fcntl.LOCK_SH)
        if not alone:
            fcntl.flock(self._gate, fcntl.LOCK_UN)

    def release(self):
        self._tests.close()
        self._gate.close()


_turn: _Turn | None = None


@pytest.hookimpl(hookwrapper=True, tryfirst=True)
def pytest_runtest_protocol(item, nextitem):
    """Under pytest-xdist (``make test``: ``-n 2``) a test that runs rclpy nodes in the test
    process (``runs_alone``: the node's 1 kHz loop, its executor and the probe share that
    process) runs while the other worker runs nothing, as in a serial run; the others run two
    at a time. Beside a CPU-heavy test on a loaded 2-core machine such a node falls behind real
    time and sheds stream messages, which a test that counts them must not see.

    A shared turn is taken for each test (so that an exclusive request waits for one test at
    most); an exclusive one is kept while this worker's next test runs alone too, and
    ``pytest_collection_modifyitems`` puts those tests first, so that they run as one block.
    The wait for a turn is outside the test's pytest-timeout (this wrapper runs first). A no-op
    without xdist."""
    global _turn
    run_dir = xdist_run_dir(item.config)
    if run_dir is None:
        yield
        return
    alone = runs_alone(item)
    if _turn is not None and _turn.alone != alone:
        _turn.release()
        _turn = None
    if _turn is None:
        _turn = _Turn(run_dir, alone)
    try:
        yield
    finally:
        if not (alone and nextitem is not None and runs_alone(nextitem)):
            _turn.release()
            _turn = None


def pytest_collection_modifyitems(config, items):
    """Mark every test by the folder it lives in (``unit``, ``ros``, ``system``): ``-m unit`` runs
    the ROS-free tests alone, ``-m "not system"`` skips the ones that start executables."""
    for item in items:
        folder = Path(str(item.fspath)).parent.name
        if folder in ("unit", "ros", "system"):
            item.add_marker(getattr(pytest.mark, folder))
    if xdist_run_dir(config) is not None:  # the tests that run alone first, in their order
        items.sort(key=lambda item: not runs_alone(item))
