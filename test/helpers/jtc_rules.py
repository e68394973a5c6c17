"""The acceptance rules of ros2_control's JointTrajectoryController for a JointTrajectory.

A JointTrajectoryController (JTC) cannot run here (no ros2_control wheel), so this module
restates, rule by rule, what it checks before it takes a message from its
``~/joint_trajectory`` topic. Source: ros2_controllers, jazzy branch,
``joint_trajectory_controller/src/joint_trajectory_controller.cpp``:
``JointTrajectoryController::topic_callback`` drops every message for which
``JointTrajectoryController::validate_trajectory_msg`` returns false; that function
(with ``validate_trajectory_point_field`` for the field sizes) checks, in this order:

1. ``partial_joints``: unless ``allow_partial_joints_goal``, the message names as many
   joints as the controller has;
2. ``joint_names_empty``: the message names at least one joint;
3. ``points_empty``: the message has at least one point;
4. ``joint_unknown``: every joint name is one of the controller's ``joints``;
5. ``last_velocity``: unless ``allow_nonzero_velocity_at_trajectory_end``, every velocity
   of the last point is within ``std::numeric_limits<float>::epsilon()`` of 0;
6. ``ends_in_past``: if ``header.stamp`` is not 0, ``header.stamp`` + the last point's
   ``time_from_start`` is not earlier than the receiving node's ``now()`` (a zero stamp
   means "start on receipt" and skips the check);
7. ``time_not_increasing``: ``time_from_start`` strictly increases from point to point;
8. ``field_size``: per point, ``positions`` has one value per joint name, ``velocities``
   and ``accelerations`` are empty or have one per joint name (with
   ``allow_integration_in_goal_trajectories``: at least one of the three is given and
   each given one has one value per joint name);
9. ``effort_without_interface``: ``effort`` is empty unless ``effort`` is one of the
   controller's ``command_interfaces``.

:func:`violations` returns the rules a message breaks; the controller rejects a message
that breaks any of them (it stops at the first, :func:`first_violation`).
"""

from dataclasses import dataclass
from pathlib import Path
from typing import Any, List, Optional, Tuple, Union

import numpy as np
import yaml

#: ``std::numeric_limits<float>::epsilon()``: the JTC's "zero" for the last velocity.
FLOAT_EPSILON = float(np.finfo(np.float32).eps)
_NS = 1_000_000_000

#: Every rule, in the order validate_trajectory_msg checks them.
RULES = ('partial_joints', 'joint_names_empty', 'points_empty', 'joint_unknown',
         'last_velocity', 'ends_in_past', 'time_not_increasing', 'field_size',
         'effort_without_interface')


@dataclass(frozen=True)
class JtcConfig:
    """The controller parameters that validate_trajectory_msg reads (JTC defaults).

    Attributes:
        joints: the controller's ``joints``.
        command_interfaces: the controller's ``command_interfaces``.
        allow_partial_joints_goal: JTC parameter of the same name.
        allow_nonzero_velocity_at_trajectory_end: JTC parameter of the same name.
        allow_integration_in_goal_trajectories: JTC parameter of the same name.
    """

    joints: Tuple[str, ...]
    command_interfaces: Tuple[str, ...] = ('position',)
    allow_partial_joints_goal: bool = False
    allow_nonzero_velocity_at_trajectory_end: bool = False
    allow_integration_in_goal_trajectories: bool = False

    @classmethod
    def from_yaml(cls, path: Union[str, Path], controller: str) -> 'JtcConfig':
        """The configuration of ``controller`` in a ros2_control parameter file."""
        data = yaml.safe_load(Path(path).read_text(encoding='utf-8'))
        params = data[controller]['ros__parameters']
        names = [f.name for f in cls.__dataclass_fields__.values()]
        values = {k: (tuple(v) if isinstance(v, list) else v)
                  for k, v in params.items() if k in names}
        return cls(**values)


def _ns(duration: Any) -> int:
    return int(duration.sec) * _NS + int(duration.nanosec)


def violations(msg: Any, config: JtcConfig, now_ns: int) -> List[str]:
    """The rules (names from :data:`RULES`) that ``msg`` breaks for ``config``.

    Args:
        msg: a ``trajectory_msgs/msg/JointTrajectory``.
        config: the receiving controller's parameters.
        now_ns: the receiving node's clock when the message arrives [ns].
    """
    out = []
    names = list(msg.joint_names)
    points = list(msg.points)
    if not config.allow_partial_joints_goal and len(names) != len(config.joints):
        out.append('partial_joints')
    if not names:
        out.append('joint_names_empty')
    if not points:
        out.append('points_empty')
        return out                      # the remaining rules read points.back()
    if any(name not in config.joints for name in names):
        out.append('joint_unknown')
    if not config.allow_nonzero_velocity_at_trajectory_end and any(
            abs(v) > FLOAT_EPSILON for v in points[-1].velocities):
        out.append('last_velocity')
    stamp = _ns(msg.header.stamp)
    if stamp != 0 and stamp + _ns(points[-1].time_from_start) < now_ns:
        out.append('ends_in_past')
    count = len(names)
    times = [_ns(p.time_from_start) for p in points]
    if any(b <= a for a, b in zip(times, times[1:])):
        out.append('time_not_increasing')
    for point in points:
        sizes = [len(point.positions), len(point.velocities), len(point.accelerations)]
        if config.allow_integration_in_goal_trajectories:
            bad = not any(sizes) or any(s not in (0, count) for s in sizes)
        else:
            bad = sizes[0] != count or any(s not in (0, count) for s in sizes[1:])
        if bad:
            out.append('field_size')
            break
    if 'effort' not in config.command_interfaces and any(len(p.effort) for p in points):
        out.append('effort_without_interface')
    return out


def first_violation(msg: Any, config: JtcConfig, now_ns: int) -> Optional[str]:
    """The rule that makes the controller reject ``msg`` (None: accepted)."""
    found = violations(msg, config, now_ns)
    return min(found, key=RULES.index) if found else None
