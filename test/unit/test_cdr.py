"""ftrm_ros.bag.cdr: vectorised CDR payloads equal rclpy's, decode with rclpy and mcap_ros2.

Three independent checks on every encoded row:

1. against ``rclpy.serialization.serialize_message`` of the equivalent rclpy message, byte for
   byte on every byte that is not padding. Fast-CDR (rmw_fastrtps_cpp) leaves its padding bytes
   uninitialised (they hold old buffer contents), so padding cannot be compared with it; where the
   padding is comes from :func:`_reference`, a small per-message CDR writer driven by the rclpy
   message's field types (not by ``cdr``'s layout code), which writes zero padding: the encoded
   row must equal its bytes *exactly*, and rclpy's bytes must equal them outside the padding;
2. round trip: ``rclpy.serialization.deserialize_message`` of the row gives the original values,
   compared bit for bit (NaN payloads, -0.0 and subnormals included);
3. an MCAP file holding the rows, read with ``mcap.reader`` and decoded with
   ``mcap_ros2.decoder.DecoderFactory`` (a CDR decoder built from the schema text alone).

``test_wrong_padding_is_caught`` shows the comparison fails for an encoder whose alignment is
wrong (doubles aligned to 4, as XCDR2 would), so a passing run means something.
"""
from __future__ import annotations

import array
import math
import struct

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, PointStamped, Vector3, Vector3Stamped
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header, MultiArrayDimension, MultiArrayLayout

from ftrm_ros.bag import cdr
from ftrm_ros.bag.writer import message_definition

NS = 1_000_000_000
PROPERTY = settings(deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow])


# --------------------------------------------------------------------------------------------
# The reference: one message at a time, from the rclpy message's own field types
# --------------------------------------------------------------------------------------------

_PRIMITIVES = {"int32": "i", "uint32": "I", "double": "d", "float": "f", "int64": "q",
               "uint64": "Q", "int16": "h", "uint16": "H", "int8": "b", "uint8": "B",
               "boolean": "?", "octet": "B"}


def _reference(msg) -> tuple[bytes, np.ndarray, int]:
    """XCDR1 little-endian bytes of ``msg`` with zero padding, a bool mask of the padding bytes,
    and the length ``serialize_message`` returns. Driven by ``get_fields_and_field_types``
    (primitives, ``string``, ``sequence<...>``, nested messages), independent of
    :mod:`ftrm_ros.bag.cdr`.

    The length: rmw_fastrtps sizes its output with the type support's serialized-size estimate,
    which also aligns for an *empty* sequence's elements; the real stream does not, so after an
    empty ``float64[]`` as the last field rclpy's bytes end with up to 4 extra (garbage) bytes.
    ``estimate`` follows that rule."""
    body = bytearray()
    padding: list[int] = []
    estimate = 0

    def advance(size: int, alignment: int) -> None:
        nonlocal estimate
        estimate += -estimate % alignment + size

    def align(n: int) -> None:
        k = -len(body) % n
        padding.extend(range(4 + len(body), 4 + len(body) + k))
        body.extend(bytes(k))

    def primitive(fmt: str, value) -> None:
        size = struct.calcsize(fmt)
        align(size)
        body.extend(struct.pack("<" + fmt, value))
        advance(size, size)

    def string(value: str) -> None:
        data = value.encode("utf-8")
        primitive("I", len(data) + 1)
        body.extend(data + b"\x00")
        advance(len(data) + 1, 1)

    def value_of(type_name: str, value) -> None:
        if type_name in _PRIMITIVES:
            primitive(_PRIMITIVES[type_name], value)
        elif type_name == "string":
            string(value)
        elif type_name.startswith("sequence<"):
            element = type_name[len("sequence<"):-1]
            primitive("I", len(value))
            if not len(value) and element in _PRIMITIVES:
                advance(0, struct.calcsize(_PRIMITIVES[element]))
            for item in value:
                value_of(element, item)
        elif "/" in type_name:
            message(value)
        else:
            raise NotImplementedError(type_name)

    def message(m) -> None:
        for name, type_name in m.get_fields_and_field_types().items():
            value_of(type_name, getattr(m, name))

    message(msg)
    mask = np.zeros(4 + len(body), dtype=bool)
    mask[padding] = True
    return cdr.ENCAPSULATION_HEADER + bytes(body), mask, 4 + estimate


