"""The gait_server node as a real process, over real DDS, on simulated time.

The server runs as ``python -m biped_gait.ros.gait_server --ros-args --params-file
config/gait.yaml -p use_sim_time:=true`` with its own ``ROS_DOMAIN_ID`` (40 + pid % 50;
tests with a server of their own use 50 more) and
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``. The test's node (own context, same
domain, on an EventsExecutor) is the simulator: it publishes ``/clock`` one control
tick at a time and advances only once the setpoint of the next tick arrived
(:class:`helpers.sim_clock.SimClock`), so every stamp, tick sequence and count below
is exact and the same on a slow or loaded host; that host only takes longer. Nothing
is judged by the wall clock: every wait is for an event, with a generous bound, and
every process started here is ended (SIGINT, then SIGKILL). One test runs the wall-
clock mode (``use_sim_time`` false) and checks only that its stream flows.
"""

from contextlib import contextmanager
import math
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any, Callable, Dict, Iterator, List, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from helpers.services import call_service
from helpers.sim_clock import SimClock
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
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from biped_gait.exceptions import BipedGaitError
from biped_gait.gait.parameters import AUTO, default_parameters, GaitParameters, PARAMETER_SPECS
from biped_gait.gait.synthesis import synthesize
from biped_gait.model.robot import load_robot
from biped_gait.ros.wire import read_stamp

pytestmark = [pytest.mark.ros, pytest.mark.slow]

REPO = Path(__file__).resolve().parent.parent
DOMAIN = 40 + os.getpid() % 50
OWN_DOMAIN = DOMAIN + 50            # tests that start a server of their own, one at a time
RATE = 500                          # the default control_rate [Hz]
PERIOD_NS = 10 ** 9 // RATE         # one tick [ns] (exact at 500 Hz)
HORIZON = 10                        # the default horizon [points]
#: Ticks the server may send ahead of /clock: the horizon plus one (documented,
#: GaitServer.lead_ticks), so a lockstep simulator has the setpoint past its next tick.
LEAD = max(HORIZON, 1) + 1
#: The simulator's first clock [ns]: off any whole second, so a stamp that is not
#: sim time (or not anchored at the first clock) shows.
START_NS = 12_345_678_901
#: Bound of every wait for an event [s]: generous, so a 10x slower host only takes longer.
WAIT = 60.0
SERVER = 'gait_server'
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
DEEP = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
SIM_TIME = ('-p', 'use_sim_time:=true')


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


def _end(process: subprocess.Popen, timeout: float = 20.0) -> Tuple[Optional[int], str]:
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


def _ns(stamp: Any) -> int:
    """A builtin_interfaces/Time [ns]."""
    return stamp.sec * 10 ** 9 + stamp.nanosec


