"""ftrm_ros.ros.foxglove_live: the live Foxglove WebSocket server, seen by a real WebSocket client;
and config/ftrm.foxglove-layout.json, whose topic paths must name the node's topics and fields.

The client here is the ``websockets`` package speaking the Foxglove WebSocket protocol by hand:
JSON ``serverInfo`` / ``advertise`` / ``subscribe``, binary message data (opcode 0x01, uint32
subscription id, uint64 timestamp, payload, little endian) and time (opcode 0x02, uint64). What
arrives is checked against messages built in the test: decoded with rclpy's
``deserialize_message`` and, independently of rclpy, with ``mcap_ros2``'s CDR decoder generated
from the schema text the server advertised (what the Foxglove app does).
"""
from __future__ import annotations

import asyncio
import importlib
import json
import re
import struct
import time
from pathlib import Path

import numpy as np
import pytest
import websockets
from ament_index_python.packages import get_package_share_directory
from geometry_msgs.msg import Vector3Stamped
from mcap_ros2._dynamic import generate_dynamic
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from ftrm_ros.bag import cdr
from ftrm_ros.ros.foxglove_live import SUBPROTOCOL, FoxgloveLive, FoxgloveLiveError
from ftrm_ros.ros.topics import TOPICS

TIMEOUT = 30.0  # generous: the wait ends on the awaited frame, this is only the failure bound
DEFLECTION, JOINTS = "/tip/deflection", "/joint_states"


@pytest.fixture
def live():
    server = FoxgloveLive(0)
    server.add_topic(DEFLECTION, Vector3Stamped)
    server.add_topic(JOINTS, JointState)
    yield server
    server.close()


async def recv_json(ws) -> dict:
    """The next text frame, as JSON (binary frames before it would be a protocol error here)."""
    frame = await asyncio.wait_for(ws.recv(), TIMEOUT)
    assert isinstance(frame, str), f"expected a JSON frame, got binary {frame[:16]!r}"
    return json.loads(frame)


async def recv_data(ws) -> tuple[int, int, bytes]:
    """The next message-data frame: (subscription id, timestamp, payload); time frames skipped."""
    while True:
        frame = await asyncio.wait_for(ws.recv(), TIMEOUT)
        if isinstance(frame, bytes) and frame[0] == 0x01:
            sub_id, stamp = struct.unpack_from("<IQ", frame, 1)
            return sub_id, stamp, frame[13:]


async def recv_data_and_time(ws) -> tuple[tuple[int, int, bytes], int]:
    """The next message-data frame and the next time frame (opcode 0x02), in whichever order the
    server sends them (the SDK queues data per client but broadcasts time at once)."""
    data, stamp = None, None
    while data is None or stamp is None:
        frame = await asyncio.wait_for(ws.recv(), TIMEOUT)
        if isinstance(frame, bytes) and frame[0] == 0x01 and data is None:
            sub_id, at = struct.unpack_from("<IQ", frame, 1)
            data = (sub_id, at, frame[13:])
        elif isinstance(frame, bytes) and frame[0] == 0x02 and stamp is None:
            stamp = struct.unpack_from("<Q", frame, 1)[0]
    return data, stamp


async def handshake(ws, topics: set[str]) -> dict[str, dict]:
    """serverInfo, then the advertised channels until every topic in ``topics`` was seen."""
    info = await recv_json(ws)
    assert info["op"] == "serverInfo" and info["name"] == "ftrm_sim"
    assert "time" in info["capabilities"]
    channels: dict[str, dict] = {}
    while not topics <= channels.keys():
        msg = await recv_json(ws)
        if msg["op"] == "advertise":
            channels.update({c["topic"]: c for c in msg["channels"]})
    return channels


def deflection_msg(sec: int, nanosec: int, x: float, y: float, z: float) -> Vector3Stamped:
    msg = Vector3Stamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = sec, nanosec, "stage"
    msg.vector.x, msg.vector.y, msg.vector.z = x, y, z
    return msg


def installed_msg(pkg: str, name: str) -> str:
    return (Path(get_package_share_directory(pkg)) / "msg" / f"{name}.msg").read_text()


