"""The recorder node as a real process, over real DDS, writing real files.

Each test uses its own ``ROS_DOMAIN_ID`` (100-199, from the pid and a per-test
offset), ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, bounded waits, and kills
every process it starts.
"""

import json
import os
from pathlib import Path
import queue
import signal
import subprocess
import sys
import threading
import time
from typing import Dict, Iterator, List

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import pytest
from rosbags.highlevel import AnyReader
import yaml

from biped_gait.bag import iter_flushed_messages
from biped_gait.exceptions import BagError

pytestmark = [pytest.mark.ros, pytest.mark.slow]

REPO = Path(__file__).resolve().parent.parent
PUBLISHER = REPO / 'test' / 'helpers' / 'bag_publisher.py'
STREAMS = ('/bench/chatter', '/bench/trajectory')
INCLUDE = "include:=['/bench/.*', '/latched']"
T0 = 1_700_000_000_000_000_000  # [ns since the epoch]


def _domain(offset: int) -> str:
    return str(100 + (os.getpid() % 25) * 4 + offset)


class Process:
    """A child process whose stdout lines are collected by a thread."""

    def __init__(self, args: List[str], env: Dict[str, str]) -> None:
        self.popen = subprocess.Popen(args, env=env, cwd=REPO, stdout=subprocess.PIPE,
                                      stderr=subprocess.PIPE, text=True,
                                      start_new_session=True)
        self.lines: 'queue.Queue[str]' = queue.Queue()
        self.stdout: List[str] = []
        self.stderr: List[str] = []
        threading.Thread(target=self._pump, args=(self.popen.stdout, self.stdout, True),
                         daemon=True).start()
        threading.Thread(target=self._pump, args=(self.popen.stderr, self.stderr, False),
                         daemon=True).start()

    def _pump(self, stream: object, into: List[str], lines: bool) -> None:
        for line in stream:
            into.append(line)
            if lines:
                self.lines.put(line)

    def expect(self, prefix: str, timeout: float) -> str:
        """The first stdout line starting with ``prefix`` (fails after ``timeout`` [s])."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f'no {prefix!r} line within {timeout} s; stdout:\n'
                                     f'{"".join(self.stdout)}\nstderr:\n{"".join(self.stderr)}')
            try:
                line = self.lines.get(timeout=min(left, 0.2))
            except queue.Empty:
                continue
            if line.startswith(prefix):
                return line[len(prefix):].strip()

    def wait(self, timeout: float) -> int:
        """Wait for the exit code (``subprocess.TimeoutExpired`` after ``timeout`` [s])."""
        return self.popen.wait(timeout=timeout)

    def kill(self) -> None:
        """SIGKILL the process group if it still runs."""
        if self.popen.poll() is None:
            try:
                os.killpg(self.popen.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.popen.wait(timeout=5)


class Spawner:
    """Starts processes in one ROS domain and kills them all at the end of the test."""

    def __init__(self) -> None:
        self.started: List[Process] = []
        self.env: Dict[str, str] = {}

    def domain(self, offset: int) -> None:
        """Start later processes in the domain of ``offset`` (one offset per test)."""
        self.env = dict(os.environ, ROS_DOMAIN_ID=_domain(offset),
                        ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1',
                        PYTHONPATH=os.pathsep.join(filter(None, [
                            str(REPO), os.environ.get('PYTHONPATH')])))

    def __call__(self, *args: str) -> Process:
        """Start ``python *args``."""
        assert self.env, 'call domain() first'
        process = Process([sys.executable, *args], self.env)
        self.started.append(process)
        return process


@pytest.fixture
def spawn() -> Iterator[Spawner]:
    """A :class:`Spawner`; every process it started is killed afterwards."""
    spawner = Spawner()
    yield spawner
    for process in spawner.started:
        process.kill()


def _recorder(spawn: Spawner, bag: Path, *params: str) -> Process:
    args = ['-m', 'biped_gait.ros.recorder', '--ros-args', '-p', f'bag_dir:={bag}']
    for param in params:
        args += ['-p', param]
    return spawn(*args)


def _read_bag(mcap_path: Path) -> Dict[str, List]:
    """Decoded messages per topic, as (log_time, message), with mcap + mcap_ros2."""
    got: Dict[str, List] = {}
    with open(mcap_path, 'rb') as file:
        reader = make_reader(file, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            got.setdefault(channel.topic, []).append((message.log_time, decoded))
    return got


def _index(topic: str, message: object) -> int:
    if topic == '/bench/chatter':
        return int(message.data)
    return int(message.points[0].positions[0])


@pytest.mark.timeout(60)
@pytest.mark.parametrize('signum', [signal.SIGTERM, signal.SIGINT], ids=['TERM', 'INT'])
def test_signal_gives_a_complete_bag(spawn: Spawner, tmp_path: Path, signum: int) -> None:
    """A late-joining recorder gets the latched message and, on a signal, all N of each stream."""
    spawn.domain(0)
    count = 1000
    publisher = spawn(str(PUBLISHER), '--count', str(count), '--rate', '500', '--ack')
    publisher.expect('LATCHED', timeout=20)
    bag = tmp_path / 'run'
    recorder = _recorder(spawn, bag, INCLUDE, 'flush_period:=0.5')
    sent = json.loads(publisher.expect('SENT', timeout=25))
    assert sent['sent'] == {topic: count for topic in STREAMS}
    ack = publisher.expect('ACK', timeout=15)  # the recorder's ~/stats saw every message
    assert publisher.wait(timeout=10) == 0
    recorder.popen.send_signal(signum)
    assert recorder.wait(timeout=15) == 0, ''.join(recorder.stderr)
    stderr = ''.join(recorder.stderr)
    assert 'Traceback' not in stderr, stderr
    assert json.loads(ack)['/latched'] == 1

    mcap_path = bag / 'run_0.mcap'
    got = _read_bag(mcap_path)
    assert sorted(got) == sorted([*STREAMS, '/latched'])
    for topic in STREAMS:
        assert [_index(topic, m) for _, m in got[topic]] == list(range(count)), topic
        times = [t for t, _ in got[topic]]
        assert times == sorted(times)
    assert [m.data for _, m in got['/latched']] == ['late joiners get this']
    assert f'/bench/chatter: received {count}, written {count}, dropped 0' in stderr

    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    assert counts == {'/bench/chatter': count, '/bench/trajectory': count, '/latched': 1}
    assert info['message_count'] == 2 * count + 1
    latched = next(t['topic_metadata'] for t in info['topics_with_message_count']
                   if t['topic_metadata']['name'] == '/latched')
    assert latched['offered_qos_profiles'][0]['durability'] == 'transient_local'
    assert latched['offered_qos_profiles'][0]['reliability'] == 'reliable'
    assert latched['type_description_hash'].startswith('RIHS01_')
    with AnyReader([bag]) as reader:  # metadata.yaml + schemas are consistent for rosbags
        assert sum(1 for _ in reader.messages()) == 2 * count + 1


@pytest.mark.timeout(60)
def test_sigkill_leaves_the_flushed_prefix_readable(spawn: Spawner, tmp_path: Path) -> None:
    """After SIGKILL, messages up to the last flushed chunk read back, without gaps."""
    spawn.domain(1)
    flush_period = 0.5
    publisher = spawn(str(PUBLISHER), '--count', '2000', '--rate', '500')
    publisher.expect('LATCHED', timeout=20)
    bag = tmp_path / 'crash'
    recorder = _recorder(spawn, bag, INCLUDE, f'flush_period:={flush_period}')
    # Kill in the middle of the 4 s stream: the recorder is writing when it dies.
    deadline = time.monotonic() + 25
    mcap_path = bag / 'crash_0.mcap'
    while time.monotonic() < deadline and _stream_bytes(mcap_path) < 20_000:
        time.sleep(0.05)
    time.sleep(1.0)
    kill_ns = time.time_ns()
    os.kill(recorder.popen.pid, signal.SIGKILL)
    assert recorder.wait(timeout=10) == -signal.SIGKILL
    assert not (bag / 'metadata.yaml').exists()

    decoder = DecoderFactory()
    indexes: Dict[str, List[int]] = {}
    last_log_time = 0
    for schema, channel, message in iter_flushed_messages(mcap_path):
        decoded = decoder.decoder_for('cdr', schema)(message.data)
        indexes.setdefault(channel.topic, []).append(
            _index(channel.topic, decoded) if channel.topic in STREAMS else 0)
        last_log_time = max(last_log_time, message.log_time)
    assert len(indexes.get('/latched', [])) == 1
    for topic in STREAMS:
        got = indexes.get(topic, [])
        assert len(got) > 100, {t: len(v) for t, v in indexes.items()}
        assert got == list(range(len(got))), topic  # a gap-free prefix of the stream
    # Nothing older than one flush period (plus the writer's 0.1 s idle poll and slack for
    # a slow VM) is lost.
    assert (kill_ns - last_log_time) * 1e-9 < flush_period + 0.6
    with pytest.raises(Exception):  # the seeking reader needs the footer
        with open(mcap_path, 'rb') as file:
            list(make_reader(file).iter_messages())


def _stream_bytes(path: Path) -> int:
    try:
        return path.stat().st_size
    except FileNotFoundError:
        return 0


@pytest.mark.timeout(30)
def test_bad_bag_dir_exits_with_1(spawn: Spawner, tmp_path: Path) -> None:
    """A bag_dir below a regular file is a clear error and exit code 1, not a traceback."""
    spawn.domain(2)
    blocker = tmp_path / 'file'
    blocker.write_text('x')
    recorder = _recorder(spawn, blocker / 'bag')
    assert recorder.wait(timeout=20) == 1
    time.sleep(0.1)  # let the pump threads read the last output
    stderr = ''.join(recorder.stderr)
    assert 'cannot start' in stderr and str(blocker / 'bag') in stderr, stderr
    assert 'Not a directory' in stderr
    assert 'Traceback' not in stderr
    bad = _recorder(spawn, tmp_path / 'ok', 'compression:=brotli')
    assert bad.wait(timeout=20) == 1
    assert not (tmp_path / 'ok').exists()


@pytest.mark.timeout(40)
def test_graph_recorder_embedded_with_direct_writes(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """An embedded GraphRecorder records graph topics and write_direct()'s /tf messages."""
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import String

    from biped_gait.bag import BagWriter, encode_tf, TF_TYPE
    from biped_gait.ros.recorder import GraphRecorder

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(_domain(3)),
               signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = Node('embedding_node', context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        writer = BagWriter(tmp_path / 'embedded', flush_period_s=0.2)
        recorder = GraphRecorder(node, writer, include=['/bench/.*'], discovery_period=0.1)
        publisher = node.create_publisher(String, '/bench/embedded', 10)
        unrelated = node.create_publisher(String, '/not_recorded', 10)
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and '/bench/embedded' not in recorder.stats:
            executor.spin_once(timeout_sec=0.05)
        assert '/bench/embedded' in recorder.stats
        while time.monotonic() < deadline and publisher.get_subscription_count() == 0:
            executor.spin_once(timeout_sec=0.05)
        for i in range(20):
            publisher.publish(String(data=str(i)))
            unrelated.publish(String(data='x'))
            assert recorder.write_direct(
                '/tf', TF_TYPE, encode_tf([(T0 + i, 'world', 'base_link', (i, 0, 0),
                                            (0, 0, 0, 1))]), T0 + i)
        while time.monotonic() < deadline and recorder.stats['/bench/embedded'].received < 20:
            executor.spin_once(timeout_sec=0.05)
        recorder.add_metadata('run', {'robot': 'paper'})
        status = {s.name: s for s in recorder.diagnostics().status}
        assert set(status) == {'recorder: bag', 'recorder: /bench/embedded', 'recorder: /tf'}
        recorder.finish()
        recorder.finish()
        with pytest.raises(BagError):
            recorder.write_direct('/tf', TF_TYPE, b'', T0)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    got = _read_bag(writer.mcap_path)
    assert sorted(got) == ['/bench/embedded', '/tf']
    assert [m.data for _, m in got['/bench/embedded']] == [str(i) for i in range(20)]
    assert [m.transforms[0].transform.translation.x for _, m in got['/tf']] == \
        [float(i) for i in range(20)]
    assert [t for t, _ in got['/tf']] == [T0 + i for i in range(20)]
    assert {k: (v.received, v.written, v.dropped) for k, v in recorder.stats.items()} == {
        '/bench/embedded': (20, 20, 0), '/tf': (20, 20, 0)}


@pytest.mark.timeout(30)
def test_full_queue_drops_and_counts(tmp_path: Path) -> None:
    """With a 1-message queue, a burst loses messages, and every one is counted."""
    import rclpy
    from rclpy.node import Node
    from rclpy.serialization import serialize_message
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import String

    from biped_gait.bag import BagWriter
    from biped_gait.ros.recorder import GraphRecorder

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(_domain(3)),
               signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = Node('queue_test', context=context)
        writer = BagWriter(tmp_path / 'burst')
        recorder = GraphRecorder(node, writer, include=['/none'], queue_size=1)
        data = serialize_message(String(data='x' * 100))
        queued = sum(recorder.write_direct('/burst', 'std_msgs/msg/String', data, T0 + i)
                     for i in range(3000))
        recorder.finish()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    stats = recorder.stats['/burst']
    assert stats.received == 3000
    assert stats.written == queued and stats.written + stats.dropped == 3000
    assert stats.dropped > 0
    assert recorder.diagnostics().status[0].level == b'\x01'  # WARN: messages dropped
    assert writer.topic_counts() == {'/burst': stats.written}
