"""biped_sim as a real process over DDS, following a real gait_server process.

Each test uses its own ``ROS_DOMAIN_ID`` (140 + pid % 40, plus an offset),
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, bounded waits, and kills every process
it started. Bounds: /joint_states at >= 95 % of the 500 Hz control rate over the
window, a step's touchdown every 0.70 +/- 0.01 s (simulator time) with a velocity
jump < 0.5 rad/s, no fall over >= 20 steps (14.5 s).
"""

import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Dict, Iterator, List, Optional, Tuple

from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray
from helpers.spinning import BackgroundSpin
from mcap.reader import make_reader
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
import yaml

from biped_gait.ros.biped_sim import MessageTemplate, TrajectoryDecoder

REPO = Path(__file__).resolve().parent.parent
RATE = 500.0
STEP = 0.7              # T_S + T_D of the paper's gait [s]
STEPS = 20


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

    def gait_server(self) -> subprocess.Popen:
        """The gait server with the paper's parameter file."""
        return self.start('-m', 'biped_gait.ros.gait_server', '--ros-args',
                          '--params-file', 'config/gait.yaml')

    def sim(self, *params: str) -> subprocess.Popen:
        """biped_sim with ``-p`` parameters."""
        args = ['-m', 'biped_gait.ros.biped_sim', '--ros-args']
        for param in params:
            args += ['-p', param]
        return self.start(*args)

    def kill_all(self) -> None:
        """SIGKILL every process still running (its whole group)."""
        for process in self.started:
            if process.poll() is None:
                try:
                    os.killpg(process.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                process.wait(timeout=5)
            process.log.close()


def output(process: subprocess.Popen) -> str:
    """Everything the process printed so far."""
    process.log.flush()
    process.log.seek(0)
    return process.log.read()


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
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(JointState, '/joint_states', self._on_state, qos,
                                      raw=True)
        self.node.create_subscription(DiagnosticArray, '/biped_sim/events', self._on_events,
                                      qos)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._spinner = BackgroundSpin(self.executor, self.context)

    def _on_state(self, data: bytes) -> None:
        with self.lock:
            self.states.append((time.monotonic(), data))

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


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(90)
def test_walks_the_live_stream_and_records_it(procs, tmp_path: Path) -> None:
    """20+ steps over DDS: joint states at the rate, touchdowns every 0.7 s, no fall, a bag."""
    p = procs(0)
    listener = Listener(_domain(0))
    try:
        server = p.gait_server()
        sim = p.sim(f'bag_dir:={tmp_path / "bag"}', 'start_delay:=0.5')
        listener.wait_for_states(40.0, [server, sim])
        first = listener.states[0][0]
        time.sleep(STEPS * STEP + 0.5)
        with listener.lock:
            states = [s for s in listener.states if s[0] >= first]
            events = [(t, v) for t, v, _ in listener.events]
        assert sim.poll() is None and server.poll() is None
        assert _terminate(sim) == 0, output(sim)[-4000:]
        assert _terminate(server) == 0, output(server)[-4000:]
    finally:
        listener.close()
    log = output(sim)
    assert 'Traceback' not in log, log[-4000:]

    wall = states[-1][0] - states[0][0]
    assert len(states) >= 0.95 * RATE * wall, (len(states), wall)
    stamps = np.array([deserialize_message(d, JointState).header.stamp.nanosec
                       for _, d in states[:200]], dtype=np.int64)
    steps = np.diff(stamps) % 1_000_000_000
    assert np.all(steps == 2_000_000), steps          # one state per 2 ms tick, in order
    kinds = [v['kind'] for _, v in events]
    assert 'fall' not in kinds, [v for _, v in events if v['kind'] == 'fall']
    # A step's touchdown lands ~S_L/2 ahead of the last foothold. A toe that scuffs the
    # ground right after liftoff (a physical event the sim may report, rarely) touches
    # down behind: counted apart, at most 2.
    steps, jumps, scuffs, last_x = [], [], 0, -np.inf
    for _, v in events:
        if v['kind'] == 'touchdown':
            if float(v['x']) > last_x + 0.1:
                steps.append(float(v['time']))
                jumps.append(float(v['velocity_jump']))
                last_x = float(v['x'])
            else:
                scuffs += 1
    assert len(steps) >= STEPS, kinds
    assert scuffs <= 2, kinds
    np.testing.assert_allclose(np.diff(steps), STEP, atol=0.01)
    assert max(jumps) < 0.5

    bag = tmp_path / 'bag'
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    for topic in ('/joint_states', '/tf', '/joint_trajectory', '/biped_sim/events',
                  '/biped_sim/zmp', '/biped_sim/ground_reaction/left', '/robot_description'):
        assert counts.get(topic, 0) > 0, (topic, counts)
    assert counts['/joint_states'] >= len(states)
    with open(bag / 'bag_0.mcap', 'rb') as stream:
        reader = make_reader(stream)
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = {a.name: a.data for a in reader.iter_attachments()}
    assert float(metadata['gait_parameters']['step_length']) == pytest.approx(0.72)
    assert 'stability_margin' in metadata['gait_report']
    assert attachments['biped.urdf'].startswith(b'<?xml')


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(90)
def test_stream_loss_holds_and_resumes(procs) -> None:
    """Killing the gait server: stream_lost, the sim holds; a new server: stream_resumed."""
    p = procs(1)
    listener = Listener(_domain(1))
    try:
        server = p.gait_server()
        sim = p.sim('record:=false', 'start_delay:=0.5')
        touchdown = listener.wait_for('touchdown', 40.0, procs=[server, sim])
        # Mid single support when the hold starts: 0.3 s after a touchdown (+ timeout).
        time.sleep(max(0.0, touchdown + 0.3 - time.monotonic()))
        os.killpg(server.pid, signal.SIGKILL)
        server.wait(timeout=5)
        killed = time.monotonic()
        lost = listener.wait_for('stream_lost', 3.0, since=killed, procs=[sim])
        assert lost - killed < 1.0
        time.sleep(1.5)
        with listener.lock:
            held = [d for t, d in listener.states if t > lost + 0.5]
        assert len(held) > 0.9 * RATE * (time.monotonic() - lost - 0.5)
        speeds = [np.abs(deserialize_message(d, JointState).velocity).max() for d in held[-50:]]
        assert max(speeds) < 0.05, speeds              # at rest: the posture is held
        assert 'fall' not in listener.kinds(since=killed), listener.kinds()
        restarted = time.monotonic()
        server = p.gait_server()
        listener.wait_for('stream_resumed', 40.0, since=restarted, procs=[server, sim])
        assert sim.poll() is None
        assert _terminate(sim) == 0, output(sim)[-4000:]
        assert _terminate(server) == 0
    finally:
        listener.close()
    assert 'Traceback' not in output(sim)


@pytest.mark.ros
@pytest.mark.timeout(30)
def test_unusable_bag_dir_is_a_startup_error(procs, tmp_path: Path) -> None:
    """A bag_dir below a regular file: a clear message and exit code 1."""
    p = procs(2)
    blocker = tmp_path / 'file'
    blocker.write_text('not a directory')
    sim = p.sim(f'bag_dir:={blocker / "bag"}')
    assert sim.wait(timeout=25) == 1
    assert 'cannot start' in output(sim)