def test_a_client_gets_the_advertised_schema_and_the_written_bytes_at_their_log_time(live):
    sent = deflection_msg(12, 345, 0.25, -0.0031, 1.5e-9)
    log_time = 12_000_000_345

    async def scenario():
        async with websockets.connect(f"ws://127.0.0.1:{live.port}", subprotocols=[SUBPROTOCOL]) as ws:
            assert ws.subprotocol == SUBPROTOCOL
            channels = await handshake(ws, {DEFLECTION, JOINTS})
            channel = channels[DEFLECTION]
            assert (channel["encoding"], channel["schemaName"], channel["schemaEncoding"]) == \
                ("cdr", "geometry_msgs/msg/Vector3Stamped", "ros2msg")
            # The .msg as installed, then its dependencies in rosbag2's layout.
            assert channel["schema"].startswith(installed_msg("geometry_msgs", "Vector3Stamped"))
            assert "\nMSG: std_msgs/Header\n" + installed_msg("std_msgs", "Header") in channel["schema"]
            assert not live.has_subscribers(DEFLECTION)
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": channel["id"]}]}))
            assert await asyncio.to_thread(live.wait_for_subscriber, DEFLECTION, TIMEOUT)
            assert live.has_subscribers(DEFLECTION) and live.has_subscribers()
            assert not live.has_subscribers(JOINTS)
            live.write(DEFLECTION, serialize_message(sent), log_time)
            return channel["schema"], *(await recv_data_and_time(ws))

    schema, (sub_id, stamp, payload), server_time = asyncio.run(scenario())
    assert (sub_id, stamp) == (7, log_time)
    assert deserialize_message(payload, Vector3Stamped) == sent
    decoded = generate_dynamic("geometry_msgs/msg/Vector3Stamped", schema)["geometry_msgs/msg/Vector3Stamped"](payload)
    assert (decoded.header.stamp.sec, decoded.header.stamp.nanosec, decoded.header.frame_id) == (12, 345, "stage")
    assert (decoded.vector.x, decoded.vector.y, decoded.vector.z) == (0.25, -0.0031, 1.5e-9)
    assert server_time == log_time


def test_write_rows_sends_each_row_with_its_log_time_and_skips_unwatched_topics(live):
    stamps = np.array([1_000_000_000, 1_001_000_000, 1_002_000_000], dtype=np.int64)
    x, y, z = np.array([0.0, 1.0, 2.0]), np.array([-1e-3, 2e-3, -3e-3]), np.array([5.0, 6.0, 7.0])
    rows = cdr.vector3_stamped(stamps, x, y, z, "stage")
    joint_rows = cdr.joint_state(stamps, ["stage"], position=[[0.1], [0.2], [0.3]])

    async def scenario():
        async with websockets.connect(f"ws://127.0.0.1:{live.port}", subprotocols=[SUBPROTOCOL]) as ws:
            channels = await handshake(ws, {DEFLECTION, JOINTS})
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": 3, "channelId": channels[DEFLECTION]["id"]}]}))
            assert await asyncio.to_thread(live.wait_for_subscriber, DEFLECTION, TIMEOUT)
            # Nobody watches the joints: nothing sent, so the next data frames are the deflection rows
            # (one client's data frames arrive in the order they were logged).
            counts = (live.write_rows(JOINTS, joint_rows, stamps), live.write_rows(DEFLECTION, rows, stamps))
            return counts, [await recv_data(ws) for _ in range(3)]

    counts, frames = asyncio.run(scenario())
    assert counts == (0, 3)
    assert [(sub_id, stamp) for sub_id, stamp, _ in frames] == [(3, int(s)) for s in stamps]
    for i, (_, _, payload) in enumerate(frames):
        msg = deserialize_message(payload, Vector3Stamped)
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1, i * 1_000_000)
        assert (msg.vector.x, msg.vector.y, msg.vector.z) == (x[i], y[i], z[i])


def test_a_client_that_disconnects_leaves_the_sink_writing(live):
    async def connect_subscribe_and_drop():
        ws = await websockets.connect(f"ws://127.0.0.1:{live.port}", subprotocols=[SUBPROTOCOL])
        channels = await handshake(ws, {DEFLECTION})
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channels[DEFLECTION]["id"]}]}))
        assert await asyncio.to_thread(live.wait_for_subscriber, DEFLECTION, TIMEOUT)
        ws.transport.abort()  # no close handshake: as a killed app

    asyncio.run(connect_subscribe_and_drop())
    payload = serialize_message(deflection_msg(1, 0, 1.0, 2.0, 3.0))
    live.write(DEFLECTION, payload, 1_000_000_000)  # whether or not the server noticed yet
    assert live.wait_for_subscriber(DEFLECTION, TIMEOUT, subscribed=False)
    assert not live.has_subscribers()
    live.write(DEFLECTION, payload, 2_000_000_000)
    assert live.write_rows(DEFLECTION, cdr.vector3_stamped([3], [0.0], [0.0], [0.0], "stage"), [3]) == 0


