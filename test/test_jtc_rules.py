"""JointTrajectoryController acceptance rules and the stream format, without a node.

The rules are restated in test/helpers/jtc_rules.py; the format (stream_fields,
stamp_mode) is biped_gait.ros.conversions'.

Each rule of ``JointTrajectoryController::validate_trajectory_msg`` (ros2_controllers,
jazzy branch, ``joint_trajectory_controller/src/joint_trajectory_controller.cpp``) has a
test that breaks it and one that shows the neighbouring message is accepted.
"""

from pathlib import Path

from builtin_interfaces.msg import Duration
from helpers.jtc_rules import first_violation, FLOAT_EPSILON, JtcConfig, RULES, violations
import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from biped_gait.exceptions import InvalidParameterError
from biped_gait.model.joints import JOINT_NAMES
from biped_gait.ros.conversions import POINT_FIELDS, STREAM_PARAMETERS
from biped_gait.ros.trajectory_wire import TrajectoryTemplate
from biped_gait.ros.wire import read_stamp

REPO = Path(__file__).resolve().parent.parent
NOW = 1_700_000_000 * 10**9           # the receiving node's clock [ns]
PERIOD = 2_000_000                    # 500 Hz [ns]
CONFIG = JtcConfig(joints=tuple(JOINT_NAMES), command_interfaces=('position', 'velocity'))


def _message(points: int = 3, joints=JOINT_NAMES, stamp: int = NOW,
             velocity: float = 0.0) -> JointTrajectory:
    """Build a message every rule accepts: positions, velocities (last: ``velocity``)."""
    msg = JointTrajectory(joint_names=list(joints))
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 10**9)
    for j in range(points):
        sec, nanosec = divmod(j * PERIOD, 10**9)
        msg.points.append(JointTrajectoryPoint(
            positions=[0.1 * j] * len(joints), velocities=[velocity] * len(joints),
            time_from_start=Duration(sec=sec, nanosec=nanosec)))
    return msg


def test_the_crafted_message_is_accepted():
    """The base message of these tests breaks no rule."""
    assert violations(_message(), CONFIG, NOW) == []
    assert first_violation(_message(), CONFIG, NOW) is None


def test_partial_joints_rule():
    """Fewer joints than the controller's: refused unless allow_partial_joints_goal."""
    msg = _message(joints=JOINT_NAMES[:5])
    assert violations(msg, CONFIG, NOW) == ['partial_joints']
    partial = JtcConfig(joints=CONFIG.joints, command_interfaces=CONFIG.command_interfaces,
                        allow_partial_joints_goal=True)
    assert violations(msg, partial, NOW) == []


def test_joint_names_empty_rule():
    """No joint names (and so no values): refused even when partial goals are allowed."""
    msg = _message(joints=())
    partial = JtcConfig(joints=CONFIG.joints, command_interfaces=CONFIG.command_interfaces,
                        allow_partial_joints_goal=True)
    assert violations(msg, partial, NOW) == ['joint_names_empty']


def test_points_empty_rule():
    """A message without points is refused."""
    assert violations(_message(points=0), CONFIG, NOW) == ['points_empty']


def test_joint_unknown_rule():
    """A joint name the controller does not have is refused."""
    msg = _message()
    msg.joint_names[2] = 'left_toe'
    assert violations(msg, CONFIG, NOW) == ['joint_unknown']


@pytest.mark.parametrize('velocity, allowed, refused', [
    (1e-3, False, True), (2 * FLOAT_EPSILON, False, True), (FLOAT_EPSILON, False, False),
    (-FLOAT_EPSILON, False, False), (0.5, True, False)])
def test_last_velocity_rule(velocity, allowed, refused):
    """|last velocity| > float epsilon: refused unless allow_nonzero_velocity_at_trajectory_end."""
    config = JtcConfig(joints=CONFIG.joints, command_interfaces=CONFIG.command_interfaces,
                       allow_nonzero_velocity_at_trajectory_end=allowed)
    found = violations(_message(velocity=velocity), config, NOW)
    assert found == (['last_velocity'] if refused else [])


