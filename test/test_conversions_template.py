"""The vectorised JointTrajectory layout of conversions.TrajectoryTemplate.

The template of a whole cycle (~1400 points at 1 kHz) is built per gait change on the
service path, so its layout is computed in numpy rather than point by point; these
tests hold it to the point-by-point CDR walk byte for byte, and to rclpy.
"""

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from trajectory_msgs.msg import JointTrajectory

from biped_gait.model.joints import JOINT_NAMES
from biped_gait.ros import conversions
from biped_gait.ros.conversions import POINT_FIELDS, TrajectoryTemplate

FIELDS = [('positions',), ('positions', 'velocities'), ('positions', 'effort'),
          ('positions', 'accelerations'), ('positions', 'velocities', 'accelerations'),
          POINT_FIELDS]


@pytest.mark.parametrize('fields', FIELDS)
@pytest.mark.parametrize('frame_id', ['', 'a', 'odom', 'odom_x'])
@pytest.mark.parametrize('names', [tuple(JOINT_NAMES), tuple(JOINT_NAMES[:5]), ('j',)])
def test_vectorised_layout_equals_the_point_by_point_walk(fields, frame_id, names):
    """Bytes and value offsets agree for any fields, alignment, length and rate."""
    for points in (1, 2, 3, 4, 5, 11, 700, 1401):
        for rate in (500.0, 1000.0, 333.3, 7.0):
            fast, fast_offsets = conversions._trajectory_layout(names, points, rate, frame_id,
                                                                fields)
            slow, slow_offsets = conversions._trajectory_layout_reference(
                names, points, rate, frame_id, fields)
            assert fast.tobytes() == slow.tobytes(), (points, rate)
            np.testing.assert_array_equal(fast_offsets, slow_offsets)


@pytest.mark.parametrize('fields', [('positions', 'velocities'), POINT_FIELDS])
def test_a_cycle_long_template_deserialises_to_the_slow_path_message(fields):
    """A 1400-point message of random values reads back as the slow-path message."""
    points = 1400
    template = TrajectoryTemplate(JOINT_NAMES, points, 1000.0, fields=fields)
    rng = np.random.default_rng(7)
    arrays = [rng.normal(size=(points, len(JOINT_NAMES))) for _ in range(4)]
    stamp = 1_700_000_000_123_456_789
    data = conversions.gait_trajectory(template, *arrays, stamp)
    assert deserialize_message(data, JointTrajectory) == template.message(*arrays, stamp=stamp)
