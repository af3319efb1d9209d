"""Vectorised CDR encoding of the simulator's high-rate ROS 2 messages, N messages per call.

``rclpy.serialization.serialize_message`` costs a few microseconds per message; at 1 kHz and
five topics that alone caps recording at a few times real time. The message types the simulator
streams have a *fixed* layout once their strings and array lengths are fixed (frame id, joint
names, the number of modes), so every message of a stream has the same size and its variable
fields (stamp, doubles) sit at the same byte offsets. Each encoder here lays the message out
once (cached), then fills an ``(N, size)`` ``uint8`` array with numpy: the constant bytes are
broadcast from a one-row template and the variable fields are written through a structured
dtype view. Row ``i`` is exactly the CDR payload of message ``i`` (what a ``cdr`` MCAP channel
stores as Message data, and what ``rclpy.serialization.deserialize_message`` accepts).

Encoders (all take numpy arrays or sequences; stamps are ``int64`` nanoseconds since the epoch of
the clock in use, split into ``builtin_interfaces/Time`` ``sec = stamp // 10**9``,
``nanosec = stamp % 10**9``):

- :func:`vector3_stamped` -- ``geometry_msgs/msg/Vector3Stamped``
- :func:`point_stamped` -- ``geometry_msgs/msg/PointStamped``
- :func:`joint_state` -- ``sensor_msgs/msg/JointState``
- :func:`float64_multiarray` -- ``std_msgs/msg/Float64MultiArray`` (one layout dimension)
- :func:`clock` -- ``rosgraph_msgs/msg/Clock``

Each returns a C-contiguous ``numpy.ndarray`` of dtype ``uint8`` and shape ``(N, size)``:
``out.tobytes()`` is the N payloads back to back, ``out[i].tobytes()`` (or ``memoryview(out[i])``)
is one, and ``out.shape[1]`` is the per-message size. That is the form
:meth:`ftrm_ros.bag.writer.McapRecorder.write_rows` and :class:`ftrm_ros.bag.chunks.MessageBatch`
take as it is (no copy, no per-message bytes).

The CDR rules applied (OMG DDS-XTypes 1.3, 7.4.3 "Extended CDR (XCDR) representation", version 1
= plain CDR, which is what ROS 2 Jazzy's rmw layers use for ``serialize_message``; OMG CORBA 3.4
part 2, 9.3 "CDR transfer syntax" for the primitive encodings):

- a 4-byte encapsulation header first: representation id ``CDR_LE`` = ``00 01`` and options
  ``00 00``; all data little-endian;
- every primitive is aligned to its own size (``int32``/``uint32`` to 4, ``float64`` to 8)
  *relative to the first byte after the encapsulation header*, padding with zero bytes;
- ``string``: ``uint32`` length counting the terminating NUL, the UTF-8 bytes, a NUL byte (an
  empty string is length 1 and a single NUL);
- sequences (``T[]``): ``uint32`` element count, then the elements, each aligned as above (so a
  ``float64[]`` may have up to 4 padding bytes between its count and its first element);
- nested messages are their fields in order, with no alignment of their own and no padding at
  the end; no trailing padding after the last field.

Padding: these encoders write zeros. ``serialize_message`` (Fast-CDR, ``rmw_fastrtps_cpp``) does
*not* initialise padding bytes: they hold whatever was in its buffer. Receivers ignore padding, so
the payloads are equivalent and decode to equal messages, but compare payloads byte by byte only
outside the padding. Also, when the last field is an *empty* ``float64[]`` (e.g. a JointState
with ``effort=[]``), ``serialize_message`` returns 4 more bytes than the message holds: it sizes its
output with the type support's size estimate, which aligns even an empty sequence's (absent)
elements to 8. These encoders end at the last field, as the CDR stream does.
"""
from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = [
    "ENCAPSULATION_HEADER",
    "MAX_STAMP_NS",
    "clock",
    "clock_row",
    "float64_multiarray",
    "float64_multiarray_dims",
    "float64_multiarray_dims_row",
    "float64_multiarray_row",
    "joint_state",
    "joint_state_row",
    "point_stamped",
    "point_stamped_row",
    "vector3_stamped",
    "vector3_stamped_row",
]

#: XCDR1 ``CDR_LE`` representation id (00 01) and zero options.
ENCAPSULATION_HEADER = b"\x00\x01\x00\x00"
_NS_PER_S = 1_000_000_000
_INT32_MAX = 2**31 - 1
_UINT32_MAX = 2**32 - 1
#: The largest stamp that fits ``builtin_interfaces/Time`` (``int32 sec``): 2**31 s minus 1 ns.
MAX_STAMP_NS = (_INT32_MAX + 1) * _NS_PER_S - 1


