"""A live Foxglove WebSocket server that forwards the CDR bytes the node publishes.

:class:`FoxgloveLive` has the shape of the node's recorder (``add_topic``, ``write``,
``write_rows``, ``close``), so the node hands both the very same CDR payloads: the rows of
:mod:`ftrm_ros.bag.cdr` or the bytes of ``rclpy.serialization.serialize_message``. No ROS graph
is involved; the Foxglove app connects straight to the server (``ws://host:port``).

Built on foxglove-sdk (0.30.3), whose server runs on its own Rust (tokio) threads:

- one private ``foxglove.Context`` per instance, so two sinks in one process never share
  channels, and a channel logs only to this server;
- ``foxglove.start_server(name, host, port, context, server_listener, capabilities=[Time])``
  binds the port when called (``port`` 0: the OS picks a free one, :attr:`FoxgloveLive.port`
  says which); a port in use raises :class:`FoxgloveLiveError` naming it;
- one ``foxglove.Channel(topic, message_encoding="cdr", schema=Schema(name="pkg/msg/Type",
  encoding="ros2msg", data=<definition>))`` per topic, the schema text being
  :func:`ftrm_ros.bag.writer.message_definition`: the same Schema a recording holds, which is
  what Foxglove needs to decode ``cdr``;
- ``Channel.log(payload, log_time=t)``: ``t`` is the simulation time [ns], the recording's
  ``log_time``; the server sends it as the message-data timestamp (WebSocket protocol: opcode
  0x01, uint32 subscription id, uint64 timestamp, payload; little endian). The server also
  advertises the ``time`` capability and broadcasts the latest simulation time, so Foxglove's
  clock follows the simulation without a ``/clock`` subscription.

Cost and blocking: ``Channel.log`` copies the payload into the queue of each subscribed client
and returns (no network I/O on the caller's thread); a client whose queue
(``message_backlog_size`` messages, default 1024) is full loses its oldest data messages, so a
slow or stalled client never blocks the caller. With no subscriber on a topic,
:meth:`FoxgloveLive.write_rows` returns before touching a row. A client that disconnects is the
server's business: nothing here raises for it. The server speaks the ``foxglove.sdk.v1``
WebSocket subprotocol (it refuses ``foxglove.websocket.v1`` with HTTP 400 in 0.30.3).
"""
from __future__ import annotations

import threading
from typing import Any

import foxglove
import numpy as np
from foxglove.websocket import Capability

from ftrm_ros.bag.writer import message_definition, message_type_name

SUBPROTOCOL = "foxglove.sdk.v1"  # what the foxglove-sdk 0.30.3 server accepts


class FoxgloveLiveError(RuntimeError):
    """The live server could not start (e.g. its port is in use); names host and port."""

    def __init__(self, message: str, port: int):
        super().__init__(message)
        self.port = port


class _Listener(foxglove.websocket.ServerListener):
    """Counts subscribed clients per topic (called on the server's threads, with the GIL)."""

    def __init__(self) -> None:
        self.counts: dict[str, int] = {}
        self.changed = threading.Condition()

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self.changed:
            self.counts[channel.topic] = self.counts.get(channel.topic, 0) + 1
            self.changed.notify_all()

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        with self.changed:
            self.counts[channel.topic] = max(0, self.counts.get(channel.topic, 0) - 1)
            self.changed.notify_all()


def _check_port(port: Any) -> int:
    if isinstance(port, bool) or not isinstance(port, int | np.integer) or not 0 <= int(port) <= 65535:
        raise FoxgloveLiveError(f"Foxglove port must be an integer in 0..65535, got {port!r}", port)
    return int(port)


