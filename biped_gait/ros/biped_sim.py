"""biped_sim: hybrid-dynamics simulation of the streamed gait, recorded to an MCAP bag.

The node follows the ``joint_trajectory`` stream of the gait server (every control
tick: the current setpoint plus look-ahead points, ``header.stamp`` = time of the
first point) with :class:`~biped_gait.sim.simulator.HybridSimulator` and
:class:`~biped_gait.sim.controller.TrackingController`: the Appendix's model (A1)-(A3)
with event-located touchdowns, impacts, double support and leg exchange, not a
replay of the plan.

Time: with ``use_sim_time`` true (the launch file, the demo and the tests set it)
**the simulation owns time**: it publishes ``/clock`` (rosgraph_msgs/Clock) every
control tick with the simulated time ``k / control_rate``, every message it publishes
is stamped with it, and the bag's log times are simulated time too. It runs in
lockstep with the stream (:mod:`biped_gait.sim.sim_runtime`): a tick is integrated only
when setpoints beyond it have arrived, and the gait server (``use_sim_time`` true)
sends each tick when ``/clock`` comes within its look-ahead of it, so neither waits
for the other. ``real_time_factor`` paces simulated time against the wall clock
(1.0 = real time, 0 = as fast as the host allows); a host too slow for it makes
simulated time run slower (the achieved factor is published on
``~/real_time_factor`` and logged when below the request), never jump: the walk is
a function of the gait and the parameters alone.

With ``use_sim_time`` false the node follows a wall-clock stream (a real-time
source) ``stream_delay`` behind its setpoint times; falling behind by more than
``max_lag`` [s] stops the simulation with an ``overrun`` event and an error (the
reference is never shifted). No ``/clock`` is published then.

The simulation runs in a child process (own interpreter and core: inside the node
it would share the GIL with the executor and the recorder's writer thread).
Setpoints are interpolated at the simulator time with cubic Hermite splines from
the streamed positions and velocities (:class:`~biped_gait.sim.controller.SetpointTrack`).
The stream is subscribed raw and its bytes are handed to the child, which decodes them
with numpy (:class:`StreamInbox`, :class:`TrajectoryDecoder`); the node's own messages
are pre-serialised (:class:`MessageTemplate`, ``/clock`` by
:class:`~biped_gait.ros.clock_source.ClockBytes`). On simulated time the child hands
its ticks over in batches of up to ``publish_batch`` ticks, held at most 5 ms of wall
time and always sent before the simulation waits for the stream
(:class:`~biped_gait.sim.sim_runtime.TickBatch`); the node still publishes every tick's
state and ``/clock``, in order. The node sets its own ROS clock from the ``/clock`` it
publishes (:class:`~biped_gait.ros.clock_source.DrivenClock`) instead of receiving
every tick back through rclpy's ``/clock`` subscription.

Stream loss: past the last streamed point the setpoint comes to rest with damping
(``hold_time_constant``); when no message came for ``stream_timeout`` [s] of wall
time while the simulation waits for one, the node
reports ``stream_lost`` and holds that posture (feedforward: the model's static
torques), and when messages return it reports ``stream_resumed`` and blends from
the hold into the stream over ``resume_blend`` [s].

Topics (frames: ROS axes, x forward, y left, z up; the paper's y is ROS z):

=================================  ==========================================  ==========
topic                              type                                        rate
=================================  ==========================================  ==========
``joint_states``                   sensor_msgs/JointState: position, velocity,  every tick
                                   effort (applied torque) per URDF joint
``~/zmp``                          geometry_msgs/PointStamped: centre of        every tick
                                   pressure of the simulated tip forces and
                                   ankle torques (``frame_id``; none while no
                                   tip pushes on the ground)
``~/ground_reaction/left|right``   geometry_msgs/WrenchStamped in              every tick
                                   ``<side>_foot`` (level, at the tip): force
                                   of the ground on the tip, torque.y = -ankle
                                   torque (zero in the air)
``~/base_pose``                    geometry_msgs/PoseStamped: ``base_link``     every tick
                                   (hip, torso pitch theta_3 about +y) in
                                   ``frame_id``
``~/tracking``                     sensor_msgs/JointState: per-joint tracking   every tick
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

Recording (``record``, default true): a :class:`~biped_gait.bag.BagWriter` in
``bag_dir`` (a new sibling if it exists; an unusable directory ends the process
with exit code 1) and an embedded :class:`~biped_gait.ros.recorder.GraphRecorder`
that records every topic of the graph raw; ``/tf`` is written directly
(:func:`~biped_gait.bag.encode_tf`, the wheels have no tf2_msgs); the gait
server's ``~/report`` goes in as MCAP metadata (``gait_parameters``,
``gait_report``) and ``/robot_description`` as the attachment ``biped.urdf``.
SIGINT/SIGTERM finish the bag.

Parameters: :data:`PARAMETERS`, each declared once with its range
(:class:`~biped_gait.ros.param_specs.NodeParameter`): the descriptor shows it
(``ros2 param describe``) and the on-set callback refuses a value outside it, naming
the parameter and the range; the ``diagnostics.*`` thresholds of ``/diagnostics`` too.

Services: ``~/reset`` (std_srvs/Trigger): restart the simulation from the current
setpoint, e.g. after a fall.
"""