@dataclass(frozen=True)
class _Layout:
    """One message's bytes: ``template`` (the constant bytes, variable fields zero) and ``dtype``,
    a structured dtype of itemsize ``size`` naming the variable fields at their offsets."""

    template: np.ndarray
    dtype: np.dtype

    @property
    def size(self) -> int:
        return int(self.template.shape[0])


class _LayoutBuilder:
    """Lays out one CDR message: constant fields are written, variable ones get an offset."""

    def __init__(self) -> None:
        self._body = bytearray()            # the bytes after the encapsulation header
        self._fields: dict[str, tuple[str, int, tuple[int, ...]]] = {}

    def _align(self, alignment: int) -> None:
        self._body += bytes(-len(self._body) % alignment)  # relative to the end of the header

    def uint32(self, value: int, what: str) -> None:
        if not 0 <= value <= _UINT32_MAX:
            raise ValueError(f"{what} = {value} does not fit a uint32")
        self._align(4)
        self._body += int(value).to_bytes(4, "little")

    def string(self, value: str, what: str) -> None:
        if not isinstance(value, str):
            raise TypeError(f"{what} must be a str, got {type(value).__name__}")
        data = value.encode("utf-8")
        if b"\x00" in data:
            raise ValueError(f"{what} {value!r} contains a NUL character, which a CDR string cannot hold")
        self.uint32(len(data) + 1, f"length of {what}")
        self._body += data + b"\x00"

    def variable(self, name: str, fmt: str, count: int = 0) -> None:
        """A field filled per message: ``fmt`` a little-endian numpy format (``<i4``, ``<u4``,
        ``<f8``); ``count`` > 0 makes it an array of that many elements."""
        itemsize = np.dtype(fmt).itemsize
        self._align(itemsize)
        shape = (count,) if count else ()
        self._fields[name] = (fmt, len(ENCAPSULATION_HEADER) + len(self._body), shape)
        self._body += bytes(itemsize * max(count, 1))

    def stamp(self) -> None:
        """``builtin_interfaces/Time``: ``int32 sec``, ``uint32 nanosec``."""
        self.variable("sec", "<i4")
        self.variable("nanosec", "<u4")

    def header(self, frame_id: str) -> None:
        """``std_msgs/Header``: stamp, ``string frame_id``."""
        self.stamp()
        self.string(frame_id, "frame_id")

    def double_sequence(self, name: str, count: int) -> None:
        """``float64[]`` of a fixed length: count, then the (8-aligned) doubles."""
        self.uint32(count, f"length of {name}")
        if count:
            self.variable(name, "<f8", count)

    def build(self) -> _Layout:
        template = np.frombuffer(ENCAPSULATION_HEADER + bytes(self._body), dtype=np.uint8)
        template.setflags(write=False)
        names = list(self._fields)
        dtype = np.dtype({
            "names": names,
            "formats": [(fmt, shape) if shape else fmt for fmt, _, shape in self._fields.values()],
            "offsets": [offset for _, offset, _ in self._fields.values()],
            "itemsize": template.shape[0],
        })
        return _Layout(template, dtype)


# --------------------------------------------------------------------------------------------
# Layouts, cached per constant part (frame id, names, lengths)
# --------------------------------------------------------------------------------------------

@lru_cache(maxsize=256)
def _header_vector3_layout(frame_id: str) -> _Layout:
    """Vector3Stamped and PointStamped: Header, then three float64 (x, y, z)."""
    b = _LayoutBuilder()
    b.header(frame_id)
    b.variable("xyz", "<f8", 3)
    return b.build()


@lru_cache(maxsize=256)
def _joint_state_layout(frame_id: str, names: tuple[str, ...], counts: tuple[int, int, int]) -> _Layout:
    b = _LayoutBuilder()
    b.header(frame_id)
    b.uint32(len(names), "length of name")
    for i, name in enumerate(names):
        b.string(name, f"name[{i}]")
    for field, count in zip(("position", "velocity", "effort"), counts):
        b.double_sequence(field, count)
    return b.build()


@lru_cache(maxsize=256)
def _float64_multiarray_layout(label: str, size: int, stride: int, data_offset: int, n: int) -> _Layout:
    b = _LayoutBuilder()
    b.uint32(1, "length of layout.dim")      # MultiArrayDimension[] dim, one element:
    b.string(label, "layout.dim[0].label")    # string label,
    b.uint32(size, "layout.dim[0].size")      # uint32 size,
    b.uint32(stride, "layout.dim[0].stride")  # uint32 stride;
    b.uint32(data_offset, "layout.data_offset")
    b.double_sequence("data", n)
    return b.build()