def test_a_second_sink_on_the_same_port_fails_naming_the_port(live):
    with pytest.raises(FoxgloveLiveError, match=rf"127\.0\.0\.1:{live.port}\b.*in use") as info:
        FoxgloveLive(live.port)
    assert info.value.port == live.port


@pytest.mark.parametrize("port", [-1, 65536, "8765", 1.5, True])
def test_a_bad_port_is_refused_naming_it(port):
    with pytest.raises(FoxgloveLiveError, match="Foxglove port must be an integer in 0..65535, got " + repr(port)):
        FoxgloveLive(port)


def test_after_close_connections_are_refused_and_writes_are_no_ops():
    live = FoxgloveLive(0)
    live.add_topic(DEFLECTION, Vector3Stamped)
    port = live.port
    assert port > 0
    live.close()
    live.close()  # idempotent
    assert live.port == port

    async def connect() -> str:
        try:
            async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], open_timeout=TIMEOUT):
                return "open"
        except ConnectionRefusedError:
            return "refused"
        except (websockets.exceptions.WebSocketException, OSError):
            return "closing"  # the SDK's listener thread was still winding down: try again

    # The server's threads stop asynchronously: never a handshake again, and soon refused.
    deadline = time.monotonic() + TIMEOUT
    outcome = asyncio.run(connect())
    while outcome == "closing" and time.monotonic() < deadline:
        outcome = asyncio.run(connect())
    assert outcome == "refused", f"after close() a connection was {outcome}"
    live.write(DEFLECTION, serialize_message(deflection_msg(0, 1, 0.0, 0.0, 0.0)), 1)
    assert live.write_rows(DEFLECTION, cdr.vector3_stamped([1], [0.0], [0.0], [0.0], "stage"), [1]) == 0
    assert not live.has_subscribers()
    with pytest.raises(RuntimeError, match="closed"):
        live.add_topic(JOINTS, JointState)


def test_programming_errors_raise_as_the_recorder_does(live):
    rows = cdr.vector3_stamped([1, 2], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], "stage")
    with pytest.raises(KeyError, match="/nope"):
        live.write("/nope", b"", 0)
    with pytest.raises(ValueError, match="already added"):
        live.add_topic(DEFLECTION, Vector3Stamped)
    with pytest.raises(TypeError, match="uint8"):
        live.write_rows(DEFLECTION, rows.astype(np.int16), [1, 2])
    with pytest.raises(ValueError, match=r"expected \(2,\)"):
        live.write_rows(DEFLECTION, rows, [1])
    with pytest.raises(ValueError, match=">= 0"):
        live.write_rows(DEFLECTION, rows, [1, -2])
    with pytest.raises(ValueError, match=">= 0"):
        live.write(DEFLECTION, bytes(rows[0]), -1)


# --- the Foxglove layout (config/ftrm.foxglove-layout.json) ---------------------------------------

LAYOUT = Path(__file__).resolve().parents[2] / "config" / "ftrm.foxglove-layout.json"
NUMERIC = {"double", "float", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64",
           "octet", "boolean"}
SEGMENT = re.compile(r"^(?P<name>[A-Za-z_][A-Za-z0-9_]*)(?P<index>\[(?:-?\d+|:|-?\d*:-?\d*)\])?$")


def message_class(type_name: str) -> type:
    """The rosidl class of ``pkg/msg/Type`` or ``pkg/Type``."""
    parts = type_name.split("/")
    return getattr(importlib.import_module(f"{parts[0]}.msg"), parts[-1])