def _canonical(value):
    """A comparable form of a message: floats by their bits (NaN payloads, -0.0 count)."""
    if isinstance(value, float):
        return struct.pack("<d", value)
    if isinstance(value, (list, tuple, array.array, np.ndarray)):
        return tuple(_canonical(v) for v in value)
    if hasattr(value, "get_fields_and_field_types"):
        return (type(value).__name__,) + tuple(_canonical(getattr(value, f)) for f in value.get_fields_and_field_types())
    return value


def assert_matches_rclpy(row: np.ndarray, msg) -> None:
    """``row`` (one encoded message) equals the zero-padded reference exactly and rclpy's bytes
    outside the padding, and deserialises to ``msg`` bit for bit."""
    ours = row.tobytes()
    ref, padding, rclpy_length = _reference(msg)
    theirs = serialize_message(msg)
    assert len(theirs) == rclpy_length, f"rclpy gave {len(theirs)} bytes, the test expected {rclpy_length}"
    theirs_np = np.frombuffer(theirs, dtype=np.uint8)[:len(ref)]
    ref_np = np.frombuffer(ref, dtype=np.uint8)
    differ = np.flatnonzero((theirs_np != ref_np) & ~padding)
    assert differ.size == 0, f"the test's writer differs from rclpy at bytes {differ.tolist()}"
    assert len(ours) == len(ref), f"{type(msg).__name__}: {len(ours)} bytes, expected {len(ref)}"
    if ours != ref:
        ours_np = np.frombuffer(ours, dtype=np.uint8)
        bad = np.flatnonzero(ours_np != ref_np)
        raise AssertionError(f"{type(msg).__name__}: bytes {bad.tolist()} differ "
                             f"(padding at {np.flatnonzero(padding).tolist()})\n ours {ours.hex(' ')}\n  ref {ref.hex(' ')}")
    back = deserialize_message(ours, type(msg))
    assert _canonical(back) == _canonical(msg)


# --------------------------------------------------------------------------------------------
# Strategies
# --------------------------------------------------------------------------------------------

def _bits(u: int) -> float:
    return struct.unpack("<d", struct.pack("<Q", u))[0]


SPECIAL = [math.nan, -math.nan, math.inf, -math.inf, 0.0, -0.0, 5e-324, -5e-324,
           2.2250738585072009e-308, -2.2250738585072014e-308, 1.7976931348623157e308,
           _bits(0x7FF0000000000001), _bits(0xFFF8000000000123), _bits(0x7FF7FFFFFFFFFFFF)]
doubles = st.one_of(st.sampled_from(SPECIAL), st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True))
stamps = st.one_of(st.sampled_from([0, 1, NS - 1, NS, cdr.MAX_STAMP_NS, (2**31 - 1) * NS]),
                   st.integers(0, cdr.MAX_STAMP_NS),
                   st.builds(lambda s, ns: s * NS + ns, st.integers(0, 2**31 - 1), st.integers(0, NS - 1)))
# ASCII ids of every length 0..15 (so every string padding 0..7 occurs), and any non-NUL text
frame_ids = st.one_of(st.integers(0, 15).map(lambda k: "abcdefghijklmnop"[:k]),
                      st.text(st.characters(blacklist_characters="\x00", blacklist_categories=("Cs",)), max_size=12))
counts = st.integers(1, 6)


def _rows(n: int, width: int):
    return st.lists(st.lists(doubles, min_size=width, max_size=width), min_size=n, max_size=n)


