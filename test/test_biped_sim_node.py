"""biped_sim as a real process over DDS, following a real gait_server process.

Both nodes run on simulated time (``use_sim_time:=true``: biped_sim owns ``/clock``)
unless a test says otherwise, so every assertion is on stamps, ticks and events of
simulated time: a slow or loaded host only makes a test take longer. Waits are on
events, with generous bounds. Each test uses its own ``ROS_DOMAIN_ID`` (140 + pid %
40, plus an offset), ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, and kills every
process it started.
"""

import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any, Dict, Iterator, List, Optional, Tuple

from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray
from helpers.processes import kill_groups, output
from helpers.services import call_service
from helpers.spinning import BackgroundSpin
from mcap.reader import make_reader
import numpy as np
import pytest
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
import yaml

from biped_gait.ros.trajectory_wire import TrajectoryDecoder
from biped_gait.ros.wire import MessageTemplate, read_stamp

REPO = Path(__file__).resolve().parent.parent
RATE = 500.0
TICK_NS = 2_000_000     # one control tick at RATE [ns]
STEP = 0.7              # T_S + T_D of the paper's gait [s]
STEPS = 20
#: Wall-clock bound [s] for a wait on an event: generous, a slow host only takes longer.
WAIT = 240.0


def _b(value: bool) -> str:
    return 'true' if value else 'false'


def _domain(offset: int) -> int:
    return 140 + (os.getpid() + offset) % 40


class Processes:
    """Child processes in one ROS domain; all are killed at the end of the test."""

    def __init__(self, domain: int) -> None:
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
                        ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1',
                        PYTHONPATH=os.pathsep.join(filter(None, [
                            str(REPO), os.environ.get('PYTHONPATH')])))
        self.started: List[subprocess.Popen] = []

    def start(self, *args: str) -> subprocess.Popen:
        """Start ``python *args`` (stdout/stderr to files read by :func:`output`)."""
        log = tempfile.TemporaryFile('w+')
        process = subprocess.Popen([sys.executable, *args], env=self.env, cwd=REPO,
                                   stdout=log, stderr=subprocess.STDOUT,
                                   start_new_session=True)
        process.log = log
        self.started.append(process)
        return process

    def gait_server(self, *params: str, sim_time: bool = True) -> subprocess.Popen:
        """The gait server with the paper's parameter file and ``-p`` parameters."""
        args = ['-m', 'biped_gait.ros.gait_server', '--ros-args',
                '--params-file', 'config/gait.yaml', '-p', f'use_sim_time:={_b(sim_time)}']
        for param in params:
            args += ['-p', param]
        return self.start(*args)

    def sim(self, *params: str, sim_time: bool = True) -> subprocess.Popen:
        """biped_sim with ``-p`` parameters."""
        args = ['-m', 'biped_gait.ros.biped_sim', '--ros-args', '-p',
                f'use_sim_time:={_b(sim_time)}']
        for param in params:
            args += ['-p', param]
        return self.start(*args)

    def kill_all(self) -> None:
        """SIGKILL every process still running (its whole group)."""
        kill_groups(self.started, timeout=5)


@pytest.fixture
def procs() -> Iterator[Processes]:
    """Yield a process starter whose processes are all killed afterwards."""
    holder: Dict[str, Processes] = {}

    def make(offset: int) -> Processes:
        holder['p'] = Processes(_domain(offset))
        return holder['p']
    yield make
    if 'p' in holder:
        holder['p'].kill_all()


