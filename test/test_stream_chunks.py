"""Pre-serialised stream chunks: stamps, rows, and what one tick publishes."""

from geometry_msgs.msg import PointStamped
import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from trajectory_msgs.msg import JointTrajectory

from biped_gait.gait.parameters import default_parameters
from biped_gait.gait.setpoints import PreparedGait
from biped_gait.gait.stream import GaitStream, stamp_ns
from biped_gait.gait.synthesis import synthesize
from biped_gait.model.joints import JOINT_NAMES
from biped_gait.model.robot import load_robot
from biped_gait.ros.stream_chunks import (CHUNK_TICKS, ChunkBuilder,
                                          ChunkPublisher)
from biped_gait.ros.trajectory_wire import TrajectoryTemplate
from biped_gait.ros.wire import PointTemplate, read_stamp

RATE = 500
HORIZON = 3
T0 = 5 * 10 ** 9


@pytest.fixture(scope='module')
def stream() -> GaitStream:
    """The default gait of the paper robot at RATE."""
    gait = synthesize(default_parameters(), load_robot('paper')).gait
    return GaitStream(PreparedGait(gait, RATE), HORIZON)


@pytest.fixture(scope='module')
def chunk(stream):
    """The second chunk of the stream, stamped from T0."""
    builder = ChunkBuilder(TrajectoryTemplate(JOINT_NAMES, HORIZON + 1, RATE),
                           PointTemplate('odom'), RATE)
    return builder.build(CHUNK_TICKS, stream.window(CHUNK_TICKS, CHUNK_TICKS), T0)


def test_every_message_carries_its_ticks_stamp(chunk):
    """Row i of every topic is stamped t0 + (first + i) / rate."""
    expected = [stamp_ns(T0, CHUNK_TICKS + i, RATE) for i in range(CHUNK_TICKS)]
    for messages in (chunk.trajectories, chunk.zmp, chunk.com):
        assert [read_stamp(m) for m in messages] == expected


def test_a_row_holds_its_ticks_setpoint_and_horizon(chunk):
    """The trajectory of row i has the setpoints of ticks first + i .. + horizon."""
    i = 17
    msg = deserialize_message(chunk.trajectories[i], JointTrajectory)
    np.testing.assert_allclose([p.positions for p in msg.points],
                               chunk.window.positions[i:i + HORIZON + 1], atol=0, rtol=0)
    zmp = deserialize_message(chunk.zmp[i], PointStamped)
    assert zmp.point.x == chunk.window.zmp[i]


def _sent(aux_every: int, restamp_trajectory: bool, chunk, stamp):
    sent = {'trajectory': [], 'zmp': [], 'com': []}
    publish = ChunkPublisher(sent['trajectory'].append, sent['zmp'].append,
                             sent['com'].append, aux_every, restamp_trajectory)
    for row in range(10):
        publish(chunk.first + row, chunk, row, None if stamp is None else stamp + row)
    return sent


def test_points_go_out_on_every_aux_tick_only(chunk):
    """aux_every 4: ~/zmp and ~/com on ticks divisible by 4, the trajectory every tick."""
    sent = _sent(4, True, chunk, None)
    assert len(sent['trajectory']) == 10
    assert sent['zmp'] == [chunk.zmp[r] for r in range(10) if (chunk.first + r) % 4 == 0]


def test_a_stamp_restamps_the_points_and_the_trajectory_if_asked(chunk):
    """With a stamp, points always carry it; the trajectory only with restamp_trajectory."""
    kept = _sent(1, False, chunk, 10 ** 9)
    moved = _sent(1, True, chunk, 10 ** 9)
    assert kept['trajectory'] == chunk.trajectories[:10]
    assert [read_stamp(m) for m in moved['trajectory']] == [10 ** 9 + r for r in range(10)]
    assert [read_stamp(m) for m in kept['com']] == [10 ** 9 + r for r in range(10)]
