"""gait_server: gait synthesis as a parameterised ROS 2 service, streamed at a control rate.

Parameters: every gait parameter of :data:`biped_gait.gait.parameters.PARAMETER_SPECS`
(same names, units, ranges; defaults from ``config/gait.yaml``) and the read-only
node parameters ``control_rate`` [Hz], ``horizon`` [points], ``frame_id``,
``autostart``, ``realtime_priority``, ``robot``, ``aux_rate``, ``stream_fields`` and
``stamp_mode`` (:data:`biped_gait.ros.conversions.STREAM_PARAMETERS`; set them at
launch: ``--ros-args -p control_rate:=1000``).

Every change goes through one path, :meth:`GaitServer._try_apply`: full synthesis
and validation; accepted -> the new gait is published on ``~/gait`` and ``~/report``
and the stream switches to it at the next step boundary; rejected ->
``SetParametersResult(successful=False, reason=...)`` naming the parameter(s) and
the violated condition, and nothing changes. ``ros2 param set`` /
``set_parameters[_atomically]`` reach it through the on-set callback, ``~/synthesize``
directly (and then sets the node's parameters so ``ros2 param get`` agrees).
The gait parameters are declared with ``dynamic_typing`` so that a wrong type is
rejected by our validator with the parameter's name (rclpy's own type check does not
name it); a pre-set callback turns integers into doubles.

Services: ``~/synthesize``, ``~/validate`` (rcl_interfaces/srv/SetParametersAtomically,
validate is a dry run), ``~/start``, ``~/stop`` (std_srvs/srv/Trigger). Stop finishes
the current step, then holds its final double-support posture: the held setpoint
(zero velocity, static torques) keeps being published at the control rate, so a
controller always has a fresh target; start walks on from that posture.

Topics: ``~/gait`` (one cycle, transient local), ``joint_trajectory`` (every tick:
setpoint plus ``horizon`` look-ahead points), ``~/zmp`` and ``~/com``
(PointStamped, every tick, or at the read-only ``aux_rate`` [Hz]), ``~/report``
(transient local), ``/robot_description`` (transient local), ``~/markers`` (~30 Hz),
``~/stream_stats`` (1 Hz), ``/diagnostics`` (1 Hz of wall time: stream and gait
health, :mod:`biped_gait.ros.diagnostics`, thresholds ``diagnostics.*`` read-only).

Time: with ``use_sim_time`` true the stream follows ``/clock`` (the simulator owns
time, :mod:`biped_gait.sim.sim_runtime`): tick 0 is the first clock received once
``joint_trajectory`` has a subscriber (so the simulator gets tick 0), tick ``k``
is stamped ``t0 + k / control_rate`` on that clock and is sent as soon as the clock
is within :meth:`GaitServer.lead_ticks` ticks (the horizon plus one) of it, so a
lockstep simulator always has the setpoints past its next tick and the two cannot
deadlock; nothing on that path reads the wall clock. A clock that stops leaves the
node serving; a clock that jumps back (a restarted simulator) re-anchors the stream
at the new time and it goes on from the tick it had reached.

With ``use_sim_time`` false, a dedicated thread (SCHED_FIFO when permitted) paces the
stream to absolute ``perf_counter`` deadlines (sleep, then spin the last
:data:`SPIN_SECONDS`). Services and parameters run on
``rclpy.experimental.EventsExecutor``. ``create_timer`` on a SingleThreadedExecutor
skips ~4 % of ticks at 1 kHz (``../shared/rclpy-timing-facts.md``).
Tick ``k``'s setpoint time (``header.stamp``) is ``t0 + k / control_rate`` exactly; a
late tick is still published (catch-up), never skipped. A producer thread (normal
priority) pre-serializes the messages in chunks, stamps included
(:mod:`biped_gait.ros.conversions`), :data:`LEAD_SECONDS` ahead, and publishes the
markers; the stream thread only publishes bytes.
"""

import collections
import os
import sys
import threading
import time
from typing import Any, Deque, Dict, List, Mapping, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped
import numpy as np
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rcl_interfaces.srv import SetParametersAtomically
import rclpy
from rclpy.clock import Clock as RclpyClock, ClockType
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
from biped_gait.gait.parameters import AUTO, default_parameters, GaitParameters, PARAMETER_SPECS
from biped_gait.gait.setpoints import PreparedGait, Setpoints, stick_figure
from biped_gait.gait.stream import GaitStream, stamp_ns
from biped_gait.gait.synthesis import SynthesisResult, synthesize
from biped_gait.model.joints import JOINT_NAMES, Phase
from biped_gait.model.robot import load_robot, RobotModel
from biped_gait.model.urdf import generate_urdf
from biped_gait.resources import urdf_path
from biped_gait.ros import conversions, diagnostics
from biped_gait.ros.clock_source import DrivenClock, read_clock
from biped_gait.thread_names import name_os_threads