def leaf_type(type_name: str, fields: list[str]) -> str:
    """The type of ``fields`` (Foxglove message-path segments, e.g. ``["vector", "y"]``,
    ``["position[0]", "@derivative"]``) in ``type_name``, checked against the message classes'
    ``get_fields_and_field_types()``; raises ``LookupError`` naming what does not exist."""
    current = type_name
    for segment in fields:
        if segment.startswith("@"):  # a Plot modifier (@derivative, @abs, ...) keeps the type
            continue
        match = SEGMENT.match(segment)
        if match is None:
            raise LookupError(f"{segment!r} is not a field segment")
        if "/" not in current:
            raise LookupError(f"{current} has no field {match['name']!r}")
        types = message_class(current).get_fields_and_field_types()
        if match["name"] not in types:
            raise LookupError(f"{current} has no field {match['name']!r} (fields: {sorted(types)})")
        field_type = types[match["name"]]
        sequence = re.fullmatch(r"sequence<([^,>]+)(?:, ?\d+)?>|([^\[]+)\[\d*\]", field_type)
        if bool(match["index"]) != bool(sequence):
            raise LookupError(f"{current}.{segment}: index and type {field_type} disagree")
        current = next(g for g in sequence.groups() if g) if sequence else field_type
    return current


def layout_paths(layout: dict) -> list[tuple[str, str, bool]]:
    """(panel id, topic path, must be numeric) for every topic the layout's panels refer to."""
    found = []
    for panel_id, config in layout["configById"].items():
        kind = panel_id.split("!")[0]
        if kind == "Plot":
            found += [(panel_id, path["value"], True) for path in config["paths"]]
        elif kind == "3D":
            found += [(panel_id, topic, False) for topic in config["topics"]]
        elif kind in ("DiagnosticSummary", "DiagnosticStatusPanel"):
            found.append((panel_id, config["topicToRender"], False))
        else:
            raise AssertionError(f"{panel_id}: a panel type this test does not know")
    return found


def node_topics() -> dict[str, str]:
    """The node's topics as a client sees them in the root namespace: name -> type."""
    return {t.name if t.name.startswith("/") else "/" + t.name: t.type
            for t in TOPICS if not t.name.startswith("~")}


def check_path(path: str, numeric: bool) -> None:
    topic, *fields = path.split(".")
    topics = node_topics()
    if topic not in topics:
        raise LookupError(f"{topic!r} is not a topic of ftrm_ros.ros.topics.TOPICS")
    kind = leaf_type(topics[topic], fields)
    if numeric and kind not in NUMERIC:
        raise LookupError(f"{path}: a Plot needs a number, the path ends in {kind}")


def split_leaves(node) -> list[str]:
    """The panel ids of a layout tree, checking every split node's shape on the way."""
    if isinstance(node, str):
        return [node]
    assert node["direction"] in ("row", "column"), node
    assert 0 < node["splitPercentage"] < 100, node
    return split_leaves(node["first"]) + split_leaves(node["second"])


def test_the_layout_is_a_foxglove_layout_whose_tree_holds_each_panel_once():
    layout = json.loads(LAYOUT.read_text())
    assert {"configById", "layout", "globalVariables", "userNodes", "playbackConfig"} <= layout.keys()
    leaves = split_leaves(layout["layout"])
    assert sorted(leaves) == sorted(layout["configById"]) and len(set(leaves)) == len(leaves)
    kinds = {panel_id.split("!")[0] for panel_id in leaves}
    assert kinds == {"3D", "Plot", "DiagnosticSummary", "DiagnosticStatusPanel"}


def test_every_topic_path_of_the_layout_is_a_node_topic_with_that_field():
    layout = json.loads(LAYOUT.read_text())
    paths = layout_paths(layout)
    wanted = {"/tip/deflection.vector.y", "/joint_states.position[0]", "/joint_states.velocity[0]",
              "/joint_states.velocity[0].@derivative", "/stability/margins.data[:]", "/beam/marker",
              "/diagnostics"}
    assert wanted <= {path for _, path, _ in paths}
    bad = {}
    for panel_id, path, numeric in paths:
        try:
            check_path(path, numeric)
        except LookupError as exc:
            bad[f"{panel_id}: {path}"] = str(exc)
    assert not bad, bad


@pytest.mark.parametrize(("path", "numeric", "error"), [
    ("/tip/deflection.vector.w", True, "Vector3 has no field 'w'"),
    ("/tip/deflections.vector.y", True, "is not a topic"),
    ("/joint_states.positions[0]", True, "JointState has no field 'positions'"),
    ("/joint_states.position", True, "index and type sequence<double> disagree"),
    ("/tip/deflection.vector", True, "a Plot needs a number"),
    ("/beam/marker.points[0].y.z", True, "double has no field 'z'"),
])
def test_the_layout_check_rejects_a_wrong_topic_or_field(path, numeric, error):
    with pytest.raises(LookupError, match=re.escape(error)):
        check_path(path, numeric)