import math
import multiprocessing
import sys
import threading
import time
import traceback
from typing import Any, Dict, List, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, PoseStamped, WrenchStamped
import numpy as np
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.clock import Clock as RosClock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from biped_gait.bag import (BagWriter, DEFAULT_MAX_BAG_DURATION, DEFAULT_MAX_BAG_SIZE, encode_tf,
                            TF_TYPE)
from biped_gait.exceptions import BagError, BipedGaitError
from biped_gait.model.joints import JOINT_NAMES
from biped_gait.model.robot import load_robot
from biped_gait.model.urdf import link_frames
from biped_gait.ros import diagnostics
from biped_gait.ros.clock_source import ClockBytes, DrivenClock
from biped_gait.ros.diagnostics import BIPED_SIM_THRESHOLDS, SimulationHealth
from biped_gait.ros.param_specs import NodeParameter
from biped_gait.ros.recorder import (GraphRecorder, make_executor, MAX_BAG_DURATION_LIMIT,
                                     MAX_BAG_SIZE_LIMIT, spin_until_shutdown)
from biped_gait.ros.sim_process import (controller_gains, every_ticks, runtime_settings,
                                        StreamMessage, worker)
from biped_gait.ros.wire import MessageTemplate, stamp_header
from biped_gait.sim.runtime_messages import (ClockRepeat, EventReport, Failure, FinalStats,
                                             GainsUpdate, LogRecord, RateReport, Ready,
                                             ResetRequest, StartPermit, TickBatch, TickReport)
from biped_gait.sim.simulator import EventKind, SimEvent, SimState
from biped_gait.thread_names import name_os_threads

#: Simulated time starts at the latest this long [s] after the node (recorder not ready).
PERMIT_TIMEOUT = 30.0
#: GIL switch interval [s] (``main``): the publishing thread gets the GIL within 1 ms.
SWITCH_INTERVAL = 1e-3
#: Diagnostic level of each event kind.
LEVELS = {EventKind.TOUCHDOWN: DiagnosticStatus.OK, EventKind.LIFTOFF: DiagnosticStatus.OK,
          EventKind.STREAM_RESUMED: DiagnosticStatus.OK, EventKind.SLIP: DiagnosticStatus.WARN,
          EventKind.STREAM_LOST: DiagnosticStatus.WARN, EventKind.FALL: DiagnosticStatus.ERROR,
          EventKind.OVERRUN: DiagnosticStatus.ERROR}

_NS = 1_000_000_000
_LATCHED = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
# /clock keeps as much history as the per-tick topics (what the bag records as offered):
# ticks leave in batches, and a reliable reader stalled for a few ms still gets each one.
_CLOCK = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
# A deep history: in lockstep the gait server sends its lead of ticks in one burst,
# and a setpoint lost to a shallow history would change the simulated walk.
_STREAM = QoSProfile(depth=200, history=HistoryPolicy.KEEP_LAST,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)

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

#: Values of the ``engine`` parameter.
ENGINES = ('paper', 'mujoco')