class Listener:
    """The test's node: /joint_states (raw: receive time, stamp) and ~/events."""

    def __init__(self, domain: int) -> None:
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = Node('biped_sim_test_listener', context=self.context)
        self.lock = threading.Lock()
        self.states: List[Tuple[float, bytes]] = []
        self.events: List[Tuple[float, Dict[str, str], str]] = []
        self.clock: List[int] = []
        self.stream: List[int] = []
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(JointState, '/joint_states', self._on_state, qos,
                                      raw=True)
        self.node.create_subscription(Clock, '/clock', self._on_clock, qos)
        self.node.create_subscription(JointTrajectory, 'joint_trajectory', self._on_stream,
                                      qos, raw=True)
        self.node.create_subscription(DiagnosticArray, '/biped_sim/events', self._on_events,
                                      qos)
        # The EventsExecutor: a SingleThreadedExecutor takes ~65 % of a core for 1 kHz of
        # messages (rclpy-timing-facts.md) and falls behind on a loaded host.
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._spinner = BackgroundSpin(self.executor, self.context)

    def _on_state(self, data: bytes) -> None:
        with self.lock:
            self.states.append((time.monotonic(), data))

    def _on_clock(self, msg: Clock) -> None:
        with self.lock:
            self.clock.append(msg.clock.sec * 1_000_000_000 + msg.clock.nanosec)

    def _on_stream(self, data: bytes) -> None:
        with self.lock:
            self.stream.append(read_stamp(data))

    def _on_events(self, msg: DiagnosticArray) -> None:
        with self.lock:
            for status in msg.status:
                values = {kv.key: kv.value for kv in status.values}
                self.events.append((time.monotonic(), values, status.message))

    def kinds(self, since: float = 0.0) -> List[str]:
        """Kinds of the events received after ``since`` (monotonic [s])."""
        with self.lock:
            return [v['kind'] for t, v, _ in self.events if t >= since]

    def wait_for(self, what: str, timeout: float, since: float = 0.0,
                 procs: Optional[List[subprocess.Popen]] = None) -> float:
        """Wait until an event of kind ``what`` arrives (after ``since``); its time."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self.lock:
                for t, values, _ in self.events:
                    if t >= since and values['kind'] == what:
                        return t
            time.sleep(0.02)
        logs = '\n'.join(output(p)[-3000:] for p in procs or [])
        raise AssertionError(f'no {what} event within {timeout} s; got {self.kinds()}\n{logs}')

    def events_of(self, kinds: Tuple[str, ...] = ('touchdown', 'liftoff')) -> List[Dict]:
        """The events of the given kinds, in order (values as received)."""
        with self.lock:
            return [v for _, v, _ in self.events if v['kind'] in kinds]

    def wait_for_count(self, what: str, count: int, timeout: float,
                       procs: List[subprocess.Popen]) -> None:
        """Wait until ``count`` events of kind ``what`` arrived."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.kinds().count(what) >= count:
                return
            for p in procs:
                assert p.poll() is None, output(p)[-4000:]
            time.sleep(0.05)
        logs = '\n'.join(output(p)[-3000:] for p in procs)
        raise AssertionError(f'{count} {what} events not within {timeout} s; got '
                             f'{self.kinds()}\n{logs}')

    def call(self, srv_type: Any, name: str, request: Any, timeout: float = WAIT) -> Any:
        """Call service ``name``; its response (AssertionError after ``timeout``)."""
        return call_service(self.node.create_client(srv_type, name), name, request, timeout)

    def wait_for_clock(self, ns: int, timeout: float, procs: List[subprocess.Popen]) -> None:
        """Wait until /clock reaches ``ns``."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self.lock:
                if self.clock and self.clock[-1] >= ns:
                    return
            time.sleep(0.05)
        raise AssertionError(f'/clock did not reach {ns} ns:\n' +
                             '\n'.join(output(p)[-3000:] for p in procs))

    def wait_for_states(self, timeout: float, procs: List[subprocess.Popen]) -> None:
        """Wait until /joint_states arrive (fail with the processes' output)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end and not self.states:
            time.sleep(0.05)
        if not self.states:
            raise AssertionError('no /joint_states:\n' + '\n'.join(output(p)[-3000:]
                                                                   for p in procs))

    def close(self) -> None:
        """Stop spinning and shut the test's context down."""
        self._spinner.stop()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _terminate(process: subprocess.Popen, timeout: float = 15.0) -> int:
    process.send_signal(signal.SIGTERM)
    return process.wait(timeout=timeout)


def test_trajectory_decoder_matches_rclpy() -> None:
    """The raw-stream decoder reads what rclpy serialises, also with empty fields."""
    decoder = TrajectoryDecoder()
    rng = np.random.default_rng(3)
    for points, joints, with_effort in ((11, 6, True), (3, 6, False), (1, 2, True)):
        msg = JointTrajectory(joint_names=[f'j{i}' * (i + 1) for i in range(joints)])
        msg.header.stamp.sec, msg.header.stamp.nanosec = 1_700_000_000, 123_456_789
        msg.header.frame_id = 'odd_length_frame'
        values = rng.normal(size=(points, 4, joints))
        for k in range(points):
            msg.points.append(JointTrajectoryPoint(
                positions=values[k, 0].tolist(), velocities=values[k, 1].tolist(),
                accelerations=values[k, 2].tolist(),
                effort=values[k, 3].tolist() if with_effort else [],
                time_from_start=Duration(sec=k, nanosec=2_000_000 * k)))
        for _ in range(2):                        # the second decode uses the cached layout
            stamp, names, times, arrays = decoder.decode(serialize_message(msg))
            assert stamp == 1_700_000_000_123_456_789
            assert names == tuple(msg.joint_names)
            np.testing.assert_array_equal(
                times, stamp + np.arange(points) * (1_000_000_000 + 2_000_000))
            for field in range(3):
                np.testing.assert_array_equal(arrays[field], values[:, field])
            if with_effort:
                np.testing.assert_array_equal(arrays[3], values[:, 3])
            else:
                assert arrays[3] is None


def test_message_template_round_trips() -> None:
    """Pre-serialised JointState messages deserialise to what was filled in."""
    template = MessageTemplate(JointState(name=['a', 'bb', 'ccc'], position=[0.0] * 3,
                                          velocity=[0.0] * 3, effort=[0.0] * 3), 9)
    values = np.arange(9.0) - 4.5
    msg = deserialize_message(template.build(5 * 10 ** 9 + 7, values), JointState)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (5, 7)
    assert list(msg.name) == ['a', 'bb', 'ccc']
    np.testing.assert_array_equal(np.concatenate([msg.position, msg.velocity, msg.effort]),
                                  values)


def _stamps(states: List[Tuple[float, bytes]]) -> np.ndarray:
    """Header stamps [ns] of serialized JointState messages."""
    return np.array([read_stamp(d) for _, d in states], dtype=np.int64)


def _bag_messages(bag: Path, topics: List[str]) -> List[Tuple[str, int, bytes]]:
    """(topic, log time [ns], data) of every message of ``topics`` in the bag's files."""
    out = []
    for path in sorted(bag.glob('*.mcap')):
        with open(path, 'rb') as stream:
            for _, channel, message in make_reader(stream).iter_messages(topics=topics):
                out.append((channel.topic, message.log_time, message.data))
    return out


def _child_pid(log: str) -> int:
    """The simulation process's pid, from biped_sim's start-up line."""
    return int(log.split(' in process ', 1)[1].split(',', 1)[0])


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(600)
def test_walks_the_live_stream_and_records_it(procs, tmp_path: Path) -> None:
    """20 steps on simulated time: no fall, every tick published once, a complete bag."""
    p = procs(0)
    listener = Listener(_domain(0))
    bag = tmp_path / 'bag'
    try:
        server = p.gait_server()
        sim = p.sim(f'bag_dir:={bag}', 'start_delay:=0.5')
        listener.wait_for_count('touchdown', STEPS, WAIT, [server, sim])
        with listener.lock:
            states, clock = list(listener.states), list(listener.clock)
            stream = list(listener.stream)
        events = listener.events_of(('touchdown', 'liftoff', 'fall', 'slip'))
        child = _child_pid(output(sim))
        os.killpg(sim.pid, signal.SIGINT)          # what Ctrl-C and ros2 launch send
        assert sim.wait(timeout=WAIT) == 0, output(sim)[-4000:]
        assert _terminate(server) == 0, output(server)[-4000:]
    finally:
        listener.close()
    log = output(sim)
    assert 'Traceback' not in log, log[-4000:]
    assert not Path(f'/proc/{child}').exists(), 'the simulation process outlived the node'

    # The clock: simulated ticks, never backwards; the states and the stream sit on it.
    clock = np.array(clock)
    assert np.all(np.diff(clock) >= 0) and np.all(clock % TICK_NS == 0)
    stamps = _stamps(states)
    assert np.array_equal(np.diff(stamps), np.full(len(stamps) - 1, TICK_NS)), \
        'a /joint_states tick is missing or repeated'
    stream = np.array(stream)
    assert np.array_equal(np.diff(stream), np.full(len(stream) - 1, TICK_NS))
    # (The test's node may join after the first ticks: the bag, below, has them all.)
    assert set(stamps[stamps <= clock[-1]]) <= set(clock)
    assert set(stream) <= set(range(0, int(stream[-1]) + 1, TICK_NS))
    kinds = [v['kind'] for v in events]
    assert 'fall' not in kinds and 'slip' not in kinds, events
    touchdowns = [v for v in events if v['kind'] == 'touchdown']
    times = np.array([float(v['time']) for v in touchdowns])
    np.testing.assert_allclose(np.diff(times), STEP, atol=1e-6)
    np.testing.assert_allclose(np.diff([float(v['x']) for v in touchdowns]), 0.36, atol=1e-3)
    assert max(float(v['velocity_jump']) for v in touchdowns) < 0.5

    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    for topic in ('/joint_states', '/tf', '/clock', '/joint_trajectory', '/biped_sim/events',
                  '/biped_sim/zmp', '/biped_sim/ground_reaction/left', '/robot_description'):
        assert counts.get(topic, 0) > 0, (topic, counts)
    assert counts['/joint_states'] >= len(states)
    # Log times are simulated time; the first frame holds the robot's initial state.
    recorded = _bag_messages(bag, ['/clock', '/tf', '/joint_states', '/joint_trajectory'])
    first = {}
    for topic, log_time, _ in recorded:
        first.setdefault(topic, log_time)
    assert first['/tf'] == first['/joint_states'] == first['/clock'] == 0, first
    assert first['/joint_trajectory'] == 0, 'the stream is recorded from its first tick'
    with open(next(bag.glob('*.mcap')), 'rb') as stream:
        reader = make_reader(stream)
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = {a.name: a.data for a in reader.iter_attachments()}
    assert float(metadata['gait_parameters']['step_length']) == pytest.approx(0.72)
    assert 'stability_margin' in metadata['gait_report']
    assert attachments['biped.urdf'].startswith(b'<?xml')


def _bag_events(bag: Path) -> List[Dict[str, str]]:
    """The simulator's events as recorded (written by the simulator itself, complete)."""
    out = []
    for _, _, data in _bag_messages(bag, ['/biped_sim/events']):
        for status in deserialize_message(data, DiagnosticArray).status:
            out.append({kv.key: kv.value for kv in status.values})
    return out


def _walk(p: Processes, listener: Listener, steps: int, bag: Path,
          *sim_params: str, server_params: Tuple[str, ...] = ()) -> List[Dict]:
    """Walk ``steps`` steps from a fresh start; the contact events up to the last liftoff."""
    server = p.gait_server(*server_params)
    sim = p.sim(f'bag_dir:={bag}', 'start_delay:=0.3', *sim_params)
    try:
        # The gait starts at the step boundary (double support): liftoffs lead touchdowns.
        # (The listener may join late: its count only bounds the wait from below.)
        listener.wait_for_count('liftoff', steps + 1, WAIT, [server, sim])
        os.killpg(sim.pid, signal.SIGINT)
        assert sim.wait(timeout=WAIT) == 0, output(sim)[-4000:]
        assert 'Traceback' not in output(sim), output(sim)[-4000:]
    finally:
        p.kill_all()
    kinds = ('touchdown', 'liftoff', 'fall', 'slip')
    events = [e for e in _bag_events(bag) if e['kind'] in kinds]
    return events[:2 * steps + 1]


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(900)
def test_the_walk_does_not_depend_on_the_host_speed(procs, tmp_path: Path) -> None:
    """Real time, as fast as possible and slower than real time: the same events."""
    runs = {}
    for k, (name, params) in enumerate({
            'unpaced': ('real_time_factor:=0.0',),
            'real time': ('real_time_factor:=1.0',),
            'slow host': ('real_time_factor:=1.0', 'tick_sleep:=0.004')}.items()):
        p = procs(10 + k)
        listener = Listener(_domain(10 + k))
        try:
            runs[name] = _walk(p, listener, 3, tmp_path / f'bag{k}', *params)
        finally:
            listener.close()
    reference = runs['unpaced']
    assert [e['kind'] for e in reference].count('touchdown') == 3, reference
    assert all(e['kind'] in ('touchdown', 'liftoff') for e in reference), reference
    for name, events in runs.items():
        assert [e['kind'] for e in events] == [e['kind'] for e in reference], name
        for event, ref in zip(events, reference):
            for key in ref:
                if key.startswith(('time', 'x', 'velocity_jump', 'normal_force')):
                    assert float(event[key]) == pytest.approx(float(ref[key]), abs=1e-9), \
                        (name, key, event, ref)


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize('server_params, sim_params, rate', [
    ((), ('engine:=mujoco',), 500),
    (('control_rate:=1000',), ('control_rate:=1000',), 1000)], ids=['mujoco', '1kHz'])
def test_the_mujoco_engine_and_1khz_walk_through_the_nodes(procs, tmp_path: Path,
                                                           server_params, sim_params,
                                                           rate) -> None:
    """engine:=mujoco, and 1 kHz control on both nodes: steps of 0.7 s, every tick."""
    p = procs(20 + rate // 1000)
    listener = Listener(_domain(20 + rate // 1000))
    try:
        events = _walk(p, listener, 2, tmp_path / 'bag', *sim_params,
                       server_params=server_params)
    finally:
        listener.close()
    kinds = [e['kind'] for e in events]
    assert kinds.count('touchdown') == 2 and 'fall' not in kinds and 'slip' not in kinds
    times = [float(e['time']) for e in events if e['kind'] == 'touchdown']
    assert times[1] - times[0] == pytest.approx(STEP, abs=2e-3)
    stamps = np.array([read_stamp(d) for _, _, d in _bag_messages(tmp_path / 'bag',
                                                                  ['/joint_states'])])
    assert np.array_equal(np.diff(stamps), np.full(len(stamps) - 1, 10 ** 9 // rate))


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(600)
def test_reset_restarts_the_simulation_after_a_fall(procs) -> None:
    """~/reset after a fall: the simulation restarts from the current setpoint."""
    from std_srvs.srv import Trigger
    p = procs(6)
    listener = Listener(_domain(6))
    try:
        server = p.gait_server()
        sim = p.sim('record:=false', 'start_delay:=0.3', 'fall_hip_height:=0.9')
        listener.wait_for_clock(200_000_000, WAIT, [server, sim])
        assert output(sim).count('fall:') == 1
        assert listener.call(Trigger, '/biped_sim/reset', Trigger.Request()).success
        end = time.monotonic() + WAIT
        # The restarted simulation falls again (the hip is below 0.9 m): two falls.
        while output(sim).count('fall:') < 2 and time.monotonic() < end:
            time.sleep(0.05)
        log = output(sim)
        assert 'reset at t=' in log and log.count('fall:') == 2, log[-3000:]
    finally:
        listener.close()


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(600)
def test_stream_loss_holds_and_resumes(procs) -> None:
    """Killing the gait server: stream_lost, the sim holds; a new server: stream_resumed."""
    p = procs(1)
    listener = Listener(_domain(1))
    try:
        server = p.gait_server()
        sim = p.sim('record:=false', 'start_delay:=0.3', 'lockstep_timeout:=0.5')
        listener.wait_for_count('touchdown', 1, WAIT, [server, sim])
        os.killpg(server.pid, signal.SIGKILL)
        server.wait(timeout=5)
        listener.wait_for_count('stream_lost', 1, WAIT, [sim])
        lost_at = int(listener.events_of(('stream_lost',))[0]['stamp_ns'])
        # Simulated time goes on in the hold; wait for 1 s of it, then look at the rates.
        listener.wait_for_clock(lost_at + 10 ** 9, WAIT, [sim])
        with listener.lock:
            held = list(listener.states[-50:])
        speeds = [np.abs(deserialize_message(d, JointState).velocity).max() for _, d in held]
        assert max(speeds) < 0.05, speeds              # at rest: the posture is held
        assert 'fall' not in listener.kinds(), listener.kinds()
        server = p.gait_server()
        listener.wait_for_count('stream_resumed', 1, WAIT, [server, sim])
        assert _terminate(sim) == 0, output(sim)[-4000:]
        assert _terminate(server) == 0
    finally:
        listener.close()
    assert 'Traceback' not in output(sim)


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(600)
def test_a_restarted_simulator_gets_the_stream_again(procs) -> None:
    """The clock stops (sim killed): the server answers; a new sim's clock: it walks again."""
    from rcl_interfaces.srv import SetParametersAtomically
    p = procs(3)
    listener = Listener(_domain(3))
    try:
        server = p.gait_server()
        sim = p.sim('record:=false', 'start_delay:=0.3', 'real_time_factor:=0.0')
        listener.wait_for_count('touchdown', 1, WAIT, [server, sim])
        os.killpg(sim.pid, signal.SIGKILL)
        sim.wait(timeout=5)
        result = listener.call(SetParametersAtomically, '/gait_server/validate',
                               SetParametersAtomically.Request()).result
        assert server.poll() is None                         # answers while the clock stands
        assert 'no parameters given' in result.reason
        sim = p.sim('record:=false', 'start_delay:=0.3', 'real_time_factor:=0.0')
        listener.wait_for_count('touchdown', 2, WAIT, [server, sim])
        assert 'fall' not in listener.kinds(), listener.kinds()
    finally:
        listener.close()
    assert 'jumped back' in output(server)


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(600)
def test_sigint_after_a_fall_finishes_the_bag(procs, tmp_path: Path) -> None:
    """A fall is reported; SIGINT to the process group still ends with a complete bag."""
    p = procs(4)
    listener = Listener(_domain(4))
    bag = tmp_path / 'bag'
    try:
        server = p.gait_server()
        sim = p.sim(f'bag_dir:={bag}', 'start_delay:=0.3', 'fall_hip_height:=0.9')
        # The fall comes at the first tick, maybe before the listener joins: wait for
        # 0.5 s of simulated time after it instead.
        listener.wait_for_clock(500_000_000, WAIT, [server, sim])
        os.killpg(sim.pid, signal.SIGINT)
        assert sim.wait(timeout=WAIT) == 0, output(sim)[-4000:]
    finally:
        listener.close()
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['message_count'] > 0
    events = [deserialize_message(d, DiagnosticArray)
              for _, _, d in _bag_messages(bag, ['/biped_sim/events'])]
    kinds = [kv.value for m in events for s in m.status for kv in s.values if kv.key == 'kind']
    assert 'fall' in kinds


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(600)
def test_wall_clock_mode_stops_cleanly_when_behind(procs) -> None:
    """use_sim_time false and a simulator slower than real time: an overrun, no jump."""
    p = procs(5)
    listener = Listener(_domain(5))
    try:
        server = p.gait_server(sim_time=False)
        sim = p.sim('record:=false', 'start_delay:=0.3', 'tick_sleep:=0.004', 'max_lag:=0.3',
                    sim_time=False)
        end = time.monotonic() + WAIT
        while 'overrun:' not in output(sim) and time.monotonic() < end:
            assert sim.poll() is None, output(sim)[-4000:]
            time.sleep(0.1)
        log = output(sim)
        assert 'overrun:' in log and 'use_sim_time:=true' in log, log[-4000:]
        assert 'shifted' not in log
        with listener.lock:
            clock = list(listener.clock)
            stamps = _stamps(listener.states)
        assert not clock, 'no /clock on the wall clock'
        assert np.all(np.abs(np.diff(stamps) - TICK_NS) <= 1), 'the simulated states jumped'
        assert sim.poll() is None and server.poll() is None
        assert _terminate(sim) == 0, log[-4000:]
    finally:
        listener.close()


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_unusable_bag_dir_is_a_startup_error(procs, tmp_path: Path) -> None:
    """A bag_dir below a regular file: a clear message and exit code 1."""
    p = procs(2)
    blocker = tmp_path / 'file'
    blocker.write_text('not a directory')
    sim = p.sim(f'bag_dir:={blocker / "bag"}')
    assert sim.wait(timeout=50) == 1
    assert 'cannot start' in output(sim)