class Client:
    """The test's node: the simulator's /clock, the stream (raw), latched topics, services.

    Args:
        domain: ROS_DOMAIN_ID.
        name: node name.
        clock_start_ns: with a value, the node is also the simulator
            (:attr:`sim`, started by :meth:`SimClock.start`) with this first clock [ns].
        stream: subscribe to ``/joint_trajectory``.
    """

    def __init__(self, domain: int, name: str = 'gait_server_test_client',
                 clock_start_ns: Optional[int] = None, stream: bool = True) -> None:
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = Node(name, context=self.context)
        self.lock = threading.Lock()
        self.arrived = threading.Condition(self.lock)
        self.stream: List[Tuple[int, bytes]] = []       # (header stamp [ns], message)
        self.max_ahead_ns: Optional[int] = None   # max of stamp - highest clock sent so far
        self.latched: Dict[str, List[Any]] = {'gait': [], 'report': [], 'description': [],
                                              'stats': [], 'zmp': [], 'com': [],
                                              'markers': []}
        node = self.node
        self.sim: Optional[SimClock] = None
        if clock_start_ns is not None:
            self.sim = SimClock(node.create_publisher(Clock, '/clock', 10), PERIOD_NS,
                                clock_start_ns, self.delivered)
        if stream:
            node.create_subscription(JointTrajectory, '/joint_trajectory', self._on_stream,
                                     DEEP, raw=True)
        for key, kind, topic, qos in (
                ('gait', JointTrajectory, f'/{SERVER}/gait', LATCHED),
                ('report', DiagnosticArray, f'/{SERVER}/report', LATCHED),
                ('description', String, '/robot_description', LATCHED),
                ('stats', DiagnosticArray, f'/{SERVER}/stream_stats', 10),
                ('zmp', PointStamped, f'/{SERVER}/zmp', DEEP),
                ('com', PointStamped, f'/{SERVER}/com', DEEP),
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
        stamp = read_stamp(data)
        highest = self.sim.highest if self.sim else None
        with self.arrived:
            self.stream.append((stamp, data))
            if highest is not None:
                ahead = stamp - highest
                self.max_ahead_ns = ahead if self.max_ahead_ns is None else \
                    max(self.max_ahead_ns, ahead)
            self.arrived.notify_all()

    def _append(self, key: str) -> Callable[[Any], None]:
        def callback(msg: Any) -> None:
            with self.lock:
                self.latched[key].append(msg)
        return callback

    def delivered(self, stamp: int, timeout: float) -> bool:
        """Wait until the newest stream message is stamped ``stamp`` [ns] or later."""
        with self.arrived:
            return self.arrived.wait_for(
                lambda: bool(self.stream) and self.stream[-1][0] >= stamp, timeout)

    def wait_for(self, predicate: Callable[[], bool], what: str,
                 timeout: float = WAIT) -> None:
        """Poll ``predicate`` until true, or fail after ``timeout`` [s]."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return
            time.sleep(0.01)
        raise AssertionError(f'timed out after {timeout} s waiting for {what}')

    def call(self, service: str, request: Any, timeout: float = WAIT) -> Any:
        """Call a service and wait (bounded) for the response."""
        return call_service(self.clients[service], service, request, timeout)

    def synthesize(self, values: Dict[str, Any], service: str = 'synthesize') -> Any:
        """Call ``service`` (SetParametersAtomically): the SetParametersResult."""
        return self.call(service, SetParametersAtomically.Request(
            parameters=_params(values))).result

    def get(self, names: List[str]) -> List[Any]:
        """Parameter values through /gait_server/get_parameters (``ros2 param get``)."""
        response = self.call('get', GetParameters.Request(names=names))
        return [rclpy.parameter.parameter_value_to_python(v) for v in response.values]

    def count(self, key: str) -> int:
        """Messages of a latched / side topic received so far."""
        with self.lock:
            return len(self.latched[key])

    def stamps(self, key: str) -> np.ndarray:
        """Header stamps [ns] of the ~/zmp or ~/com messages received so far."""
        with self.lock:
            return np.array([_ns(m.header.stamp) for m in self.latched[key]], dtype=np.int64)

    def mark(self) -> int:
        """Number of stream messages received so far."""
        with self.lock:
            return len(self.stream)

    def stream_since(self, mark: int) -> List[Tuple[int, bytes]]:
        """(header stamp [ns], serialized message) received after ``mark``."""
        with self.lock:
            return list(self.stream[mark:])

    def last_stamp(self) -> Optional[int]:
        """Header stamp [ns] of the newest stream message (None before any)."""
        with self.lock:
            return self.stream[-1][0] if self.stream else None

    def stats(self) -> Dict[str, str]:
        """The last ~/stream_stats as key -> value."""
        with self.lock:
            msg = self.latched['stats'][-1]
        return {kv.key: kv.value for kv in msg.status[0].values}

    def settle(self, clock: int, t0: int) -> int:
        """Wait until the stream reached the lead of ``clock``: the newest stamp [ns].

        That is the last tick of the grid ``t0 + k / rate`` at or before ``clock``
        plus LEAD ticks (``clock`` [ns] need not be on the grid).
        """
        want = t0 + (clock + LEAD * PERIOD_NS - t0) // PERIOD_NS * PERIOD_NS
        self.wait_for(lambda: self.last_stamp() == want,
                      f'the stream up to the lead of the clock {clock} ns ({want} ns); '
                      f'newest {self.last_stamp()} ns')
        return want

    def close(self) -> None:
        """Stop the clock and spinning, destroy the node, shut the context down."""
        if self.sim:
            self.sim.stop()
        self._spinner.stop()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture(scope='module')
def server():
    """The gait server process on sim time (config/gait.yaml, 500 Hz)."""
    process = _start_server(DOMAIN, *SIM_TIME)
    yield process
    code, err = _end(process)
    assert code == 0, f'server did not exit cleanly on SIGINT ({code}): {err[-2000:]}'


@pytest.fixture(scope='module')
def client(server):
    """The test client, the simulator started at START_NS, once the server streams."""
    c = Client(DOMAIN, clock_start_ns=START_NS)
    try:
        c.sim.start()
        c.wait_for(lambda: c.mark() > 50, 'the stream')
        yield c
    finally:
        c.close()


@pytest.fixture(scope='module')
def t0() -> int:
    """Stamp of tick 0 [ns]: the first clock the server saw (the simulator sent no other)."""
    return START_NS


@pytest.fixture(scope='module')
def default_gait():
    """The core's gait for config/gait.yaml and the paper's robot."""
    return synthesize(default_parameters(), load_robot('paper')).gait


def ticks_of(stream: List[Tuple[int, bytes]], t0: int) -> np.ndarray:
    """Tick index of every message from its header stamp, checked to be t0 + k / rate."""
    offsets = np.array([stamp for stamp, _ in stream], dtype=np.int64) - t0
    off_grid = offsets[offsets % PERIOD_NS != 0]
    assert not len(off_grid), f'stamps not t0 + k / rate: offsets {off_grid[:5]} ns'
    return offsets // PERIOD_NS


def assert_consecutive(ticks: np.ndarray, what: str = 'the stream') -> None:
    """Every tick from the first to the last, once, in order."""
    gaps = [(int(ticks[i]), int(ticks[i + 1])) for i in np.flatnonzero(np.diff(ticks) != 1)]
    assert not gaps, f'{what}: missing or repeated ticks (before, after): {gaps[:10]}'


def assert_continuous(stream: List[Tuple[int, bytes]], t0: int, count: int) -> np.ndarray:
    """At least ``count`` ticks, each arrived once, in order: their indices."""
    ticks = ticks_of(stream, t0)
    assert len(ticks) >= count, f'{len(ticks)} messages, at least {count} expected'
    assert_consecutive(ticks)
    return ticks


def last_tick(client: Client, t0: int) -> int:
    """The tick of the last message received (-1 before any)."""
    stamp = client.last_stamp()
    return -1 if stamp is None else (stamp - t0) // PERIOD_NS


def assert_within_lead(client: Client) -> None:
    """No message so far was stamped more than LEAD ticks past the highest clock sent."""
    ahead = client.max_ahead_ns
    assert ahead is None or ahead <= LEAD * PERIOD_NS, \
        f'a tick {ahead / PERIOD_NS} ticks ahead of /clock (lead {LEAD})'


def stream_until(client: Client, t0: int, mark: int, tick: int) -> List[Tuple[int, bytes]]:
    """The stream since ``mark``, once tick ``tick`` was received (within the lead)."""
    client.wait_for(lambda: last_tick(client, t0) >= tick, f'tick {tick}')
    assert_within_lead(client)
    return client.stream_since(mark)


def record(client: Client, t0: int, ticks: int) -> List[Tuple[int, bytes]]:
    """The stream of the next ``ticks`` ticks."""
    mark = client.mark()
    return stream_until(client, t0, mark, last_tick(client, t0) + ticks)


def decode(stream: List[Tuple[int, bytes]], every: int = 1) -> List[JointTrajectory]:
    """Deserialize every ``every``-th message."""
    return [deserialize_message(data, JointTrajectory) for _, data in stream[::every]]


def arrays(msg: JointTrajectory) -> Tuple[np.ndarray, np.ndarray]:
    """Positions and velocities (points, 6) of a message."""
    return (np.array([p.positions for p in msg.points]),
            np.array([p.velocities for p in msg.points]))


def assert_gait_at(msg: JointTrajectory, gait: Any, tick: int) -> None:
    """The message holds ``gait`` sampled at ticks ``tick`` .. ``tick + HORIZON``."""
    ref = gait.sample((tick + np.arange(HORIZON + 1)) / RATE)
    positions, velocities = arrays(msg)
    np.testing.assert_allclose(positions, ref.positions, atol=1e-9, rtol=0)
    np.testing.assert_allclose(velocities, ref.velocities, atol=1e-9, rtol=0)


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


# -- servers of their own (before the shared one starts) -----------------------------------
@pytest.mark.parametrize('override, name', [('hip_height:=0.634', 'hip_height'),
                                            ('step_length:=.nan', 'step_length')])
def test_bad_launch_parameters_exit_with_reason(override, name):
    """An infeasible or invalid launch parameter ends the node with status 2 and the name."""
    process = _start_server(OWN_DOMAIN, *SIM_TIME, '-p', override)
    try:
        process.wait(timeout=WAIT)
    except subprocess.TimeoutExpired:
        pass
    finally:
        code, err = _end(process, timeout=5.0)
    assert code == 2, err[-2000:]
    assert name in err


@contextmanager
def _own(*ros_args: str, clock_start_ns: Optional[int] = None
         ) -> Iterator[Tuple[subprocess.Popen, Client]]:
    """A server on OWN_DOMAIN and a client (the simulator if ``clock_start_ns``)."""
    process = _start_server(OWN_DOMAIN, *ros_args)
    client = Client(OWN_DOMAIN, 'gait_server_own_client', clock_start_ns=clock_start_ns)
    try:
        yield process, client
    finally:
        client.close()
        code, err = _end(process)
    assert code == 0, f'server did not exit cleanly on SIGINT ({code}): {err[-2000:]}'


def test_wall_clock_mode_streams_consecutive_ticks():
    """use_sim_time false: the stream flows, stamps t0 + k / rate, no tick missing."""
    with _own('-p', 'use_sim_time:=false') as (_, client):
        client.wait_for(lambda: client.mark() >= 300 and client.count('stats'),
                        '300 stream messages and ~/stream_stats')
        t0 = int(client.stats()['start_stamp_ns'])
        assert_continuous(client.stream_since(0), t0, 300)


def test_clock_jumping_back_restamps_and_goes_on(default_gait):
    """/clock from 5 s back to 0: the next tick is stamped 0, the ticks go on consecutively."""
    first = 4_500_000_000
    with _own(*SIM_TIME, clock_start_ns=first) as (process, client):
        sim = client.sim
        sim.start()
        client.wait_for(lambda: sim.newest is not None and sim.newest >= 5_000_000_000,
                        'the clock at 5 s')
        clock = sim.pause()
        client.settle(clock, first)
        mark = client.mark()
        before = ticks_of(client.stream_since(0), first)
        assert before[0] == 0
        assert_consecutive(before, 'before the jump')
        reached = int(before[-1]) + 1                  # the next tick to send
        sim.publish(0)                                 # the simulator restarted
        client.settle(0, 0)                            # tick ``reached`` at 0
        sim.resume(from_ns=0)
        client.wait_for(lambda: client.mark() - mark >= 300, '300 ticks after the jump')
        after = client.stream_since(mark)
        stamps = np.array([stamp for stamp, _ in after])
        np.testing.assert_array_equal(stamps, np.arange(len(after)) * PERIOD_NS,
                                      err_msg='not stamped on the new clock, consecutively')
        for j, msg in zip(range(0, len(after), 5), decode(after, every=5)):
            assert_gait_at(msg, default_gait, reached + j)
        # ~/zmp and ~/com follow the same new clock (those stamped before 4.5 s).
        for key in ('zmp', 'com'):
            client.wait_for(lambda: np.sum(client.stamps(key) < first) >= len(after),
                            f'{key} after the jump')
            side = client.stamps(key)
            np.testing.assert_array_equal(
                side[side < first][:len(after)], stamps, err_msg=f'{key} after the jump')
        markers = client.count('markers')
        client.wait_for(lambda: client.count('markers') >= markers + 3,
                        'marker arrays after the jump')
        assert process.poll() is None


# -- simulated time: stamps, lead, a clock that stops --------------------------------------
def test_stamps_are_clock_ticks_from_the_first_clock(client, t0, default_gait):
    """Every stamp is t0 + k / rate (t0: the first /clock), tick 0 first, no gap."""
    stream = stream_until(client, t0, 0, 300)
    ticks = ticks_of(stream, t0)
    assert stream[0][0] == START_NS and ticks[0] == 0, 'tick 0 is not at the first clock'
    assert_consecutive(ticks)
    assert_gait_at(decode(stream[:1])[0], default_gait, 0)
    # The clock itself ran on the same grid: every stamp the clock has passed is a
    # /clock value that was sent.
    sim = client.sim
    passed = [stamp for stamp, _ in stream if stamp <= sim.highest]
    assert passed and set(passed) <= sim.published
    # ~/zmp and ~/com from the start (their first messages may precede discovery):
    # the same ticks on the same clock.
    for key in ('zmp', 'com'):
        client.wait_for(lambda: len(client.stamps(key))
                        and client.stamps(key)[-1] >= stream[-1][0], f'{key} up to tick 300')
        side = client.stamps(key)
        side = side[side <= stream[-1][0]]
        assert len(side) > 100, key
        assert_consecutive(ticks_of([(stamp, b'') for stamp in side], t0), key)
    # ~/stream_stats (1 Hz of sim time) reports the same anchor once streaming.
    client.wait_for(lambda: client.count('stats')
                    and int(client.stats()['ticks_published']) > 0,
                    '~/stream_stats of the running stream')
    assert int(client.stats()['start_stamp_ns']) == START_NS


def test_stream_equals_core_and_is_continuous(client, t0, default_gait):
    """Over 1000 ticks (2 s) every tick arrives and equals synthesize() at the same times."""
    stream = record(client, t0, 1000)
    ticks = assert_continuous(stream, t0, 1000)
    for msg, tick in zip(decode(stream, every=7), ticks[::7]):
        assert len(msg.points) == HORIZON + 1
        ref = default_gait.sample((tick + np.arange(HORIZON + 1)) / RATE)
        positions, velocities = arrays(msg)
        np.testing.assert_allclose(positions, ref.positions, atol=1e-9, rtol=0)
        np.testing.assert_allclose(velocities, ref.velocities, atol=1e-9, rtol=0)
        np.testing.assert_allclose(np.array([p.effort for p in msg.points]), ref.efforts,
                                   atol=1e-6, rtol=0)
        ns = [_ns(p.time_from_start) for p in msg.points]
        assert ns == [j * 10 ** 9 // RATE for j in range(HORIZON + 1)]


def test_zmp_com_and_markers(client, t0, default_gait):
    """~/zmp and ~/com: every tick, in odom with x forward and z up; markers published."""
    before = {k: client.count(k) for k in ('zmp', 'com', 'markers')}
    client.wait_for(lambda: all(client.count(k) >= before[k] + 200 for k in ('zmp', 'com'))
                    and client.count('markers') >= before['markers'] + 3,
                    '200 zmp and com messages and 3 marker arrays')
    with client.lock:
        zmp = client.latched['zmp'][before['zmp']:before['zmp'] + 200]
        com = client.latched['com'][before['com']:before['com'] + 200]
        markers = client.latched['markers'][before['markers']:]
    for points, kind in ((zmp, 'zmp'), (com, 'com')):
        stamps = np.array([_ns(m.header.stamp) for m in points])
        assert np.all((stamps - t0) % PERIOD_NS == 0), f'{kind}: a stamp is not a tick'
        ticks = (stamps - t0) // PERIOD_NS
        assert_consecutive(ticks, kind)
        assert all(m.header.frame_id == 'odom' and m.point.y == 0.0 for m in points)
        ref = default_gait.sample(ticks / RATE)
        xyz = np.array([[m.point.x, m.point.y, m.point.z] for m in points])
        if kind == 'zmp':
            np.testing.assert_allclose(xyz[:, 0], ref.zmp, atol=1e-9)
            assert np.all(xyz[:, 2] == 0.0)
        else:
            np.testing.assert_allclose(xyz[:, [0, 2]], ref.com, atol=1e-9)
    assert np.ptp([m.point.x for m in com]) > 0.05, 'the body does not advance'
    shown = max(_ns(array.markers[0].header.stamp) for array in markers)
    client.wait_for(lambda: client.last_stamp() >= shown, 'the tick the markers show')
    sent = {stamp for stamp, _ in client.stream_since(0)}
    for array in markers:
        kinds = [(m.ns, m.type) for m in array.markers]
        assert ('stick', Marker.LINE_STRIP) in kinds and ('zmp', Marker.SPHERE) in kinds
        assert ('support', Marker.LINE_STRIP) in kinds
        assert all(m.header.frame_id == 'odom' for m in array.markers)
        # Stamped with the tick they show: a stream stamp, on sim time.
        assert {_ns(m.header.stamp) for m in array.markers} <= sent


def test_never_ahead_of_the_clock_by_more_than_the_lead(client, t0):
    """No tick is sent before /clock reaches its stamp - LEAD ticks; it is sent then."""
    sim = client.sim
    clock = sim.pause()
    try:
        client.settle(clock, t0)
        # A clock 37.5 ticks ahead (a simulator on its own grid): the burst up to it.
        mark = client.mark()
        probe = clock + 37 * PERIOD_NS + PERIOD_NS // 2
        sim.publish(probe)
        newest = client.settle(probe, t0)
        time.sleep(0.5)                                # anything beyond would come now
        assert client.last_stamp() == newest
        burst = ticks_of(client.stream_since(mark), t0)
        assert len(burst) == 37 and burst[-1] == (newest - t0) // PERIOD_NS
        assert_consecutive(burst, 'the burst')
    finally:
        sim.resume()
    # Over everything received: no stamp more than the lead past the highest clock sent
    # before it arrived (a server cannot know a clock not yet sent; also checked by
    # every stream_until).
    assert client.max_ahead_ns is not None
    assert_within_lead(client)


def test_stopped_clock_keeps_services_and_halts_the_stream(client, server, t0):
    """The clock stands: services answer, no tick is sent; it moves: the next tick follows."""
    sim = client.sim
    start = client.mark()
    clock = sim.pause()
    try:
        client.settle(clock, t0)
        count = client.mark()
        result = client.synthesize({'step_length': 0.64}, 'validate')
        assert result.successful and 'feasible' in result.reason, result.reason
        result = client.synthesize({'step_length': math.nan}, 'validate')
        assert not result.successful and 'step_length' in result.reason
        stopped = client.call('stop', Trigger.Request())
        started = client.call('start', Trigger.Request())
        assert stopped.success and started.success, (stopped.message, started.message)
        assert client.get(['control_rate']) == [RATE]
        time.sleep(1.0)                                # a while with the clock standing
        assert server.poll() is None
        assert client.mark() == count, f'{client.mark() - count} ticks sent on a stopped clock'
    finally:
        sim.resume()
    stream = stream_until(client, t0, start, last_tick(client, t0) + 200)
    assert_continuous(stream, t0, 200)


# -- latched topics ----------------------------------------------------------------------
def test_late_joiner_gets_latched_topics(client, default_gait):
    """A node started after the server receives ~/gait, ~/report and /robot_description."""
    late = Client(DOMAIN, 'gait_server_late_joiner', stream=False)
    try:
        late.wait_for(lambda: all(late.count(k) for k in ('gait', 'report', 'description')),
                      'the latched topics')
        gait = late.latched['gait'][-1]
        assert len(gait.points) == round(default_gait.cycle_duration * RATE)
        cycle = default_gait.sample_cycle(RATE)
        positions = np.array([p.positions for p in gait.points])
        np.testing.assert_allclose(positions, cycle.positions, atol=1e-9, rtol=0)
        assert _ns(gait.header.stamp) <= client.sim.highest, '~/gait not on sim time'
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
    assert_continuous(stream_until(client, t0, mark, last_tick(client, t0) + 150), t0, 150)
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
    assert_continuous(stream_until(client, t0, mark, last_tick(client, t0) + 150), t0, 150)
    _assert_unchanged(client)


def test_flood_of_bad_requests(client, server, t0):
    """200 bad requests (8 in flight): all rejected with a reason, node alive, no tick lost."""
    mark = client.mark()
    synth = client.clients['synthesize']
    assert synth.wait_for_service(timeout_sec=WAIT)
    pending: List[Any] = []
    for i in range(200):
        values, _ = BAD[i % len(BAD)]
        pending.append(synth.call_async(SetParametersAtomically.Request(
            parameters=_params(values))))
        client.wait_for(lambda: len([f for f in pending if not f.done()]) < 8,
                        'a free slot among 8 requests in flight')
    client.wait_for(lambda: all(f.done() for f in pending), 'the flood responses')
    results = [f.result().result for f in pending]
    assert all(not r.successful and r.reason for r in results)
    assert server.poll() is None
    assert_continuous(stream_until(client, t0, mark, last_tick(client, t0) + 250), t0, 250)
    _assert_unchanged(client)


# -- accepted changes --------------------------------------------------------------------
def test_synthesize_switches_at_step_boundary(client, t0, default_gait):
    """~/synthesize: accepted, get_parameters agrees, switch at a step boundary, continuous."""
    new = GaitParameters.from_mapping({'step_length': 0.64}, default_parameters())
    new_gait = synthesize(new, load_robot('paper')).gait
    mark = client.mark()
    reports, gaits = client.count('report'), client.count('gait')
    result = client.synthesize({'step_length': 0.64})
    assert result.successful, result.reason
    assert client.get(['step_length', 'hip_velocity_start']) == [0.64, AUTO]
    client.wait_for(lambda: client.count('report') > reports and client.count('gait') > gaits,
                    'a new ~/report and ~/gait')
    report_msg = client.latched['report'][-1]
    report = {kv.key: kv.value for kv in report_msg.status[0].values}
    switch = int(report['stream.switch_tick'])
    step_ticks = round(default_gait.step_duration * RATE)
    assert switch % step_ticks == 0, 'the switch is not at a step boundary'
    assert int(report['stream.switch_stamp_ns']) == t0 + switch * PERIOD_NS
    gait = client.latched['gait'][-1]
    for msg in (report_msg, gait):                      # stamped now: a /clock value
        assert _ns(msg.header.stamp) in client.sim.published, 'not stamped on sim time'
    cycle = new_gait.sample_cycle(RATE)
    np.testing.assert_allclose(np.array([p.positions for p in gait.points]), cycle.positions,
                               atol=1e-9, rtol=0)
    blend = math.ceil(new.single_support_duration * RATE)
    stream = stream_until(client, t0, mark, switch + blend + 200)
    ticks = assert_continuous(stream, t0, 250)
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
            assert_gait_at(msg, default_gait, tick)


def test_set_parameters_accepts_and_get_agrees(client, t0):
    """set_parameters with a valid value: accepted, applied, a new ~/gait published."""
    gaits = client.count('gait')
    mark = client.mark()
    (result,) = client.call('set', SetParameters.Request(
        parameters=_params({'swing_clearance': 0.06}))).results
    assert result.successful, result.reason
    assert client.get(['swing_clearance', 'step_length']) == [0.06, 0.64]
    client.wait_for(lambda: client.count('gait') > gaits, 'a new ~/gait')
    (result,) = client.call('set', SetParameters.Request(
        parameters=_params({'hip_height': 1}))).results        # an integer: a double
    assert not result.successful and 'hip_height' in result.reason
    assert_continuous(stream_until(client, t0, mark, last_tick(client, t0) + 150), t0, 150)


def _tick_and_time(message: str, t0: int) -> int:
    """The tick of a ~/start or ~/stop answer, checked against its sim time ``t=``."""
    found = re.search(r'tick (\d+) \(t=([0-9.]+) s\)', message)
    assert found, message
    tick = int(found.group(1))
    assert abs(float(found.group(2)) - (t0 + tick * PERIOD_NS) * 1e-9) < 1e-6, message
    return tick


def test_stop_holds_then_start_walks(client, t0):
    """~/stop holds a still posture (zero velocity), the stream goes on; ~/start walks."""
    mark = client.mark()
    response = client.call('stop', Trigger.Request())
    assert response.success
    held_from = _tick_and_time(response.message, t0)
    settle = math.ceil(0.2 * RATE)
    stream_until(client, t0, mark, held_from + settle + 100)
    assert client.call('stop', Trigger.Request()).message == 'already stopped'
    response = client.call('start', Trigger.Request())
    assert response.success
    walking_from = _tick_and_time(response.message, t0)
    stream = stream_until(client, t0, mark, walking_from + 250)
    ticks = assert_continuous(stream, t0, settle + 100 + 250)
    msgs = decode(stream)
    held = [m for m, k in zip(msgs, ticks) if held_from + settle <= k < held_from + settle + 100]
    assert len(held) == 100 and all(not np.any(arrays(m)[1]) for m in held)
    first = arrays(held[0])[0][0]
    assert all(np.array_equal(arrays(m)[0][0], first) for m in held)
    velocities = arrays(msgs[-1])[1]
    assert np.abs(velocities).max() > 0.01, 'not walking again after ~/start'
