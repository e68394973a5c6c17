"""The wire layer (ros/wire.py, ros/trajectory_wire.py) against rclpy and rosbags.

Every hot topic's bytes are held to rclpy's deserialiser field by field and, byte for
byte, to what the rosbags ROS 2 Jazzy typestore serialises for the same message (its
padding is zero, as ours); rclpy's and rosbags' serialisations are decoded by ours;
a wrong encapsulation header is refused.
"""

from builtin_interfaces.msg import Duration
from geometry_msgs.msg import PointStamped, PoseStamped, WrenchStamped
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from biped_gait.bag.msgdefs import jazzy_typestore
from biped_gait.model.joints import JOINT_NAMES
from biped_gait.ros import wire
from biped_gait.ros.conversions import POINT_FIELDS
from biped_gait.ros.trajectory_wire import (gait_trajectory, TrajectoryDecoder,
                                            TrajectoryTemplate)

STORE = jazzy_typestore()
STAMP = 1_700_000_000_123_456_789


def _with_frame(msg, frame_id: str):
    msg.header.frame_id = frame_id
    return msg


#: biped_sim's templated messages (and odd frame lengths for every alignment).
MESSAGES = [
    ('joint_states', JointState(name=list(JOINT_NAMES), position=[0.0] * 6,
                                velocity=[0.0] * 6, effort=[0.0] * 6), 18),
    ('tracking', JointState(name=list(JOINT_NAMES), position=[0.0] * 6,
                            velocity=[0.0] * 6), 12),
    ('odd names', JointState(name=['a', 'bb', 'ccc'], position=[0.0] * 3,
                             velocity=[0.0] * 3, effort=[0.0] * 3), 9),
    ('zmp', _with_frame(PointStamped(), 'odom'), 3),
    ('zmp, frame of 1', _with_frame(PointStamped(), 'a'), 3),
    ('base_pose', _with_frame(PoseStamped(), 'odom_x'), 7),
    ('ground_reaction', _with_frame(WrenchStamped(), 'left_foot'), 6),
]


def _same(ours, theirs) -> None:
    """Assert that an rclpy message and a rosbags message hold the same values."""
    for name in ours.get_fields_and_field_types():
        mine, other = getattr(ours, name), getattr(theirs, name)
        if hasattr(mine, 'get_fields_and_field_types'):
            _same(mine, other)
        elif isinstance(mine, list) and mine and hasattr(mine[0], 'get_fields_and_field_types'):
            assert len(mine) == len(other), name
            for a, b in zip(mine, other):
                _same(a, b)
        elif isinstance(mine, (str, int, float)):
            assert mine == other, name
        else:
            np.testing.assert_array_equal(np.asarray(mine), np.asarray(other), err_msg=name)


def _expected(msg, values: np.ndarray, stamp: int):
    """``msg`` with its first float64 values and its header stamp set (rclpy objects)."""
    out = deserialize_message(serialize_message(msg), type(msg))
    it = iter(values.tolist())
    for name in ('position', 'velocity', 'effort'):
        if hasattr(out, name) and len(getattr(out, name)):
            setattr(out, name, [next(it) for _ in getattr(out, name)])
    targets = {PointStamped: [('point', 'xyz')],
               PoseStamped: [('pose.position', 'xyz'), ('pose.orientation', 'xyzw')],
               WrenchStamped: [('wrench.force', 'xyz'), ('wrench.torque', 'xyz')]}
    for path, axes in targets.get(type(out), []):
        node = out
        for part in path.split('.'):
            node = getattr(node, part)
        for axis in axes:
            setattr(node, axis, next(it))
    out.header.stamp.sec, out.header.stamp.nanosec = divmod(stamp, 10 ** 9)
    return out


@pytest.mark.parametrize('label, msg, count', MESSAGES, ids=[m[0] for m in MESSAGES])
def test_a_templated_message_reads_back_in_rclpy_field_by_field(label, msg, count):
    """The rclpy deserialiser reads what MessageTemplate built to the message with those values."""
    values = np.random.default_rng(count).normal(size=count)
    got = deserialize_message(wire.MessageTemplate(msg, count).build(STAMP, values), type(msg))
    assert got == _expected(msg, values, STAMP)


@pytest.mark.parametrize('label, msg, count', MESSAGES, ids=[m[0] for m in MESSAGES])
def test_a_templated_message_is_the_rosbags_serialisation(label, msg, count):
    """The bytes are those the rosbags Jazzy typestore writes, and it reads the values."""
    template = wire.MessageTemplate(msg, count)
    values = np.random.default_rng(count + 1).normal(size=count)
    data = template.build(STAMP, values)
    theirs = STORE.deserialize_cdr(data, template.type_name)
    _same(_expected(msg, values, STAMP), theirs)
    assert bytes(STORE.serialize_cdr(theirs, template.type_name)) == data


