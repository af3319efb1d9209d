"""The node's publisher thread: publishes the CDR bytes the physics thread hands over while the
middleware is slow (``SimNode._send``), bounded, in order, shedding only high-rate streams."""
from __future__ import annotations

import collections
import threading

#: Messages waiting for the publisher thread (~25 ms of output at 1 kHz): past this the oldest
#: are dropped and counted (real time: live streams stay fresh, latency bounded), or the physics
#: thread waits for room (as fast as possible, where no message may be lost).
OUTBOX_CAPACITY = 128
#: Wake the publisher thread once this many messages are waiting (besides once a tick); it also
#: takes at most this many at a time, so the others stay droppable.
OUTBOX_BATCH = 16


class Outbox:
    """Publishes on its own thread the CDR bytes the physics thread hands over (``SimNode._publish``).

    A publish can stall in the middleware for long stretches: after a subscriber process is
    SIGKILLed, Fast DDS re-creates its dead shared-memory port on every send until the dead
    participant's lease expires (20 s by default), and a publish then takes ~110 µs instead of
    ~17 µs (RELIABILITY.md, bug 6). rclpy holds the GIL while it publishes, so this thread does
    not give the loop CPU for free; what it gives is that the physics thread no longer waits for
    each publish in turn (it takes the GIL back within the 0.2 ms switch interval) and that what
    cannot be published in time is shed here instead of delaying the simulation. The node
    diverts to it only while publishing is slow (the hand-over costs ~5 points of a core at
    1 kHz). FIFO, so every topic keeps its order; at most ``batch`` messages are taken at a time,
    so waiting ones stay droppable and latency stays bounded. Bounded by ``capacity``: in real
    time the oldest waiting *droppable* message (the high-rate streams) is dropped and counted
    (``dropped``) — diagnostics, margins and markers are kept; with ``block=True`` (as fast as
    possible) ``put`` waits for room instead. Messages still waiting when the context is shut
    down (SIGINT/SIGTERM) are discarded uncounted: nobody can receive them any more.
    """

    def __init__(self, logger, context=None, capacity: int = OUTBOX_CAPACITY, batch: int = OUTBOX_BATCH):
        self._pending: collections.deque = collections.deque()
        self._cond = threading.Condition()
        self._capacity = capacity
        self._batch = batch
        self._closing = False
        self._busy = False
        self._logger = logger
        self._context = context
        self.dropped = 0
        self.published = 0
        self.errors = 0
        self.last_error: str = ""
        self._thread = threading.Thread(target=self._run, name="ftrm-publisher", daemon=True)
        self._thread.start()

    def put(self, publisher, data: bytes, *, droppable: bool = True, block: bool = False,
            kick: bool = False) -> None:
        with self._cond:
            while block and len(self._pending) >= self._capacity and not self._closing and self.alive:
                self._cond.notify()
                self._cond.wait(0.1)
            if len(self._pending) >= self._capacity:
                self._drop_oldest()
            self._pending.append((publisher, data, droppable))
            if kick or len(self._pending) >= self._batch:
                self._cond.notify()

    def _drop_oldest(self) -> None:
        for index, entry in enumerate(self._pending):
            if entry[2]:
                del self._pending[index]
                self.dropped += 1
                return

    def kick(self) -> None:
        """Wake the publisher thread if anything waits (once a tick, from the physics thread)."""
        with self._cond:
            if self._pending:
                self._cond.notify()

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._pending and not self._closing:
                    self._cond.wait()
                if not self._pending:
                    return
                batch = [self._pending.popleft() for _ in range(min(self._batch, len(self._pending)))]
                self._busy = True
                self._cond.notify_all()  # a blocked ``put`` has room again
            try:
                self._publish_batch(batch)
            finally:
                with self._cond:
                    self._busy = False

    def _publish_batch(self, batch: list) -> None:
        for publisher, data, _ in batch:
            if self._context is not None and not self._context.ok():
                return  # shut down: nobody can receive these any more
            try:
                publisher.publish(data)
                self.published += 1
            except Exception as exc:  # noqa: BLE001 - counted and reported, never fatal
                self.errors += 1
                self.last_error = f"{type(exc).__name__}: {exc}"
                if self.errors == 1 and not self._closing:
                    try:
                        self._logger.warning(f"publishing failed (counted in diagnostics): {self.last_error}")
                    except Exception:  # noqa: BLE001 - the logger must not end the thread
                        pass

    @property
    def pending(self) -> int:
        return len(self._pending)

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    @property
    def idle(self) -> bool:
        """Nothing waiting and nothing being published (so a direct publish keeps the order)."""
        with self._cond:
            return not self._pending and not self._busy

    def close(self, timeout: float = 5.0) -> None:
        """Publish what waits (unless the context is shut down), then stop the thread (idempotent)."""
        with self._cond:
            self._closing = True
            if self._context is not None and not self._context.ok():
                self._pending.clear()
            self._cond.notify_all()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout)
        with self._cond:  # left behind by a publisher stuck past the timeout: counted, not hidden
            self.dropped += sum(1 for _ in self._pending)
            self._pending.clear()
