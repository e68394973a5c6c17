"""The gait_server node as a real process, over real DDS.

The server runs as ``python -m biped_gait.ros.gait_server --ros-args --params-file
config/gait.yaml`` with its own ``ROS_DOMAIN_ID`` (40 + pid % 50) and
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``; the client is a node of this process
on an EventsExecutor (own context, same domain). Every wait is bounded and every
process started here is ended (SIGINT, then SIGKILL).
"""

import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any, Callable, Dict, List, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from helpers.spinning import BackgroundSpin
from hypothesis import given, HealthCheck, settings, strategies as st
import numpy as np
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters, SetParametersAtomically
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from biped_gait.exceptions import BipedGaitError
from biped_gait.parameters import AUTO, default_parameters, GaitParameters, PARAMETER_SPECS
from biped_gait.robot import load_robot
from biped_gait.ros.conversions import read_stamp
from biped_gait.synthesis import synthesize

pytestmark = [pytest.mark.ros, pytest.mark.slow]

REPO = Path(__file__).resolve().parent.parent
DOMAIN = 40 + os.getpid() % 50
RATE = 500                       # the default control_rate
HORIZON = 10                     # the default horizon
SERVER = 'gait_server'
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _env(domain: int) -> Dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONPATH=os.pathsep.join([str(REPO), env.get('PYTHONPATH', '')]))
    return env


def _start_server(domain: int, *ros_args: str) -> subprocess.Popen:
    args = [sys.executable, '-m', 'biped_gait.ros.gait_server', '--ros-args',
            '--params-file', 'config/gait.yaml', *ros_args]
    # stderr to a file: a pipe read only at the end could fill and block the server.
    errors = tempfile.TemporaryFile(mode='w+')
    process = subprocess.Popen(args, cwd=REPO, env=_env(domain), stdout=subprocess.DEVNULL,
                               stderr=errors, text=True, start_new_session=True)
    process.errors = errors
    return process


def _end(process: subprocess.Popen, timeout: float = 10.0) -> Tuple[Optional[int], str]:
    """SIGINT, wait, then SIGKILL: the return code (None if killed) and stderr."""
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
    try:
        code: Optional[int] = process.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait(timeout=5.0)
        code = None
    process.errors.seek(0)
    err = process.errors.read()
    process.errors.close()
    return code, err


def _value(value: Any) -> ParameterValue:
    """A ParameterValue of the Python ``value`` (double, integer, string, bool)."""
    if isinstance(value, bool):
        return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
    if isinstance(value, int):
        return ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
    if isinstance(value, float):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=str(value))


def _params(values: Dict[str, Any]) -> List[ParameterMsg]:
    return [ParameterMsg(name=name, value=_value(value)) for name, value in values.items()]


