"""gait_server: gait synthesis as a parameterised ROS 2 service, streamed at a control rate.

Parameters: :data:`PARAMETERS` (:mod:`biped_gait.ros.gait_server_parameters`): the gait
parameters (dynamic, those of :data:`biped_gait.gait.parameters.PARAMETER_SPECS`) and
read-only node parameters (``control_rate`` [Hz], ``horizon``, ``stream_fields``, ...;
set them at launch: ``--ros-args -p control_rate:=1000``). Every change of a gait
parameter goes through one path, :meth:`GaitServer._try_apply`: full synthesis and
validation; accepted -> the new gait is published on ``~/gait`` and ``~/report`` and
the stream switches to it at the next step boundary; rejected ->
``SetParametersResult(successful=False, reason=...)`` naming the parameter(s) and the
violated condition, and nothing changes. ``ros2 param set`` reaches it through the
on-set callback, ``~/synthesize`` directly (and then sets the node's parameters so
``ros2 param get`` agrees). The gait parameters are declared with ``dynamic_typing``
so that a wrong type is rejected by our validator with the parameter's name; a pre-set
callback turns integers into doubles.

Services: ``~/synthesize``, ``~/validate`` (rcl_interfaces/srv/SetParametersAtomically,
validate is a dry run), ``~/start``, ``~/stop`` (std_srvs/srv/Trigger). Stop finishes
the current step, then holds its final double-support posture (zero velocity, static
torques), still published at the control rate; start walks on from that posture.

Topics: ``~/gait`` (one cycle, transient local), ``joint_trajectory`` (every tick:
setpoint plus ``horizon`` look-ahead points), ``~/zmp`` and ``~/com`` (PointStamped,
every tick, or at ``aux_rate`` [Hz]), ``~/report`` and ``/robot_description``
(transient local), ``~/markers`` (~30 Hz), ``~/stream_stats`` (1 Hz), ``/diagnostics``
(1 Hz of wall time, :mod:`biped_gait.ros.server_reports`).

Time and threads: a :class:`~biped_gait.ros.tick_streamer.TickStreamer` paces the
stream on its stream and producer threads: with ``use_sim_time`` it follows ``/clock``
(tick 0 at the first clock once ``joint_trajectory`` has a subscriber, tick ``k``
stamped ``t0 + k / control_rate`` and sent once the clock is within the horizon plus
one ticks; a clock that jumps back re-anchors), else absolute wall-clock deadlines
(SCHED_FIFO when permitted); no tick is skipped. The main thread spins an
``rclpy.experimental.EventsExecutor`` (``create_timer`` on a SingleThreadedExecutor
skips ~4 % of ticks at 1 kHz, ``../shared/rclpy-timing-facts.md``) that owns the
parameters, the synthesis and the latched topics, and edits the stream's schedule only
through :meth:`TickStreamer.schedule`.
"""

import sys
import threading
import time
import traceback
from typing import Any, Dict, List, Mapping, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped
from rcl_interfaces.msg import SetParametersResult
from rcl_interfaces.srv import SetParametersAtomically
import rclpy
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from biped_gait.exceptions import BipedGaitError
from biped_gait.gait.parameters import GaitParameters, PARAMETER_SPECS
from biped_gait.gait.setpoints import PreparedGait
from biped_gait.gait.stream import GaitStream
from biped_gait.gait.synthesis import SynthesisResult, synthesize
from biped_gait.model.joints import JOINT_NAMES
from biped_gait.model.robot import load_robot, RobotModel
from biped_gait.ros import diagnostics
from biped_gait.ros.clock_source import DrivenClock
from biped_gait.ros.gait_messages import CycleMessages, robot_description, SetpointMarkers
from biped_gait.ros.gait_server_parameters import (normalise, PARAMETERS, request_changes,
                                                   screen)
