"""What gait_server shows of a gait besides the stream: ``~/gait``, ``~/markers``, the URDF.

:class:`CycleMessages` serialises one whole cycle of a prepared gait for the latched
``~/gait`` (a ``JointTrajectory`` template per cycle length, the last few kept: a
gait change usually keeps the length); :class:`SetpointMarkers` draws one setpoint
as ``~/markers`` (stick figure, ZMP, CoM, support interval on the ground, ROS frame x
forward, z up [m]); :func:`robot_description` is the text of ``/robot_description``.
"""

import collections

from visualization_msgs.msg import MarkerArray

from biped_gait.gait.setpoints import PreparedGait, Setpoints, stick_figure
from biped_gait.model.joints import JOINT_NAMES, Phase
from biped_gait.model.robot import RobotModel
from biped_gait.model.urdf import generate_urdf
from biped_gait.resources import urdf_path
from biped_gait.ros import conversions
from biped_gait.ros.trajectory_wire import gait_trajectory, TrajectoryTemplate

#: Cycle templates kept (one per number of points).
CACHED_TEMPLATES = 4
#: Half width [m] of the support interval drawn in single support (a point contact).
_TIP_HALF_WIDTH = 0.01


class CycleMessages:
    """The ``~/gait`` message of a prepared gait: one cycle from gait time 0 (left stance).

    Args:
        rate: the control rate [Hz] (spacing of the points).
    """

    def __init__(self, rate: int) -> None:
        self._rate = rate
        self._cache: 'collections.OrderedDict[int, TrajectoryTemplate]' = \
            collections.OrderedDict()

    def build(self, prepared: PreparedGait, stamp: int) -> bytes:
        """The serialised ``JointTrajectory`` of ``prepared``'s cycle, stamped ``stamp`` [ns]."""
        cycle = prepared.cycle
        return gait_trajectory(self._template(len(cycle)), cycle.positions, cycle.velocities,
                               cycle.accelerations, cycle.efforts, stamp)

    def _template(self, points: int) -> TrajectoryTemplate:
        template = self._cache.pop(points, None)
        if template is None:
            template = TrajectoryTemplate(JOINT_NAMES, points, self._rate)
        self._cache[points] = template
        while len(self._cache) > CACHED_TEMPLATES:
            self._cache.popitem(last=False)
        return template


class SetpointMarkers:
    """``~/markers`` of one setpoint (used by one thread: the builder reuses its messages).

    Args:
        robot: the robot (link lengths of the stick figure).
        frame_id: the markers' frame.
    """

    def __init__(self, robot: RobotModel, frame_id: str) -> None:
        self._robot = robot
        self._builder = conversions.MarkerBuilder(frame_id)

    def build(self, window: Setpoints, i: int, stamp: int) -> MarkerArray:
        """The markers of row ``i`` of ``window``, stamped ``stamp`` [ns]."""
        figure = stick_figure(window.positions[i], window.stance[i], window.stance_tip[i],
                              self._robot)
        rear = float(figure['stance_tip'][0])
        if window.phase[i] == Phase.DOUBLE_SUPPORT:
            support = tuple(sorted((rear, float(figure['swing_tip'][0]))))
        else:
            support = (rear - _TIP_HALF_WIDTH, rear + _TIP_HALF_WIDTH)
        return self._builder.update(figure, float(window.zmp[i]), window.com[i], support,
                                    stamp)


def robot_description(robot: RobotModel, name: str) -> str:
    """The URDF of ``robot`` (the shipped one for the paper's robot).

    Args:
        robot: the loaded model.
        name: the ``robot`` parameter it was loaded from.

    Returns:
        The URDF text.
    """
    if robot.name == 'paper_five_link' or name == 'paper':
        return urdf_path().read_text(encoding='utf-8')
    return generate_urdf(robot)
