"""biped_sim: hybrid-dynamics simulation of the streamed gait, recorded to an MCAP bag.

The node follows the ``joint_trajectory`` stream of the gait server (every control
tick: the current setpoint plus look-ahead points, ``header.stamp`` = time of the
first point) with :class:`~biped_gait.simulator.HybridSimulator` and
:class:`~biped_gait.controller.TrackingController`: the Appendix's model (A1)-(A3)
with event-located touchdowns, impacts, double support and leg exchange, not a
replay of the plan.

Timing: the simulation runs in a child process (:class:`SimulationLoop`, own
interpreter and core: inside the node it would share the GIL with the executor and
the recorder's writer thread). It advances one control period (``control_rate``,
default 500 Hz; RK4 sub-steps of ``integrator_step``) per tick at absolute
``perf_counter`` deadlines (``../shared/rclpy-timing-facts.md``: a loop sleeping
to absolute deadlines holds the rate where ``create_timer`` skips ticks) and sends
each tick's state to the node, which publishes it. Simulator time t [s] is ROS time
``origin + t``, ``origin`` being the first setpoint's time; the simulation runs
``stream_delay`` behind the stream's setpoint times and waits for a late stream
(up to ``stream_timeout``) rather than running past the last streamed point. A late
tick is caught up (ticks run back to back); after a stall of more than
:data:`MAX_LAG` the time base is shifted instead (logged). Setpoints are
interpolated at the simulator time with cubic Hermite splines from the streamed
positions and velocities (:class:`~biped_gait.controller.SetpointTrack`). The
stream is subscribed raw and decoded with numpy (:class:`TrajectoryDecoder`); the
node's own messages are pre-serialised (:class:`MessageTemplate`).

Stream loss: past the last streamed point the setpoint comes to rest with damping
(``hold_time_constant``); when no message came for ``stream_timeout`` [s] the node
reports ``stream_lost`` and holds that posture (feedforward: the model's static
torques), and when messages return it reports ``stream_resumed`` and blends from
the hold into the stream over ``resume_blend`` [s].

Topics (frames: ROS axes, x forward, y left, z up; the paper's y is ROS z):

=================================  ==========================================  ==========
topic                              type                                        rate
=================================  ==========================================  ==========
``/joint_states``                  sensor_msgs/JointState: position, velocity,  every tick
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
                                   liftoff, slip, fall, stream lost/resumed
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

Services: ``~/reset`` (std_srvs/Trigger): restart the simulation from the current
setpoint, e.g. after a fall.
"""

import math
import multiprocessing
import os
import queue
import signal
import struct
import sys
import threading
import time
import traceback
from typing import Any, Dict, List, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, PoseStamped, WrenchStamped
import numpy as np
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from biped_gait.bag import BagWriter, encode_tf, TF_TYPE
from biped_gait.controller import (BlendedSetpoints, ControllerGains, SetpointTrack,
                                   TrackingController)
from biped_gait.exceptions import BagError, BipedGaitError, SimulationError
from biped_gait.joints import JOINT_NAMES
from biped_gait.robot import load_robot
from biped_gait.simulator import (EventKind, HybridSimulator, SimEvent, SimState,
                                  SimulatorConfig)
from biped_gait.urdf import HIP_HALF_WIDTH

#: Largest lag [s] behind the wall clock that is caught up (ticks back to back); beyond
#: it the time base shifts (a jump of the setpoints). The track keeps this much history.
MAX_LAG = 1.0
#: GIL switch interval [s] (``main``): the publishing thread gets the GIL within 1 ms.
SWITCH_INTERVAL = 1e-3
#: Diagnostic level of each event kind.
LEVELS = {EventKind.TOUCHDOWN: DiagnosticStatus.OK, EventKind.LIFTOFF: DiagnosticStatus.OK,
          EventKind.STREAM_RESUMED: DiagnosticStatus.OK, EventKind.SLIP: DiagnosticStatus.WARN,
          EventKind.STREAM_LOST: DiagnosticStatus.WARN, EventKind.FALL: DiagnosticStatus.ERROR}

_NS = 1_000_000_000
_LATCHED = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
_STREAM = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)

#: QoS recorded for the node's own topics (what their publishers offer).
_OFFERED = [{'history': 'keep_last', 'depth': 10, 'reliability': 'reliable',
             'durability': 'volatile'}]
_OFFERED_EVENTS = [{'history': 'keep_last', 'depth': 100, 'reliability': 'reliable',
                    'durability': 'volatile'}]

try:                                        # not in the wheels: /tf goes only to the bag
    from tf2_msgs.msg import TFMessage
