"""The node's publisher thread (``ftrm_ros.ros.outbox.Outbox``) with fake publishers: order, bounds, shedding, faults."""
import threading
import time

from ftrm_ros.ros.outbox import Outbox


class FakePublisher:
    def __init__(self, delay=0.0, fail_on=()):
        self.got, self.delay, self.fail_on = [], delay, set(fail_on)
        self.gate = threading.Event()
        self.gate.set()

    def publish(self, data):
        self.gate.wait(5)
        if self.delay:
            time.sleep(self.delay)
        if data in self.fail_on:
            raise RuntimeError(f"cannot publish {data!r}")
        self.got.append(data)


class FakeLogger:
    def __init__(self):
        self.warnings = []

    def warning(self, text):
        self.warnings.append(text)


class FakeContext:
    def __init__(self):
        self.up = True

    def ok(self):
        return self.up


def wait_until(predicate, timeout=5.0):
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.001)


def test_fifo_per_publisher_and_everything_published():
    a, b = FakePublisher(), FakePublisher()
    box = Outbox(FakeLogger(), capacity=10_000, batch=16)
    for k in range(500):
        box.put(a if k % 3 else b, k, kick=k % 50 == 0)
    box.close()
    assert a.got == [k for k in range(500) if k % 3] and b.got == [k for k in range(500) if not k % 3]
    assert box.dropped == 0 and box.published == 500 and box.idle


def test_full_outbox_sheds_the_oldest_stream_messages_only_and_counts_them():
    stream, diagnostics = FakePublisher(), FakePublisher()
    stream.gate.clear()  # the middleware stalls: nothing leaves the outbox
    box = Outbox(FakeLogger(), capacity=8, batch=1)
    box.put(stream, "s0", kick=True)
    wait_until(lambda: box.pending == 0)  # "s0" is being published (blocked at the gate)
    box.put(diagnostics, "d0", droppable=False)
    for k in range(1, 21):
        box.put(stream, f"s{k}")
    assert box.pending == 8 and box.dropped == 13  # 1 + 20 stream messages, 7 of them kept
    stream.gate.set()
    box.close()
    assert diagnostics.got == ["d0"]  # never shed
    assert stream.got == ["s0"] + [f"s{k}" for k in range(14, 21)]  # the newest survive, in order
    assert box.dropped == 13


def test_blocking_put_waits_for_room_instead_of_dropping():
    slow = FakePublisher(delay=0.002)
    box = Outbox(FakeLogger(), capacity=4, batch=2)
    for k in range(40):
        box.put(slow, k, block=True)
    box.close()
    assert slow.got == list(range(40)) and box.dropped == 0


def test_failures_are_counted_logged_once_and_the_thread_goes_on():
    pub, log = FakePublisher(fail_on={3, 7}), FakeLogger()
    box = Outbox(log, capacity=100, batch=4)
    for k in range(10):
        box.put(pub, k, kick=True)
    wait_until(lambda: box.idle)
    assert box.alive  # a failed publish does not end the thread
    box.close()
    assert pub.got == [0, 1, 2, 4, 5, 6, 8, 9] and box.errors == 2 and not box.alive
    assert len(log.warnings) == 1 and "cannot publish 3" in log.warnings[0] and "cannot publish 7" in box.last_error


def test_nothing_is_published_into_a_shut_down_context():
    pub, context = FakePublisher(), FakeContext()
    pub.gate.clear()
    box = Outbox(FakeLogger(), context=context, capacity=100, batch=1)
    for k in range(5):
        box.put(pub, k, kick=True)
    wait_until(lambda: box.pending == 4)  # 0 is at the gate
    context.up = False  # SIGINT: rclpy shut the context down
    pub.gate.set()
    box.close()
    assert pub.got == [0] and box.errors == 0 and box.pending == 0


def test_idle_means_nothing_waiting_and_nothing_in_flight():
    pub = FakePublisher()
    pub.gate.clear()
    box = Outbox(FakeLogger(), capacity=100, batch=4)
    assert box.idle
    box.put(pub, 1, kick=True)
    wait_until(lambda: box.pending == 0)
    assert not box.idle  # taken, but still being published: a direct publish now could overtake it
    pub.gate.set()
    wait_until(lambda: box.idle)
    box.close()