def test_last_velocity_rule_reads_only_the_last_point():
    """A moving middle point is fine when the last point is at rest."""
    msg = _message()
    msg.points[1].velocities = [3.0] * len(JOINT_NAMES)
    assert violations(msg, CONFIG, NOW) == []


def test_ends_in_past_rule():
    """A message whose last point is before now is refused; ending exactly now is not."""
    end = 2 * PERIOD                  # time_from_start of the last of 3 points
    assert violations(_message(stamp=NOW - end - 1), CONFIG, NOW) == ['ends_in_past']
    assert violations(_message(stamp=NOW - end), CONFIG, NOW) == []


def test_zero_stamp_skips_the_end_time_rule():
    """header.stamp 0 means 'start on receipt': never in the past."""
    assert violations(_message(stamp=0), CONFIG, NOW) == []


@pytest.mark.parametrize('times', [(0, 0, PERIOD), (0, 2 * PERIOD, PERIOD)])
def test_time_not_increasing_rule(times):
    """Equal or decreasing time_from_start is refused."""
    msg = _message()
    for point, ns in zip(msg.points, times):
        point.time_from_start = Duration(sec=0, nanosec=ns)
    assert violations(msg, CONFIG, NOW) == ['time_not_increasing']


@pytest.mark.parametrize('field, size, refused', [
    ('positions', 5, True), ('positions', 0, True), ('velocities', 5, True),
    ('accelerations', 7, True), ('velocities', 0, False), ('accelerations', 6, False)])
def test_field_size_rule(field, size, refused):
    """positions: one per joint; velocities, accelerations: none or one per joint."""
    msg = _message()
    setattr(msg.points[1], field, [0.0] * size)
    assert violations(msg, CONFIG, NOW) == (['field_size'] if refused else [])


def test_field_size_rule_with_integration():
    """With allow_integration_in_goal_trajectories: any one field, of the right size."""
    config = JtcConfig(joints=CONFIG.joints, command_interfaces=CONFIG.command_interfaces,
                       allow_integration_in_goal_trajectories=True)
    msg = _message()
    msg.points[1].positions = []
    assert violations(msg, config, NOW) == []
    msg.points[1].velocities = []
    assert violations(msg, config, NOW) == ['field_size']


def test_effort_rule():
    """Effort values are refused unless the controller has an effort command interface."""
    msg = _message()
    msg.points[0].effort = [1.0] * len(JOINT_NAMES)
    assert violations(msg, CONFIG, NOW) == ['effort_without_interface']
    effort = JtcConfig(joints=CONFIG.joints, command_interfaces=('effort',))
    assert violations(msg, effort, NOW) == []


def test_first_violation_follows_the_order_of_the_source():
    """With several rules broken, the first one validate_trajectory_msg checks is reported."""
    msg = _message(stamp=1, velocity=1.0)
    msg.points[0].effort = [1.0] * len(JOINT_NAMES)
    assert violations(msg, CONFIG, NOW) == ['last_velocity', 'ends_in_past',
                                            'effort_without_interface']
    assert first_violation(msg, CONFIG, NOW) == 'last_velocity'
    assert RULES.index('last_velocity') < RULES.index('effort_without_interface')


def test_config_of_the_shipped_controller():
    """config/ros2_controllers.yaml: six joints, position + velocity, moving ends allowed."""
    config = JtcConfig.from_yaml(REPO / 'config' / 'ros2_controllers.yaml',
                                 'joint_trajectory_controller')
    assert config.joints == tuple(JOINT_NAMES)
    assert config.command_interfaces == ('position', 'velocity')
    assert config.allow_nonzero_velocity_at_trajectory_end


# -- the stream format -----------------------------------------------------------


def _arrays(points: int, seed: int = 3):
    rng = np.random.default_rng(seed)
    return [rng.normal(size=(points, len(JOINT_NAMES))) for _ in range(4)]