@lru_cache(maxsize=256)
def _float64_multiarray_dims_layout(dims: tuple[tuple[str, int, int], ...], n: int) -> _Layout:
    """A Float64MultiArray with several labelled dimensions (label, size, stride), data_offset 0."""
    b = _LayoutBuilder()
    b.uint32(len(dims), "length of layout.dim")
    for i, (label, size, stride) in enumerate(dims):
        b.string(label, f"layout.dim[{i}].label")
        b.uint32(size, f"layout.dim[{i}].size")
        b.uint32(stride, f"layout.dim[{i}].stride")
    b.uint32(0, "layout.data_offset")
    b.double_sequence("data", n)
    return b.build()


@lru_cache(maxsize=1)
def _clock_layout() -> _Layout:
    b = _LayoutBuilder()
    b.stamp()
    return b.build()


# --------------------------------------------------------------------------------------------
# Filling
# --------------------------------------------------------------------------------------------

def _stamps(stamp_ns, what: str) -> tuple[np.ndarray, np.ndarray]:
    """``(sec, nanosec)`` of integer nanosecond stamps; ValueError names ``what`` when one is
    negative or beyond :data:`MAX_STAMP_NS` (``int32 sec``)."""
    stamps = np.asarray(stamp_ns)
    if stamps.ndim != 1:
        raise ValueError(f"{what}: stamp_ns must be one-dimensional (N,), got shape {stamps.shape}")
    if stamps.dtype.kind not in "iu":
        raise TypeError(f"{what}: stamp_ns must be integer nanoseconds, got dtype {stamps.dtype}")
    if stamps.size:
        low, high = int(stamps.min()), int(stamps.max())
        if low < 0 or high > MAX_STAMP_NS:
            bad = int(np.flatnonzero((stamps < 0) | (stamps > MAX_STAMP_NS))[0])
            raise ValueError(
                f"{what}: stamp_ns[{bad}] = {int(stamps[bad])} ns is out of range: builtin_interfaces/Time "
                f"has int32 sec, so a stamp must be 0 .. {MAX_STAMP_NS} ns (0 .. 2**31 s)")
    stamps = stamps.astype(np.int64, copy=False)
    sec = stamps // _NS_PER_S
    return sec, stamps - sec * _NS_PER_S


def _doubles(values, shape: tuple[int, ...], name: str) -> np.ndarray:
    """``values`` as float64 of ``shape`` (scalars and rows broadcast); ValueError names it."""
    array = np.asarray(values, dtype=np.float64)
    try:
        return np.broadcast_to(array, shape)
    except ValueError:
        raise ValueError(f"{name} has shape {array.shape}, expected {shape}") from None


def _fill(layout: _Layout, n: int, **fields: np.ndarray) -> np.ndarray:
    out = np.empty((n, layout.size), dtype=np.uint8)
    out[:] = layout.template
    records = out.view(layout.dtype).reshape(n)
    for name, values in fields.items():
        records[name] = values
    return out


def _header_vector3(what: str, stamp_ns, x, y, z, frame_id: str) -> np.ndarray:
    sec, nanosec = _stamps(stamp_ns, f"{what} header.stamp")
    n = sec.shape[0]
    layout = _header_vector3_layout(frame_id)
    xyz = np.empty((n, 3), dtype=np.float64)
    for column, (name, values) in enumerate((("x", x), ("y", y), ("z", z))):
        xyz[:, column] = _doubles(values, (n,), f"{what} {name}")
    return _fill(layout, n, sec=sec, nanosec=nanosec, xyz=xyz)


def vector3_stamped(stamp_ns, x, y, z, frame_id: str) -> np.ndarray:
    """``geometry_msgs/msg/Vector3Stamped`` payloads: ``header.stamp`` from ``stamp_ns`` (N,),
    ``header.frame_id``, ``vector`` = (``x``, ``y``, ``z``), each (N,) or a scalar.

    Returns ``(N, size)`` uint8, ``size = 4 + align8(12 + len(frame_id) + 1) + 24``."""
    return _header_vector3("Vector3Stamped", stamp_ns, x, y, z, frame_id)


def point_stamped(stamp_ns, x, y, z, frame_id: str) -> np.ndarray:
    """``geometry_msgs/msg/PointStamped`` payloads (the same layout as Vector3Stamped):
    ``header.stamp`` from ``stamp_ns`` (N,), ``header.frame_id``, ``point`` = (``x``, ``y``, ``z``)."""
    return _header_vector3("PointStamped", stamp_ns, x, y, z, frame_id)