except ImportError:                         # pragma: no cover - depends on the install
    TFMessage = None

#: name -> (default, description, dynamic at run time). Numbers accept ints and doubles.
PARAMETERS: Dict[str, Tuple[Any, str, bool]] = {
    'kp': (2500.0, 'PD position gain K_p [1/s^2] (omega_n^2 of the error dynamics)', True),
    'kd': (100.0, 'PD velocity gain K_d [1/s] (2 zeta omega_n)', True),
    'torque_limit': (200.0, 'per-joint torque limit [N m]', True),
    'integrator_step': (5e-4, 'RK4 step [s]', False),
    'control_rate': (500.0, 'control and publishing rate [Hz]', False),
    'stream_timeout': (0.2, 'no setpoint for this long [s] = stream lost: hold', False),
    'stream_delay': (0.02, 'the simulation runs this long [s] behind the setpoint times '
                           'of the stream: a margin for late messages', False),
    'start_delay': (1.0, 'wait after the first setpoint before simulating [s] (the '
                         'embedded recorder subscribes to the graph meanwhile)', False),
    'hold_time_constant': (0.05, 'damping time constant of the hold [s]', False),
    'resume_blend': (0.5, 'blend from the hold into a resumed stream [s]', False),
    'friction_coefficient': (0.8, 'tip-ground friction coefficient mu [-] (slip check)',
                             False),
    'fall_hip_height': (0.35, 'a hip below this height [m] is a fall', False),
    'fall_torso_tilt': (0.7, '|torso pitch| above this [rad] is a fall', False),
    'scrape_clearance': (0.01, 'a swing tip touching the ground while planned higher '
                               'than this [m] is a fall', False),
    'contact_tolerance': (1e-4, 'touchdown hover tolerance [m] once the plan has the '
                                'tip on the ground', False),
    'tf_rate': (100.0, 'rate of /tf into the bag [Hz]; 0 = every control tick', False),
    'aux_rate': (100.0, 'rate of ~/zmp, ~/ground_reaction/*, ~/base_pose and ~/tracking '
                        '[Hz]; 0 = every control tick (/joint_states: every tick)', False),
    'frame_id': ('odom', 'world frame of ~/zmp, ~/base_pose and /tf', False),
    'record': (True, 'record the whole graph into bag_dir', False),
    'bag_dir': ('bags/biped_sim', 'bag directory (a new sibling if it exists)', False),
    'report_topic': ('/gait_server/report', 'gait report (transient local) to store as '
                                            'bag metadata', False),
    'robot': ('paper', "robot model: 'paper', a name in config/robots/ or a YAML path",
              False),
    'engine': ('paper', "dynamics engine: 'paper' (the Appendix model, A1-A3) or 'mujoco' "
               '(biped_gait.mujoco_engine, same robot file and controller)', False),
}

#: Values of the ``engine`` parameter.
ENGINES = ('paper', 'mujoco')

_POSITIVE = ('integrator_step', 'control_rate', 'stream_timeout', 'hold_time_constant',
             'resume_blend', 'friction_coefficient', 'fall_torso_tilt', 'scrape_clearance',
             'torque_limit')
_NON_NEGATIVE = ('kp', 'kd', 'fall_hip_height', 'contact_tolerance', 'tf_rate', 'aux_rate',
                 'start_delay', 'stream_delay')