from biped_gait.ros.param_specs import declare_parameters
from biped_gait.ros.server_reports import ServerReports
from biped_gait.ros.stream_chunks import Chunk, ChunkBuilder, ChunkPublisher
from biped_gait.ros.tick_streamer import TickStreamer
from biped_gait.ros.trajectory_wire import TrajectoryTemplate
from biped_gait.ros.wire import PointTemplate, read_clock
from biped_gait.thread_names import name_os_threads

#: GIL switch interval [s] in ``main``: a thread waiting for the GIL (the stream
#: thread after its sleep) gets it within this time even while a synthesis runs.
SWITCH_INTERVAL = 1e-4
_CLOCK = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
_LATCHED = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
# Reliable, and a history of 1000 messages (1-2 s): a subscriber stalled on a loaded
# machine still receives every tick (depth 10 lost some here, and depth 100 lost some
# on simulated time, where the stream runs as fast as the simulator).
_STREAM = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)


def _ok(reason: str = '') -> SetParametersResult:
    return SetParametersResult(successful=True, reason=reason)


def _fail(reason: str) -> SetParametersResult:
    return SetParametersResult(successful=False, reason=reason)


class GaitServer(Node):
    """The ``gait_server`` node (see the module docstring).

    Threads: the main thread (the executor) owns the parameters, the synthesis, the
    latched topics, ``~/stream_stats`` and ``/diagnostics``; the stream thread calls
    the :class:`ChunkPublisher` and the producer thread :meth:`_publish_markers` (both
    owned by the :class:`TickStreamer`, which holds the shared stream state behind its
    locks).

    Raises:
        BipedGaitError: the launch parameters (params file, ``-p``) are infeasible,
            or the robot model cannot be loaded.
        rclpy.exceptions.InvalidParameterValueException: a launch value is rejected
            (type, NaN, range), with our reason.
    """

    def __init__(self, **kwargs: Any) -> None:
        # Undeclared names reach the on-set callback, which rejects them by name (rclpy's
        # own ParameterNotDeclaredException reason lists no name in Jazzy).
        kwargs.setdefault('allow_undeclared_parameters', True)
        super().__init__('gait_server', **kwargs)
        self._applying = False          # set while we store already-validated values
        self._declaring = True          # launch values: gait parameters checked one by one
        self._apply_lock = threading.RLock()
        self.add_pre_set_parameters_callback(normalise)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        values = self._declare()
        self._declaring = False
        self._robot: RobotModel = load_robot(values['robot'])
        self._params = GaitParameters.from_mapping(
            {name: self._value(name) for name in PARAMETER_SPECS})
        result = synthesize(self._params, self._robot)
        self._sim_time = bool(self._value('use_sim_time'))
        self._rate, self._horizon = int(values['control_rate']), int(values['horizon'])
        self._reports = ServerReports(
            self._robot.name, self._sim_time, self._rate, self._horizon,
            {name: values[name] for name in diagnostics.GAIT_SERVER_THRESHOLDS}, time.monotonic())
        self._cycles = CycleMessages(self._rate)
        self._create_publishers()
        prepared = PreparedGait(result.gait, self._rate)
        self._streamer = self._create_streamer(values, prepared)
        self._pub_description.publish(String(data=robot_description(self._robot,
                                                                    values['robot'])))
        self._publish_gait(prepared)
        self._publish_report(prepared, result, self._params, 0)
        self._create_services()
        self.create_timer(1.0, self._publish_stats)
        diagnostics.publish_periodically(self, self.diagnostic_statuses, self._now_ns)
        if self._sim_time:
            # Raw, and rclpy's own /clock subscription removed: the node clock is set
            # from this one (one subscription at the control rate instead of two).
            self._driven_clock = DrivenClock(self)
            self.create_subscription(Clock, '/clock', self._on_clock, _CLOCK, raw=True)
        self._streamer.start()
        name_os_threads()

    def _create_publishers(self) -> None:
        self._pub_gait = self.create_publisher(JointTrajectory, '~/gait', _LATCHED)
        self._pub_report = self.create_publisher(DiagnosticArray, '~/report', _LATCHED)
        self._pub_description = self.create_publisher(String, '/robot_description', _LATCHED)
        self._pub_trajectory = self.create_publisher(JointTrajectory, 'joint_trajectory',
                                                     _STREAM)
        self._pub_zmp = self.create_publisher(PointStamped, '~/zmp', _STREAM)
        self._pub_com = self.create_publisher(PointStamped, '~/com', _STREAM)
        self._pub_markers = self.create_publisher(MarkerArray, '~/markers', 10)
        self._pub_stats = self.create_publisher(DiagnosticArray, '~/stream_stats', 10)

    def _create_services(self) -> None:
        self.create_service(SetParametersAtomically, '~/synthesize', self._on_synthesize)
        self.create_service(SetParametersAtomically, '~/validate', self._on_validate)
        self.create_service(Trigger, '~/start', self._on_start)
        self.create_service(Trigger, '~/stop', self._on_stop)

    def _create_streamer(self, values: Mapping[str, Any], prepared: PreparedGait
                         ) -> TickStreamer:
        """The pacer of the stream, with the message templates the parameters ask for."""
        trajectory = TrajectoryTemplate(
            JOINT_NAMES, self._horizon + 1, self._rate, fields=values['stream_fields'],
            stamp_mode=values['stamp_mode'])
        point = PointTemplate(values['frame_id'])
        trajectory.verify()
        point.verify()
        self._markers = SetpointMarkers(self._robot, values['frame_id'])    # producer's
        aux_rate = int(values['aux_rate'])
        send = ChunkPublisher(
            self._pub_trajectory.publish, self._pub_zmp.publish, self._pub_com.publish,
            1 if aux_rate <= 0 else int(round(self._rate / aux_rate)),
            restamp_trajectory=self._sim_time and values['stamp_mode'] == 'setpoint')
        return TickStreamer(
            GaitStream(prepared, self._horizon, bool(values['autostart'])),
            ChunkBuilder(trajectory, point, self._rate).build, send, self._rate,
            self._horizon, sim_time=self._sim_time, now_ns=self._now_ns,
            realtime_priority=int(values['realtime_priority']), ready=self._heard,
            markers=self._publish_markers, context_ok=self.context.ok,
            logger=self.get_logger())

    # -- parameters -------------------------------------------------------------
    def _declare(self) -> Dict[str, Any]:
        """Declare :data:`PARAMETERS` (the on-set callback checks the launch values).

        Integers from a params file (``hip_height: 1``) are stored as doubles.
        """
        values = declare_parameters(self, PARAMETERS)
        ints = [Parameter(name, Parameter.Type.DOUBLE, float(self._value(name)))
                for name in PARAMETER_SPECS
                if self.get_parameter(name).type_ == Parameter.Type.INTEGER]
        if ints:
            self._store(ints)
        return values

    def _value(self, name: str) -> Any:
        return self.get_parameter(name).value

    def _store(self, parameters: List[Parameter]) -> SetParametersResult:
        """Set already-validated values (the on-set callback lets them through)."""
        self._applying = True
        try:
            return self.set_parameters_atomically(parameters)
        finally:
            self._applying = False

    def _on_set_parameters(self, parameters: List[Parameter]) -> SetParametersResult:
        """On-set callback (declaration, ``ros2 param set``, set_parameters services).

        The node parameters are checked against :data:`PARAMETERS`; the gait
        parameters by their own validator, as in ``~/synthesize`` (at declaration one
        by one, later together by a full synthesis: :meth:`_try_apply`).
        """
        if self._applying:
            return _ok()
        changes, checked = screen(parameters, self.has_parameter)
        if not checked.successful or not changes:
            return checked
        if not self._declaring:
            return self._try_apply(changes)
        try:
            for name, value in changes.items():
                PARAMETER_SPECS[name].check(value)
        except BipedGaitError as err:
            return _fail(str(err))
        return _ok()

    def _try_apply(self, changes: Mapping[str, Any], dry_run: bool = False,
                   store: bool = False) -> SetParametersResult:
        """The one path of every change: validate, synthesise, then apply.

        Args:
            changes: gait parameter name -> value (missing ones keep their values).
            dry_run: only validate (``~/validate``).
            store: also set the node's parameters (``~/synthesize``; the on-set
                callback path has rclpy store them).

        Returns:
            successful=True with a short summary, or False with the reason (the
            parameters, the violated condition, the value and the limit); on
            failure nothing changes.
        """
        names = ', '.join(map(str, changes))
        with self._apply_lock:
            try:
                params = GaitParameters.from_mapping(changes, base=self._params)
                result = synthesize(params, self._robot)
            except BipedGaitError as err:
                return _fail(str(err))
            except (ArithmeticError, ValueError) as err:
                # a numerical failure of the synthesis on an input it accepted (a
                # numpy ValueError or LinAlgError, an overflow): rejected, keep serving
                return _fail(f'{names}: internal error {type(err).__name__}: {err}')
            report = result.report
            summary = (f'feasible: V_h1={report.v_h1:.4g} m/s, V_h2={report.v_h2:.4g} m/s, '
                       f'stability margin {report.stability_margin:.4g} m')
            if dry_run:
                return _ok(summary)
            if store:
                values = params.as_dict()
                stored = self._store([Parameter(name, value=values[name]) for name in changes])
                if not stored.successful:
                    return stored
            try:
                tick = self._adopt(params, result)
            except (ArithmeticError, ValueError) as err:
                # a numerical failure sampling the accepted gait (PreparedGait, the
                # ~/gait message): not expected; reported, the old gait streams on
                self.get_logger().error(f'applying {dict(changes)} failed:\n'
                                        + traceback.format_exc())
                return _fail(f'{names}: internal error while applying '
                             f'{type(err).__name__}: {err}')
            when = 'on ~/start' if tick is None else f'at tick {tick}'
            return _ok(f'{summary}; streamed {when}')

    def _adopt(self, params: GaitParameters, result: SynthesisResult) -> Optional[int]:
        """Make a validated gait current: publish ~/gait, schedule it, publish ~/report."""
        prepared = PreparedGait(result.gait, self._rate)
        self._publish_gait(prepared)
        tick = self._streamer.schedule(
            lambda stream, earliest: stream.switch_gait(prepared, earliest))
        self._params = params
        self._publish_report(prepared, result, params, tick)
        return tick

    # -- services ---------------------------------------------------------------
    def _handle(self, request: SetParametersAtomically.Request,
                dry_run: bool) -> SetParametersResult:
        try:
            changes = request_changes(request)
        except ValueError as err:
            return _fail(str(err))
        return self._try_apply(changes, dry_run=dry_run, store=not dry_run)

    def _on_synthesize(self, request: SetParametersAtomically.Request,
                       response: SetParametersAtomically.Response
                       ) -> SetParametersAtomically.Response:
        response.result = self._handle(request, dry_run=False)
        return response

    def _on_validate(self, request: SetParametersAtomically.Request,
                     response: SetParametersAtomically.Response
                     ) -> SetParametersAtomically.Response:
        response.result = self._handle(request, dry_run=True)
        return response

    def _on_start(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        tick = self._streamer.schedule(GaitStream.start)
        response.success = True
        response.message = 'already walking' if tick is None else \
            f'walking from tick {tick} (t={self._seconds(tick):.6f} s)'
        return response

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response
                 ) -> Trigger.Response:
        self._streamer.gait_stream.prepare_stop()   # the static torques, outside the lock
        tick = self._streamer.schedule(GaitStream.stop)
        response.success = True
        response.message = 'already stopped' if tick is None else \
            f'holding the posture reached at the step boundary at tick {tick} ' \
            f'(t={self._seconds(tick):.6f} s)'
        return response

    # -- latched topics -----------------------------------------------------------
    def _now_ns(self) -> int:
        """The node's clock [ns] (simulated time with ``use_sim_time``)."""
        return self.get_clock().now().nanoseconds

    def _seconds(self, tick: Optional[int]) -> float:
        """Setpoint time of ``tick`` [s] (ROS time), 0 before the stream started."""
        if tick is None:
            return 0.0
        return self._streamer.stamp(tick) * 1e-9

    def _publish_gait(self, prepared: PreparedGait) -> None:
        """~/gait: one cycle from gait time 0 (left stance), stamped now."""
        self._pub_gait.publish(self._cycles.build(prepared, self._now_ns()))

    def _publish_report(self, prepared: PreparedGait, result: SynthesisResult,
                        params: GaitParameters, tick: Optional[int]) -> None:
        """~/report: the synthesis report, the requested parameters, the switch."""
        self._pub_report.publish(self._reports.report(
            self._now_ns(), prepared, result, params, tick,
            None if tick is None else self._streamer.stamp(tick)))

    # -- stream (called by the streamer's threads) ----------------------------------
    def _heard(self) -> bool:
        """Whether ``joint_trajectory`` has a subscriber (tick 0 waits for one on /clock)."""
        return self._pub_trajectory.get_subscription_count() > 0

    def _on_clock(self, data: bytes) -> None:
        """Newest simulated time (raw Clock): the node's clock, then the stream's feed."""
        ns = read_clock(data)
        self._driven_clock.update(ns)
        self._streamer.clock(ns)

    def _publish_markers(self, chunk: Chunk, row: int, stamp: int) -> None:
        """~/markers of the setpoint published last (producer thread)."""
        self._pub_markers.publish(self._markers.build(chunk.window, row, stamp))

    def lead_ticks(self) -> int:
        """Ticks sent ahead of ``/clock`` on simulated time: the horizon plus one (>= 2)."""
        return self._streamer.lead_ticks

    def stream_statistics(self) -> Dict[str, object]:
        """Ticks published, late ticks, lateness statistics and the stream's state."""
        return self._streamer.statistics()

    def _publish_stats(self) -> None:
        self._pub_stats.publish(self._reports.stream_stats(self._now_ns(),
                                                           self.stream_statistics()))

    def diagnostic_statuses(self) -> List[DiagnosticStatus]:
        """The node's statuses now: the stream and the gait (levels: diagnostics module)."""
        now = time.monotonic()
        return self._reports.statuses(self.stream_statistics(), self._streamer.clock_age(now),
                                      now)

    def destroy_node(self) -> None:
        """Stop the stream threads, then destroy the node."""
        streamer = getattr(self, '_streamer', None)
        if streamer is not None:
            streamer.close()
        super().destroy_node()


