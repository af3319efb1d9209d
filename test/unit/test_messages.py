"""The beam marker's CDR template (ros/messages.py): the bytes ``encode`` patches decode to the
message ``message`` builds and rclpy serialises, in one plane and in three axes."""
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from visualization_msgs.msg import Marker

from ftrm_ros.ros.messages import MARKER_POINTS, BeamMarker
from ftrm_ros.sim.engine import Engine

GANTRY = {"stage.joints": ["x", "y", "z"], "beam.axis": "-z", "beam.thickness_axis": "+x", "model.planes": "both",
          "disturbance.axis": "+z", "motion.profile": "hold"}


@pytest.mark.parametrize("config", [{}, {"model.planes": "both"}, GANTRY])
def test_encoded_marker_is_the_serialised_message(config):
    engine = Engine(config)
    frame = engine.advance(321)
    built, encoded = BeamMarker(), BeamMarker()
    for j, now in ((0, 0), (100, 1_234_567_891), (320, 2**31 * 10**9 - 1)):
        carriage, eta = frame.carriage[j], [e[j] for e in frame.plane_eta]
        expected = deserialize_message(serialize_message(built.message(engine, 1, now, carriage, eta)), Marker)
        got = deserialize_message(encoded.encode(engine, 1, now, carriage, eta), Marker)
        assert got == expected
        assert (got.header.stamp.sec, got.header.stamp.nanosec) == divmod(now, 10**9)
        assert len(got.points) == MARKER_POINTS
    # The tip point is the published tip position (carriage + L e_a + deflection), to rounding.
    tip = got.points[-1]
    assert np.allclose([tip.x, tip.y, tip.z], frame.tip_position[320], rtol=0, atol=1e-15)


@pytest.mark.parametrize("config", [{}, GANTRY])
def test_a_block_of_markers_is_each_marker_alone(config):
    """``encode_rows`` (a block's markers at once, as the node records them) gives, row by row,
    the bytes of ``encode`` of that marker alone, and those decode to the rclpy message."""
    engine = Engine(config)
    frame = engine.advance(200)
    steps = np.array([0, 33, 66, 100, 133, 166, 199])
    now = (steps + 1) * 1_000_000 + 7
    # One instance for the block and the single markers: rclpy leaves the padding bytes of the
    # message it serialises into the template as it finds them, so two templates may differ there.
    alone, built = BeamMarker(), BeamMarker()
    rows = alone.encode_rows(engine, 1, now, frame.carriage[steps], [e[steps] for e in frame.plane_eta])
    assert rows.dtype == np.uint8 and rows.shape[0] == steps.size
    for i, j in enumerate(steps):
        carriage, eta = frame.carriage[j], [e[j] for e in frame.plane_eta]
        assert rows[i].tobytes() == alone.encode(engine, 1, int(now[i]), carriage, eta)
        expected = deserialize_message(serialize_message(built.message(engine, 1, int(now[i]), carriage, eta)), Marker)
        assert deserialize_message(rows[i].tobytes(), Marker) == expected