#: name -> declaration: default, description, dynamic at run time, range. Numbers with a
#: float default accept ints and doubles; each range is the descriptor's (``ros2 param
#: describe``) and the on-set callback's, from this one declaration.
PARAMETERS: Dict[str, NodeParameter] = {
    'kp': NodeParameter(2500.0, 'PD position gain K_p [1/s^2] (omega_n^2 of the error '
                                'dynamics)', True, (0.0, 1e6)),
    'kd': NodeParameter(100.0, 'PD velocity gain K_d [1/s] (2 zeta omega_n)', True,
                        (0.0, 1e5)),
    'torque_limit': NodeParameter(200.0, 'per-joint torque limit [N m]', True, (1e-3, 1e5)),
    'integrator_step': NodeParameter(5e-4, 'RK4 step [s]', False, (1e-6, 0.1)),
    'control_rate': NodeParameter(500.0, 'control and publishing rate [Hz]', False,
                                  (1.0, 10000.0)),
    'real_time_factor': NodeParameter(
        1.0, 'simulated time per wall time with use_sim_time (1 = real time, 0 = as fast as '
             'possible); a slower host makes simulated time run slower, it never jumps',
        False, (0.0, 1000.0)),
    'stream_timeout': NodeParameter(0.2, 'use_sim_time false: no setpoint for this long [s] '
                                         '= stream lost: hold', False, (1e-3, 3600.0)),
    'lockstep_timeout': NodeParameter(
        10.0, 'use_sim_time true: waiting this long [s] of wall time for the next setpoint = '
              'stream lost: hold (simulated time goes on)', False, (1e-3, 3600.0)),
    'stream_delay': NodeParameter(
        0.02, 'use_sim_time false: the simulation runs this long [s] behind the setpoint '
              'times of the stream: a margin for late messages', False, (0.0, 10.0)),
    'max_lag': NodeParameter(
        1.0, 'use_sim_time false: this far [s] behind the wall-clock stream the simulation '
             'stops with an overrun error', False, (1e-3, 3600.0)),
    'tick_sleep': NodeParameter(
        0.0, 'test aid: wall time [s] slept after every tick, to make the simulation slower '
             'than real time on purpose', False, (0.0, 1.0)),
    'start_delay': NodeParameter(
        1.0, 'wait after the first setpoint before simulating [s] (the embedded recorder '
             'subscribes to the graph meanwhile)', False, (0.0, 3600.0)),
    'hold_time_constant': NodeParameter(0.05, 'damping time constant of the hold [s]', False,
                                        (1e-4, 100.0)),
    'resume_blend': NodeParameter(0.5, 'blend from the hold into a resumed stream [s]', False,
                                  (1e-4, 100.0)),
    'friction_coefficient': NodeParameter(
        0.8, 'tip-ground friction coefficient mu [-] (slip check)', False, (0.01, 10.0)),
    'fall_hip_height': NodeParameter(0.35, 'a hip below this height [m] is a fall', False,
                                     (0.0, 10.0)),
    'fall_torso_tilt': NodeParameter(0.7, '|torso pitch| above this [rad] is a fall', False,
                                     (1e-3, math.pi)),
    'scrape_clearance': NodeParameter(
        0.01, 'a swing tip touching the ground while planned higher than this [m] is a fall',
        False, (1e-6, 1.0)),
    'contact_tolerance': NodeParameter(
        1e-4, 'touchdown hover tolerance [m] once the plan has the tip on the ground', False,
        (0.0, 0.1)),
    'tf_rate': NodeParameter(100.0, 'rate of /tf into the bag [Hz]; 0 = every control tick',
                             False, (0.0, 10000.0)),
    'aux_rate': NodeParameter(
        100.0, 'rate of ~/zmp, ~/ground_reaction/*, ~/base_pose and ~/tracking [Hz]; 0 = '
               'every control tick (joint_states: every tick)', False, (0.0, 10000.0)),
    'publish_batch': NodeParameter(
        4, 'use_sim_time true: ticks the simulation process hands to the node at once (at '
           'most 5 ms of wall time; fewer wake-ups per tick); every tick is still '
           'published, in order', False, (1, 1000)),
    'frame_id': NodeParameter('odom', 'world frame of ~/zmp, ~/base_pose and /tf'),
    'record': NodeParameter(True, 'record the whole graph into bag_dir'),
    'max_bag_duration': NodeParameter(
        float(DEFAULT_MAX_BAG_DURATION), 'split the bag into a new file after this long [s] '
        'of recording (0 = never)', False, (0.0, MAX_BAG_DURATION_LIMIT)),
    'max_bag_size': NodeParameter(
        DEFAULT_MAX_BAG_SIZE, 'split the bag into a new file at this size [bytes] (0 = never)',
        False, (0, MAX_BAG_SIZE_LIMIT)),
    'bag_dir': NodeParameter('bags/biped_sim', 'bag directory (a new sibling if it exists)'),
    'report_topic': NodeParameter('gait_server/report', 'gait report (transient local) to '
                                                        'store as bag metadata'),
    'robot': NodeParameter('paper', "robot model: 'paper', a name in config/robots/ or a "
                                    'YAML path'),
    'engine': NodeParameter('paper', "dynamics engine: 'paper' (the Appendix model, A1-A3) "
                                     "or 'mujoco' (biped_gait.sim.mujoco_engine, same robot file "
                                     'and controller)', choices=ENGINES),
    **BIPED_SIM_THRESHOLDS,
}