def _columns(values, n: int, name: str) -> np.ndarray:
    """A JointState value array: (N, J), or None / an empty sequence for an empty field."""
    if values is None:
        return np.empty((n, 0), dtype=np.float64)
    array = np.asarray(values, dtype=np.float64)
    if array.ndim == 1 and array.shape[0] == 0:
        return np.empty((n, 0), dtype=np.float64)
    if array.ndim != 2 or array.shape[0] != n:
        raise ValueError(f"joint_state: {name} has shape {array.shape}, expected (N, J) with N = {n}")
    return array


def joint_state(stamp_ns, names: Sequence[str], position=None, velocity=None, effort=None,
                frame_id: str = "") -> np.ndarray:
    """``sensor_msgs/msg/JointState`` payloads: ``header.stamp`` from ``stamp_ns`` (N,),
    ``header.frame_id``, ``name`` = ``names`` (the same J names in every message), and
    ``position`` / ``velocity`` / ``effort`` as (N, J_k) float64 arrays (J_k is normally J;
    ``None`` or ``[]`` leaves that field empty, as JointState allows).

    Returns ``(N, size)`` uint8."""
    if isinstance(names, str):
        raise TypeError("joint_state: names must be a sequence of str, not a str")
    sec, nanosec = _stamps(stamp_ns, "JointState header.stamp")
    n = sec.shape[0]
    columns = {name: _columns(values, n, name)
               for name, values in (("position", position), ("velocity", velocity), ("effort", effort))}
    layout = _joint_state_layout(frame_id, tuple(names), tuple(c.shape[1] for c in columns.values()))
    return _fill(layout, n, sec=sec, nanosec=nanosec, **{k: v for k, v in columns.items() if v.shape[1]})


def float64_multiarray(data, label: str, *, size: int | None = None, stride: int | None = None,
                       data_offset: int = 0) -> np.ndarray:
    """``std_msgs/msg/Float64MultiArray`` payloads with one layout dimension:
    ``layout.dim = [MultiArrayDimension(label=label, size=size, stride=stride)]`` (``size`` and
    ``stride`` default to n), ``layout.data_offset``, and ``data`` = row i of ``data`` (N, n).

    Returns ``(N, size)`` uint8 (``out.shape[1]`` is the message size, not the ``size`` argument)."""
    values = np.asarray(data, dtype=np.float64)
    if values.ndim != 2:
        raise ValueError(f"float64_multiarray: data must be (N, n), got shape {values.shape}")
    n_messages, n = values.shape
    layout = _float64_multiarray_layout(label, n if size is None else int(size),
                                        n if stride is None else int(stride), int(data_offset), n)
    return _fill(layout, n_messages, **({"data": values} if n else {}))


def float64_multiarray_dims(data, dims: Sequence[tuple[str, int, int]]) -> np.ndarray:
    """``std_msgs/msg/Float64MultiArray`` payloads with the labelled dimensions ``dims``
    ((label, size, stride) each, row-major: e.g. ``(("plane", 2, 10), ("mode", 5, 5))``) and row i
    of ``data`` (N, n) as ``data``. Returns ``(N, size)`` uint8."""
    values = np.asarray(data, dtype=np.float64)
    if values.ndim != 2:
        raise ValueError(f"float64_multiarray_dims: data must be (N, n), got shape {values.shape}")
    layout = _float64_multiarray_dims_layout(tuple((str(a), int(b), int(c)) for a, b, c in dims), values.shape[1])
    return _fill(layout, values.shape[0], **({"data": values} if values.shape[1] else {}))


def clock(stamp_ns) -> np.ndarray:
    """``rosgraph_msgs/msg/Clock`` payloads: ``clock`` from ``stamp_ns`` (N,). Returns ``(N, 12)``
    uint8."""
    sec, nanosec = _stamps(stamp_ns, "Clock clock")
    return _fill(_clock_layout(), sec.shape[0], sec=sec, nanosec=nanosec)


# --------------------------------------------------------------------------------------------
# One message: the same bytes without numpy's per-call overhead (a real-time block of one step)
# --------------------------------------------------------------------------------------------

_STRUCT_CODE = {"i4": "i", "u4": "I", "f8": "d"}


