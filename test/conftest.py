"""Shared test set-up. Every ROS test runs in its own domain, with localhost discovery only."""
import os
import threading
import time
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


def pytest_collection_modifyitems(config, items):
    """Mark every test by the folder it lives in (``unit``, ``ros``, ``system``): ``-m unit`` runs
    the ROS-free tests alone, ``-m "not system"`` skips the ones that start executables."""
    for item in items:
        folder = Path(str(item.fspath)).parent.name
        if folder in ("unit", "ros", "system"):
            item.add_marker(getattr(pytest.mark, folder))