#: Default look-ahead points per streamed message. 10 points are 20 ms at 500 Hz and
#: 10 ms at 1 kHz: longer than the 3-15 ms stalls seen on these VMs, so a
#: JointTrajectoryController keeps interpolating a valid trajectory through a late
#: message. Pre-serialized, the horizon costs the server little (measured at 1 kHz:
#: 21 % of a core with 0 look-ahead points, 26 % with 10, 28 % with 50), but every
#: Python subscriber that deserializes pays ~10 us per point (50 points at 1 kHz
#: saturate a core, rclpy-timing-facts.md): 11 points keep one near 10 % of a core.
DEFAULT_HORIZON = 10
#: The pacing loop sleeps until this long before a deadline, then spins [s].
SPIN_SECONDS = 100e-6
#: Ticks pre-built per chunk, by the producer thread.
CHUNK_TICKS = 64
#: The producer keeps this much pre-built ahead of the stream [s]: requests (switch,
#: stop, start) act on ticks after it. Off the stream thread, because a chunk costs
#: ~1 ms of Python when caches are cold (it does between ticks), 5x a hot loop.
LEAD_SECONDS = 0.1
#: Marker rate [Hz].
MARKER_RATE = 30.0
#: Delay between the start of the stream thread and tick 0 [s].
START_DELAY = 0.05
#: GIL switch interval [s] in ``main``: a thread waiting for the GIL (the stream
#: thread after its sleep) gets it within this time even while a synthesis runs.
SWITCH_INTERVAL = 1e-4
#: Latenesses kept for the statistics (p50/p99 of the last so many ticks).
STATS_WINDOW = 1000

#: Default SCHED_FIFO priority of the stream thread (as ros2_control's controller
#: manager: tried, and a warning if not permitted). On this 2-core VM with other load,
#: at 1 kHz: ~190 ticks in 12 000 later than one period and p99 lateness ~2 ms with
#: normal scheduling; ~30 late and p99 ~0.3 ms with SCHED_FIFO.
DEFAULT_REALTIME_PRIORITY = 50

NODE_PARAMETERS = ('control_rate', 'horizon', 'frame_id', 'autostart', 'robot',
                   'realtime_priority', 'aux_rate', *conversions.STREAM_PARAMETERS,
                   *diagnostics.GAIT_SERVER_THRESHOLDS)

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


def _descriptor(name: str) -> ParameterDescriptor:
    spec = PARAMETER_SPECS[name]
    text = f'{spec.description} [{spec.unit}] (paper symbol {spec.symbol}; ' \
           f'range {spec.minimum:g} .. {spec.maximum:g})'
    if spec.auto:
        text += f"; a double or the string '{AUTO}'"
    return ParameterDescriptor(
        name=name, description=text, dynamic_typing=True,
        additional_constraints='validated together with all gait parameters by a full '
                               'synthesis; a rejected change leaves everything unchanged',
        floating_point_range=[FloatingPointRange(from_value=spec.minimum,
                                                 to_value=spec.maximum, step=0.0)])


def _node_descriptor(description: str, integer_range: Optional[Tuple[int, int]] = None
                     ) -> ParameterDescriptor:
    descriptor = ParameterDescriptor(description=description + ' (read-only: set at launch)',
                                     read_only=True)
    if integer_range:
        descriptor.integer_range = [IntegerRange(from_value=integer_range[0],
                                                 to_value=integer_range[1], step=1)]
    return descriptor


class _Chunk:
    """CHUNK_TICKS pre-built ticks: serialized messages (stamps set) and their setpoints."""

    __slots__ = ('first', 'trajectories', 'zmp', 'com', 'window', 't0')

    def __init__(self, first: int, trajectories: List[bytes], zmp: List[bytes],
                 com: List[bytes], window: Setpoints, t0: int = 0) -> None:
        self.t0 = t0                # the stamp of tick 0 [ns] the messages carry
        self.first = first
        self.trajectories = trajectories
        self.zmp = zmp
        self.com = com
        self.window = window


