"""The node's live Foxglove server (``viz.foxglove_port``), watched by a real WebSocket client:
the node's topics advertised, a subscribed stream arriving as the CDR the node publishes, its
values those of the closed-form response at the message stamps; a port in use refused."""
import asyncio
import json
import socket
import struct

import numpy as np
import pytest
import websockets
from conftest import start_sim
from geometry_msgs.msg import Vector3Stamped
from rclpy.serialization import deserialize_message

from ftrm_ros.model.closed_form import mode_response
from ftrm_ros.model.modes import build_modal_model
from ftrm_ros.model.params import BeamParams, ModelParams
from ftrm_ros.model.simulate import InitialConditions
from ftrm_ros.ros.foxglove_live import SUBPROTOCOL
from ftrm_ros.ros.topics import TOPICS

TIMEOUT = 30.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def watch(port: int, topic: str, count: int):
    """Connect, wait for the advertisements, subscribe to ``topic``, return (advertised topics,
    the first ``count`` (timestamp, payload) of it)."""
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL]) as ws:
        channels: dict[str, dict] = {}
        wanted = {t.name if t.name.startswith("/") else "/" + t.name for t in TOPICS if t.direction == "out"}
        while not wanted <= channels.keys():
            frame = await asyncio.wait_for(ws.recv(), TIMEOUT)
            if isinstance(frame, str) and json.loads(frame)["op"] == "advertise":
                channels.update({c["topic"]: c for c in json.loads(frame)["channels"]})
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channels[topic]["id"]}]}))
        got = []
        while len(got) < count:
            frame = await asyncio.wait_for(ws.recv(), TIMEOUT)
            if isinstance(frame, bytes) and frame[0] == 0x01:
                sub_id, stamp = struct.unpack_from("<IQ", frame, 1)
                assert sub_id == 1
                got.append((stamp, frame[13:]))
        return channels, got


def test_a_foxglove_client_sees_the_tip_deflection_of_the_closed_form(ros):
    port = free_port()
    sim = start_sim(ros, **{"viz.foxglove_port": port, "sim.publish_rate": 100.0})
    assert sim.viz is not None and sim.viz.port == port
    channels, got = asyncio.run(watch(port, "/tip/deflection", 50))
    assert channels["/tip/deflection"]["schemaName"] == "geometry_msgs/msg/Vector3Stamped"
    assert channels["/tip/deflection"]["encoding"] == "cdr"
    msgs = [deserialize_message(payload, Vector3Stamped) for _, payload in got]
    stamps = np.array([m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in msgs])
    assert [t for t, _ in got] == stamps.tolist()  # the frame's timestamp is the simulation time
    np.testing.assert_array_equal(np.diff(stamps), 10_000_000)  # every 10 ms step, in order
    m = build_modal_model(BeamParams(), ModelParams(num_modes=5))
    x0 = InitialConditions().modal_state(m)
    t = stamps * 1e-9
    ref = sum(mode_response(m.omega[i], 0.0, m.tip_participation[i], t, acceleration=0.1, amplitude=0.001,
                            frequency=15.0, eta0=x0[i, 0], eta_dot0=x0[i, 1]) for i in range(5))
    w = np.array([msg.vector.y for msg in msgs])
    assert np.abs(w - ref).max() < 1e-9 * np.abs(ref).max()


def test_a_port_in_use_refuses_the_parameter(ros):
    from ftrm_ros.model.errors import ParameterError
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(ParameterError, match=rf"viz\.foxglove_port = {port} is not allowed: cannot start the "
                                                 rf"Foxglove server on 127\.0\.0\.1:{port}"):
            start_sim(ros, **{"viz.foxglove_port": port})


def test_a_failed_start_releases_the_foxglove_port(ros, tmp_path):
    """The recording cannot be created (the file exists): the node refuses to start, and the
    Foxglove server it had opened is closed again, so the port can be taken at once."""
    existing = tmp_path / "taken.mcap"
    existing.write_bytes(b"keep me")
    port = free_port()
    with pytest.raises(FileExistsError, match="taken.mcap"):
        start_sim(ros, **{"viz.foxglove_port": port, "record.path": str(existing)})
    assert existing.read_bytes() == b"keep me"
    sim = start_sim(ros, **{"viz.foxglove_port": port})
    assert sim.viz is not None and sim.viz.port == port