def test_a_block_holds_one_message_per_row():
    """MessageTemplate.block(values (K, n)) equals K single builds (stamps 0)."""
    template = wire.MessageTemplate(MESSAGES[0][1], 18)
    values = np.random.default_rng(5).normal(size=(4, 18))
    block = template.block(values)
    assert [row.tobytes() for row in block] == [template.build(0, v) for v in values]


def test_point_template_rows_read_back_in_rclpy_and_rosbags():
    """Rows of a PointTemplate: rclpy reads the points, rosbags writes the same bytes."""
    template = wire.PointTemplate('odom')
    xyz = np.random.default_rng(6).normal(size=(5, 3))
    rows = wire.split(wire.with_stamps(template.build(xyz), STAMP + np.arange(5)))
    for k, data in enumerate(rows):
        msg = deserialize_message(data, PointStamped)
        assert (msg.point.x, msg.point.y, msg.point.z) == tuple(xyz[k])
        assert msg.header.frame_id == 'odom' and wire.read_stamp(data) == STAMP + k
        theirs = STORE.deserialize_cdr(data, 'geometry_msgs/msg/PointStamped')
        assert bytes(STORE.serialize_cdr(theirs, 'geometry_msgs/msg/PointStamped')) == data


def test_clock_bytes_read_back_in_rclpy_and_rosbags():
    """ClockBytes.build(ns) is the Clock of ns for rclpy, rosbags and read_clock."""
    clock = wire.ClockBytes()
    for ns in (0, 5, STAMP):
        data = clock.build(ns)
        msg = deserialize_message(data, Clock)
        assert msg.clock.sec * 10 ** 9 + msg.clock.nanosec == ns == wire.read_clock(data)
        assert bytes(STORE.serialize_cdr(STORE.deserialize_cdr(data, 'rosgraph_msgs/msg/Clock'),
                                         'rosgraph_msgs/msg/Clock')) == data


def test_restamp_and_set_stamp_write_the_header_stamp():
    """Functions restamp and set_stamp change header.stamp as rclpy reads it, nothing else."""
    msg = _with_frame(PointStamped(), 'odom')
    msg.point.x = 1.5
    data = serialize_message(msg)
    again = bytearray(wire.restamp(data, STAMP))
    assert deserialize_message(bytes(again), PointStamped) == _expected(msg, np.array(
        [1.5, 0.0, 0.0]), STAMP)
    wire.set_stamp(again, 42)
    assert wire.read_stamp(bytes(again)) == 42


@pytest.mark.parametrize('fields', [('positions',), ('positions', 'velocities'),
                                    ('positions', 'effort'), POINT_FIELDS])
@pytest.mark.parametrize('frame_id', ['', 'odom_x'])
@pytest.mark.parametrize('points', [1, 3, 11])
def test_a_trajectory_template_is_the_rosbags_serialisation(fields, frame_id, points):
    """Stream messages: rosbags reads every field and writes the very same bytes."""
    template = TrajectoryTemplate(JOINT_NAMES, points, 500.0, frame_id, fields)
    arrays = [np.random.default_rng(j).normal(size=(points, 6)) for j in range(4)]
    data = template.stamped(template.build(*(a[None] for a in arrays)),
                            np.array([STAMP]))[0].tobytes()
    theirs = STORE.deserialize_cdr(data, 'trajectory_msgs/msg/JointTrajectory')
    _same(template.message(*arrays, stamp=STAMP), theirs)
    assert bytes(STORE.serialize_cdr(theirs, 'trajectory_msgs/msg/JointTrajectory')) == data


def test_a_window_block_is_one_message_per_tick():
    """build_window row k holds setpoint rows k .. k + points - 1 (rclpy reads them)."""
    template = TrajectoryTemplate(JOINT_NAMES, 4, 500.0)
    rng = np.random.default_rng(8)

    class Window:
        positions, velocities, accelerations, efforts = (rng.normal(size=(9, 6))
                                                         for _ in range(4))
    block = template.build_window(Window, 6)
    for k in range(6):
        msg = deserialize_message(block[k].tobytes(), JointTrajectory)
        assert msg == template.message(*(getattr(Window, a)[k:k + 4] for a in (
            'positions', 'velocities', 'accelerations', 'efforts')))