class GaitServer(Node):
    """The ``gait_server`` node (see the module docstring).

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
        self._declaring = True
        self._apply_lock = threading.RLock()
        self.add_pre_set_parameters_callback(self._normalise_parameters)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._declare_node_parameters()
        self._robot: RobotModel = load_robot(self._value('robot'))
        self._declare_gait_parameters()
        self._declaring = False
        self._params = GaitParameters.from_mapping(
            {name: self._value(name) for name in PARAMETER_SPECS})
        result = synthesize(self._params, self._robot)

        self._sim_time = bool(self._value('use_sim_time'))
        self._rate = int(self._value('control_rate'))
        self._period = 1.0 / self._rate
        self._horizon = int(self._value('horizon'))
        self._frame_id = str(self._value('frame_id'))
        self._templates = _TemplateCache(self._rate)
        self._trajectory_template = conversions.TrajectoryTemplate(
            JOINT_NAMES, self._horizon + 1, self._rate,
            fields=self._value('stream_fields'), stamp_mode=self._value('stamp_mode'))
        self._point_template = conversions.PointTemplate(self._frame_id)
        self._trajectory_template.verify()
        self._point_template.verify()

        self._pub_gait = self.create_publisher(JointTrajectory, '~/gait', _LATCHED)
        self._pub_report = self.create_publisher(DiagnosticArray, '~/report', _LATCHED)
        self._pub_description = self.create_publisher(String, '/robot_description', _LATCHED)
        self._pub_trajectory = self.create_publisher(JointTrajectory, 'joint_trajectory',
                                                     _STREAM)
        self._pub_zmp = self.create_publisher(PointStamped, '~/zmp', _STREAM)
        self._pub_com = self.create_publisher(PointStamped, '~/com', _STREAM)
        self._pub_markers = self.create_publisher(MarkerArray, '~/markers', 10)
        self._pub_stats = self.create_publisher(DiagnosticArray, '~/stream_stats', 10)

        # Stream state. ``_lock`` guards ``_stream`` and ``_produced`` (the first tick not
        # yet pre-built); ``_produce_lock`` keeps chunks in order in ``_ring`` (appended
        # by the producer, popped by the stream thread).
        self._lock = threading.Lock()
        self._produce_lock = threading.Lock()
        prepared = PreparedGait(result.gait, self._rate)
        self._stream = GaitStream(prepared, self._horizon, bool(self._value('autostart')))
        self._produced = 0
        self._ring: Deque[_Chunk] = collections.deque()
        self._current: Optional[Tuple[_Chunk, int]] = None   # last published (chunk, row)
        self._tick = -1                 # last published tick
        self._m0 = time.perf_counter() + START_DELAY     # deadline of tick 0 [s]
        # Stamp of tick 0 [ns]. On simulated time it is set by the first /clock (and
        # moved by a clock that jumps back); messages are re-stamped when sent.
        self._t0 = 0 if self._sim_time else \
            self.get_clock().now().nanoseconds + int(START_DELAY * 1e9)
        self._clock_cond = threading.Condition()
        self._clock_ns: Optional[int] = None    # newest /clock [ns] (simulated time)
        self._clock_back = False                # /clock jumped back since last read
        self._restamp = self._sim_time and self._value('stamp_mode') == 'setpoint'
        self._late_ticks = 0
        self._max_lateness = 0.0
        self._lateness = np.zeros(STATS_WINDOW)
        self._markers = conversions.MarkerBuilder(self._frame_id)
        self._halt = threading.Event()
        self._realtime = False
        self._stream_error = ''

        self._publish_description()
        self._publish_gait(prepared)
        self._publish_report(prepared, result, self._params, 0)
        self.create_service(SetParametersAtomically, '~/synthesize', self._on_synthesize)
        self.create_service(SetParametersAtomically, '~/validate', self._on_validate)
        self.create_service(Trigger, '~/start', self._on_start)
        self.create_service(Trigger, '~/stop', self._on_stop)
        self.create_timer(1.0, self._publish_stats)
        self._start_diagnostics()
        if self._sim_time:
            # Raw, and rclpy's own /clock subscription removed: the node clock is set
            # from this one (one subscription at the control rate instead of two).
            self._driven_clock = DrivenClock(self)
            self.create_subscription(Clock, '/clock', self._on_clock, _CLOCK, raw=True)
        self._produce()
        self._threads = [threading.Thread(target=self._stream_loop, name='gait_stream',
                                          daemon=True),
                         threading.Thread(target=self._producer_loop, name='gait_producer',
                                          daemon=True)]
        for thread in self._threads:
            thread.start()
        name_os_threads()

    # -- parameters -------------------------------------------------------------
    def _declare_node_parameters(self) -> None:
        self.declare_parameter('control_rate', 500, _node_descriptor(
            'Stream rate [Hz]: one setpoint message per tick', (1, 1000)))
        self.declare_parameter('horizon', DEFAULT_HORIZON, _node_descriptor(
            'Look-ahead points per joint_trajectory message, spaced 1/control_rate',
            (0, 200)))
        self.declare_parameter('frame_id', 'odom', _node_descriptor(
            'Frame of ~/zmp, ~/com and ~/markers (x forward, z up)'))
        self.declare_parameter('autostart', True, _node_descriptor(
            'Walk from start-up (true) or hold the initial posture until ~/start'))
        self.declare_parameter('realtime_priority', DEFAULT_REALTIME_PRIORITY, _node_descriptor(
            'SCHED_FIFO priority of the stream thread (0: normal scheduling); needs '
            'CAP_SYS_NICE or an rtprio limit, else normal scheduling with a warning',
            (0, 99)))
        self.declare_parameter('aux_rate', 0, _node_descriptor(
            'Rate of ~/zmp and ~/com [Hz] (on ticks k with k % (control_rate / aux_rate) '
            '== 0); 0 = every tick', (0, 1000)))
        self.declare_parameter('robot', 'paper', _node_descriptor(
            "Robot model: 'paper' (Table I), a name in config/robots/ or a YAML path"))
        for spec in conversions.STREAM_PARAMETERS.values():     # checked by the template
            descriptor = _node_descriptor(spec.description)
            descriptor.additional_constraints = spec.constraint
            self.declare_parameter(spec.name, list(spec.default) if spec.array
                                   else spec.default, descriptor)

    def _declare_gait_parameters(self) -> None:
        defaults = default_parameters().as_dict()
        self.declare_parameters('', [(name, defaults[name], _descriptor(name))
                                     for name in PARAMETER_SPECS])
        # Integers from a params file (``hip_height: 1``) are stored as doubles.
        ints = [Parameter(name, Parameter.Type.DOUBLE, float(self._value(name)))
                for name in PARAMETER_SPECS
                if self.get_parameter(name).type_ == Parameter.Type.INTEGER]
        if ints:
            self._store(ints)

    def _value(self, name: str) -> Any:
        return self.get_parameter(name).value

    def _store(self, parameters: List[Parameter]) -> SetParametersResult:
        """Set already-validated values (the on-set callback lets them through)."""
        self._applying = True
        try:
            return self.set_parameters_atomically(parameters)
        finally:
            self._applying = False

    def _normalise_parameters(self, parameters: List[Parameter]) -> List[Parameter]:
        """Pre-set callback: integer values of gait parameters become doubles."""
        out = []
        for param in parameters:
            if param.name in PARAMETER_SPECS and param.type_ == Parameter.Type.INTEGER:
                try:
                    param = Parameter(param.name, Parameter.Type.DOUBLE, float(param.value))
                except (OverflowError, ValueError):
                    pass
            out.append(param)
        return out

    def _on_set_parameters(self, parameters: List[Parameter]) -> SetParametersResult:
        """On-set callback (declaration, ``ros2 param set``, set_parameters services)."""
        try:
            if self._applying:
                return _ok()
            changes = {}
            for param in parameters:
                if param.name in PARAMETER_SPECS:
                    if param.type_ == Parameter.Type.NOT_SET:
                        return _fail(f'{param.name}: a value is required (cannot be unset)')
                    changes[param.name] = param.value
                elif param.name not in NODE_PARAMETERS and not self.has_parameter(param.name):
                    # (declared ones, e.g. rclpy's use_sim_time, pass; others are unknown)
                    return _fail(f'{param.name}: unknown parameter')
            if not changes:
                return _ok()
            if self._declaring:
                for name, value in changes.items():
                    PARAMETER_SPECS[name].check(value)
                return _ok()
            return self._try_apply(changes)
        except BipedGaitError as err:
            return _fail(str(err))
        except Exception as err:    # noqa: B902 -- a callback must never raise
            return _fail(f'{", ".join(p.name for p in parameters)}: internal error '
                         f'{type(err).__name__}: {err}')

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
        with self._apply_lock:
            try:
                params = GaitParameters.from_mapping(changes, base=self._params)
                result = synthesize(params, self._robot)
            except BipedGaitError as err:
                return _fail(str(err))
            except Exception as err:    # noqa: B902 -- never let a request crash the node
                return _fail(f'{", ".join(map(str, changes))}: internal error '
                             f'{type(err).__name__}: {err}')
            report = result.report
            summary = (f'feasible: V_h1={report.v_h1:.4g} m/s, V_h2={report.v_h2:.4g} m/s, '
                       f'stability margin {report.stability_margin:.4g} m')
            if dry_run:
                return _ok(summary)
            try:
                if store:
                    values = params.as_dict()
                    stored = self._store([Parameter(name, value=values[name])
                                          for name in changes])
                    if not stored.successful:
                        return stored
                tick = self._adopt(params, result)
            except Exception as err:    # noqa: B902 -- not expected; report, keep serving
                self.get_logger().error(f'applying {dict(changes)} failed: {err!r}')
                return _fail(f'{", ".join(map(str, changes))}: internal error while applying '
                             f'{type(err).__name__}: {err}')
            when = 'on ~/start' if tick is None else f'at tick {tick}'
            return _ok(f'{summary}; streamed {when}')

    def _adopt(self, params: GaitParameters, result: SynthesisResult) -> Optional[int]:
        """Make a validated gait current: publish ~/gait, schedule it, publish ~/report."""
        prepared = PreparedGait(result.gait, self._rate)
        self._publish_gait(prepared)
        with self._lock:
            tick = self._stream.switch_gait(prepared, self._produced + self._horizon)
        self._params = params
        self._publish_report(prepared, result, params, tick)
        return tick

    # -- services ---------------------------------------------------------------
    def _request_changes(self, request: SetParametersAtomically.Request) -> Dict[str, Any]:
        """Name -> value of a request (ValueError with the reason when malformed)."""
        changes: Dict[str, Any] = {}
        for msg in request.parameters:
            name = msg.name
            if name in NODE_PARAMETERS:
                raise ValueError(f'{name}: a read-only node parameter, not a gait parameter')
            if name in changes:
                raise ValueError(f'{name}: given twice')
            try:
                param = Parameter.from_parameter_msg(msg)
            except Exception as err:    # noqa: B902 -- e.g. an unknown type code
                raise ValueError(f'{name}: malformed value ({err})') from err
            if param.type_ == Parameter.Type.NOT_SET:
                raise ValueError(f'{name}: no value given')
            changes[name] = param.value
        if not changes:
            raise ValueError('no parameters given: name at least one gait parameter')
        return changes

    def _handle(self, request: SetParametersAtomically.Request,
                dry_run: bool) -> SetParametersResult:
        try:
            changes = self._request_changes(request)
        except ValueError as err:
            return _fail(str(err))
        except Exception as err:        # noqa: B902
            return _fail(f'malformed request: {type(err).__name__}: {err}')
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
        with self._lock:
            tick = self._stream.start(self._produced + self._horizon)
        response.success = True
        response.message = 'already walking' if tick is None else \
            f'walking from tick {tick} (t={self._seconds(tick):.6f} s)'
        return response

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response
                 ) -> Trigger.Response:
        self._stream.prepare_stop()         # the static torques, outside the lock
        with self._lock:
            tick = self._stream.stop(self._produced + self._horizon)
        response.success = True
        response.message = 'already stopped' if tick is None else \
            f'holding the posture reached at the step boundary at tick {tick} ' \
            f'(t={self._seconds(tick):.6f} s)'
        return response

    # -- latched topics -----------------------------------------------------------
    def _publish_description(self) -> None:
        if self._robot.name == 'paper_five_link' or self._value('robot') == 'paper':
            text = urdf_path().read_text(encoding='utf-8')
        else:
            text = generate_urdf(self._robot)
        self._pub_description.publish(String(data=text))

    def _seconds(self, tick: Optional[int]) -> float:
        """Setpoint time of ``tick`` [s] (ROS time), 0 before the stream started."""
        if tick is None:
            return 0.0
        return stamp_ns(self._t0, tick, self._rate) * 1e-9

    def _publish_gait(self, prepared: PreparedGait) -> None:
        """~/gait: one cycle from gait time 0 (left stance), stamped now."""
        cycle = prepared.cycle
        self._pub_gait.publish(conversions.gait_trajectory(
            self._templates.get(len(cycle)), cycle.positions, cycle.velocities,
            cycle.accelerations, cycle.efforts, self.get_clock().now().nanoseconds))

    def _publish_report(self, prepared: PreparedGait, result: SynthesisResult,
                        params: GaitParameters, tick: Optional[int]) -> None:
        """~/report: the synthesis report, the requested parameters, the switch."""
        stream = {'switch_tick': 'on start' if tick is None else tick,
                  'switch_stamp_ns': '' if tick is None else stamp_ns(self._t0, tick, self._rate),
                  'control_rate': self._rate, 'horizon': self._horizon,
                  'cycle_ticks': prepared.cycle_ticks, 'periodic': prepared.periodic}
        self._pub_report.publish(conversions.report_array(
            self.get_clock().now().nanoseconds, result.report.as_dict(), params.as_dict(),
            stream, self._robot.name))
        self._gait_health = (result.report.as_dict(), params.friction_coefficient)

    # -- stream -------------------------------------------------------------------
    def _produce(self) -> '_Chunk':
        """Pre-build the next CHUNK_TICKS ticks: serialized messages, stamps included.

        Called by the producer thread; by the stream thread only if the ring ran dry.
        """
        with self._produce_lock:
            with self._lock:
                first = self._produced
                window = self._stream.window(first, CHUNK_TICKS)
                self._produced = first + CHUNK_TICKS
                self._stream.prune(max(min(first, self._tick), 0))
            ticks = np.arange(first, first + CHUNK_TICKS)
            t0 = self._t0
            stamps = np.array([stamp_ns(t0, int(k), self._rate) for k in ticks])
            blocks = [self._trajectory_template.build_window(window, CHUNK_TICKS),
                      self._point_template.build(
                          conversions.zmp_points(window.zmp[:CHUNK_TICKS])),
                      self._point_template.build(
                          conversions.ros_points(window.com[:CHUNK_TICKS]))]
            stamped = [self._trajectory_template.stamped(blocks[0], stamps)] + \
                [conversions.with_stamps(block, stamps) for block in blocks[1:]]
            chunk = _Chunk(first, *[conversions.split(block) for block in stamped], window, t0)
            self._ring.append(chunk)
            return chunk

    def _locate(self, tick: int) -> Tuple['_Chunk', int]:
        """The chunk holding ``tick`` and the row in it (drops chunks already sent).

        Always the oldest chunk of the ring: when it ran dry, the chunk that
        :meth:`_produce` returns here may be a later one than ``tick`` needs (the
        producer thread may have built the next one first, under the same lock).
        """
        while True:
            if not self._ring:
                self._produce()
                continue
            chunk = self._ring[0]
            if tick < chunk.first + CHUNK_TICKS:
                return chunk, tick - chunk.first
            self._ring.popleft()

    def _aux_every(self) -> int:
        """Ticks between ~/zmp and ~/com messages (``aux_rate``; 1 = every tick)."""
        rate = int(self._value('aux_rate'))
        return 1 if rate <= 0 else max(int(round(self._rate / rate)), 1)

    def lead_ticks(self) -> int:
        """Ticks sent ahead of ``/clock`` on simulated time: the horizon plus one (>= 2).

        The newest message then reaches at least two ticks past the clock, beyond
        the end of the tick a lockstep simulator integrates next.
        """
        return max(self._horizon, 1) + 1

    def _unheard(self, anchored: bool) -> bool:
        """Before the stream starts on /clock: nobody subscribes to it yet."""
        return not anchored and self._pub_trajectory.get_subscription_count() == 0

    def _on_clock(self, data: bytes) -> None:
        """Newest simulated time (raw Clock); wakes the stream thread. A jump back is flagged."""
        ns = read_clock(data)
        self._driven_clock.update(ns)
        self._clock_wall = time.monotonic()         # /diagnostics: the age of /clock
        with self._clock_cond:
            if self._clock_ns is not None and ns < self._clock_ns:
                self._clock_back = True
            self._clock_ns = ns
            self._clock_cond.notify()

    def _stream_loop(self) -> None:
        """Publish tick after tick (stream thread): on /clock, or to wall-clock deadlines."""
        if self._sim_time:
            self._stream_on_clock()
        else:
            self._stream_on_wall_clock()

    def _stream_on_clock(self) -> None:
        """Publish every tick whose stamp is within the lead of /clock; never skip one."""
        try:
            lead_ns = stamp_ns(0, self.lead_ticks(), self._rate)
            aux_every = self._aux_every()
            tick = 0
            publish = (self._pub_trajectory.publish, self._pub_zmp.publish,
                       self._pub_com.publish)
            anchored = False
            while not self._halt.is_set():
                with self._clock_cond:
                    while not self._halt.is_set() and (
                            self._clock_ns is None or self._unheard(anchored) or (
                                not self._clock_back and anchored
                                and stamp_ns(self._t0, tick, self._rate) - lead_ns
                                > self._clock_ns)):
                        self._clock_cond.wait(0.1)
                    if self._halt.is_set():
                        break
                    clock = self._clock_ns
                    if self._clock_back or not anchored:
                        # Tick ``tick`` is sent at this clock: re-anchor tick 0's stamp.
                        self._t0 = clock - stamp_ns(0, tick, self._rate)
                        if anchored:
                            self.get_logger().warning(
                                f'/clock jumped back to {clock * 1e-9:.3f} s (a restarted '
                                f'simulator?): the stream goes on from tick {tick} there')
                        self._clock_back = False
                        anchored = True
                t0, rate, limit = self._t0, self._rate, clock + lead_ns
                while True:
                    stamp = stamp_ns(t0, tick, rate)
                    if stamp > limit:
                        break
                    chunk, row = self._locate(tick)
                    # Messages pre-built before the stream (re-)anchored carry another t0.
                    fresh = chunk.t0 == t0
                    data = chunk.trajectories[row]
                    publish[0](conversions.restamp(data, stamp)
                               if self._restamp and not fresh else data)
                    if tick % aux_every == 0:
                        for send, data in ((publish[1], chunk.zmp[row]),
                                           (publish[2], chunk.com[row])):
                            send(data if fresh else conversions.restamp(data, stamp))
                    self._current = (chunk, row)
                    self._tick = tick
                    tick += 1
        except Exception as err:            # noqa: B902 -- context shut down, etc.
            if not self._halt.is_set() and rclpy.ok():
                self._stream_error = f'{type(err).__name__}: {err}'
                self.get_logger().fatal(f'stream thread stopped: {self._stream_error}')

    def _stream_on_wall_clock(self) -> None:
        """Publish tick after tick at absolute deadlines; never skip one."""
        try:
            self._set_realtime(int(self._value('realtime_priority')))
            aux_every = self._aux_every()
            tick = 0
            publish = (self._pub_trajectory.publish, self._pub_zmp.publish,
                       self._pub_com.publish)
            while not self._halt.is_set():
                deadline = self._m0 + tick * self._period
                remaining = deadline - time.perf_counter()
                if remaining > SPIN_SECONDS:
                    time.sleep(remaining - SPIN_SECONDS)
                while time.perf_counter() < deadline:
                    pass
                lateness = time.perf_counter() - deadline
                chunk, row = self._locate(tick)
                publish[0](chunk.trajectories[row])
                if tick % aux_every == 0:
                    publish[1](chunk.zmp[row])
                    publish[2](chunk.com[row])
                self._current = (chunk, row)
                self._tick = tick
                self._lateness[tick % STATS_WINDOW] = lateness
                if lateness > self._period:
                    self._late_ticks += 1
                self._max_lateness = max(self._max_lateness, lateness)
                tick += 1
        except Exception as err:            # noqa: B902 -- context shut down, etc.
            if not self._halt.is_set() and rclpy.ok():
                self._stream_error = f'{type(err).__name__}: {err}'
                self.get_logger().fatal(f'stream thread stopped: {self._stream_error}')

    def _producer_loop(self) -> None:
        """Keep LEAD_SECONDS pre-built ahead, sample ahead, publish markers (~30 Hz)."""
        lead = max(2 * CHUNK_TICKS, int(round(LEAD_SECONDS * self._rate)))
        try:
            while not self._halt.wait(1.0 / MARKER_RATE):
                while self._produced - max(self._tick, 0) < lead:
                    self._produce()
                self._publish_markers()
                self._stream.prefetch(max(self._tick, 0) + 2 * self._rate)
        except Exception as err:            # noqa: B902 -- context shut down, etc.
            if not self._halt.is_set() and rclpy.ok():
                self._stream_error = f'producer: {type(err).__name__}: {err}'
                self.get_logger().error(f'producer thread stopped: {self._stream_error}')

    def _set_realtime(self, priority: int) -> None:
        """Make the calling (stream) thread SCHED_FIFO at ``priority`` if permitted."""
        if priority <= 0:
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            self._realtime = True
        except (AttributeError, OSError) as err:
            self.get_logger().warning(
                f'stream thread keeps normal scheduling (SCHED_FIFO {priority}: {err}); '
                'expect ms-level jitter on a loaded machine')

    def _publish_markers(self) -> None:
        """~/markers of the setpoint published last."""
        current = self._current
        if current is None:
            return
        chunk, i = current
        w = chunk.window
        figure = stick_figure(w.positions[i], w.stance[i], w.stance_tip[i], self._robot)
        rear = float(figure['stance_tip'][0])
        if w.phase[i] == Phase.DOUBLE_SUPPORT:
            support = tuple(sorted((rear, float(figure['swing_tip'][0]))))
        else:
            support = (rear - 0.01, rear + 0.01)
        stamp = stamp_ns(self._t0, chunk.first + i, self._rate)
        markers = self._markers.update(figure, float(w.zmp[i]), w.com[i], support, stamp)
        self._pub_markers.publish(markers)

    def stream_statistics(self) -> Dict[str, object]:
        """Ticks published, late ticks, lateness statistics and the stream's state."""
        tick = self._tick
        count = min(tick + 1, STATS_WINDOW)
        recent = np.sort(self._lateness[:count]) if count > 0 else np.zeros(1)
        with self._lock:
            state = self._stream.state(max(tick, 0))
        return {'ticks_published': tick + 1, 'late_ticks': self._late_ticks,
                'max_lateness_s': self._max_lateness,
                'lateness_p50_s': float(recent[len(recent) // 2]),
                'lateness_p99_s': float(recent[min(int(0.99 * len(recent)),
                                                   len(recent) - 1)]),
                'control_rate_hz': self._rate, 'horizon': self._horizon,
                'realtime': self._realtime, 'stream_error': self._stream_error,
                'start_stamp_ns': self._t0,
                'tick': tick, **state}

    def _publish_stats(self) -> None:
        stats = self.stream_statistics()
        self._pub_stats.publish(conversions.diagnostic_array(
            self.get_clock().now().nanoseconds,
            [('gait_server: stream', 2 if stats['stream_error'] else
              0 if stats['late_ticks'] == 0 else 1,
              f'{stats["ticks_published"]} ticks, {stats["late_ticks"]} late',
              self._robot.name, stats)]))

    # -- /diagnostics -------------------------------------------------------------
    def _start_diagnostics(self) -> None:
        """Declare the thresholds; ``/diagnostics`` every PERIOD s of wall time.

        A steady-clock timer: on simulated time the node clock can stand still.
        """
        self._thresholds = {name: self.declare_parameter(name, spec.default,
                                                         spec.descriptor()).value
                            for name, spec in diagnostics.GAIT_SERVER_THRESHOLDS.items()}
        for name, spec in diagnostics.GAIT_SERVER_THRESHOLDS.items():
            reason = spec.check(name, self._thresholds[name])
            if reason is not None:              # an integer for a double, out of range
                raise InvalidParameterValueException(name, self._thresholds[name], reason)
        self._clock_wall: Optional[float] = None
        self._last_report = (time.monotonic(), 0, 0)    # (wall [s], ticks, late ticks)
        self._pub_diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_timer(diagnostics.PERIOD, self._publish_diagnostics,
                          clock=RclpyClock(clock_type=ClockType.STEADY_TIME))

    def diagnostic_statuses(self) -> List[DiagnosticStatus]:
        """The node's statuses now: the stream and the gait (levels: diagnostics module)."""
        stats = self.stream_statistics()
        now = time.monotonic()
        then, ticks, late = self._last_report
        self._last_report = (now, int(stats['ticks_published']), int(stats['late_ticks']))
        clock_wall = self._clock_wall
        report, mu = self._gait_health
        return [diagnostics.stream_status(
                    'gait_server: stream', self._robot.name, stats, sim_time=self._sim_time,
                    clock_age=None if clock_wall is None else now - clock_wall,
                    late_in_period=int(stats['late_ticks']) - late,
                    ticks_in_period=int(stats['ticks_published']) - ticks,
                    period=now - then, thresholds=self._thresholds),
                diagnostics.gait_status(
                    'gait_server: gait', self._robot.name, report, mu,
                    float(self._thresholds['diagnostics.min_stability_margin']))]

    def _publish_diagnostics(self) -> None:
        self._pub_diagnostics.publish(diagnostics.diagnostic_array(
            self.get_clock().now().nanoseconds, self.diagnostic_statuses()))

    def destroy_node(self) -> None:
        """Stop the stream thread, then destroy the node."""
        self._halt.set()
        for thread in getattr(self, '_threads', []):
            if thread is not threading.current_thread():
                thread.join(timeout=1.0)
        super().destroy_node()


class _TemplateCache:
    """TrajectoryTemplate of a whole cycle, per number of points (a few kept)."""

    def __init__(self, rate: int) -> None:
        self._rate = rate
        self._cache: 'collections.OrderedDict[int, conversions.TrajectoryTemplate]' = \
            collections.OrderedDict()

    def get(self, points: int) -> conversions.TrajectoryTemplate:
        template = self._cache.pop(points, None)
        if template is None:
            template = conversions.TrajectoryTemplate(JOINT_NAMES, points, self._rate)
        self._cache[points] = template
        while len(self._cache) > 4:
            self._cache.popitem(last=False)
        return template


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
        except Exception as err:            # noqa: B902 -- keep serving
            node.get_logger().error(f'callback failed: {type(err).__name__}: {err}')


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
