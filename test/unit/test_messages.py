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