def _quaternion_y(angle: float) -> Tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``angle`` [rad] about +y."""
    return 0.0, math.sin(0.5 * angle), 0.0, math.cos(0.5 * angle)


class BipedSim(Node):
    """The ``biped_sim`` node (see the module docstring).

    The node does the ROS side (subscriptions, publishers, parameters, services,
    recording); the simulation runs in a child process (:class:`SimulationLoop`).

    Raises:
        BagError: ``bag_dir`` cannot be created or written (with ``record``).
        ValueError: a parameter value is out of range.
        rclpy.exceptions.ParameterException: a parameter override of the wrong type.
        BipedGaitError: the robot model cannot be loaded.
        RuntimeError: the simulation process did not start.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('biped_sim', **kwargs)
        self._declaring = True
        self.add_on_set_parameters_callback(self._on_set_parameters)
        for name, spec in PARAMETERS.items():
            self.declare_parameter(name, spec.default, spec.descriptor())
        self._declaring = False
        p = {name: self.get_parameter(name).value for name in PARAMETERS}
        self._p = p
        self.robot = load_robot(p['robot'])
        self._sim_time = bool(self.get_parameter('use_sim_time').value)
        settings = runtime_settings(p, self._sim_time)   # validates the gains
        self._now_ns = 0                             # ROS time of the last tick [ns]
        self._rate = float(p['control_rate'])
        self._frame = str(p['frame_id'])
        self._tf_every = every_ticks(self._rate, p['tf_rate'])
        self._aux_every = every_ticks(self._rate, p['aux_rate'])
        self._received = 0
        self._stats: Dict[str, Any] = {}
        self._recorder = None
        self._writer: Optional[BagWriter] = None
        self._attached: set = set()
        self._reports = 0
        self._first_tick: Optional[int] = None
        self._rtf: Optional[float] = None
        self._health = SimulationHealth()           # /diagnostics: from the events

        self._pubs = {
            'joint_states': self.create_publisher(JointState, 'joint_states', _STATE),
            'tracking': self.create_publisher(JointState, '~/tracking', _STATE),
            'zmp': self.create_publisher(PointStamped, '~/zmp', _STATE),
            'ground_reaction/left': self.create_publisher(
                WrenchStamped, '~/ground_reaction/left', _STATE),
            'ground_reaction/right': self.create_publisher(
                WrenchStamped, '~/ground_reaction/right', _STATE),
            'base_pose': self.create_publisher(PoseStamped, '~/base_pose', _STATE),
            'events': self.create_publisher(DiagnosticArray, '~/events', 100),
        }
        self._pub_clock = (self.create_publisher(Clock, '/clock', _CLOCK)
                           if self._sim_time else None)
        self._clock_msg = ClockBytes()
        # The node publishes /clock: it sets its own ROS clock from it, instead of
        # receiving every tick back through rclpy's /clock subscription.
        self._driven_clock = DrivenClock(self) if self._sim_time else None
        self._pub_rtf = self.create_publisher(Float64, '~/real_time_factor', 10)
        self._pub_tf = (self.create_publisher(TFMessage, '/tf', 100)
                        if TFMessage is not None else None)
        self._templates = self._build_templates()
        encode_tf([(0, 'a', 'b', (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))])  # load the typestore
        if p['record']:
            self._start_recording(str(p['bag_dir']))

        context = multiprocessing.get_context('spawn')
        self._conn, child = context.Pipe(duplex=False)
        self._inbox = context.Queue()
        self._stop = context.Event()
        self._process = context.Process(target=worker,
                                        args=(settings, self._inbox, child, self._stop),
                                        name='biped_sim_dynamics', daemon=True)
        self._process.start()
        child.close()
        if not self._conn.poll(30.0):
            self._process.kill()
            raise RuntimeError('the simulation process did not start within 30 s')
        ready = self._conn.recv()
        if not isinstance(ready, Ready):
            raise RuntimeError(f'the simulation process failed:\n{getattr(ready, "text", ready)}')

        self._stream_sub = self.create_subscription(
            JointTrajectory, 'joint_trajectory', self._on_trajectory, _STREAM, raw=True)
        self._permit_deadline = time.monotonic() + PERMIT_TIMEOUT
        self._permit_timer = self.create_timer(
            0.05, self._permit_start, clock=RosClock(clock_type=ClockType.STEADY_TIME))
        self.create_subscription(String, '/robot_description', self._on_description, _LATCHED)
        self.create_subscription(DiagnosticArray, str(p['report_topic']), self._on_report,
                                 _LATCHED)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self._finished = False
        self._start_diagnostics()
        self._thread = threading.Thread(target=self._receive, name='biped_sim_publish',
                                        daemon=True)
        self._thread.start()
        name_os_threads()
        clock = (f'on simulated time (/clock, real_time_factor {p["real_time_factor"]:g})'
                 if self._sim_time else 'on the wall clock (use_sim_time false)')
        self.get_logger().info(
            f'simulating at {self._rate:g} Hz (RK4 {float(p["integrator_step"]) * 1e3:g} ms) '
            f'{clock} in process {self._process.pid}, waiting for joint_trajectory'
            + (f'; recording into {self._writer.path}' if self._writer else ''))

    # -- parameters -----------------------------------------------------------------
    def _on_set_parameters(self, parameters: List[Parameter]) -> SetParametersResult:
        """Validate every change (launch overrides too); send gain changes to the sim."""
        changes = {}
        for param in parameters:
            if param.name not in PARAMETERS:
                return SetParametersResult(successful=False,
                                           reason=f'{param.name}: unknown parameter')
            reason = PARAMETERS[param.name].check(param.name, param.value)
            if reason is not None:
                return SetParametersResult(successful=False, reason=reason)
            changes[param.name] = param.value
        if self._declaring:
            return SetParametersResult(successful=True)
        self._p.update(changes)
        self._send(GainsUpdate(controller_gains(self._p)))
        return SetParametersResult(successful=True)

    def _send(self, message: tuple) -> None:
        """Queue a message for the simulation process (never blocks)."""
        try:
            self._inbox.put_nowait(message)
        except (ValueError, OSError):
            pass                                     # closed: shutting down

    # -- recording -------------------------------------------------------------------
    def _start_recording(self, bag_dir: str) -> None:
        """Create the bag and the embedded graph recorder (raises BagError)."""
        self._writer = BagWriter(
            bag_dir, max_bag_duration=float(self._p['max_bag_duration']),
            max_bag_size=int(self._p['max_bag_size']),
            on_split=lambda closed, opened: self.get_logger().info(
                f'bag split: {closed.name} complete, recording into {opened.name}'))
        self._writer.start()
        # Own topics are written directly (write_direct): the bag gets exactly what was
        # published, without a DDS round trip into this process's executor.
        own = ['/tf', '/clock'] + [pub.topic_name for pub in self._pubs.values()]
        # Log times on simulated time: the newest tick's (the node's own /clock).
        clock = (lambda: self._now_ns) if self._sim_time else None
        self._recorder = GraphRecorder(
            self, self._writer, exclude=own, clock=clock,
            dropped_warn=int(self._p['diagnostics.dropped_warn']),
            dropped_error=int(self._p['diagnostics.dropped_error']))

    def _on_description(self, msg: String) -> None:
        self._attach('biped.urdf', msg.data.encode('utf-8'), 'application/xml')

    def _attach(self, name: str, data: bytes, media_type: str) -> None:
        key = (name, hash(data))
        if self._recorder is None or key in self._attached:
            return
        self._attached.add(key)
        try:
            self._recorder.add_attachment(name, data, media_type)
        except BagError as err:
            self.get_logger().warning(f'cannot attach {name}: {err}')

    def _on_report(self, msg: DiagnosticArray) -> None:
        """Store the gait server's report (parameters and synthesis values) as metadata."""
        if self._recorder is None:
            return
        report: Dict[str, str] = {}
        for status in msg.status:
            report.update({kv.key: kv.value for kv in status.values})
        parameters = {key.split('.', 1)[1]: value for key, value in report.items()
                      if key.startswith('parameters.')}
        suffix = '' if self._reports == 0 else f'_{self._reports}'
        self._reports += 1
        try:
            if parameters:
                self._recorder.add_metadata(f'gait_parameters{suffix}', parameters)
            self._recorder.add_metadata(f'gait_report{suffix}', report)
        except (BagError, ValueError) as err:
            self.get_logger().warning(f'cannot store the gait report: {err}')

    # -- stream ----------------------------------------------------------------------
    def _on_trajectory(self, data: bytes) -> None:
        """Forward a streamed message (raw CDR) to the simulation process, which decodes it."""
        self._received += 1
        self._send(StreamMessage(data, time.monotonic()))

    def _permit_start(self) -> None:
        """Let simulated time start once the recorder receives the stream (or at once)."""
        topic = self._stream_sub.topic_name
        recorder = self._recorder
        late = time.monotonic() > self._permit_deadline
        if recorder is None or not recorder.wanted(topic) or recorder.receiving(topic) or late:
            if late and recorder is not None:
                self.get_logger().warning(f'the recorder does not receive {topic} after '
                                          f'{PERMIT_TIMEOUT:g} s: starting anyway')
            self._send(StartPermit())
            self._permit_timer.cancel()
            name_os_threads()                       # the queue's feeder thread too

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        self._send(ResetRequest())
        self._health.reset()
        response.success = True
        response.message = 'restarting from the current setpoint at the next tick'
        return response

    # -- publishing ------------------------------------------------------------------
    def _receive(self) -> None:
        """Publish what the simulation process sends, until it ends."""
        failed = False
        while True:
            try:
                message = self._conn.recv()
            except (EOFError, OSError):
                if not self._finished:
                    self._log('error', 'the simulation process ended')
                    self._health.failed('ended unexpectedly')
                return
            try:
                if isinstance(message, TickBatch):
                    for report in message.reports():
                        self._publish(report)
                elif isinstance(message, TickReport):
                    self._publish(message)
                elif isinstance(message, EventReport):
                    self._publish_events(message)
                elif isinstance(message, ClockRepeat):
                    self._publish_clock(message.stamp_ns)
                elif isinstance(message, RateReport):
                    self._publish_rate(message)
                elif isinstance(message, LogRecord):
                    self._log(message.severity, message.text)
                elif isinstance(message, FinalStats):
                    self._stats = message.stats
                    return
                elif isinstance(message, Failure):
                    self._log('error', f'simulation process failed:\n{message.text}')
                    self._health.failed(message.text.strip().splitlines()[-1])
                    return
            except Exception as err:        # noqa: B902 -- e.g. the context shut down
                if self.context.ok() and not failed:
                    failed = True
                    print(f'biped_sim: publishing failed: {type(err).__name__}: {err}\n'
                          f'{traceback.format_exc()}', file=sys.stderr, flush=True)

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

    def _emit(self, key: str, stamp: int, values: np.ndarray) -> None:
        """Publish a templated message and record it directly (no DDS round trip)."""
        data = self._templates[key].build(stamp, values)
        publisher = self._pubs[key]
        publisher.publish(data)
        if self._recorder is not None:
            try:
                self._recorder.write_direct(publisher.topic_name,
                                            self._templates[key].type_name, data,
                                            self._log_time(stamp), _OFFERED)
            except BagError:
                pass                                 # finished: shutting down

    def _log_time(self, stamp: int) -> int:
        """Log time [ns] of a message of ours in the bag: simulated time, or the wall clock."""
        return stamp if self._sim_time else time.time_ns()

    def _publish_clock(self, stamp: int) -> None:
        """``/clock`` (simulated time only), into the bag too."""
        self._now_ns = max(self._now_ns, stamp)
        if self._pub_clock is None:
            return
        data = self._clock_msg.build(stamp)
        self._pub_clock.publish(data)
        self._driven_clock.update(self._now_ns)
        if self._recorder is not None:
            try:
                self._recorder.write_direct('/clock', 'rosgraph_msgs/msg/Clock', data, stamp,
                                            _OFFERED)
            except BagError:
                pass                                 # finished: shutting down

    def _publish_rate(self, report: RateReport) -> None:
        """~/real_time_factor; a warning when the host cannot keep the requested factor."""
        self._pub_rtf.publish(Float64(data=float(report.achieved)))
        self._rtf = report.achieved
        if report.requested > 0 and report.achieved < 0.9 * report.requested:
            self.get_logger().info(
                f'simulating at {report.achieved:.2f}x real time (requested '
                f'{report.requested:g}x; t={report.sim_time:.2f} s): the host is slower, '
                'simulated time runs slower', throttle_duration_sec=10.0)

    def _publish(self, tick: TickReport) -> None:
        """Publish one tick (its state, then ``/clock``: a clock follower sees the state)."""
        stamp, t, state, events = tick.stamp_ns, tick.time, tick.state, tick.events
        self._emit('joint_states', stamp, tick.joints)
        if events:
            self._publish_events(EventReport(stamp, t, events))
        if state is not None:
            first = self._first_tick is None
            self._first_tick = tick.tick if first else self._first_tick
            if first or tick.tick % self._tf_every == 0:
                self._publish_tf(state, stamp)
            if first or tick.tick % self._aux_every == 0:
                self._publish_aux(state, tick.setpoint, stamp)
        if tick.clock:
            self._publish_clock(stamp)
        else:
            self._now_ns = stamp

    def _publish_events(self, report: EventReport) -> None:
        """~/events (into the bag too) and one log line per event."""
        self._health.update(report.events)
        msg = self._events_message(report.events, report.stamp_ns, report.time)
        self._pubs['events'].publish(msg)
        if self._recorder is not None:
            try:
                self._recorder.write_direct(self._pubs['events'].topic_name,
                                            'diagnostic_msgs/msg/DiagnosticArray',
                                            serialize_message(msg),
                                            self._log_time(report.stamp_ns), _OFFERED_EVENTS)
            except BagError:
                pass                                 # finished: shutting down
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
            [state.hip[0], 0.0, state.hip[1], *_quaternion_y(float(state.theta[2]))]))

    def _log_event(self, event: SimEvent) -> None:
        # rclpy wants one severity per call site: one call per level.
        text = f't={event.time:.4f} s {event.kind.value}: {event.message}'
        level = LEVELS[event.kind]
        if level == DiagnosticStatus.ERROR:
            self.get_logger().error(text)
        elif level == DiagnosticStatus.WARN:
            self.get_logger().warning(text)
        else:
            self.get_logger().info(text)

    def transforms(self, state: SimState, stamp: int) -> List[tuple]:
        """``/tf`` of a state: frame_id -> base_link and the link frames of the URDF."""
        return [(stamp, parent, child, xyz, _quaternion_y(angle))
                for parent, child, xyz, angle in link_frames(
                    self.robot, self._frame, state.hip, float(state.theta[2]),
                    state.positions)]

    def _publish_tf(self, state: SimState, stamp: int) -> None:
        transforms = self.transforms(state, stamp)
        if self._recorder is not None:
            try:
                self._recorder.write_direct('/tf', TF_TYPE, encode_tf(transforms),
                                            self._log_time(stamp))
            except BagError:
                pass                                 # finished: shutting down
        if self._pub_tf is not None:                 # pragma: no cover - needs tf2_msgs
            from geometry_msgs.msg import TransformStamped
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

    def _events_message(self, events: List[SimEvent], now: int,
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

    # -- /diagnostics -----------------------------------------------------------------
    def _start_diagnostics(self) -> None:
        """``/diagnostics`` every :data:`diagnostics.PERIOD` s of wall time (steady clock)."""
        self._pub_diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_timer(diagnostics.PERIOD, self._publish_diagnostics,
                          clock=RosClock(clock_type=ClockType.STEADY_TIME))

    def diagnostic_statuses(self) -> List[DiagnosticStatus]:
        """The node's statuses now: real-time factor, simulation, recorder (if recording)."""
        robot = self.robot.name
        out = [diagnostics.real_time_factor_status(
                   'biped_sim: real-time factor', robot, self._rtf,
                   float(self._p['real_time_factor']),
                   float(self._p['diagnostics.min_real_time_fraction'])),
               self._health.status(
                   'biped_sim: simulation', robot, self._now_ns * 1e-9,
                   self._first_tick is not None,
                   {'setpoint_messages': self._received,
                    'clock': 'sim' if self._sim_time else 'wall'})]
        if self._recorder is not None:
            out.append(self._recorder.health('biped_sim: recorder', robot))
        return out

    def _publish_diagnostics(self) -> None:
        if self._finished:
            return
        # Stamped with the node's clock: simulated time (the newest tick) or the wall clock.
        stamp = self._now_ns if self._sim_time else self.get_clock().now().nanoseconds
        self._pub_diagnostics.publish(diagnostics.diagnostic_array(
            stamp, self.diagnostic_statuses()))

    # -- shutdown --------------------------------------------------------------------
    def finish(self) -> None:
        """Stop the simulation process, then finish the bag (safe to call twice)."""
        if not self._finished:
            self._finished = True
            self._stop.set()
            self._thread.join(timeout=3.0)
            self._inbox.close()
            self._inbox.cancel_join_thread()
            self._process.join(timeout=3.0)
            if self._process.is_alive():
                self._process.kill()
                self._process.join(timeout=2.0)
            stats = self._stats
            self._log('info', f'{stats.get("ticks", 0)} ticks, {stats.get("steps", 0)} RK4 '
                      f'steps, {stats.get("stream_waits", 0)} waits for the stream, '
                      f'{stats.get("pacer_reanchors", 0)} times slower than real time, '
                      f'{self._received} setpoint messages, simulated time '
                      f'{self._now_ns * 1e-9:.3f} s')
        if self._recorder is not None:
            self._recorder.finish()

    def _log(self, severity: str, text: str) -> None:
        """Log through the node, or to stderr once the context is shut down."""
        if not self.context.ok():
            print(f'[{severity.upper()}] [biped_sim]: {text}', file=sys.stderr, flush=True)
        elif severity == 'error':               # rclpy: one severity per call site
            self.get_logger().error(text)
        elif severity == 'warning':
            self.get_logger().warning(text)
        else:
            self.get_logger().info(text)

    def destroy_node(self) -> None:
        """Finish, then destroy the node."""
        self.finish()
        super().destroy_node()


def main(args: Optional[List[str]] = None) -> int:
    """Run the simulator (``ros2 run biped_gait biped_sim``).

    Returns:
        0 after SIGINT/SIGTERM, 1 if the parameters, the robot or ``bag_dir`` are
        unusable or the bag cannot be finished.
    """
    sys.setswitchinterval(SWITCH_INTERVAL)
    rclpy.init(args=args)       # installs rclpy's SIGINT and SIGTERM handlers (shut down)
    try:
        node = BipedSim()
    except (BagError, BipedGaitError, ValueError, ParameterException) as err:
        print(f'biped_sim: cannot start: {err}', file=sys.stderr)
        rclpy.try_shutdown()
        return 1
    executor = make_executor()
    executor.add_node(node)
    code = 0
    try:
        spin_until_shutdown(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        try:
            node.finish()
        except BagError:
            code = 1
        node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