def _trajectory(points: int, joints: int, with_effort: bool, seed: int) -> JointTrajectory:
    rng = np.random.default_rng(seed)
    msg = JointTrajectory(joint_names=[f'j{i}' * (i + 1) for i in range(joints)])
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(STAMP, 10 ** 9)
    msg.header.frame_id = 'odd_length_frame'
    for k in range(points):
        values = rng.normal(size=(4, joints))
        msg.points.append(JointTrajectoryPoint(
            positions=values[0].tolist(), velocities=values[1].tolist(),
            accelerations=values[2].tolist(), effort=values[3].tolist() if with_effort else [],
            time_from_start=Duration(sec=k, nanosec=2_000_000 * k)))
    return msg


def _assert_decoded(decoded, msg: JointTrajectory) -> None:
    stamp, names, times, arrays = decoded
    assert stamp == msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec
    assert names == tuple(msg.joint_names)
    np.testing.assert_array_equal(times, [stamp + p.time_from_start.sec * 10 ** 9
                                          + p.time_from_start.nanosec for p in msg.points])
    for name, array in zip(POINT_FIELDS, arrays):
        values = [list(getattr(p, name)) for p in msg.points]
        if all(len(v) == len(names) for v in values):
            np.testing.assert_array_equal(array, values)
        else:
            assert array is None


@pytest.mark.parametrize('points, joints, with_effort', [(11, 6, True), (3, 6, False),
                                                         (1, 2, True)])
def test_the_decoder_reads_rclpy_and_rosbags_serialisations(points, joints, with_effort):
    """What rclpy and rosbags serialise decodes to the message's values, twice (cached)."""
    msg = _trajectory(points, joints, with_effort, points)
    decoder = TrajectoryDecoder()
    # rclpy's buffer can run past the message (stale bytes), which rosbags refuses.
    exact = serialize_message(msg)[:wire.FieldOffsets(msg).end]
    theirs = STORE.deserialize_cdr(exact, 'trajectory_msgs/msg/JointTrajectory')
    for data in (serialize_message(msg), bytes(STORE.serialize_cdr(
            theirs, 'trajectory_msgs/msg/JointTrajectory'))):
        for _ in range(2):
            _assert_decoded(decoder.decode(data), msg)


def test_the_decoder_reads_a_new_shape_and_new_names():
    """A message of another shape, or of other names of the same lengths, is read anew."""
    decoder = TrajectoryDecoder()
    first = _trajectory(11, 6, True, 1)
    _assert_decoded(decoder.decode(serialize_message(first)), first)
    renamed = _trajectory(11, 6, True, 2)
    renamed.joint_names = [name.upper() for name in renamed.joint_names]
    _assert_decoded(decoder.decode(serialize_message(renamed)), renamed)
    shorter = _trajectory(5, 6, False, 3)
    _assert_decoded(decoder.decode(serialize_message(shorter)), shorter)


def test_the_decoder_reads_what_the_gait_server_streams():
    """A cycle-long gait_trajectory decodes to the arrays it was built from."""
    template = TrajectoryTemplate(JOINT_NAMES, 700, 1000.0)
    arrays = [np.random.default_rng(j).normal(size=(700, 6)) for j in range(4)]
    stamp, names, times, decoded = TrajectoryDecoder().decode(
        gait_trajectory(template, *arrays, STAMP))
    assert (stamp, names) == (STAMP, tuple(JOINT_NAMES))
    np.testing.assert_array_equal(times, STAMP + np.round(np.arange(700) * 1e6).astype(int))
    for got, want in zip(decoded, arrays):
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize('header', [b'\x00\x00\x00\x00', b'\x00\x07\x00\x00',
                                    b'\x01\x01\x00\x00'])
def test_a_wrong_encapsulation_header_is_refused(header):
    """Big-endian CDR, XCDR2 or garbage in bytes 0-1: ValueError naming the header."""
    data = header + serialize_message(_trajectory(3, 6, True, 4))[4:]
    with pytest.raises(ValueError, match=r'encapsulation header .*little-endian CDR'):
        TrajectoryDecoder().decode(data)
    with pytest.raises(ValueError, match='encapsulation header'):
        wire.read_stamp(data)


def test_a_truncated_or_empty_message_is_refused():
    """A JointTrajectory cut short, or nothing at all: ValueError, not a wrong array."""
    data = serialize_message(_trajectory(3, 6, True, 5))
    for bad in (data[:40], b''):
        with pytest.raises(ValueError, match='JointTrajectory'):
            TrajectoryDecoder().decode(bad)
    with pytest.raises(ValueError, match='12 bytes'):
        wire.read_stamp(data[:8])