class FoxgloveLive:
    """A Foxglove WebSocket server on ``host:port`` (port 0: a free one) streaming CDR channels.

    Thread-safe: ``write``/``write_rows`` may be called from any thread. Every method returns
    quickly (:meth:`close` within the SDK's shutdown of its server threads).
    """

    def __init__(self, port: int, host: str = "127.0.0.1", name: str = "ftrm_sim",
                 message_backlog_size: int | None = None):
        port = _check_port(port)
        self._context = foxglove.Context()
        self._listener = _Listener()
        self._channels: dict[str, foxglove.Channel] = {}
        self._closed = False
        self._latest_ns = -1
        try:
            self._server = foxglove.start_server(
                name=name, host=host, port=port, context=self._context,
                server_listener=self._listener, capabilities=[Capability.Time],
                message_backlog_size=message_backlog_size)
        except RuntimeError as exc:  # the SDK's FoxgloveError: "Failed to bind port: ..."
            raise FoxgloveLiveError(f"cannot start the Foxglove server on {host}:{port}: {exc}", port) from exc
        self._port = int(self._server.port)  # the server reports 0 once stopped: keep it
        self.host = host

    @property
    def port(self) -> int:
        """The TCP port the server is bound to."""
        return self._port

    @property
    def url(self) -> str:
        """``ws://host:port``, what the Foxglove app opens (Open connection → Foxglove WebSocket)."""
        return f"ws://{self.host}:{self._port}"

    def add_topic(self, topic: str, msg_class: type) -> None:
        """Advertise ``topic`` with the ``ros2msg`` schema of ``msg_class`` and encoding ``cdr``.

        Raises ``ValueError`` for an empty or duplicate topic, ``TypeError`` for a class that is
        not a ROS 2 message, :class:`ftrm_ros.bag.writer.DefinitionNotFoundError` for an unknown
        type, ``RuntimeError`` once closed.
        """
        if self._closed:
            raise RuntimeError("the Foxglove server is closed")
        if not isinstance(topic, str) or not topic:
            raise ValueError(f"topic must be a non-empty string, got {topic!r}")
        if topic in self._channels:
            raise ValueError(f"topic {topic!r} was already added")
        type_name = message_type_name(msg_class)
        schema = foxglove.Schema(name=type_name, encoding="ros2msg",
                                 data=message_definition(type_name).encode("utf-8"))
        self._channels[topic] = foxglove.Channel(topic, message_encoding="cdr", schema=schema,
                                                 context=self._context)

    def _channel(self, topic: str) -> foxglove.Channel:
        channel = self._channels.get(topic)
        if channel is None:
            raise KeyError(f"topic {topic!r} was not added with add_topic()")
        return channel

    def has_subscribers(self, topic: str | None = None) -> bool:
        """Whether a client is subscribed to ``topic`` (``None``: to any topic). Cheap."""
        if self._closed:
            return False
        if topic is not None:
            return self._channel(topic).has_sinks()
        return any(channel.has_sinks() for channel in self._channels.values())

    def wait_for_subscriber(self, topic: str, timeout: float, subscribed: bool = True) -> bool:
        """Block until a client is subscribed to ``topic`` (``subscribed=False``: until none is),
        or ``timeout`` [s]; returns whether that happened. Messages written once it returns True
        reach the client: the SDK registers a subscription before it reports it."""
        self._channel(topic)
        with self._listener.changed:
            return self._listener.changed.wait_for(
                lambda: (self._listener.counts.get(topic, 0) > 0) == subscribed, timeout)

    def _advance_time(self, log_time_ns: int) -> None:
        """Broadcast the simulation time to clients (the ``time`` capability) when it advanced."""
        if log_time_ns > self._latest_ns:
            self._latest_ns = log_time_ns
            self._server.broadcast_time(log_time_ns)

    def write(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """Send one CDR payload on ``topic`` with timestamp ``log_time_ns`` (simulation time [ns],
        integer >= 0). A no-op when nobody is subscribed or after :meth:`close`. Raises for
        programming errors only: an unknown topic (``KeyError``), a bad time or payload type."""
        channel = self._channel(topic)
        if isinstance(log_time_ns, bool) or not isinstance(log_time_ns, int | np.integer):
            raise TypeError(f"topic {topic!r}: log_time_ns must be integer nanoseconds, got {log_time_ns!r}")
        if log_time_ns < 0:
            raise ValueError(f"topic {topic!r}: log_time_ns must be >= 0, got {log_time_ns}")
        if not isinstance(data, bytes | bytearray | memoryview):
            raise TypeError(f"topic {topic!r}: data must be CDR bytes, got {type(data).__name__}")
        if self._closed or not channel.has_sinks():
            return
        channel.log(bytes(data), log_time=int(log_time_ns))
        self._advance_time(int(log_time_ns))

    def write_rows(self, topic: str, rows: np.ndarray, log_times_ns: Any) -> int:
        """Send N CDR payloads at once: row i of the ``(N, size)`` uint8 C-contiguous ``rows`` with
        timestamp ``log_times_ns[i]`` (as :meth:`ftrm_ros.bag.writer.McapRecorder.write_rows`).

        Returns how many were handed to the server: N while a client is subscribed to ``topic``,
        0 when none is (the rows are not read) or after :meth:`close`. Validation errors as
        ``McapRecorder.write_rows`` (``KeyError``, ``TypeError``, ``ValueError``).
        """
        channel = self._channel(topic)
        if not isinstance(rows, np.ndarray) or rows.dtype != np.uint8 or rows.ndim != 2:
            raise TypeError(f"topic {topic!r}: rows must be an (N, size) uint8 numpy array")
        if not rows.flags.c_contiguous:
            raise ValueError(f"topic {topic!r}: rows must be C-contiguous")
        times = np.asarray(log_times_ns)
        if times.dtype.kind not in "iu":
            raise TypeError(f"topic {topic!r}: log_times_ns must be integer nanoseconds, got dtype {times.dtype}")
        if times.shape != (rows.shape[0],):
            raise ValueError(f"topic {topic!r}: log_times_ns has shape {times.shape}, "
                             f"expected ({rows.shape[0]},)")
        if rows.shape[0] == 0:
            return 0
        if times.dtype.kind == "i" and int(times.min()) < 0:
            raise ValueError(f"topic {topic!r}: log_times_ns must be >= 0, got {int(times.min())}")
        if self._closed or not channel.has_sinks():
            return 0
        log = channel.base.log  # foxglove.Channel.log minus its per-call type dispatch
        for row, stamp in zip(_row_bytes(rows), times.tolist()):
            log(row, stamp, None)
        self._advance_time(int(times.max()))
        return rows.shape[0]

    def close(self) -> None:
        """Stop the server (clients are disconnected, the port is released). Idempotent; later
        writes are no-ops."""
        if self._closed:
            return
        self._closed = True
        self._server.stop()
        for channel in self._channels.values():
            channel.close()

    def __enter__(self) -> FoxgloveLive:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _row_bytes(rows: np.ndarray) -> list[bytes]:
    """The rows of a C-contiguous (N, size) uint8 array as N ``bytes`` (one copy, one slice each)."""
    blob = rows.tobytes()
    size = rows.shape[1]
    return [blob[i:i + size] for i in range(0, len(blob), size)] if size else [b""] * rows.shape[0]
