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
it would share the GIL with the executor and the recorder's writer thread;
:class:`~biped_gait.ros.sim_process.SimulationProcess`). Setpoints are interpolated
at the simulator time with cubic Hermite splines from the streamed positions and
velocities (:class:`~biped_gait.sim.setpoint_sources.SetpointTrack`). The stream is
subscribed raw and its bytes are decoded with numpy in the child
(:class:`~biped_gait.ros.sim_process.StreamInbox`); the node's own messages are
pre-serialised (:class:`~biped_gait.ros.sim_publishers.SimPublishers`). On simulated
time the child hands its ticks over in batches of up to ``publish_batch`` ticks, held
at most 5 ms of wall time and always sent before the simulation waits for the stream
(:class:`~biped_gait.sim.sim_runtime.TickBatch`); the node still publishes every
tick's state and ``/clock``, in order, and sets its own ROS clock from that
``/clock`` (:class:`~biped_gait.ros.clock_source.DrivenClock`).

Stream loss: past the last streamed point the setpoint comes to rest with damping
(``hold_time_constant``); when no message came for ``stream_timeout`` [s] of wall
time while the simulation waits for one, the node
reports ``stream_lost`` and holds that posture (feedforward: the model's static
torques), and when messages return it reports ``stream_resumed`` and blends from
the hold into the stream over ``resume_blend`` [s].

Topics: ``joint_states`` every tick, ``~/tracking``, ``~/zmp``,
``~/ground_reaction/left|right``, ``~/base_pose`` at ``aux_rate``, ``~/events``,
``/clock``, ``~/real_time_factor``, ``/diagnostics`` (:mod:`biped_gait.ros.diagnostics`)
and ``/tf`` at ``tf_rate``: the table of :mod:`biped_gait.ros.sim_publishers`.

Recording (``record``, default true,
:class:`~biped_gait.ros.sim_recording.SimRecording`): a bag in
``bag_dir`` (a new sibling if it exists; an unusable directory ends the process
with exit code 1) and an embedded :class:`~biped_gait.ros.graph_recorder.GraphRecorder`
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
import sys
import threading
import time
import traceback
from typing import Any, Dict, List, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.clock import Clock as RosClock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from biped_gait.exceptions import BagError, BipedGaitError
from biped_gait.gait import report_payload
from biped_gait.model.robot import load_robot
from biped_gait.ros import diagnostics
from biped_gait.ros.diagnostics import BIPED_SIM_THRESHOLDS, SimulationHealth
from biped_gait.ros.executor import run_until_shutdown
from biped_gait.ros.param_specs import (BAG_DIR, check_parameters, CONTROL_RATE,
                                        declare_parameters, FRAME_ID, MAX_BAG_DURATION,
                                        MAX_BAG_SIZE, NodeParameter, ROBOT)
from biped_gait.ros.sim_process import (controller_gains, every_ticks, runtime_settings,
                                        SimulationProcess, StreamMessage)
from biped_gait.ros.sim_publishers import SimPublishers
from biped_gait.ros.sim_recording import SimRecording
from biped_gait.sim.engine import ENGINES as ENGINE_REGISTRY
from biped_gait.sim.runtime_messages import (Failure, FinalStats, GainsUpdate, LogRecord,
                                             ResetRequest, StartPermit)
from biped_gait.thread_names import name_os_threads

#: Simulated time starts at the latest this long [s] after the node (recorder not ready).
PERMIT_TIMEOUT = 30.0
#: GIL switch interval [s] (``main``): the publishing thread gets the GIL within 1 ms.
SWITCH_INTERVAL = 1e-3

_LATCHED = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
# A deep history: in lockstep the gait server sends its lead of ticks in one burst,
# and a setpoint lost to a shallow history would change the simulated walk.
_STREAM = QoSProfile(depth=200, history=HistoryPolicy.KEEP_LAST,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)

#: Values of the ``engine`` parameter (the engine registry's names).
ENGINES = tuple(ENGINE_REGISTRY)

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
    'control_rate': CONTROL_RATE,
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
    'tf_rate': NodeParameter(100, 'rate of /tf into the bag [Hz]; 0 = every control tick',
                             False, (0, 10000)),
    'aux_rate': NodeParameter(
        100, 'rate of ~/zmp, ~/ground_reaction/*, ~/base_pose and ~/tracking [Hz]; 0 = '
             'every control tick (joint_states: every tick)', False, (0, 10000)),
    'publish_batch': NodeParameter(
        4, 'use_sim_time true: ticks the simulation process hands to the node at once (at '
           'most 5 ms of wall time; fewer wake-ups per tick); every tick is still '
           'published, in order', False, (1, 1000)),
    'frame_id': FRAME_ID,
    'record': NodeParameter(True, 'record the whole graph into bag_dir'),
    'max_bag_duration': MAX_BAG_DURATION,
    'max_bag_size': MAX_BAG_SIZE,
    'bag_dir': BAG_DIR.with_default('bags/biped_sim'),
    'report_topic': NodeParameter('gait_server/report', 'gait report (transient local) to '
                                                        'store as bag metadata'),
    'robot': ROBOT,
    'engine': NodeParameter('paper', "dynamics engine: 'paper' (the Appendix model, A1-A3) "
                                     "or 'mujoco' (biped_gait.sim.mujoco_engine, same robot file "
                                     'and controller)', choices=ENGINES),
    **BIPED_SIM_THRESHOLDS,
}