@pytest.mark.parametrize('fields', [('positions',), ('positions', 'velocities'),
                                    ('positions', 'velocities', 'accelerations'),
                                    ('positions', 'effort'), POINT_FIELDS])
@pytest.mark.parametrize('points', [1, 2, 5, 11])
def test_template_carries_exactly_the_chosen_fields(fields, points):
    """Pre-serialized bytes equal the slow-path message: chosen fields full, others empty."""
    template = TrajectoryTemplate(JOINT_NAMES, points, 500, fields=fields)
    arrays = _arrays(points)
    data = template.stamped(template.build(*(a[None] for a in arrays)), np.array([NOW]))[0]
    msg = deserialize_message(data.tobytes(), JointTrajectory)
    assert msg == template.message(*arrays, stamp=NOW)
    for point, j in zip(msg.points, range(points)):
        for name, array in zip(POINT_FIELDS, arrays):
            expected = array[j] if name in fields else np.zeros(0)
            np.testing.assert_array_equal(getattr(point, name), expected)


def test_stamp_modes():
    """'setpoint' writes the first point's time into header.stamp, 'zero' leaves 0."""
    stamps = np.array([NOW, NOW + PERIOD])
    for mode, expected in (('setpoint', list(stamps)), ('zero', [0, 0])):
        template = TrajectoryTemplate(JOINT_NAMES, 3, 500, stamp_mode=mode)
        block = template.build(*(np.stack([a, a]) for a in _arrays(3)))
        assert [read_stamp(row.tobytes()) for row in template.stamped(block, stamps)] == expected
        assert template.message(*_arrays(3), stamp=NOW).header.stamp.sec == \
            (expected[0] // 10**9)


def test_default_stream_is_refused_and_the_jtc_setting_accepted():
    """The default four fields break the shipped JTC's effort rule; pos + vel break none."""
    config = JtcConfig.from_yaml(REPO / 'config' / 'ros2_controllers.yaml',
                                 'joint_trajectory_controller')
    arrays = _arrays(11)
    default = TrajectoryTemplate(JOINT_NAMES, 11, 500).message(*arrays, stamp=NOW)
    assert violations(default, config, NOW) == ['effort_without_interface']
    jtc = TrajectoryTemplate(JOINT_NAMES, 11, 500, fields=('positions', 'velocities'))
    assert violations(jtc.message(*arrays, stamp=NOW), config, NOW) == []


def test_stream_fields_are_returned_in_message_order():
    """Any order is accepted; the template keeps the message's field order."""
    assert STREAM_PARAMETERS['stream_fields'].check(['effort', 'positions']) == \
        ('positions', 'effort')
    assert STREAM_PARAMETERS['stream_fields'].default == POINT_FIELDS


@pytest.mark.parametrize('value, words', [
    (['velocities', 'effort'], 'must include positions'),
    (['positions', 'jerk'], "unknown field 'jerk'"),
    (['positions', 'positions'], 'must not repeat'),
    ('positions', 'must be a string array'),
    ([1, 2], 'must be a string array'),
    ([], 'must include positions')])
def test_bad_stream_fields_are_rejected_by_name(value, words):
    """Every bad stream_fields names the parameter and what is wrong."""
    with pytest.raises(InvalidParameterError) as err:
        TrajectoryTemplate(JOINT_NAMES, 3, 500, fields=value)
    assert err.value.parameters == ('stream_fields',) and words in str(err.value)


@pytest.mark.parametrize('value', ['now', '', 0, None])
def test_bad_stamp_mode_is_rejected_by_name(value):
    """stamp_mode is one of 'setpoint', 'zero'; anything else names the parameter."""
    with pytest.raises(InvalidParameterError) as err:
        TrajectoryTemplate(JOINT_NAMES, 3, 500, stamp_mode=value)
    assert err.value.parameters == ('stamp_mode',)