class _Packer:
    """One message of a layout: its template and a ``struct.Struct`` per variable field, packed
    at the field's offset (tens of µs of numpy calls per message become ~2 µs)."""

    def __init__(self, layout: _Layout):
        self.template = layout.template.tobytes()
        self.fields = {}
        for name, (dtype, offset) in layout.dtype.fields.items():
            count = int(np.prod(dtype.shape)) if dtype.shape else 1
            self.fields[name] = (struct.Struct("<" + _STRUCT_CODE[dtype.base.str[1:]] * count), offset)

    def pack(self, **values) -> np.ndarray:
        buf = bytearray(self.template)
        for name, args in values.items():
            packer, offset = self.fields[name]
            packer.pack_into(buf, offset, *args)
        return np.frombuffer(bytes(buf), dtype=np.uint8).reshape(1, -1)


@lru_cache(maxsize=256)
def _packer(kind: str, *key) -> _Packer:
    """The packer of the layout ``kind`` with the constant part ``key`` (cached by the same key)."""
    layouts = {"vector3": _header_vector3_layout, "joints": _joint_state_layout,
               "multiarray": _float64_multiarray_layout, "dims": _float64_multiarray_dims_layout,
               "clock": _clock_layout}
    return _Packer(layouts[kind](*key))


def _stamp_one(stamp_ns: int, what: str) -> tuple[int, int]:
    if not isinstance(stamp_ns, (int, np.integer)) or isinstance(stamp_ns, bool):
        raise TypeError(f"{what}: stamp_ns must be integer nanoseconds, got {type(stamp_ns).__name__}")
    if not 0 <= stamp_ns <= MAX_STAMP_NS:
        raise ValueError(f"{what}: stamp_ns = {int(stamp_ns)} ns is out of range: builtin_interfaces/Time has "
                         f"int32 sec, so a stamp must be 0 .. {MAX_STAMP_NS} ns (0 .. 2**31 s)")
    return divmod(int(stamp_ns), _NS_PER_S)


def vector3_stamped_row(stamp_ns: int, x: float, y: float, z: float, frame_id: str) -> np.ndarray:
    """One :func:`vector3_stamped` message as a ``(1, size)`` uint8 row: the same bytes."""
    sec, nanosec = _stamp_one(stamp_ns, "Vector3Stamped header.stamp")
    return _packer("vector3", frame_id).pack(sec=(sec,), nanosec=(nanosec,), xyz=(x, y, z))


def point_stamped_row(stamp_ns: int, x: float, y: float, z: float, frame_id: str) -> np.ndarray:
    """One :func:`point_stamped` message as a ``(1, size)`` uint8 row: the same bytes."""
    sec, nanosec = _stamp_one(stamp_ns, "PointStamped header.stamp")
    return _packer("vector3", frame_id).pack(sec=(sec,), nanosec=(nanosec,), xyz=(x, y, z))


def joint_state_row(stamp_ns: int, names: Sequence[str], position: Sequence[float] = (),
                    velocity: Sequence[float] = (), effort: Sequence[float] = (), frame_id: str = "") -> np.ndarray:
    """One :func:`joint_state` message as a ``(1, size)`` uint8 row: the same bytes."""
    if isinstance(names, str):
        raise TypeError("joint_state: names must be a sequence of str, not a str")
    sec, nanosec = _stamp_one(stamp_ns, "JointState header.stamp")
    columns = {"position": tuple(position), "velocity": tuple(velocity), "effort": tuple(effort)}
    packer = _packer("joints", frame_id, tuple(names), tuple(len(c) for c in columns.values()))
    return packer.pack(sec=(sec,), nanosec=(nanosec,), **{k: v for k, v in columns.items() if v})


def float64_multiarray_row(data: Sequence[float], label: str) -> np.ndarray:
    """One :func:`float64_multiarray` message (size = stride = n, offset 0) as a ``(1, size)``
    uint8 row: the same bytes."""
    values = tuple(data)
    n = len(values)
    return _packer("multiarray", label, n, n, 0, n).pack(**({"data": values} if n else {}))


def float64_multiarray_dims_row(data: Sequence[float], dims: Sequence[tuple[str, int, int]]) -> np.ndarray:
    """One :func:`float64_multiarray_dims` message as a ``(1, size)`` uint8 row: the same bytes."""
    values = tuple(data)
    key = tuple((str(a), int(b), int(c)) for a, b, c in dims)
    return _packer("dims", key, len(values)).pack(**({"data": values} if values else {}))


def clock_row(stamp_ns: int) -> np.ndarray:
    """One :func:`clock` message as a ``(1, 12)`` uint8 row: the same bytes."""
    sec, nanosec = _stamp_one(stamp_ns, "Clock clock")
    return _packer("clock").pack(sec=(sec,), nanosec=(nanosec,))
