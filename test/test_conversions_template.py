"""The vectorised JointTrajectory layout of trajectory_wire.TrajectoryTemplate.

The template of a whole cycle (~1400 points at 1 kHz) is built per gait change on the
service path, so rclpy serialises at most three points and the rest is laid out in
numpy; these tests hold it to rclpy's serialisation of the whole message byte for
byte (padding zeroed), and to rclpy's deserialiser.
"""

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from trajectory_msgs.msg import JointTrajectory

from biped_gait.model.joints import JOINT_NAMES
from biped_gait.ros import trajectory_wire
from biped_gait.ros.conversions import POINT_FIELDS
from biped_gait.ros.trajectory_wire import gait_trajectory, TrajectoryTemplate

FIELDS = [('positions',), ('positions', 'velocities'), ('positions', 'effort'),
          ('positions', 'accelerations'), ('positions', 'velocities', 'accelerations'),
          POINT_FIELDS]


@pytest.mark.parametrize('fields', FIELDS)
@pytest.mark.parametrize('frame_id', ['', 'a', 'odom', 'odom_x'])
@pytest.mark.parametrize('names', [tuple(JOINT_NAMES), tuple(JOINT_NAMES[:5]), ('j',)])
def test_vectorised_layout_equals_rclpys_whole_message(fields, frame_id, names):
    """Bytes and value offsets agree for any fields, alignment and length."""
    for points in (1, 2, 3, 4, 5, 11, 700, 1401):
        fast, fast_offsets = trajectory_wire._trajectory_layout(names, points, 1000.0,
                                                                frame_id, fields)
        slow, slow_offsets = trajectory_wire._trajectory_layout_reference(
            names, points, 1000.0, frame_id, fields)
        assert fast.tobytes() == slow.tobytes(), points
        np.testing.assert_array_equal(fast_offsets, slow_offsets)


@pytest.mark.parametrize('rate', [500.0, 1000.0, 333.3, 7.0])
def test_vectorised_times_equal_rclpys_for_any_rate(rate):
    """time_from_start = round(j * 1e9 / rate) ns in the bytes, as rclpy writes it."""
    for points in (1, 3, 4, 50):
        fast, _ = trajectory_wire._trajectory_layout(JOINT_NAMES, points, rate, 'odom',
                                                     POINT_FIELDS)
        slow, _ = trajectory_wire._trajectory_layout_reference(JOINT_NAMES, points, rate,
                                                               'odom', POINT_FIELDS)
        assert fast.tobytes() == slow.tobytes(), points


@pytest.mark.parametrize('fields', [('positions', 'velocities'), POINT_FIELDS])
def test_a_cycle_long_template_deserialises_to_the_slow_path_message(fields):
    """A 1400-point message of random values reads back as the slow-path message."""
    points = 1400
    template = TrajectoryTemplate(JOINT_NAMES, points, 1000.0, fields=fields)
    rng = np.random.default_rng(7)
    arrays = [rng.normal(size=(points, len(JOINT_NAMES))) for _ in range(4)]
    stamp = 1_700_000_000_123_456_789
    data = gait_trajectory(template, *arrays, stamp)
    assert deserialize_message(data, JointTrajectory) == template.message(*arrays, stamp=stamp)
