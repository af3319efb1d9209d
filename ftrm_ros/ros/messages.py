"""Message builders of the `sim` node that are not high-rate rows (those are :mod:`ftrm_ros.bag.cdr`):
stamps, parameter descriptors, labelled arrays and the beam marker."""
from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from visualization_msgs.msg import Marker

MARKER_POINTS = 21


def stamp(ns: int) -> Time:
    """``builtin_interfaces/Time`` of a simulation time [ns] >= 0."""
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def descriptor(spec) -> ParameterDescriptor:
    """The ROS descriptor of a :class:`ftrm_ros.sim.parameters.ParamSpec`: description with unit and
    when it applies, range, choices, read-only for start-up parameters.

    ``dynamic_typing``: ``ros2 param set … 30`` (an integer) must be accepted for a double; the
    node's pre-set callback turns it into a double (so ``describe`` keeps saying double), and a
    wrong type is refused by the node's own check, whose reason names the parameter and the
    allowed values."""
    unit = f" [{spec.unit}]" if spec.unit else ""
    when = {"live": "applies live, at the next step", "reset": "applies at the next reset",
            "start": "read at start-up"}[spec.applies]
    extra = "one of: " + ", ".join(spec.choices) if spec.choices else ""
    desc = ParameterDescriptor(description=f"{spec.description}{unit}; {when}", additional_constraints=extra,
                               read_only=spec.applies == "start", dynamic_typing=True)
    if spec.kind is float and spec.low is not None:
        desc.floating_point_range = [FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high))]
    elif spec.kind is int and spec.low is not None:
        desc.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=1)]
    return desc


def multiarray(values: np.ndarray, label: str = "", dims: tuple | None = None) -> Float64MultiArray:
    """A one-dimensional ``Float64MultiArray`` whose dimension is labelled ``label``, or one with
    the labelled dimensions ``dims`` ((label, size, stride) each, row-major)."""
    msg = Float64MultiArray()
    n = int(values.size)
    if dims is None:
        dims = ((label, n, n),)
    msg.layout.dim = [MultiArrayDimension(label=a, size=int(b), stride=int(c)) for a, b, c in dims]
    msg.data = values.astype(float).tolist()
    return msg