def _time(stamp: int) -> Time:
    return Time(sec=stamp // NS, nanosec=stamp % NS)


# --------------------------------------------------------------------------------------------
# Equality with rclpy
# --------------------------------------------------------------------------------------------

@PROPERTY
@given(data=st.data(), frame_id=frame_ids, n=counts)
@example(data=None, frame_id="stage", n=2)
def test_vector3_and_point_stamped(data, frame_id, n):
    if data is None:
        stamp_list, xyz = [0, cdr.MAX_STAMP_NS], [[math.nan, -0.0, 5e-324], [math.inf, -math.inf, 1.0]]
    else:
        stamp_list = data.draw(st.lists(stamps, min_size=n, max_size=n))
        xyz = data.draw(_rows(n, 3))
    stamp_ns = np.array(stamp_list, dtype=np.int64)
    values = np.array(xyz, dtype=np.float64).reshape(n, 3)
    v_rows = cdr.vector3_stamped(stamp_ns, values[:, 0], values[:, 1], values[:, 2], frame_id)
    p_rows = cdr.point_stamped(stamp_ns, values[:, 0], values[:, 1], values[:, 2], frame_id)
    assert v_rows.shape == p_rows.shape and v_rows.shape[0] == n and v_rows.flags.c_contiguous
    for i in range(n):
        header = Header(stamp=_time(stamp_list[i]), frame_id=frame_id)
        x, y, z = (float(v) for v in values[i])
        assert_matches_rclpy(v_rows[i], Vector3Stamped(header=header, vector=Vector3(x=x, y=y, z=z)))
        assert_matches_rclpy(p_rows[i], PointStamped(header=header, point=Point(x=x, y=y, z=z)))


@PROPERTY
@given(data=st.data(), frame_id=frame_ids, n=counts, joints=st.integers(1, 3))
@example(data=None, frame_id="", n=1, joints=1)
def test_joint_state(data, frame_id, n, joints):
    if data is None:
        stamp_list, names = [123 * NS + 456], ["stage"]
        position, velocity, effort = [[1.0]], [[-0.0]], [[math.nan]]
    else:
        stamp_list = data.draw(st.lists(stamps, min_size=n, max_size=n))
        names = data.draw(st.lists(frame_ids, min_size=joints, max_size=joints))
        position, velocity, effort = (data.draw(_rows(n, joints)) for _ in range(3))
    arrays = [np.array(v, dtype=np.float64).reshape(n, joints) for v in (position, velocity, effort)]
    rows = cdr.joint_state(np.array(stamp_list, dtype=np.int64), names, *arrays, frame_id=frame_id)
    assert rows.shape[0] == n
    for i in range(n):
        msg = JointState(header=Header(stamp=_time(stamp_list[i]), frame_id=frame_id), name=list(names),
                         position=arrays[0][i].tolist(), velocity=arrays[1][i].tolist(),
                         effort=arrays[2][i].tolist())
        assert_matches_rclpy(rows[i], msg)


def test_joint_state_empty_fields():
    """JointState may leave velocity / effort empty (common for position-only joints); rclpy's
    bytes then end with 4 bytes beyond the message (see :func:`_reference`), these do not."""
    rows = cdr.joint_state(np.array([5 * NS], dtype=np.int64), ["a", "bc"], [[1.0, 2.0]], None, [])
    msg = JointState(header=Header(stamp=Time(sec=5)), name=["a", "bc"], position=[1.0, 2.0])
    assert_matches_rclpy(rows[0], msg)


@PROPERTY
@given(data=st.data(), label=frame_ids, n=counts, width=st.integers(1, 20))
@example(data=None, label="mode", n=1, width=5)
def test_float64_multiarray(data, label, n, width):
    values = (np.array([[math.nan, -0.0, 5e-324, -math.inf, 1.5]]) if data is None
              else np.array(data.draw(_rows(n, width)), dtype=np.float64).reshape(n, width))
    rows = cdr.float64_multiarray(values, label)
    assert rows.shape[0] == n
    for i in range(n):
        msg = Float64MultiArray(layout=MultiArrayLayout(dim=[MultiArrayDimension(label=label, size=width, stride=width)],
                                                        data_offset=0),
                                data=values[i].tolist())
        assert_matches_rclpy(rows[i], msg)


def test_float64_multiarray_explicit_layout_and_empty_data():
    rows = cdr.float64_multiarray(np.array([[1.0, 2.0]]), "x", size=7, stride=3, data_offset=2)
    msg = Float64MultiArray(layout=MultiArrayLayout(dim=[MultiArrayDimension(label="x", size=7, stride=3)], data_offset=2),
                            data=[1.0, 2.0])
    assert_matches_rclpy(rows[0], msg)
    empty = cdr.float64_multiarray(np.empty((3, 0)), "mode")
    msg = Float64MultiArray(layout=MultiArrayLayout(dim=[MultiArrayDimension(label="mode", size=0, stride=0)]))
    assert empty.shape[0] == 3
    assert_matches_rclpy(empty[2], msg)


@PROPERTY
@given(stamp_list=st.lists(stamps, min_size=1, max_size=8))
def test_clock(stamp_list):
    rows = cdr.clock(np.array(stamp_list, dtype=np.int64))
    assert rows.shape == (len(stamp_list), 12)
    for row, stamp in zip(rows, stamp_list):
        assert_matches_rclpy(row, Clock(clock=_time(stamp)))


def test_every_string_padding_occurs():
    """frame_id lengths 0..7 give every padding 0..7 before the doubles (the strategy's ASCII ids)."""
    pads = set()
    for k in range(8):
        msg = Vector3Stamped(header=Header(frame_id="x" * k))
        _, padding, _ = _reference(msg)
        pads.add(int(padding.sum()))
        assert_matches_rclpy(cdr.vector3_stamped(np.array([0]), 0.0, 0.0, 0.0, "x" * k)[0], msg)
    assert pads == set(range(8))


def test_uint64_and_int32_stamps_accepted():
    expected = cdr.clock(np.array([3 * NS + 7], dtype=np.int64))
    assert np.array_equal(cdr.clock(np.array([3 * NS + 7], dtype=np.uint64)), expected)
    assert np.array_equal(cdr.clock(np.array([7], dtype=np.int32)), cdr.clock(np.array([7])))


# --------------------------------------------------------------------------------------------
# The comparison can fail
# --------------------------------------------------------------------------------------------

@pytest.fixture
def fresh_layouts():
    caches = [cdr._header_vector3_layout, cdr._joint_state_layout, cdr._float64_multiarray_layout, cdr._clock_layout]
    for c in caches:
        c.cache_clear()
    yield
    for c in caches:
        c.cache_clear()


def test_wrong_padding_is_caught(monkeypatch, fresh_layouts):
    """An encoder aligning doubles to 4 (XCDR2's rule) must fail against rclpy for some frame ids."""
    original = cdr._LayoutBuilder._align
    monkeypatch.setattr(cdr._LayoutBuilder, "_align", lambda self, n: original(self, min(n, 4)))
    failures = 0
    for k in range(8):
        row = cdr.vector3_stamped(np.array([NS]), 1.0, 2.0, 3.0, "f" * k)[0]
        msg = Vector3Stamped(header=Header(stamp=Time(sec=1), frame_id="f" * k), vector=Vector3(x=1.0, y=2.0, z=3.0))
        try:
            assert_matches_rclpy(row, msg)
        except AssertionError:
            failures += 1
    assert failures == 4  # the lengths whose string end is not 8-aligned


def test_nonzero_padding_is_caught():
    row = cdr.vector3_stamped(np.array([NS]), 1.0, 2.0, 3.0, "ab")[0].copy()
    msg = Vector3Stamped(header=Header(stamp=Time(sec=1), frame_id="ab"), vector=Vector3(x=1.0, y=2.0, z=3.0))
    assert_matches_rclpy(row, msg)
    _, padding, _ = _reference(msg)
    row[np.flatnonzero(padding)[0]] = 0x5A
    with pytest.raises(AssertionError, match="differ"):
        assert_matches_rclpy(row, msg)


def test_wrong_value_is_caught():
    row = cdr.clock(np.array([NS + 1]))[0]
    with pytest.raises(AssertionError):
        assert_matches_rclpy(row, Clock(clock=Time(sec=1, nanosec=2)))


# --------------------------------------------------------------------------------------------
# MCAP: the rows as Message data decode with mcap_ros2
# --------------------------------------------------------------------------------------------

@settings(deadline=None, max_examples=10, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(frame_id=frame_ids, n=st.integers(1, 40), width=st.integers(1, 20), joints=st.integers(1, 3),
       seed=st.integers(0, 2**32 - 1))
def test_mcap_roundtrip(tmp_path, frame_id, n, width, joints, seed):
    rng = np.random.default_rng(seed)
    stamp_ns = np.sort(rng.integers(0, cdr.MAX_STAMP_NS, n, endpoint=True))
    values = rng.standard_normal((n, 3 + 3 * joints + width))
    values.flat[rng.integers(0, values.size, 5)] = [math.nan, -0.0, math.inf, -math.inf, 5e-324]
    names = [f"joint{j}" for j in range(joints)]
    pos, vel, eff = (values[:, 3 + j * joints: 3 + (j + 1) * joints] for j in range(3))
    data = values[:, 3 + 3 * joints:]
    streams = {
        "/tip": ("geometry_msgs/msg/Vector3Stamped", cdr.vector3_stamped(stamp_ns, *values[:, :3].T, frame_id)),
        "/point": ("geometry_msgs/msg/PointStamped", cdr.point_stamped(stamp_ns, *values[:, :3].T, "world")),
        "/joints": ("sensor_msgs/msg/JointState", cdr.joint_state(stamp_ns, names, pos, vel, eff, frame_id=frame_id)),
        "/modes": ("std_msgs/msg/Float64MultiArray", cdr.float64_multiarray(data, "mode")),
        "/clock": ("rosgraph_msgs/msg/Clock", cdr.clock(stamp_ns)),
    }
    path = tmp_path / f"cdr_{seed}.mcap"
    with open(path, "wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD, chunk_size=4096)
        writer.start(profile="ros2")
        channels = {}
        for topic, (type_name, _) in streams.items():
            schema = writer.register_schema(type_name, "ros2msg", message_definition(type_name).encode())
            channels[topic] = writer.register_channel(topic, "cdr", schema)
        for i in range(n):
            for topic, (_, rows) in streams.items():
                writer.add_message(channels[topic], int(stamp_ns[i]), rows[i].tobytes(), int(stamp_ns[i]), i + 1)
        writer.finish()

    got: dict[str, list] = {topic: [] for topic in streams}
    with open(path, "rb") as f:
        for _, channel, message, decoded in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            got[channel.topic].append((message.log_time, decoded))
    assert {k: len(v) for k, v in got.items()} == {k: n for k in streams}
    bits = lambda a: [struct.pack("<d", float(v)) for v in a]
    for i in range(n):
        sec, nanosec = divmod(int(stamp_ns[i]), NS)
        for topic in ("/tip", "/point", "/joints"):
            header = got[topic][i][1].header
            assert (header.stamp.sec, header.stamp.nanosec) == (sec, nanosec)
            assert header.frame_id == (frame_id if topic != "/point" else "world")
        tip, point = got["/tip"][i][1].vector, got["/point"][i][1].point
        assert bits([tip.x, tip.y, tip.z]) == bits(values[i, :3]) == bits([point.x, point.y, point.z])
        joint = got["/joints"][i][1]
        assert list(joint.name) == names
        assert (bits(joint.position), bits(joint.velocity), bits(joint.effort)) == (bits(pos[i]), bits(vel[i]), bits(eff[i]))
        modes = got["/modes"][i][1]
        assert [(d.label, d.size, d.stride) for d in modes.layout.dim] == [("mode", width, width)]
        assert modes.layout.data_offset == 0 and bits(modes.data) == bits(data[i])
        clock_msg = got["/clock"][i][1].clock
        assert (clock_msg.sec, clock_msg.nanosec) == (sec, nanosec)


# --------------------------------------------------------------------------------------------
# Input validation
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("stamp", [-1, -NS, cdr.MAX_STAMP_NS + 1, 2**63 - 1])
@pytest.mark.parametrize("encode, field", [
    (lambda s: cdr.vector3_stamped(s, 0.0, 0.0, 0.0, "stage"), "Vector3Stamped header.stamp"),
    (lambda s: cdr.point_stamped(s, 0.0, 0.0, 0.0, "world"), "PointStamped header.stamp"),
    (lambda s: cdr.joint_state(s, ["stage"], np.zeros((2, 1)), np.zeros((2, 1)), np.zeros((2, 1))), "JointState header.stamp"),
    (lambda s: cdr.clock(s), "Clock clock"),
])
def test_out_of_range_stamps_name_the_field(encode, field, stamp):
    with pytest.raises(ValueError, match=rf"{field}: stamp_ns\[1\] = {stamp} ns is out of range"):
        encode(np.array([0, stamp], dtype=np.int64))


def test_stamp_beyond_int64_in_uint64():
    with pytest.raises(ValueError, match=r"Clock clock: stamp_ns\[0\]"):
        cdr.clock(np.array([2**64 - 1], dtype=np.uint64))


def test_bad_inputs():
    with pytest.raises(TypeError, match="integer nanoseconds"):
        cdr.clock(np.array([1.5]))
    with pytest.raises(ValueError, match="one-dimensional"):
        cdr.clock(np.zeros((2, 2), dtype=np.int64))
    with pytest.raises(ValueError, match="NUL"):
        cdr.vector3_stamped(np.array([0]), 0.0, 0.0, 0.0, "a\x00b")
    with pytest.raises(ValueError, match=r"Vector3Stamped y has shape \(3,\), expected \(2,\)"):
        cdr.vector3_stamped(np.array([0, 1]), 0.0, np.zeros(3), 0.0, "stage")
    with pytest.raises(ValueError, match=r"velocity has shape \(2, 2\), expected \(N, J\) with N = 3"):
        cdr.joint_state(np.array([0, 1, 2]), ["a", "b"], np.zeros((3, 2)), np.zeros((2, 2)))
    with pytest.raises(TypeError, match="names must be a sequence"):
        cdr.joint_state(np.array([0]), "stage", np.zeros((1, 1)))
    with pytest.raises(ValueError, match=r"data must be \(N, n\)"):
        cdr.float64_multiarray(np.zeros(5), "mode")
    with pytest.raises(ValueError, match="uint32"):
        cdr.float64_multiarray(np.zeros((1, 2)), "mode", size=-1)


def test_empty_batch():
    assert cdr.clock(np.array([], dtype=np.int64)).shape == (0, 12)
    assert cdr.vector3_stamped(np.array([], dtype=np.int64), [], [], [], "stage").shape[0] == 0


# --------------------------------------------------------------------------------------------
# One message at a time (the real-time path): rclpy's message and the vectorised bytes
# --------------------------------------------------------------------------------------------

@PROPERTY
@given(stamp=stamps, frame_id=frame_ids, xyz=st.lists(doubles, min_size=3, max_size=3),
       names=st.lists(frame_ids, min_size=1, max_size=3), data=st.data())
def test_one_row_encoders_equal_rclpy_and_the_vectorised_bytes(stamp, frame_id, xyz, names, data):
    x, y, z = xyz
    header = Header(stamp=_time(stamp), frame_id=frame_id)
    one = np.array([stamp], dtype=np.int64)
    row = cdr.vector3_stamped_row(stamp, x, y, z, frame_id)
    assert row.shape == (1, cdr.vector3_stamped(one, x, y, z, frame_id).shape[1]) and row.dtype == np.uint8
    assert_matches_rclpy(row[0], Vector3Stamped(header=header, vector=Vector3(x=x, y=y, z=z)))
    assert row.tobytes() == cdr.vector3_stamped(one, [x], [y], [z], frame_id).tobytes()
    row = cdr.point_stamped_row(stamp, x, y, z, frame_id)
    assert_matches_rclpy(row[0], PointStamped(header=header, point=Point(x=x, y=y, z=z)))
    assert row.tobytes() == cdr.point_stamped(one, [x], [y], [z], frame_id).tobytes()
    j = len(names)
    position, velocity, effort = (data.draw(st.lists(doubles, min_size=j, max_size=j)) for _ in range(3))
    row = cdr.joint_state_row(stamp, names, position, velocity, effort, frame_id=frame_id)
    assert_matches_rclpy(row[0], JointState(header=header, name=names, position=position, velocity=velocity,
                                            effort=effort))
    assert row.tobytes() == cdr.joint_state(one, names, [position], [velocity], [effort], frame_id=frame_id).tobytes()
    modes = data.draw(st.lists(doubles, min_size=0, max_size=8))
    row = cdr.float64_multiarray_row(modes, frame_id)
    layout = MultiArrayLayout(dim=[MultiArrayDimension(label=frame_id, size=len(modes), stride=len(modes))])
    assert_matches_rclpy(row[0], Float64MultiArray(layout=layout, data=modes))
    assert row.tobytes() == cdr.float64_multiarray(np.array([modes], dtype=np.float64).reshape(1, len(modes)),
                                                   frame_id).tobytes()
    row = cdr.clock_row(stamp)
    assert_matches_rclpy(row[0], Clock(clock=_time(stamp)))
    assert row.tobytes() == cdr.clock(one).tobytes()


def test_one_row_encoders_refuse_what_the_vectorised_ones_refuse():
    with pytest.raises(ValueError, match=r"Vector3Stamped header.stamp: stamp_ns = -1 ns is out of range"):
        cdr.vector3_stamped_row(-1, 0.0, 0.0, 0.0, "stage")
    with pytest.raises(ValueError, match=r"Clock clock: stamp_ns = 2147483648000000000 ns is out of range"):
        cdr.clock_row(cdr.MAX_STAMP_NS + 1)
    with pytest.raises(TypeError, match="stamp_ns must be integer nanoseconds, got float"):
        cdr.point_stamped_row(1.5, 0.0, 0.0, 0.0, "world")
    with pytest.raises(TypeError, match="names must be a sequence of str, not a str"):
        cdr.joint_state_row(0, "stage", (1.0,))
    with pytest.raises(ValueError, match="NUL"):
        cdr.vector3_stamped_row(0, 0.0, 0.0, 0.0, "a\x00b")
