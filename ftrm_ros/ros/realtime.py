"""What real-time ROS code does to its control thread (as ros2_control's ``realtime_tools``):
SCHED_FIFO priority, locked memory, and a wait that spins for the last stretch before a deadline.

Each is opt-in (``sim.realtime_priority``, ``sim.lock_memory``, ``sim.spin_before_deadline``)
and each refusal by the OS comes back as a warning text instead of an exception: a simulator on
a desktop without rtprio limits must still run. Always on, since they need no privilege: the
physics thread's timer slack and, once the node is built, a quieter garbage collector
(:func:`quiet_collector`). BENCHMARKS.md has the A/B measurements.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import threading
import time

MCL_CURRENT, MCL_FUTURE = 1, 2
PR_SET_TIMERSLACK = 29  # <linux/prctl.h>


def set_timer_slack(nanoseconds: int = 1) -> str | None:
    """Set the calling thread's timer slack (Linux ``prctl(PR_SET_TIMERSLACK)``): how much later
    than asked the kernel may end its sleeps, to batch wake-ups (50 µs by default; SCHED_FIFO
    threads have none). Needs no privilege. None on success, else why not (never raises)."""
    if not os.path.exists("/proc/self/timerslack_ns"):
        return "timer slack is a Linux setting"
    try:
        libc = ctypes.CDLL(None, use_errno=True)  # this process's C library, no ldconfig lookup
        done = libc.prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(max(1, int(nanoseconds))), 0, 0, 0)
    except (OSError, AttributeError) as err:
        return f"prctl is not available ({err})"
    if done != 0:
        return f"prctl(PR_SET_TIMERSLACK) refused ({os.strerror(ctypes.get_errno())})"
    return None


def set_fifo_priority(priority: int) -> str | None:
    """Give the calling thread SCHED_FIFO at ``priority`` (1..99); 0 leaves it alone.

    Returns None on success, else why not (no CAP_SYS_NICE / ``ulimit -r`` too low, or no
    SCHED_FIFO on this OS). On Linux, pid 0 of ``sched_setscheduler`` is the calling thread."""
    if priority <= 0:
        return None
    if not hasattr(os, "sched_setscheduler"):
        return "SCHED_FIFO is not available on this OS"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
    except OSError as err:
        return (f"SCHED_FIFO priority {priority} refused ({err.strerror}): run with CAP_SYS_NICE or an "
                f"rtprio limit >= {priority} (/etc/security/limits.conf), e.g. as ros2_control documents")
    return None


def fifo_priority() -> int:
    """The calling thread's SCHED_FIFO priority, 0 if it is not SCHED_FIFO."""
    if not hasattr(os, "sched_getscheduler") or os.sched_getscheduler(0) != os.SCHED_FIFO:
        return 0
    return os.sched_getparam(0).sched_priority


def lock_memory() -> str | None:
    """``mlockall(MCL_CURRENT | MCL_FUTURE)``: no page fault ever stalls the loop. None on
    success, else why not (usually the memlock limit, ``ulimit -l``)."""
    libc_name = ctypes.util.find_library("c")
    if libc_name is None:
        return "mlockall is not available (no C library found)"
    libc = ctypes.CDLL(libc_name, use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        return (f"mlockall refused ({os.strerror(err)}): raise the memlock limit (ulimit -l unlimited) "
                "or grant CAP_IPC_LOCK")
    return None


#: Allocations between two young-generation collections after :func:`quiet_collector` (Python's
#: default is 700).
GC_THRESHOLD0 = 7000


def quiet_collector(threshold0: int = GC_THRESHOLD0) -> None:
    """Make the cyclic garbage collector's pauses of the whole process (it holds the GIL, so every
    thread waits) shorter and rarer, once start-up is over: the garbage of start-up is collected,
    then ``gc.freeze()`` moves every object alive now (modules, the node, its models) to a
    generation no collection walks, and the young generation is collected every ``threshold0``
    allocations instead of 700. Garbage cycles made later are still collected. ``sim`` calls it
    when the node is built, before its physics thread starts (``SimNode(before_loop=…)``), so the
    one full collection does not hold up the loop. Measured in the node recording in real time
    (BENCHMARKS.md): a full collection 50 ms -> 3 ms, young collections 5 -> 1.2 a second."""
    gc.collect()
    gc.freeze()
    _, threshold1, threshold2 = gc.get_threshold()
    gc.set_threshold(int(threshold0), threshold1, threshold2)


def wait_until(deadline: float, stop: threading.Event, spin_s: float = 0.0) -> bool:
    """Sleep until the monotonic time ``deadline``, the last ``spin_s`` seconds busy-waiting
    (a sleep's wake-up is late by the scheduler's latency; a spin is not, at the price of CPU).
    Returns early, True, when ``stop`` is set."""
    rest = deadline - time.monotonic() - spin_s
    if rest > 0 and stop.wait(rest):
        return True
    while time.monotonic() < deadline:
        if stop.is_set():
            return True
    return stop.is_set()