class BeamMarker:
    """The arm as a ``LINE_STRIP`` of ``MARKER_POINTS`` points in frame ``world``: the carriage
    position r, plus x along the beam axis e_a, plus each simulated plane's deflection
    w_p(x) = Σ φ_n(x)/φ_n(L)·η_pn (the modes' shape ratios) along its direction e_p. In the default
    configuration: x along the beam, y = s + w(x), z = 0.

    Built once per model (``version`` changes when the model does): the message, and its CDR bytes
    as a template in which the stamp and the points sit at fixed offsets (found by serialising
    sentinel values once). ``encode_rows`` writes the stamps and points of a whole block's markers
    into copies of those bytes (``encode``: one of them); ``message`` refills the message object,
    which rclpy then has to serialise."""

    def __init__(self):
        self._version = None

    def _build(self, engine, version) -> None:
        length = engine.modal.beam.length
        x = np.linspace(0.0, length, MARKER_POINTS)
        self._shapes = [plane.modal.shape_ratio(x) for plane in engine.planes]  # (n, points) each
        self._along = np.outer(x, engine.geometry.axis.vector)  # (points, 3)
        self._directions = [plane.direction for plane in engine.planes]
        marker = Marker()
        marker.header.frame_id = "world"
        marker.ns, marker.id = "ftrm_beam", 0
        marker.type, marker.action = Marker.LINE_STRIP, Marker.ADD
        marker.pose.orientation.w = 1.0
        marker.scale.x = 0.005
        marker.color.r, marker.color.g, marker.color.b, marker.color.a = 0.2, 0.6, 1.0, 1.0
        # Sentinels: every point coordinate a distinct value, to find where the points' bytes are.
        sentinel = [1e300 * (1.0 + 1e-3 * k) for k in range(3 * MARKER_POINTS)]
        marker.points = [Point(x=sentinel[3 * i], y=sentinel[3 * i + 1], z=sentinel[3 * i + 2])
                         for i in range(MARKER_POINTS)]
        marker.header.stamp.sec, marker.header.stamp.nanosec = 0x5A5A5A5A, 0x3C3C3C3C
        template = bytearray(serialize_message(marker))
        first = bytes(np.array(sentinel, dtype="<f8").tobytes())
        self._points_at = template.find(first)
        self._stamp_at = template.find(np.array([0x5A5A5A5A, 0x3C3C3C3C], dtype="<u4").tobytes())
        if self._points_at < 0 or self._stamp_at < 0:  # never expected: the layout is fixed
            raise RuntimeError("beam marker: the points or the stamp were not found in its CDR bytes")
        self._template = template
        marker.points = [Point(x=0.0, y=0.0, z=0.0) for _ in x]
        self._marker, self._version = marker, version

    def _points(self, carriage: np.ndarray, plane_eta) -> np.ndarray:
        """The points of N markers, (N, MARKER_POINTS, 3): ``carriage`` (N, 3), each plane's η (N, n).
        Summed mode by mode in a fixed order, so a marker's points do not depend on N."""
        xyz = self._along[None, :, :] + np.asarray(carriage, dtype=float)[:, None, :]
        for shape, direction, eta in zip(self._shapes, self._directions, plane_eta):
            eta = np.asarray(eta, dtype=float)
            w = eta[:, :1] * shape[0]
            for k in range(1, shape.shape[0]):
                w += eta[:, k:k + 1] * shape[k]
            xyz[:, :, direction.index] += direction.sign * w
        return xyz

    def message(self, engine, version, now_ns: int, carriage, plane_eta) -> Marker:
        """``carriage`` (3,) the carriage's world position, ``plane_eta`` each plane's η (n,)."""
        if self._version != version:
            self._build(engine, version)
        marker = self._marker
        marker.header.stamp = stamp(now_ns)
        points = self._points(np.asarray(carriage, dtype=float)[None, :], [np.asarray(e)[None, :] for e in plane_eta])
        for point, (px, py, pz) in zip(marker.points, points[0].tolist()):
            point.x, point.y, point.z = px, py, pz
        return marker

    def encode(self, engine, version, now_ns: int, carriage, plane_eta) -> bytes:
        """The CDR bytes of ``message(...)`` (the same fields; padding bytes as rclpy left them)."""
        return self.encode_rows(engine, version, np.array([now_ns], dtype=np.int64),
                                np.asarray(carriage, dtype=float)[None, :],
                                [np.asarray(e)[None, :] for e in plane_eta])[0].tobytes()

    def encode_rows(self, engine, version, now_ns: np.ndarray, carriage: np.ndarray, plane_eta) -> np.ndarray:
        """The CDR bytes of N markers at once, ``(N, size)`` uint8 (row i: ``encode`` of stamp
        ``now_ns[i]`` [ns] >= 0, ``carriage[i]`` and each plane's ``eta[i]``): the template
        repeated, the stamps and the points written as columns."""
        if self._version != version:
            self._build(engine, version)
        now = np.asarray(now_ns, dtype=np.int64)
        n = now.shape[0]
        rows = np.empty((n, len(self._template)), dtype=np.uint8)
        rows[:] = np.frombuffer(self._template, dtype=np.uint8)
        stamps = np.empty((n, 2), dtype="<u4")
        stamps[:, 0], stamps[:, 1] = np.divmod(now, 1_000_000_000)
        rows[:, self._stamp_at:self._stamp_at + 8] = stamps.view(np.uint8)
        points = self._points(carriage, plane_eta).astype("<f8").reshape(n, -1).view(np.uint8)
        rows[:, self._points_at:self._points_at + points.shape[1]] = points
        return rows
