"""biped_sim's published topics: the publishers, their message templates, the tick fan-out.

:class:`SimPublishers` creates the node's publishers (``joint_states``, ``~/tracking``,
``~/zmp``, ``~/ground_reaction/*``, ``~/base_pose``, ``~/events``, ``/clock``,
``~/real_time_factor``, ``/tf``) and turns what the simulation process sends
(:mod:`biped_gait.sim.sim_runtime` messages) into messages: the per-tick ones are
pre-serialised (:class:`~biped_gait.ros.wire.MessageTemplate`, ``/clock`` by
:class:`~biped_gait.ros.wire.ClockBytes`) and written into the embedded
recorder directly (no DDS round trip). It keeps the node's time: the newest tick's
stamp, which drives the node's own ROS clock on simulated time
(:class:`~biped_gait.ros.clock_source.DrivenClock`).

Topics (frames: ROS axes, x forward, y left, z up; the paper's y is ROS z):

=================================  ==========================================  ==========
topic                              type                                        rate
=================================  ==========================================  ==========
``joint_states``                   sensor_msgs/JointState: position, velocity,  every tick
                                   effort (applied torque) per URDF joint
``~/zmp``                          geometry_msgs/PointStamped: centre of        ``aux_rate``
                                   pressure of the simulated tip forces and
                                   ankle torques (``frame_id``; none while no
                                   tip pushes on the ground)
``~/ground_reaction/left|right``   geometry_msgs/WrenchStamped in              ``aux_rate``
                                   ``<side>_foot`` (level, at the tip): force
                                   of the ground on the tip, torque.y = -ankle
                                   torque (zero in the air)
``~/base_pose``                    geometry_msgs/PoseStamped: ``base_link``     ``aux_rate``
                                   (hip, torso pitch theta_3 about +y) in
                                   ``frame_id``
``~/tracking``                     sensor_msgs/JointState: per-joint tracking   ``aux_rate``
                                   error q_d - q (position) [rad] and
                                   q_d' - q' (velocity) [rad/s]
``~/events``                       diagnostic_msgs/DiagnosticArray: one status  on events
                                   per touchdown (impact velocity jump),
                                   liftoff, slip, fall, stream lost/resumed,
                                   overrun
``/clock``                         rosgraph_msgs/Clock: simulated time          every tick
                                   (``use_sim_time`` true)
``~/real_time_factor``             std_msgs/Float64: achieved real-time factor  1 Hz (wall)
``/diagnostics``                   diagnostic_msgs/DiagnosticArray: real-time   1 Hz (wall)
                                   factor, simulation state, recorder counts
                                   (levels: :mod:`biped_gait.ros.diagnostics`)
``/tf`` (bag; live only with       tf2_msgs/TFMessage: ``frame_id`` ->          ``tf_rate``
``tf2_msgs``)                      ``base_link`` and every URDF link frame
=================================  ==========================================  ==========

``~/tracking`` is a JointState because it is per joint: names, position and
velocity arrays plot directly (``/biped_sim/tracking.position[1]``), where a
DiagnosticArray would carry strings.
"""

import math
import time
from typing import Any, Dict, List, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, PoseStamped, TransformStamped, WrenchStamped
import numpy as np
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from biped_gait.bag import encode_tf, TF_TYPE
from biped_gait.exceptions import BagError
from biped_gait.model.joints import JOINT_NAMES
from biped_gait.model.robot import RobotModel
from biped_gait.model.urdf import link_frames
from biped_gait.ros.clock_source import DrivenClock
from biped_gait.ros.conversions import stamp_header
from biped_gait.ros.diagnostics import SimulationHealth
from biped_gait.ros.wire import ClockBytes, MessageTemplate
from biped_gait.sim.runtime_messages import (ClockRepeat, EventReport, RateReport, TickBatch,
                                             TickReport)
from biped_gait.sim.sim_types import EventKind, SimEvent, SimState

#: Diagnostic level of each event kind.
LEVELS = {EventKind.TOUCHDOWN: DiagnosticStatus.OK, EventKind.LIFTOFF: DiagnosticStatus.OK,
          EventKind.STREAM_RESUMED: DiagnosticStatus.OK, EventKind.SLIP: DiagnosticStatus.WARN,
          EventKind.STREAM_LOST: DiagnosticStatus.WARN, EventKind.FALL: DiagnosticStatus.ERROR,
          EventKind.OVERRUN: DiagnosticStatus.ERROR}