class Client:
    """The test's node: records the stream (raw) and latched topics, calls services."""

    def __init__(self, domain: int, name: str = 'gait_server_test_client') -> None:
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = Node(name, context=self.context)
        self.lock = threading.Lock()
        self.stream: List[Tuple[int, bytes]] = []
        self.latched: Dict[str, List[Any]] = {'gait': [], 'report': [], 'description': [],
                                              'stats': [], 'zmp': [], 'com': [],
                                              'markers': []}
        node = self.node
        node.create_subscription(JointTrajectory, '/joint_trajectory', self._on_stream,
                                 QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE),
                                 raw=True)
        for key, kind, topic, qos in (
                ('gait', JointTrajectory, f'/{SERVER}/gait', LATCHED),
                ('report', DiagnosticArray, f'/{SERVER}/report', LATCHED),
                ('description', String, '/robot_description', LATCHED),
                ('stats', DiagnosticArray, f'/{SERVER}/stream_stats', 10),
                ('zmp', PointStamped, f'/{SERVER}/zmp', 100),
                ('com', PointStamped, f'/{SERVER}/com', 100),
                ('markers', MarkerArray, f'/{SERVER}/markers', 10)):
            node.create_subscription(kind, topic, self._append(key), qos)
        self.clients = {
            'synthesize': node.create_client(SetParametersAtomically, f'/{SERVER}/synthesize'),
            'validate': node.create_client(SetParametersAtomically, f'/{SERVER}/validate'),
            'set': node.create_client(SetParameters, f'/{SERVER}/set_parameters'),
            'set_atomically': node.create_client(SetParametersAtomically,
                                                 f'/{SERVER}/set_parameters_atomically'),
            'get': node.create_client(GetParameters, f'/{SERVER}/get_parameters'),
            'start': node.create_client(Trigger, f'/{SERVER}/start'),
            'stop': node.create_client(Trigger, f'/{SERVER}/stop'),
        }
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(node)
        self._spinner = BackgroundSpin(self.executor, self.context)

    def _on_stream(self, data: bytes) -> None:
        with self.lock:
            self.stream.append((time.time_ns(), data))

    def _append(self, key: str) -> Callable[[Any], None]:
        def callback(msg: Any) -> None:
            with self.lock:
                self.latched[key].append(msg)
        return callback

    def wait_for(self, predicate: Callable[[], bool], timeout: float, what: str) -> None:
        """Poll ``predicate`` until true, or fail after ``timeout`` [s]."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return
            time.sleep(0.02)
        raise AssertionError(f'timed out after {timeout} s waiting for {what}')

    def call(self, service: str, request: Any, timeout: float = 10.0) -> Any:
        """Call a service and wait (bounded) for the response."""
        client = self.clients[service]
        assert client.wait_for_service(timeout_sec=timeout), f'{service} not available'
        done = threading.Event()
        future = client.call_async(request)
        future.add_done_callback(lambda _: done.set())
        assert done.wait(timeout), f'{service}: no response within {timeout} s'
        return future.result()

    def synthesize(self, values: Dict[str, Any], service: str = 'synthesize') -> Any:
        """Call ``service`` (SetParametersAtomically): the SetParametersResult."""
        return self.call(service, SetParametersAtomically.Request(
            parameters=_params(values))).result

    def get(self, names: List[str]) -> List[Any]:
        """Parameter values through /gait_server/get_parameters (``ros2 param get``)."""
        response = self.call('get', GetParameters.Request(names=names))
        return [rclpy.parameter.parameter_value_to_python(v) for v in response.values]

    def mark(self) -> int:
        """Number of stream messages received so far."""
        with self.lock:
            return len(self.stream)

    def stream_since(self, mark: int) -> List[Tuple[int, bytes]]:
        """(receive time [ns], serialized message) received after ``mark``."""
        with self.lock:
            return list(self.stream[mark:])

    def stats(self) -> Dict[str, str]:
        """The last ~/stream_stats as key -> value."""
        with self.lock:
            msg = self.latched['stats'][-1]
        return {kv.key: kv.value for kv in msg.status[0].values}

    def close(self) -> None:
        """Stop spinning, destroy the node, shut the context down."""
        self._spinner.stop()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture(scope='module')
def server():
    """The gait server process (default parameters from config/gait.yaml, 500 Hz)."""
    process = _start_server(DOMAIN)
    yield process
    code, err = _end(process)
    assert code == 0, f'server did not exit cleanly on SIGINT ({code}): {err[-2000:]}'


@pytest.fixture(scope='module')
def client(server):
    """The test client, once the server streams and its statistics arrived."""
    c = Client(DOMAIN)
    try:
        c.wait_for(lambda: len(c.stream) > 50 and c.latched['stats'], 30.0,
                   'the stream and ~/stream_stats')
        yield c
    finally:
        c.close()


@pytest.fixture(scope='module')
def t0(client) -> int:
    """Setpoint time of tick 0 [ns], from ~/stream_stats."""
    return int(client.stats()['start_stamp_ns'])


@pytest.fixture(scope='module')
def default_gait():
    """The core's gait for config/gait.yaml and the paper's robot."""
    return synthesize(default_parameters(), load_robot('paper')).gait


def ticks_of(stream: List[Tuple[int, bytes]], t0: int) -> np.ndarray:
    """Tick index of every message from its header stamp (checked to be a whole tick)."""
    stamps = np.array([read_stamp(data) for _, data in stream], dtype=np.int64)
    exact = (stamps - t0) * RATE / 1e9
    ticks = np.round(exact).astype(np.int64)
    assert np.abs(exact - ticks).max() < 1e-3, 'a stamp is not t0 + k / rate'
    return ticks


def assert_continuous(stream: List[Tuple[int, bytes]], t0: int, seconds: float,
                      client: Optional['Client'] = None) -> np.ndarray:
    """Every tick of the window (at least ``seconds`` long) arrived, once, in order."""
    ticks = ticks_of(stream, t0)
    server = client.stats() if client else {}
    assert len(ticks) and ticks[-1] - ticks[0] >= seconds * RATE * 0.9, \
        f'{len(ticks)} messages for a {seconds} s window'
    gaps = [(int(ticks[i]), int(ticks[i + 1])) for i in np.flatnonzero(np.diff(ticks) != 1)]
    assert not gaps, f'missing or repeated ticks (before, after): {gaps[:10]}; server: ' \
        f'late {server.get("late_ticks")}, max lateness {server.get("max_lateness_s")} s'
    return ticks


def now_tick(t0: int) -> int:
    """The tick whose setpoint time is now."""
    return int((time.time_ns() - t0) * RATE // 10 ** 9)


def last_tick(client: 'Client', t0: int) -> int:
    """The tick of the last message received (-1 before any)."""
    stream = client.stream_since(client.mark() - 1)
    return int(ticks_of(stream, t0)[-1]) if stream else -1


def stream_until(client: 'Client', t0: int, mark: int, tick: int,
                 timeout: float = 10.0) -> List[Tuple[int, bytes]]:
    """The stream since ``mark``, once tick ``tick`` was received."""
    client.wait_for(lambda: last_tick(client, t0) >= tick, timeout, f'tick {tick}')
    return client.stream_since(mark)


def record(client: 'Client', t0: int, seconds: float) -> List[Tuple[int, bytes]]:
    """The stream of the next ``seconds``."""
    mark = client.mark()
    return stream_until(client, t0, mark, now_tick(t0) + int(seconds * RATE))


def decode(stream: List[Tuple[int, bytes]], every: int = 1) -> List[JointTrajectory]:
    """Deserialize every ``every``-th message."""
    return [deserialize_message(data, JointTrajectory) for _, data in stream[::every]]


def arrays(msg: JointTrajectory) -> Tuple[np.ndarray, np.ndarray]:
    """Positions and velocities (points, 6) of a message."""
    return (np.array([p.positions for p in msg.points]),
            np.array([p.velocities for p in msg.points]))


# -- the stream ------------------------------------------------------------------------
def test_stream_equals_core_and_is_continuous(client, t0, default_gait):
    """Over 2 s every tick arrives and equals synthesize() sampled at the same times."""
    stream = record(client, t0, 2.0)
    ticks = assert_continuous(stream, t0, 2.0, client)
    for msg, tick in zip(decode(stream, every=7), ticks[::7]):
        assert len(msg.points) == HORIZON + 1
        ref = default_gait.sample((tick + np.arange(HORIZON + 1)) / RATE)
        positions, velocities = arrays(msg)
        np.testing.assert_allclose(positions, ref.positions, atol=1e-9, rtol=0)
        np.testing.assert_allclose(velocities, ref.velocities, atol=1e-9, rtol=0)
        np.testing.assert_allclose(np.array([p.effort for p in msg.points]), ref.efforts,
                                   atol=1e-6, rtol=0)
        ns = [p.time_from_start.sec * 10 ** 9 + p.time_from_start.nanosec for p in msg.points]
        assert ns == [j * 10 ** 9 // RATE for j in range(HORIZON + 1)]


def test_zmp_com_and_markers(client, t0, default_gait):
    """~/zmp and ~/com: every tick, in odom with x forward and z up; markers at ~30 Hz."""
    def counts():
        with client.lock:
            return {k: len(client.latched[k]) for k in ('zmp', 'com', 'markers')}

    before = counts()
    client.wait_for(lambda: counts()['markers'] >= before['markers'] + 15, 5.0,
                    '15 marker arrays')
    after = counts()
    assert after['zmp'] - before['zmp'] > 200 and after['com'] - before['com'] > 200
    with client.lock:
        zmp = client.latched['zmp'][before['zmp']:after['zmp']]
        com = client.latched['com'][before['com']:after['com']]
        markers = client.latched['markers'][-1]
    for points, kind in ((zmp, 'zmp'), (com, 'com')):
        stamps = np.array([m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec
                           for m in points])
        ticks = np.round((stamps - t0) * RATE / 1e9).astype(np.int64)
        assert np.array_equal(np.diff(ticks), np.ones(len(ticks) - 1)), kind
        assert all(m.header.frame_id == 'odom' and m.point.y == 0.0 for m in points)
        ref = default_gait.sample(ticks / RATE)
        xyz = np.array([[m.point.x, m.point.y, m.point.z] for m in points])
        if kind == 'zmp':
            np.testing.assert_allclose(xyz[:, 0], ref.zmp, atol=1e-9)
            assert np.all(xyz[:, 2] == 0.0)
        else:
            np.testing.assert_allclose(xyz[:, [0, 2]], ref.com, atol=1e-9)
    assert np.ptp([m.point.x for m in com]) > 0.05, 'the body does not advance'
    kinds = [(m.ns, m.type) for m in markers.markers]
    assert ('stick', Marker.LINE_STRIP) in kinds and ('zmp', Marker.SPHERE) in kinds
    assert ('support', Marker.LINE_STRIP) in kinds
    assert all(m.header.frame_id == 'odom' for m in markers.markers)


def test_late_joiner_gets_latched_topics(client, default_gait):
    """A node started after the server receives ~/gait, ~/report and /robot_description."""
    late = Client(DOMAIN, 'gait_server_late_joiner')
    try:
        late.wait_for(lambda: all(late.latched[k] for k in ('gait', 'report', 'description')),
                      15.0, 'the latched topics')
        gait = late.latched['gait'][-1]
        assert len(gait.points) == round(default_gait.cycle_duration * RATE)
        cycle = default_gait.sample_cycle(RATE)
        positions = np.array([p.positions for p in gait.points])
        np.testing.assert_allclose(positions, cycle.positions, atol=1e-9, rtol=0)
        report = {kv.key: kv.value for kv in late.latched['report'][-1].status[0].values}
        for key in ('T_m', 'V_h1', 'V_h2', 'stability_margin', 'mean_speed',
                    'impact_velocity_jump', 'peak_joint_torque', 'max_friction_ratio',
                    'parameters.step_length', 'requested.hip_velocity_start'):
            assert key in report, key
        assert report['requested.hip_velocity_start'] == AUTO
        assert float(report['parameters.step_length']) == 0.72
        urdf = late.latched['description'][-1].data
        assert urdf.lstrip().startswith('<?xml') and '<robot' in urdf and 'left_knee' in urdf
    finally:
        late.close()


# -- rejections --------------------------------------------------------------------------
BAD = [
    ({'step_length': math.nan}, 'step_length'),
    ({'step_length': math.inf}, 'step_length'),
    ({'single_support_duration': -math.inf}, 'single_support_duration'),
    ({'step_length': 5.0}, 'step_length'),
    ({'swing_clearance': 0.0}, 'swing_clearance'),
    ({'step_length': 'abc'}, 'step_length'),
    ({'hip_velocity_start': 'fast'}, 'hip_velocity_start'),
    ({'friction_coefficient': True}, 'friction_coefficient'),
    ({'stride': 0.5}, 'stride'),
    ({'hip_height': 0.634}, 'hip_height'),
    ({'friction_coefficient': 0.05}, 'friction_coefficient'),
    ({'control_rate': 1000}, 'control_rate'),
]


def _assert_unchanged(client: Client) -> None:
    defaults = default_parameters().as_dict()
    names = list(PARAMETER_SPECS)
    assert dict(zip(names, client.get(names))) == defaults


@pytest.mark.parametrize('service', ['synthesize', 'validate', 'set_atomically'])
def test_rejections_name_the_parameter(client, t0, service):
    """NaN, inf, out of range, wrong type, unknown, infeasible: rejected by name, stream on."""
    mark = client.mark()
    for values, name in BAD:
        result = client.synthesize(values, service)
        assert not result.successful, values
        assert name in result.reason, (values, result.reason)
    assert_continuous(stream_until(client, t0, mark, now_tick(t0) + 150), t0, 0.25, client)
    _assert_unchanged(client)


def test_set_parameters_rejections(client, t0):
    """set_parameters (what ``ros2 param set`` calls) rejects each bad value by name."""
    mark = client.mark()
    for values, name in BAD:
        response = client.call('set', SetParameters.Request(parameters=_params(values)))
        (result,) = response.results
        assert not result.successful, values
        assert name in result.reason, (values, result.reason)
    unset = ParameterMsg(name='step_length', value=ParameterValue())
    (result,) = client.call('set', SetParameters.Request(parameters=[unset])).results
    assert not result.successful and 'step_length' in result.reason
    assert_continuous(stream_until(client, t0, mark, now_tick(t0) + 150), t0, 0.25, client)
    _assert_unchanged(client)


def test_flood_of_bad_requests(client, server, t0):
    """200 bad requests (8 in flight): all rejected with a reason, node alive, no tick lost."""
    mark = client.mark()
    synth = client.clients['synthesize']
    pending: List[Any] = []
    results = []
    for i in range(200):
        values, _ = BAD[i % len(BAD)]
        pending.append(synth.call_async(SetParametersAtomically.Request(
            parameters=_params(values))))
        while len([f for f in pending if not f.done()]) >= 8:
            time.sleep(0.001)
    client.wait_for(lambda: all(f.done() for f in pending), 30.0, 'the flood responses')
    results = [f.result().result for f in pending]
    assert all(not r.successful and r.reason for r in results)
    assert server.poll() is None
    assert_continuous(stream_until(client, t0, mark, now_tick(t0) + 150), t0, 0.5, client)
    _assert_unchanged(client)


# -- accepted changes --------------------------------------------------------------------
def test_synthesize_switches_at_step_boundary(client, t0, default_gait):
    """~/synthesize: accepted, get_parameters agrees, switch at a step boundary, continuous."""
    new = GaitParameters.from_mapping({'step_length': 0.64}, default_parameters())
    new_gait = synthesize(new, load_robot('paper')).gait
    mark = client.mark()
    reports = len(client.latched['report'])
    result = client.synthesize({'step_length': 0.64})
    assert result.successful, result.reason
    assert client.get(['step_length', 'hip_velocity_start']) == [0.64, AUTO]
    client.wait_for(lambda: len(client.latched['report']) > reports, 5.0, 'a new ~/report')
    report = {kv.key: kv.value for kv in client.latched['report'][-1].status[0].values}
    switch = int(report['stream.switch_tick'])
    step_ticks = round(default_gait.step_duration * RATE)
    assert switch % step_ticks == 0, 'the switch is not at a step boundary'
    assert int(report['stream.switch_stamp_ns']) == t0 + switch * 10 ** 9 // RATE
    gait = client.latched['gait'][-1]
    cycle = new_gait.sample_cycle(RATE)
    np.testing.assert_allclose(np.array([p.positions for p in gait.points]), cycle.positions,
                               atol=1e-9, rtol=0)
    blend = math.ceil(new.single_support_duration * RATE)
    stream = stream_until(client, t0, mark, switch + blend + 200)
    ticks = assert_continuous(stream, t0, 0.5, client)
    assert ticks[0] < switch
    msgs = decode(stream)
    positions = np.array([m.points[0].positions for m in msgs])
    velocities = np.array([m.points[0].velocities for m in msgs])
    step = np.diff(positions, axis=0) - 0.5 / RATE * (velocities[1:] + velocities[:-1])
    assert np.abs(step).max() < 1e-4, 'positions jump'
    assert np.abs(np.diff(velocities, axis=0)).max() < 100.0 / RATE, 'velocities jump'
    parity = (switch // step_ticks) % 2
    for msg, tick in zip(msgs, ticks):
        if tick >= switch + blend:
            ref = new_gait.sample(parity * new_gait.step_duration
                                  + (tick + np.arange(HORIZON + 1) - switch) / RATE)
            np.testing.assert_allclose(arrays(msg)[0], ref.positions, atol=1e-9, rtol=0)
        elif tick < switch - HORIZON:
            ref = default_gait.sample((tick + np.arange(HORIZON + 1)) / RATE)
            np.testing.assert_allclose(arrays(msg)[0], ref.positions, atol=1e-9, rtol=0)


def test_set_parameters_accepts_and_get_agrees(client, t0):
    """set_parameters with a valid value: accepted, applied, a new ~/gait published."""
    gaits = len(client.latched['gait'])
    mark = client.mark()
    (result,) = client.call('set', SetParameters.Request(
        parameters=_params({'swing_clearance': 0.06}))).results
    assert result.successful, result.reason
    assert client.get(['swing_clearance', 'step_length']) == [0.06, 0.64]
    client.wait_for(lambda: len(client.latched['gait']) > gaits, 5.0, 'a new ~/gait')
    (result,) = client.call('set', SetParameters.Request(
        parameters=_params({'hip_height': 1}))).results        # an integer: a double
    assert not result.successful and 'hip_height' in result.reason
    assert_continuous(stream_until(client, t0, mark, now_tick(t0) + 150), t0, 0.25, client)


def test_stop_holds_then_start_walks(client, t0):
    """~/stop holds a still posture (zero velocity), the stream goes on; ~/start walks."""
    mark = client.mark()
    response = client.call('stop', Trigger.Request())
    assert response.success and 'tick' in response.message
    held_from = int(response.message.split('tick ')[1].split()[0])
    settle = math.ceil(0.2 * RATE)
    stream_until(client, t0, mark, held_from + settle + 100)
    assert client.call('stop', Trigger.Request()).message == 'already stopped'
    response = client.call('start', Trigger.Request())
    assert response.success
    stream = stream_until(client, t0, mark, now_tick(t0) + 250)
    ticks = assert_continuous(stream, t0, 1.0, client)
    msgs = decode(stream)
    held = [m for m, k in zip(msgs, ticks) if held_from + settle <= k < held_from + settle + 100]
    assert held and all(not np.any(arrays(m)[1]) for m in held)
    first = arrays(held[0])[0][0]
    assert all(np.array_equal(arrays(m)[0][0], first) for m in held)
    velocities = arrays(msgs[-1])[1]
    assert np.abs(velocities).max() > 0.01, 'not walking again after ~/start'


# -- launch-time validation --------------------------------------------------------------
@pytest.mark.parametrize('override, name', [('hip_height:=0.634', 'hip_height'),
                                            ('step_length:=.nan', 'step_length')])
def test_bad_launch_parameters_exit_with_reason(override, name):
    """An infeasible or invalid launch parameter ends the node with status 2 and the name."""
    process = _start_server(DOMAIN + 50, '-p', override)
    try:
        process.wait(timeout=30.0)
    finally:
        code, err = _end(process, timeout=5.0)
    assert code == 2, err[-2000:]
    assert name in err


# -- the validation path, fuzzed (no DDS) --------------------------------------------------
VALUES = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10, 10),
                   st.floats(0.0, 1.5), st.text(max_size=6), st.booleans(), st.none(),
                   st.just(AUTO), st.lists(st.floats(), max_size=2))
NAMES = st.one_of(st.sampled_from(sorted(PARAMETER_SPECS)), st.text(min_size=1, max_size=8))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.dictionaries(NAMES, VALUES, min_size=1, max_size=4))
def test_validation_fuzz(changes):
    """The path of _try_apply on any input: a gait, or a BipedGaitError naming a parameter."""
    base = default_parameters()
    try:
        result = synthesize(GaitParameters.from_mapping(changes, base=base),
                            load_robot('paper'))
    except BipedGaitError as err:
        assert str(err)
        names = set(getattr(err, 'parameters', ()))
        assert names, err
        assert names & (set(changes) | set(PARAMETER_SPECS)), err
    else:
        assert np.isfinite(result.report.stability_margin)