class BipedSim(Node):
    """The ``biped_sim`` node (see the module docstring).

    The node wires parameters, subscriptions and services to library objects: the
    simulation process (:class:`SimulationProcess`), the publishers
    (:class:`SimPublishers`, a thread of the node publishes what the process sends)
    and the recording (:class:`SimRecording`).

    Raises:
        BagError: ``bag_dir`` cannot be created or written (with ``record``).
        ValueError: a controller gain is invalid.
        rclpy.exceptions.ParameterException: a parameter override of the wrong type or
            outside its range (the message names the parameter and the limit).
        BipedGaitError: the robot model cannot be loaded.
        RuntimeError: the simulation process did not start.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('biped_sim', **kwargs)
        self._declaring = True
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._p = p = declare_parameters(self, PARAMETERS)
        self._declaring = False
        self.robot = load_robot(p['robot'])
        self._sim_time = bool(self.get_parameter('use_sim_time').value)
        settings = runtime_settings(p, self._sim_time)   # validates the gains
        rate = p['control_rate']
        self._received = 0                           # setpoint messages
        self._stats: Dict[str, Any] = {}             # the simulation's final counts
        self._finished = False
        self._health = SimulationHealth()            # /diagnostics: from the events
        self.topics = SimPublishers(self, self.robot, p['frame_id'], self._sim_time,
                                    every_ticks(rate, p['tf_rate']),
                                    every_ticks(rate, p['aux_rate']), self._health)
        self._recording = self._start_recording() if p['record'] else None
        self._process = SimulationProcess(settings)
        self._stream_sub = self.create_subscription(
            JointTrajectory, 'joint_trajectory', self._on_trajectory, _STREAM, raw=True)
        self._permit_deadline = time.monotonic() + PERMIT_TIMEOUT
        self._permit_timer = self.create_timer(
            0.05, self._permit_start, clock=RosClock(clock_type=ClockType.STEADY_TIME))
        self.create_subscription(String, '/robot_description', self._on_description, _LATCHED)
        self.create_subscription(DiagnosticArray, p['report_topic'], self._on_report, _LATCHED)
        self.create_service(Trigger, '~/reset', self._on_reset)
        diagnostics.publish_periodically(self, self.diagnostic_statuses, self._stamp_ns)
        self._thread = threading.Thread(target=self._receive, name='biped_sim_publish',
                                        daemon=True)
        self._thread.start()
        name_os_threads()
        self._log_start()

    def _log_start(self) -> None:
        p = self._p
        clock = (f'on simulated time (/clock, real_time_factor {p["real_time_factor"]:g})'
                 if self._sim_time else 'on the wall clock (use_sim_time false)')
        self.get_logger().info(
            f'simulating at {p["control_rate"]:g} Hz (RK4 {p["integrator_step"] * 1e3:g} ms) '
            f'{clock} in process {self._process.pid}, waiting for joint_trajectory'
            + (f'; recording into {self._recording.path}' if self._recording else ''))

    # -- parameters -----------------------------------------------------------------
    def _on_set_parameters(self, parameters: List[Parameter]) -> SetParametersResult:
        """Check every change (launch overrides too); send gain changes to the sim."""
        result = check_parameters(PARAMETERS, parameters)
        if result.successful and not self._declaring:
            self._p.update({param.name: param.value for param in parameters})
            self._process.send(GainsUpdate(controller_gains(self._p)))
        return result

    # -- recording -------------------------------------------------------------------
    def _start_recording(self) -> SimRecording:
        """The bag and the embedded graph recorder (raises BagError)."""
        p = self._p
        # Log times on simulated time: the newest tick's (the node's own /clock).
        clock = (lambda: self.topics.now_ns) if self._sim_time else None
        recording = SimRecording(
            self, p['bag_dir'], float(p['max_bag_duration']), int(p['max_bag_size']),
            self.topics.own_topics, clock, int(p['diagnostics.dropped_warn']),
            int(p['diagnostics.dropped_error']))
        self.topics.recorder = recording.recorder
        return recording

    def _on_description(self, msg: String) -> None:
        if self._recording is not None:
            self._recording.attach('biped.urdf', msg.data.encode('utf-8'), 'application/xml')

    def _on_report(self, msg: DiagnosticArray) -> None:
        """Store the gait server's report (parameters and synthesis values) as metadata."""
        if self._recording is None:
            return
        try:
            report = report_payload.decode(kv for status in msg.status for kv in status.values)
        except ValueError as err:
            self.get_logger().warning(f'cannot read the gait report: {err}')
            return
        parameters = report.get('parameters')
        self._recording.add_report(
            dict(report_payload.encode(parameters if isinstance(parameters, dict) else {})),
            dict(report_payload.encode(report)))

    # -- stream ----------------------------------------------------------------------
    def _on_trajectory(self, data: bytes) -> None:
        """Forward a streamed message (raw CDR) to the simulation process, which decodes it."""
        self._received += 1
        self._process.send(StreamMessage(data, time.monotonic()))

    def _permit_start(self) -> None:
        """Let simulated time start once the recorder receives the stream (or at once)."""
        topic = self._stream_sub.topic_name
        late = time.monotonic() > self._permit_deadline
        if self._recording is None or self._recording.receives(topic) or late:
            if late and self._recording is not None:
                self.get_logger().warning(f'the recorder does not receive {topic} after '
                                          f'{PERMIT_TIMEOUT:g} s: starting anyway')
            self._process.send(StartPermit())
            self._permit_timer.cancel()
            name_os_threads()                       # the queue's feeder thread too

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        self._process.send(ResetRequest())
        self._health.reset()
        response.success = True
        response.message = 'restarting from the current setpoint at the next tick'
        return response

    # -- publishing ------------------------------------------------------------------
    def _receive(self) -> None:
        """Publish what the simulation process sends, until it ends (the publishing thread)."""
        failed = False
        while True:
            try:
                message = self._process.recv()
            except (EOFError, OSError):
                if not self._finished:
                    self._log('error', 'the simulation process ended')
                    self._health.failed('ended unexpectedly')
                return
            try:
                if self.topics.handle(message):
                    continue
                if isinstance(message, LogRecord):
                    self._log(message.severity, message.text)
                elif isinstance(message, FinalStats):
                    self._stats = message.stats
                    return
                elif isinstance(message, Failure):
                    self._log('error', f'simulation process failed:\n{message.text}')
                    self._health.failed(message.text.strip().splitlines()[-1])
                    return
            except Exception as err:  # noqa: B902 -- the publishing thread's boundary: it
                # must go on draining the pipe (else the simulation process blocks); a
                # publish fails e.g. once the context is shut down. Logged once.
                if self.context.ok() and not failed:
                    failed = True
                    print(f'biped_sim: publishing failed: {type(err).__name__}: {err}\n'
                          f'{traceback.format_exc()}', file=sys.stderr, flush=True)

    # -- /diagnostics -----------------------------------------------------------------
    def _stamp_ns(self) -> int:
        """Stamp of /diagnostics: the node's clock, simulated time (the newest tick) or wall."""
        return self.topics.now_ns if self._sim_time else self.get_clock().now().nanoseconds

    def diagnostic_statuses(self) -> List[DiagnosticStatus]:
        """The node's statuses now: real-time factor, simulation, recorder (if recording)."""
        if self._finished:
            return []
        robot, topics = self.robot.name, self.topics
        out = [diagnostics.real_time_factor_status(
                   'biped_sim: real-time factor', robot, topics.rtf,
                   float(self._p['real_time_factor']),
                   float(self._p['diagnostics.min_real_time_fraction'])),
               self._health.status(
                   'biped_sim: simulation', robot, topics.now_ns * 1e-9,
                   topics.first_tick is not None,
                   {'setpoint_messages': self._received,
                    'clock': 'sim' if self._sim_time else 'wall'})]
        if self._recording is not None:
            out.append(self._recording.health('biped_sim: recorder', robot))
        return out

    # -- shutdown --------------------------------------------------------------------
    def finish(self) -> None:
        """Stop the simulation process, then finish the bag (safe to call twice)."""
        if not self._finished:
            self._finished = True
            self._process.stop()
            self._thread.join(timeout=3.0)
            self._process.close()
            stats = self._stats
            self._log('info', f'{stats.get("ticks", 0)} ticks, {stats.get("steps", 0)} RK4 '
                      f'steps, {stats.get("stream_waits", 0)} waits for the stream, '
                      f'{stats.get("pacer_reanchors", 0)} times slower than real time, '
                      f'{self._received} setpoint messages, simulated time '
                      f'{self.topics.now_ns * 1e-9:.3f} s')
        if self._recording is not None:
            self._recording.finish()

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
    return run_until_shutdown(node)


if __name__ == '__main__':
    sys.exit(main())