_NS = 1_000_000_000
# /clock keeps as much history as the per-tick topics (what the bag records as offered):
# ticks leave in batches, and a reliable reader stalled for a few ms still gets each one.
_CLOCK = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
# Per-tick topics keep 2 s of history at 500 Hz: a subscriber stalled for less than
# that (a loaded host) still gets every tick, reliably.
_STATE = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
#: QoS recorded for the node's own topics (what their publishers offer).
_OFFERED = [{'history': 'keep_last', 'depth': 1000, 'reliability': 'reliable',
             'durability': 'volatile'}]
_OFFERED_EVENTS = [{'history': 'keep_last', 'depth': 100, 'reliability': 'reliable',
                    'durability': 'volatile'}]

try:                                        # not in the wheels: /tf goes only to the bag
    from tf2_msgs.msg import TFMessage
except ImportError:                         # pragma: no cover - depends on the install
    TFMessage = None


def quaternion_y(angle: float) -> Tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``angle`` [rad] about +y."""
    return 0.0, math.sin(0.5 * angle), 0.0, math.cos(0.5 * angle)


class SimPublishers:
    """The publishers of biped_sim and the fan-out of each simulated tick.

    Args:
        node: the node that owns the publishers (and logs the events).
        robot: the robot model (link frames, lateral ZMP, ``hardware_id``).
        frame_id: world frame of ``~/zmp``, ``~/base_pose`` and ``/tf``.
        sim_time: the node owns time (publishes ``/clock``; log times are simulated).
        tf_every: ticks between ``/tf`` messages.
        aux_every: ticks between ``~/tracking``, ``~/zmp``, ``~/ground_reaction/*``
            and ``~/base_pose`` messages.
        health: takes the events (``/diagnostics``).

    Attributes:
        recorder: the embedded :class:`~biped_gait.ros.graph_recorder.GraphRecorder`
            the node's own messages are written into, or None (not recording).
        now_ns: ROS time of the newest tick [ns] (written by the publishing thread).
        first_tick: index of the first published tick with a state, or None.
        rtf: the achieved real-time factor last reported, or None.
    """

    def __init__(self, node: Node, robot: RobotModel, frame_id: str, sim_time: bool,
                 tf_every: int, aux_every: int, health: SimulationHealth) -> None:
        self._node = node
        self.robot = robot
        self._frame = frame_id
        self._sim_time = sim_time
        self._tf_every, self._aux_every = tf_every, aux_every
        self._health = health
        self.recorder: Any = None
        self.now_ns = 0
        self.first_tick: Optional[int] = None
        self.rtf: Optional[float] = None
        self._pubs = {
            'joint_states': node.create_publisher(JointState, 'joint_states', _STATE),
            'tracking': node.create_publisher(JointState, '~/tracking', _STATE),
            'zmp': node.create_publisher(PointStamped, '~/zmp', _STATE),
            'ground_reaction/left': node.create_publisher(
                WrenchStamped, '~/ground_reaction/left', _STATE),
            'ground_reaction/right': node.create_publisher(
                WrenchStamped, '~/ground_reaction/right', _STATE),
            'base_pose': node.create_publisher(PoseStamped, '~/base_pose', _STATE),
            'events': node.create_publisher(DiagnosticArray, '~/events', 100),
        }
        self._pub_clock = node.create_publisher(Clock, '/clock', _CLOCK) if sim_time else None
        self._clock_msg = ClockBytes()
        # The node publishes /clock: it sets its own ROS clock from it, instead of
        # receiving every tick back through rclpy's /clock subscription.
        self._driven_clock = DrivenClock(node) if sim_time else None
        self._pub_rtf = node.create_publisher(Float64, '~/real_time_factor', 10)
        self._pub_tf = (node.create_publisher(TFMessage, '/tf', 100)
                        if TFMessage is not None else None)
        self._templates = self._build_templates()
        encode_tf([(0, 'a', 'b', (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))])  # load the typestore

    @property
    def own_topics(self) -> List[str]:
        """The topics written into the bag directly (not subscribed from the graph)."""
        return ['/tf', '/clock'] + [pub.topic_name for pub in self._pubs.values()]

    def handle(self, message: Any) -> bool:
        """Publish a message of the simulation process; False if it publishes nothing."""
        if isinstance(message, TickBatch):
            for report in message.reports():
                self.publish_tick(report)
        elif isinstance(message, TickReport):
            self.publish_tick(message)
        elif isinstance(message, EventReport):
            self.publish_events(message)
        elif isinstance(message, ClockRepeat):
            self.publish_clock(message.stamp_ns)
        elif isinstance(message, RateReport):
            self.publish_rate(message)
        else:
            return False
        return True

    def _build_templates(self) -> Dict[str, MessageTemplate]:
        names = list(JOINT_NAMES)
        js = MessageTemplate(JointState(name=names, position=[0.0] * 6, velocity=[0.0] * 6,
                                        effort=[0.0] * 6), 18)
        tracking = MessageTemplate(JointState(name=names, position=[0.0] * 6,
                                              velocity=[0.0] * 6), 12)
        zmp = PointStamped()
        zmp.header.frame_id = self._frame
        pose = PoseStamped()
        pose.header.frame_id = self._frame
        out = {'joint_states': js, 'tracking': tracking, 'zmp': MessageTemplate(zmp, 3),
               'base_pose': MessageTemplate(pose, 7)}
        for side in ('left', 'right'):
            wrench = WrenchStamped()
            wrench.header.frame_id = f'{side}_foot'
            out[f'ground_reaction/{side}'] = MessageTemplate(wrench, 6)
        return out

    def _record(self, topic: str, type_name: str, data: bytes, log_time: int,
                offered: Optional[List[Dict[str, Any]]] = None) -> None:
        """Write one of our messages into the bag (if recording)."""
        if self.recorder is not None:
            try:
                self.recorder.write_direct(topic, type_name, data, log_time, offered)
            except BagError:
                pass                                 # finished: shutting down

    def _emit(self, key: str, stamp: int, values: np.ndarray) -> None:
        """Publish a templated message and record it directly (no DDS round trip)."""
        template = self._templates[key]
        data = template.build(stamp, values)
        publisher = self._pubs[key]
        publisher.publish(data)
        self._record(publisher.topic_name, template.type_name, data, self._log_time(stamp),
                     _OFFERED)

    def _log_time(self, stamp: int) -> int:
        """Log time [ns] of a message of ours in the bag: simulated time, or the wall clock."""
        return stamp if self._sim_time else time.time_ns()

    def publish_clock(self, stamp: int) -> None:
        """``/clock`` (simulated time only), into the bag too; advances :attr:`now_ns`."""
        self.now_ns = max(self.now_ns, stamp)
        if self._pub_clock is None:
            return
        data = self._clock_msg.build(stamp)
        self._pub_clock.publish(data)
        self._driven_clock.update(self.now_ns)
        self._record('/clock', 'rosgraph_msgs/msg/Clock', data, stamp, _OFFERED)

    def publish_rate(self, report: RateReport) -> None:
        """~/real_time_factor; a note when the host cannot keep the requested factor."""
        self._pub_rtf.publish(Float64(data=float(report.achieved)))
        self.rtf = report.achieved
        if report.requested > 0 and report.achieved < 0.9 * report.requested:
            self._node.get_logger().info(
                f'simulating at {report.achieved:.2f}x real time (requested '
                f'{report.requested:g}x; t={report.sim_time:.2f} s): the host is slower, '
                'simulated time runs slower', throttle_duration_sec=10.0)

    def publish_tick(self, tick: TickReport) -> None:
        """Publish one tick (its state, then ``/clock``: a clock follower sees the state)."""
        stamp, t, state, events = tick.stamp_ns, tick.time, tick.state, tick.events
        self._emit('joint_states', stamp, tick.joints)
        if events:
            self.publish_events(EventReport(stamp, t, events))
        if state is not None:
            first = self.first_tick is None
            self.first_tick = tick.tick if first else self.first_tick
            if first or tick.tick % self._tf_every == 0:
                self._publish_tf(state, stamp)
            if first or tick.tick % self._aux_every == 0:
                self._publish_aux(state, tick.setpoint, stamp)
        if tick.clock:
            self.publish_clock(stamp)
        else:
            self.now_ns = stamp

    def publish_events(self, report: EventReport) -> None:
        """~/events (into the bag too) and one log line per event."""
        self._health.update(report.events)
        msg = self.events_message(report.events, report.stamp_ns, report.time)
        publisher = self._pubs['events']
        publisher.publish(msg)
        self._record(publisher.topic_name, 'diagnostic_msgs/msg/DiagnosticArray',
                     serialize_message(msg), self._log_time(report.stamp_ns), _OFFERED_EVENTS)
        for event in report.events:
            self._log_event(event)

    def _publish_aux(self, state: SimState, setpoint: Tuple[np.ndarray, np.ndarray],
                     stamp: int) -> None:
        """~/tracking, ~/zmp, ~/ground_reaction/*, ~/base_pose."""
        self._emit('tracking', stamp, np.concatenate([setpoint[0] - state.positions,
                                                      setpoint[1] - state.velocities]))
        left_n, right_n = state.left_force[1], state.right_force[1]
        if math.isfinite(state.cop) and left_n + right_n > 0:
            lateral = self.robot.hip_half_width * (left_n - right_n) / (left_n + right_n)
            self._emit('zmp', stamp, np.array([state.cop, lateral, 0.0]))
        for side, force, ankle in (('left', state.left_force, state.left_ankle_torque),
                                   ('right', state.right_force, state.right_ankle_torque)):
            torque = -float(ankle) if force[1] > 0 else 0.0
            self._emit(f'ground_reaction/{side}', stamp,
                       np.array([force[0], 0.0, force[1], 0.0, torque, 0.0]))
        self._emit('base_pose', stamp, np.array(
            [state.hip[0], 0.0, state.hip[1], *quaternion_y(float(state.theta[2]))]))

    def _log_event(self, event: SimEvent) -> None:
        # rclpy wants one severity per call site: one call per level.
        text = f't={event.time:.4f} s {event.kind.value}: {event.message}'
        level = LEVELS[event.kind]
        if level == DiagnosticStatus.ERROR:
            self._node.get_logger().error(text)
        elif level == DiagnosticStatus.WARN:
            self._node.get_logger().warning(text)
        else:
            self._node.get_logger().info(text)

    def transforms(self, state: SimState, stamp: int) -> List[tuple]:
        """``/tf`` of a state: frame_id -> base_link and the link frames of the URDF."""
        return [(stamp, parent, child, xyz, quaternion_y(angle))
                for parent, child, xyz, angle in link_frames(
                    self.robot, self._frame, state.hip, float(state.theta[2]),
                    state.positions)]

    def _publish_tf(self, state: SimState, stamp: int) -> None:
        transforms = self.transforms(state, stamp)
        if self.recorder is not None:
            self._record('/tf', TF_TYPE, encode_tf(transforms), self._log_time(stamp))
        if self._pub_tf is not None:                 # pragma: no cover - needs tf2_msgs
            msg = TFMessage()
            for ns, parent, child, xyz, quat in transforms:
                t = TransformStamped()
                stamp_header(t, ns)
                t.header.frame_id, t.child_frame_id = parent, child
                t.transform.translation.x, t.transform.translation.y, \
                    t.transform.translation.z = xyz
                r = t.transform.rotation
                r.x, r.y, r.z, r.w = quat
                msg.transforms.append(t)
            self._pub_tf.publish(msg)

    def events_message(self, events: List[SimEvent], now: int,
                       t_now: float) -> DiagnosticArray:
        """One status per event; ``now`` [ns] is the ROS time of simulator time ``t_now``."""
        msg = DiagnosticArray()
        stamp_header(msg, now)
        for event in events:
            stamp = now + int(round((event.time - t_now) * _NS))
            values = [KeyValue(key='kind', value=event.kind.value),
                      KeyValue(key='time', value=repr(float(event.time))),
                      KeyValue(key='stamp_ns', value=str(stamp))]
            if event.tip:
                values.append(KeyValue(key='tip', value=event.tip))
            values += [KeyValue(key=k, value=repr(float(v))) for k, v in event.values.items()]
            if event.velocity_jump is not None:
                values += [KeyValue(key=f'velocity_jump.theta_{i + 1}', value=repr(float(v)))
                           for i, v in enumerate(event.velocity_jump)]
            msg.status.append(DiagnosticStatus(
                level=LEVELS[event.kind], name=f'biped_sim: {event.kind.value}',
                message=event.message, hardware_id=self.robot.name, values=values))
        return msg