def _spin(node: Node) -> None:
    """Spin on an EventsExecutor; an exception in a callback is logged, not fatal.

    ``spin_once`` in a loop: ``EventsExecutor.spin()`` (rclpy 7.1) does not return
    on shutdown (SIGINT, SIGTERM, ``try_shutdown``); ``spin_once`` raises
    KeyboardInterrupt or ExternalShutdownException as the executors do.
    """
    executor = EventsExecutor()
    executor.add_node(node)
    while rclpy.ok():
        try:
            executor.spin_once(timeout_sec=0.1)
        except (KeyboardInterrupt, ExternalShutdownException):
            raise
        except Exception:   # noqa: B902 -- the executor thread's boundary: a failed
            # callback (a bug) must not end the node; log its traceback, keep serving
            node.get_logger().error('callback failed:\n' + traceback.format_exc())


def main(args: Optional[List[str]] = None) -> int:
    """Run the gait server (``ros2 run biped_gait gait_server``).

    Returns:
        0, or 2 when the launch parameters are invalid or infeasible.
    """
    sys.setswitchinterval(SWITCH_INTERVAL)
    rclpy.init(args=args)
    try:
        node = GaitServer()
    except (BipedGaitError, InvalidParameterTypeException,
            InvalidParameterValueException) as err:
        print(f'gait_server: invalid launch parameters: {err}', file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    try:
        _spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