class MessageTemplate:
    """Serialised messages of one type and fixed layout, filled from numpy (hot path).

    The layout comes from rclpy's own serialiser: the message is serialised with
    distinct sentinel values in its ``count`` float64 fields (in field order), whose
    byte offsets are then looked up; :meth:`build` copies the bytes, writes the
    values and ``header.stamp`` (the first field). The constructor checks the result
    with ``deserialize_message``. About 3 us per message instead of ~35 us.

    Args:
        msg: a message whose first ``count`` float64 values (in serialisation order)
            are to be filled; its other fields are fixed.
        count: number of values.

    Raises:
        RuntimeError: the layout cannot be determined.
    """

    def __init__(self, msg: Any, count: int) -> None:
        self.msg_type = type(msg)
        self.type_name = _type_name(self.msg_type)
        sentinels = 1.0e9 + 0.123456789 + np.arange(count)
        data = serialize_message(self._filled(msg, sentinels))
        offsets = []
        for value in sentinels:
            key = struct.pack('<d', float(value))
            offset = data.find(key)
            if offset < 0 or data.find(key, offset + 1) >= 0 or (offset - 4) % 8:
                raise RuntimeError(f'cannot template {self.type_name}')
            offsets.append(offset)
        self.size = _exact_size(data, msg)
        width = 4 + 8 * -(-(len(data) - 4) // 8)
        self._buffer = np.zeros(width, dtype=np.uint8)
        self._buffer[:len(data)] = np.frombuffer(data, dtype=np.uint8)
        self._index = (np.array(offsets) - 4) // 8
        check = np.linspace(-3.0, 3.0, count)
        expected = self._filled(msg, check)
        _stamp(expected, 1_234 * _NS + 5)
        # Compare messages, not bytes: CDR padding bytes are not initialised by rclpy.
        if deserialize_message(self.build(1_234 * _NS + 5, check), self.msg_type) != expected:
            raise RuntimeError(f'template of {self.type_name} does not round-trip')

    @staticmethod
    def _filled(msg: Any, values: np.ndarray) -> Any:
        """A copy of ``msg`` with its float64 fields set from ``values`` in order."""
        out = deserialize_message(serialize_message(msg), type(msg))
        it = iter(values.tolist())
        _fill(out, it)
        return out

    def build(self, stamp_ns: int, values: np.ndarray) -> bytes:
        """Serialised message with ``values`` and ``header.stamp`` = ``stamp_ns``."""
        buffer = self._buffer.copy()
        buffer[4:].view('<f8')[self._index] = values
        struct.pack_into('<iI', buffer, 4, *divmod(int(stamp_ns), _NS))
        return buffer[:self.size].tobytes()


def _exact_size(data: bytes, msg: Any) -> int:
    """Length of ``data`` without trailing alignment padding after the last field.

    rclpy's serialiser can leave up to 4 bytes of padding after a message ending in an
    empty sequence; strict CDR readers (rosbags) reject those bytes, so they are cut
    while the shorter buffer still deserialises to the same message.
    """
    size = len(data)
    while size > 8:
        try:
            if deserialize_message(data[:size - 4], type(msg)) != deserialize_message(
                    data, type(msg)):
                break
        except Exception:  # a truncated buffer is rejected by the deserialiser
            break
        size -= 4
    return size


def _type_name(msg_type: Any) -> str:
    module = msg_type.__module__.split('.')
    return f'{module[0]}/{module[1]}/{msg_type.__name__}'


def _fill(msg: Any, values: Any) -> bool:
    """Set the float64 fields of ``msg`` (depth first, serialisation order) from ``values``."""
    for name, kind in msg.get_fields_and_field_types().items():
        value = getattr(msg, name)
        if kind == 'double':
            try:
                setattr(msg, name, next(values))
            except StopIteration:
                return False
        elif kind.startswith('sequence<double'):
            n = len(value)
            taken = []
            for _ in range(n):
                try:
                    taken.append(next(values))
                except StopIteration:
                    break
            setattr(msg, name, taken + list(value)[len(taken):])
            if len(taken) < n:
                return False
        elif hasattr(value, 'get_fields_and_field_types'):
            if not _fill(value, values):
                return False
    return True


class TrajectoryDecoder:
    """Decode serialised (CDR) ``trajectory_msgs/JointTrajectory`` messages into arrays.

    A raw subscription plus this decoder costs a few microseconds per message where
    rclpy's deserialisation of an 11-point message costs ~160 us (Python objects per
    point). The byte layout (offsets of every double and stamp) is derived by walking
    the CDR once and cached; a message is decoded from the cache when its length and
    every sequence length at the cached offsets agree, else the layout is derived
    again. ``test/test_biped_sim_node.py`` checks it against ``serialize_message``.
    """

    def __init__(self) -> None:
        self._layout: Optional[Dict[str, Any]] = None

    @staticmethod
    def _walk(data: bytes) -> Dict[str, Any]:
        """Derive the layout of one message (raises ValueError if malformed)."""
        u32 = struct.Struct('<I')
        offset = 4                                    # after the encapsulation header

        def align(off: int, size: int) -> int:
            return off + (-(off - 4)) % size

        def read_u32(off: int) -> Tuple[int, int]:
            off = align(off, 4)
            return u32.unpack_from(data, off)[0], off + 4

        def read_string(off: int) -> Tuple[str, int]:
            size, off = read_u32(off)
            return data[off:off + size - 1].decode('utf-8'), off + size

        offset += 8                                   # header.stamp (sec, nanosec)
        _, offset = read_string(offset)               # header.frame_id
        count, offset = read_u32(offset)
        names = []
        for _ in range(count):
            name, offset = read_string(offset)
            names.append(name)
        points, offset = read_u32(offset)
        fields = [[] for _ in range(4)]              # double indices per field
        lengths = []                                  # (byte offset, length) of sequences
        times = []
        for _ in range(points):
            for field in fields:
                n, offset = read_u32(offset)
                lengths.append((offset - 4, n))
                if n:                                 # no padding before an empty sequence
                    offset = align(offset, 8)
                field.append((offset - 4) // 8 + np.arange(n))
                offset += 8 * n
            offset = align(offset, 4)
            times.append(offset)
            offset += 8
        if offset > len(data):
            raise ValueError('truncated JointTrajectory')
        full = [points > 0 and all(len(index) == len(names) for index in field)
                for field in fields]
        return {'size': len(data), 'names': tuple(names),
                'fields': [np.stack(field) if ok else None for field, ok in zip(fields, full)],
                'lengths': np.array([o // 4 for o, _ in lengths], dtype=np.intp),
                'counts': np.array([n for _, n in lengths], dtype=np.uint32),
                'times': np.array(times, dtype=np.intp) // 4}

    def decode(self, data: bytes) -> Tuple[int, Tuple[str, ...], np.ndarray, List[np.ndarray]]:
        """(header stamp [ns], joint names, point times [ns] (N,), [pos, vel, acc, eff]).

        Each array is (N, joints), or None for a field some point leaves empty.

        Raises:
            ValueError: a malformed message.
        """
        layout = self._layout
        words = np.frombuffer(data, dtype='<u4', count=len(data) // 4)
        if (layout is None or layout['size'] != len(data)
                or (words[layout['lengths']] != layout['counts']).any()):
            try:
                layout = self._layout = self._walk(data)
            except (struct.error, UnicodeDecodeError, IndexError) as err:
                raise ValueError(f'malformed JointTrajectory: {err}') from err
        doubles = np.frombuffer(data, dtype='<f8', count=(len(data) - 4) // 8, offset=4)
        stamp = int(words[1]) * _NS + int(words[2])
        t = layout['times']
        times = stamp + words[t].astype(np.int64) * _NS + words[t + 1]
        arrays = [None if index is None else doubles[index] for index in layout['fields']]
        return stamp, layout['names'], times, arrays


def _quaternion_y(angle: float) -> Tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``angle`` [rad] about +y."""
    return 0.0, math.sin(0.5 * angle), 0.0, math.cos(0.5 * angle)


def _stamp(msg: Any, ns: int) -> None:
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(ns), _NS)


class SimulationLoop:
    """The simulation side of biped_sim, run in its own process (numpy, no rclpy).

    Receives streamed points, gain changes and requests over ``conn`` and sends back,
    every control tick, the simulated state to publish. Running it in a child process
    gives it its own interpreter (and core): inside the node process it would share
    the GIL with the executor and the recorder's writer thread, which measurably
    slows it down (``biped_sim`` with recording used ~50 % of a core in the
    simulation thread, ~2.5x its stand-alone cost).

    Messages in (a ``multiprocessing.Queue``, so that the node never blocks on a send):
    ``('points', times_ns, pos, vel, acc, eff, received_monotonic)``, ``('gains', kp,
    kd, torque_limit)``, ``('reset',)``; ``stop`` (an ``Event``) ends the loop.
    Messages out: ``('ready',)``, ``('tick', tick, stamp_ns, time, joints (18,), state
    or None, setpoint or None, events)``, ``('log', severity, text)``, ``('stats',
    dict)`` (the last), ``('fatal', traceback)``.

    Args:
        settings: the node's parameter values (name -> value).
        inbox: queue of messages from the node.
        conn: the worker's sending end of a ``multiprocessing.Pipe``.
        stop: set by the node to end the loop.
    """

    def __init__(self, settings: Dict[str, Any], inbox: Any, conn: Any, stop: Any) -> None:
        p = settings
        self.p = p
        self.inbox = inbox
        self.conn = conn
        self.stop_event = stop
        robot = load_robot(p['robot'])
        self.controller = TrackingController(robot, _gains(p))
        config = SimulatorConfig(
            integrator_step=float(p['integrator_step']),
            friction_coefficient=float(p['friction_coefficient']),
            fall_hip_height=float(p['fall_hip_height']),
            fall_torso_tilt=float(p['fall_torso_tilt']),
            scrape_clearance=float(p['scrape_clearance']),
            contact_tolerance=float(p['contact_tolerance']))
        if p['engine'] == 'mujoco':
            from biped_gait.mujoco_engine import MujocoSimulator
            self.sim = MujocoSimulator(robot, self.controller, config)
        else:
            self.sim = HybridSimulator(robot, self.controller, config)
        self.rate = float(p['control_rate'])
        self.period = 1.0 / self.rate
        self.period_ns = int(round(_NS / self.rate))
        self.snapshot_every = min(_every(self.rate, p['tf_rate']),
                                  _every(self.rate, p['aux_rate']))
        self.timeout = float(p['stream_timeout'])
        self.track = self._new_track()
        self.source: Any = self.track
        self.hold: Optional[SetpointTrack] = None
        self.lost = False
        self.origin_ns: Optional[int] = None           # ROS time of simulator time 0
        self.last_rx: Optional[float] = None           # monotonic time of the last points
        self.pending: List[tuple] = []
        self.stop = False
        self.reset_requested = False
        self.stats = {'ticks': 0, 'stream_waits': 0, 'time_base_shifts': 0, 'messages': 0}

    def _new_track(self) -> SetpointTrack:
        return SetpointTrack(hold_time_constant=float(self.p['hold_time_constant']))

    def _log(self, severity: str, text: str) -> None:
        self.conn.send(('log', severity, text))

    def _poll(self, timeout: float = 0.0) -> None:
        """Take every message from the node (waiting up to ``timeout`` [s] for one)."""
        if self.stop_event.is_set():
            self.stop = True
        try:
            message = self.inbox.get(timeout=timeout) if timeout > 0 else \
                self.inbox.get_nowait()
        except queue.Empty:
            return
        while True:
            kind = message[0]
            if kind == 'points':
                self.pending.append(message[1:6])
                self.last_rx = message[6]
                self.stats['messages'] += 1
            elif kind == 'gains':
                self.controller.gains = ControllerGains(*message[1:])
            elif kind == 'reset':
                self.reset_requested = True
            try:
                message = self.inbox.get_nowait()
            except queue.Empty:
                return

    def _merge(self) -> bool:
        """Add the pending points to the track (simulator seconds); True if there were any."""
        pending, self.pending = self.pending, []
        for times, pos, vel, acc, eff in pending:
            if self.origin_ns is None:
                self.origin_ns = int(times[0])
            try:
                self.track.update((times - self.origin_ns) * 1e-9, pos, vel, acc, eff,
                                  history=MAX_LAG + 0.1)
            except ValueError as err:
                self._log('warning', f'joint_trajectory ignored: {err}')
        return bool(pending)

    def run(self) -> None:
        """Wait for the stream, then simulate tick after tick until told to stop."""
        m0 = self._wait_for_stream()
        if m0 is None:
            return
        tick = int(round(self.sim.time / self.period))
        while not self.stop:
            tick += 1
            deadline = m0 + tick * self.period
            remaining = deadline - time.perf_counter()
            if remaining > 0:
                self._poll(remaining)
                remaining = deadline - time.perf_counter()
                if remaining > 0:
                    time.sleep(remaining)
            elif -remaining > MAX_LAG:
                shift = int(-remaining / self.period) + 1
                m0 += shift * self.period
                self.origin_ns += shift * self.period_ns
                self.track.shift(-shift * self.period)
                self.stats['time_base_shifts'] += 1
                self._log('warning', f'{-remaining * 1e3:.0f} ms behind the wall clock: '
                          f'time base shifted by {shift} ticks')
            self._poll()
            events = self._update_stream()
            while (not self.lost and not self.stop and not self.sim.fallen
                   and self.track.end_time < self.sim.time + self.period):
                # The stream is late: wait for it (up to stream_timeout), then catch up.
                self.stats['stream_waits'] += 1
                self._poll(0.0005)
                events += self._update_stream()
            if self.reset_requested:
                self.reset_requested = False
                self.sim.reset_from_setpoint(self.source(self.sim.time), self.sim.time,
                                             self.sim.stance_x)
                self._log('info', f'reset at t={self.sim.time:.3f} s')
            try:
                events += self.sim.advance(self.source, self.period)
            except SimulationError as err:
                events.append(SimEvent(EventKind.FALL, self.sim.time, str(err)))
                self.sim.fallen = True
            self.stats['ticks'] = tick
            self._send_tick(tick, events)

    def _send_tick(self, tick: int, events: List[SimEvent]) -> None:
        stamp = self.origin_ns + int(round(self.sim.time * _NS))
        state = setpoint = None
        if tick % self.snapshot_every == 0:
            state = self.sim.snapshot()
            sp = self.source(state.time)
            setpoint = (np.asarray(sp.positions), np.asarray(sp.velocities))
        self.conn.send(('tick', tick, stamp, self.sim.time,
                        np.concatenate(self.sim.joint_state()), state, setpoint, events))

    def _wait_for_stream(self) -> Optional[float]:
        """Block until setpoints arrive (then ``start_delay``); return perf_counter of t = 0.

        The simulation starts at the newest setpoint. The delay lets the embedded
        recorder subscribe to the graph first: its first discovery (schemas, QoS,
        latched messages) stalls the node's executor for a few hundred ms.
        """
        first = None
        delay = float(self.p['start_delay'])
        while not self.stop:
            self._poll(0.01)
            newest = self.pending[-1][0][0] if self.pending else None
            if self._merge():
                first = first if first is not None else time.monotonic()
            if (newest is not None and time.monotonic() - first >= delay
                    and time.monotonic() - self.last_rx < 0.05):
                start = (newest - self.origin_ns) * 1e-9
                self.sim.reset_from_setpoint(self.track(start), time=start)
                self._log('info', f'simulating from the setpoint of t={start:.3f} s: '
                          f'{self.sim.mode.name.lower()} support, '
                          f'{self.sim.stance.name.lower()} stance')
                return (time.perf_counter() - (time.time_ns() - self.origin_ns) * 1e-9
                        + float(self.p['stream_delay']))
        return None

    def _update_stream(self) -> List[SimEvent]:
        """Merge new setpoints; detect stream loss and resumption."""
        events: List[SimEvent] = []
        t = self.sim.time
        if self.pending:
            if self.lost:
                self.lost = False
                self.track = self._new_track()
                self._merge()
                blend = float(self.p['resume_blend'])
                self.source = BlendedSetpoints(self.hold, self.track, t, blend)
                events.append(SimEvent(EventKind.STREAM_RESUMED, t,
                                       f'setpoints resumed: blending into them over {blend} s',
                                       values={'blend': blend}))
            else:
                self._merge()
        elif (not self.lost and time.monotonic() - self.last_rx > self.timeout
              and self.track.end_time < t + self.period):
            self.lost = True
            self.hold = self.track
            self.source = self.hold
            age = time.monotonic() - self.last_rx
            events.append(SimEvent(EventKind.STREAM_LOST, t,
                                   f'no setpoint for {age:.3f} s: holding the posture',
                                   values={'age': age, 'timeout': self.timeout}))
        if isinstance(self.source, BlendedSetpoints) and t >= self.source.end:
            self.source = self.track
        return events


def _worker(settings: Dict[str, Any], inbox: Any, conn: Any, stop: Any) -> None:
    """Entry point of the simulation process (``multiprocessing``, spawn start method)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)     # the node coordinates the shutdown
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    parent = os.getppid()
    threading.Thread(target=_orphan_watch, args=(parent,), daemon=True).start()
    try:
        loop = SimulationLoop(settings, inbox, conn, stop)
        conn.send(('ready',))
        loop.run()
        conn.send(('stats', dict(loop.stats, steps=loop.sim.steps)))
    except (EOFError, BrokenPipeError, OSError):
        pass                                         # the node is gone
    except Exception:                                # noqa: B902 -- report, then end
        try:
            conn.send(('fatal', traceback.format_exc()))
        except (BrokenPipeError, OSError):
            pass


def _orphan_watch(parent: int) -> None:
    """End the simulation process when the node's process is gone (e.g. SIGKILL-ed)."""
    while os.getppid() == parent:
        time.sleep(0.5)
    os._exit(0)


def _every(rate: float, value: float) -> int:
    """Ticks between publications at ``value`` [Hz] for a control ``rate`` (0: every tick)."""
    return 1 if value <= 0 else max(int(round(rate / float(value))), 1)


def _gains(p: Dict[str, Any]) -> ControllerGains:
    return ControllerGains(kp=float(p['kp']), kd=float(p['kd']),
                           torque_limit=float(p['torque_limit']))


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
        for name, (default, text, dynamic) in PARAMETERS.items():
            numeric = isinstance(default, float)
            self.declare_parameter(name, default, ParameterDescriptor(
                description=text + ('' if dynamic else ' (read-only: set at launch)'),
                read_only=not dynamic, dynamic_typing=numeric))
        self._declaring = False
        p = {name: self.get_parameter(name).value for name in PARAMETERS}
        self._p = p
        self.robot = load_robot(p['robot'])
        _gains(p)                                    # validates the gains
        self._rate = float(p['control_rate'])
        self._frame = str(p['frame_id'])
        self._tf_every = _every(self._rate, p['tf_rate'])
        self._aux_every = _every(self._rate, p['aux_rate'])
        self._names: Optional[Tuple[str, ...]] = None
        self._index: Optional[List[int]] = None
        self._received = 0
        self._stats: Dict[str, Any] = {}
        self._recorder = None
        self._writer: Optional[BagWriter] = None
        self._attached: set = set()
        self._reports = 0

        self._pubs = {
            '/joint_states': self.create_publisher(JointState, '/joint_states', 10),
            'tracking': self.create_publisher(JointState, '~/tracking', 10),
            'zmp': self.create_publisher(PointStamped, '~/zmp', 10),
            'ground_reaction/left': self.create_publisher(
                WrenchStamped, '~/ground_reaction/left', 10),
            'ground_reaction/right': self.create_publisher(
                WrenchStamped, '~/ground_reaction/right', 10),
            'base_pose': self.create_publisher(PoseStamped, '~/base_pose', 10),
            'events': self.create_publisher(DiagnosticArray, '~/events', 100),
        }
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
        self._process = context.Process(target=_worker,
                                        args=(dict(p), self._inbox, child, self._stop),
                                        name='biped_sim_dynamics', daemon=True)
        self._process.start()
        child.close()
        if not self._conn.poll(30.0):
            self._process.kill()
            raise RuntimeError('the simulation process did not start within 30 s')
        ready = self._conn.recv()
        if ready[0] != 'ready':
            raise RuntimeError(f'the simulation process failed:\n{ready[-1]}')

        self._decoder = TrajectoryDecoder()
        self.create_subscription(JointTrajectory, 'joint_trajectory', self._on_trajectory,
                                 _STREAM, raw=True)
        self.create_subscription(String, '/robot_description', self._on_description, _LATCHED)
        self.create_subscription(DiagnosticArray, str(p['report_topic']), self._on_report,
                                 _LATCHED)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self._finished = False
        self._thread = threading.Thread(target=self._receive, name='biped_sim_publish',
                                        daemon=True)
        self._thread.start()
        self.get_logger().info(
            f'simulating at {self._rate:g} Hz (RK4 {float(p["integrator_step"]) * 1e3:g} ms) '
            f'in process {self._process.pid}, waiting for joint_trajectory'
            + (f'; recording into {self._writer.path}' if self._writer else ''))

    # -- parameters -----------------------------------------------------------------
    def _on_set_parameters(self, parameters: List[Parameter]) -> SetParametersResult:
        """Validate every change (launch overrides too); send gain changes to the sim."""
        changes = {}
        for param in parameters:
            if param.name not in PARAMETERS:
                return SetParametersResult(successful=False,
                                           reason=f'{param.name}: unknown parameter')
            default = PARAMETERS[param.name][0]
            value = param.value
            if isinstance(default, float):
                if isinstance(value, bool) or not isinstance(value, (int, float)) \
                        or not math.isfinite(value):
                    return SetParametersResult(
                        successful=False, reason=f'{param.name}: {value!r} is not a finite number')
                if param.name in _POSITIVE and not value > 0:
                    return SetParametersResult(successful=False,
                                               reason=f'{param.name}: {value} must be > 0')
                if param.name in _NON_NEGATIVE and value < 0:
                    return SetParametersResult(successful=False,
                                               reason=f'{param.name}: {value} must be >= 0')
            elif type(value) is not type(default):
                return SetParametersResult(
                    successful=False,
                    reason=f'{param.name}: {value!r} is not a {type(default).__name__}')
            elif param.name == 'engine' and value not in ENGINES:
                return SetParametersResult(
                    successful=False,
                    reason=f'engine: {value!r} is not one of {", ".join(ENGINES)}')
            changes[param.name] = value
        if self._declaring:
            return SetParametersResult(successful=True)
        self._p.update(changes)
        gains = _gains(self._p)
        self._send(('gains', gains.kp, gains.kd, gains.torque_limit))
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
        from biped_gait.ros.recorder import GraphRecorder
        self._writer = BagWriter(bag_dir)
        self._writer.start()
        # Own topics are written directly (write_direct): the bag gets exactly what was
        # published, without a DDS round trip into this process's executor.
        own = ['/tf'] + [pub.topic_name for pub in self._pubs.values()]
        self._recorder = GraphRecorder(self, self._writer, exclude=own,
                                       stats_topic='~/recorder_stats')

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
        """Forward the streamed points (ROS times [ns]) to the simulation (raw message)."""
        try:
            _, names, times, (pos, vel, acc, eff) = self._decoder.decode(data)
        except ValueError as err:
            self.get_logger().warning(f'joint_trajectory ignored: {err}',
                                      throttle_duration_sec=5.0)
            return
        if names != self._names:
            missing = [j for j in JOINT_NAMES if j not in names]
            if missing:
                self.get_logger().warning(f'joint_trajectory lacks {missing}: ignored',
                                          throttle_duration_sec=5.0)
                return
            self._names, self._index = names, [names.index(j) for j in JOINT_NAMES]
        if pos is None or vel is None or not len(times):
            self.get_logger().warning('joint_trajectory points need positions and velocities '
                                      'for every joint: ignored', throttle_duration_sec=5.0)
            return
        index = self._index
        pos, vel = pos[:, index], vel[:, index]
        acc = np.zeros_like(pos) if acc is None else acc[:, index]
        eff = None if eff is None else eff[:, index]
        self._received += 1
        self._send(('points', times, pos, vel, acc, eff, time.monotonic()))

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        self._send(('reset',))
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
                return
            kind = message[0]
            try:
                if kind == 'tick':
                    self._publish(*message[1:])
                elif kind == 'log':
                    self._log(message[1], message[2])
                elif kind == 'stats':
                    self._stats = message[1]
                    return
                elif kind == 'fatal':
                    self._log('error', f'simulation process failed:\n{message[1]}')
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
        out = {'/joint_states': js, 'tracking': tracking, 'zmp': MessageTemplate(zmp, 3),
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
                                            time.time_ns(), _OFFERED)
            except BagError:
                pass                                 # finished: shutting down

    def _publish(self, tick: int, stamp: int, t: float, joints: np.ndarray,
                 state: Optional[SimState], setpoint: Optional[Tuple[np.ndarray, np.ndarray]],
                 events: List[SimEvent]) -> None:
        """Publish one tick: ``stamp`` [ns] is the ROS time of simulator time ``t`` [s]."""
        self._emit('/joint_states', stamp, joints)
        if events:
            msg = self._events_message(events, stamp, t)
            self._pubs['events'].publish(msg)
            if self._recorder is not None:
                try:
                    self._recorder.write_direct(self._pubs['events'].topic_name,
                                                'diagnostic_msgs/msg/DiagnosticArray',
                                                serialize_message(msg), time.time_ns(),
                                                _OFFERED_EVENTS)
                except BagError:
                    pass
            for event in events:
                self._log_event(event)
        if state is not None:
            if tick % self._tf_every == 0:
                self._publish_tf(state, stamp)
            if tick % self._aux_every == 0:
                self._publish_aux(state, setpoint, stamp)

    def _publish_aux(self, state: SimState, setpoint: Tuple[np.ndarray, np.ndarray],
                     stamp: int) -> None:
        """~/tracking, ~/zmp, ~/ground_reaction/*, ~/base_pose."""
        self._emit('tracking', stamp, np.concatenate([setpoint[0] - state.positions,
                                                      setpoint[1] - state.velocities]))
        left_n, right_n = state.left_force[1], state.right_force[1]
        if math.isfinite(state.cop) and left_n + right_n > 0:
            lateral = HIP_HALF_WIDTH * (left_n - right_n) / (left_n + right_n)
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
        q = state.positions
        thigh, shank = float(self.robot.length[1]), float(self.robot.length[0])
        out = [(stamp, self._frame, 'base_link', (float(state.hip[0]), 0.0, float(state.hip[1])),
                _quaternion_y(float(state.theta[2])))]
        for side, offset, y in (('left', 0, HIP_HALF_WIDTH), ('right', 3, -HIP_HALF_WIDTH)):
            out += [(stamp, 'base_link', f'{side}_thigh', (0.0, y, 0.0),
                     _quaternion_y(float(q[offset]))),
                    (stamp, f'{side}_thigh', f'{side}_shank', (0.0, 0.0, -thigh),
                     _quaternion_y(float(q[offset + 1]))),
                    (stamp, f'{side}_shank', f'{side}_foot', (0.0, 0.0, -shank),
                     _quaternion_y(float(q[offset + 2])))]
        return out

    def _publish_tf(self, state: SimState, stamp: int) -> None:
        transforms = self.transforms(state, stamp)
        if self._recorder is not None:
            try:
                self._recorder.write_direct('/tf', TF_TYPE, encode_tf(transforms),
                                            time.time_ns())
            except BagError:
                pass                                 # finished: shutting down
        if self._pub_tf is not None:                 # pragma: no cover - needs tf2_msgs
            from geometry_msgs.msg import TransformStamped
            msg = TFMessage()
            for ns, parent, child, xyz, quat in transforms:
                t = TransformStamped()
                _stamp(t, ns)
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
        _stamp(msg, now)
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
                      f'steps, {stats.get("stream_waits", 0)} waits for a late stream, '
                      f'{stats.get("time_base_shifts", 0)} time base shifts, '
                      f'{self._received} setpoint messages')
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
    from biped_gait.ros.recorder import make_executor, spin_until_shutdown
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
