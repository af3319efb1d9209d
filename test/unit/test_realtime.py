"""The physics thread's real-time helpers (ftrm_ros/ros/realtime.py), checked against what the
kernel reports back (``prctl(PR_GET_TIMERSLACK)``, ``sched_getscheduler``), never against timing."""
import ctypes
import ctypes.util
import os
import subprocess
import sys
import threading

import pytest

from ftrm_ros.ros import realtime

PR_GET_TIMERSLACK = 30

linux = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="prctl and SCHED_FIFO are Linux's")


def in_thread(function):
    """Run ``function`` in a new thread (the helpers act on the calling thread) and return its result."""
    out = {}
    thread = threading.Thread(target=lambda: out.update(result=function()))
    thread.start()
    thread.join()
    return out["result"]


@linux
def test_timer_slack_is_set_for_the_calling_thread_only():
    libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
    before = libc.prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0)
    refused, slack = in_thread(lambda: (realtime.set_timer_slack(1), libc.prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0)))
    assert refused is None and slack == 1
    assert libc.prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0) == before  # this thread kept its own


@linux
def test_fifo_priority_is_granted_or_refused_with_the_reason():
    """Granted (the thread then reports SCHED_FIFO at that priority) or refused with a text naming
    what to change; 0 leaves the thread alone."""
    def attempt():
        refused = realtime.set_fifo_priority(10)
        return refused, realtime.fifo_priority(), os.sched_getscheduler(0)
    refused, priority, policy = in_thread(attempt)
    if refused is None:
        assert priority == 10 and policy == os.SCHED_FIFO
    else:
        assert "SCHED_FIFO priority 10 refused" in refused and "rtprio" in refused
        assert priority == 0 and policy != os.SCHED_FIFO
    assert in_thread(lambda: (realtime.set_fifo_priority(0), realtime.fifo_priority())) == (None, 0)


def test_wait_until_returns_early_when_stopped():
    """A set stop event ends the wait at once, and says so; a deadline in the past returns False."""
    stop = threading.Event()
    assert realtime.wait_until(0.0, stop) is False
    stop.set()
    assert realtime.wait_until(float("inf"), stop, spin_s=0.001) is True


QUIET_COLLECTOR_CHILD = """
import gc, weakref
gc.disable()                                  # no automatic collection before the call
from ftrm_ros.ros import realtime
class Node:
    pass
kept = Node(); kept.me = kept                 # alive at start-up: frozen
litter = Node(); litter.me = litter           # start-up's garbage: collected, not frozen
gone = weakref.ref(litter)
del litter
realtime.quiet_collector(5000)
gc.enable()
assert gone() is None
assert gc.get_freeze_count() > 1000, gc.get_freeze_count()
assert gc.get_threshold()[0] == 5000
cycle = Node(); cycle.me = cycle              # garbage after start-up, only the collector frees it
dead = weakref.ref(cycle)
del cycle
junk = [[] for _ in range(2000)]              # fewer allocations than the new threshold
assert dead() is not None
junk += [[] for _ in range(8000)]             # past it: collected without a gc.collect() call
assert dead() is None
print("ok")
"""


def test_quiet_collector_freezes_start_up_objects_and_still_collects_cycles():
    """In a fresh interpreter (the collector is process-wide): start-up's garbage cycles are
    collected, what is alive is frozen, the young generation waits for ``threshold0``
    allocations, and a garbage cycle made afterwards is still freed by the automatic collection."""
    done = subprocess.run([sys.executable, "-c", QUIET_COLLECTOR_CHILD], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr
