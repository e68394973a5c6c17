"""The recorder node as a real process, over real DDS, writing real files.

Each test uses a ``ROS_DOMAIN_ID`` of its own process slot (100-199, from the pid
and an offset), ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, and kills every
process it starts. Nothing here passes or fails by the wall clock: the tests
assert on message sequences, counts and events, and wait for events with
generous bounded timeouts (a slow host only makes them slower).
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
from typing import Any, Dict, Iterator, List

from helpers.blocked_writer import BlockedWriter
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader as Rosbag2Reader
from rosbags.typesys import get_typestore, Stores
import yaml

from biped_gait.bag import bag_files, BagWriter, iter_flushed_messages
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
        self._pumps = [
            threading.Thread(target=self._pump, args=(self.popen.stdout, self.stdout, True),
                             daemon=True),
            threading.Thread(target=self._pump, args=(self.popen.stderr, self.stderr, False),
                             daemon=True)]
        for pump in self._pumps:
            pump.start()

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
        """Wait for the exit code and the end of its output (bounded by ``timeout`` [s])."""
        code = self.popen.wait(timeout=timeout)
        for pump in self._pumps:  # the pipes are closed: the pumps read to the end
            pump.join(timeout=timeout)
        return code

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


def _read_bag(bag: Path) -> Dict[str, List]:
    """Decoded messages per topic, as (log_time, message), file by file with mcap + mcap_ros2."""
    got: Dict[str, List] = {}
    for mcap_path in bag_files(bag):
        with open(mcap_path, 'rb') as file:
            reader = make_reader(file, decoder_factories=[DecoderFactory()])
            for _, channel, message, decoded in reader.iter_decoded_messages(
                    log_time_order=False):
                got.setdefault(channel.topic, []).append((message.log_time, decoded))
    return got


def _info(bag: Path) -> Dict[str, Any]:
    return yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']


def _index(topic: str, message: object) -> int:
    if topic == '/bench/chatter':
        return int(message.data)
    return int(message.points[0].positions[0])


def _stream_indexes(got: Dict[str, List]) -> Dict[str, List[int]]:
    return {topic: [_index(topic, m) for _, m in got.get(topic, [])] for topic in STREAMS}


@pytest.mark.timeout(240)
@pytest.mark.parametrize('signum', [signal.SIGTERM, signal.SIGINT], ids=['TERM', 'INT'])
def test_signal_gives_a_complete_bag(spawn: Spawner, tmp_path: Path, signum: int) -> None:
    """A late-joining recorder gets the latched message and, on a signal, all N of each stream."""
    spawn.domain(0)
    count = 1000
    publisher = spawn(str(PUBLISHER), '--count', str(count), '--rate', '500', '--ack',
                      '--timeout', '90')
    publisher.expect('LATCHED', timeout=60)
    bag = tmp_path / 'run'
    recorder = _recorder(spawn, bag, INCLUDE, 'flush_period:=0.5')
    sent = json.loads(publisher.expect('SENT', timeout=120))
    assert sent['sent'] == {topic: count for topic in STREAMS}
    ack = publisher.expect('ACK', timeout=120)  # the recorder's ~/stats saw every message
    assert publisher.wait(timeout=60) == 0
    recorder.popen.send_signal(signum)
    assert recorder.wait(timeout=60) == 0, ''.join(recorder.stderr)
    stderr = ''.join(recorder.stderr)
    assert 'Traceback' not in stderr, stderr
    assert json.loads(ack)['/latched'] == 1

    assert [p.name for p in bag_files(bag)] == ['run_0.mcap']  # default limits: no split
    got = _read_bag(bag)
    assert sorted(got) == sorted([*STREAMS, '/latched'])
    assert _stream_indexes(got) == {topic: list(range(count)) for topic in STREAMS}
    for topic in STREAMS:
        times = [t for t, _ in got[topic]]
        assert times == sorted(times)
    assert [m.data for _, m in got['/latched']] == ['late joiners get this']
    assert f'/bench/chatter: received {count}, written {count}, dropped 0' in stderr

    info = _info(bag)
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


@pytest.mark.timeout(240)
def test_split_recording_reads_back_completely(spawn: Spawner, tmp_path: Path) -> None:
    """max_bag_duration splits a 4 s stream into >= 3 files; both readers get all of it."""
    spawn.domain(1)
    count = 2000  # at 500 Hz: at least 4 s of receive times, so >= 3 files of <= 1 s
    publisher = spawn(str(PUBLISHER), '--count', str(count), '--rate', '500', '--ack',
                      '--timeout', '90')
    publisher.expect('LATCHED', timeout=60)
    bag = tmp_path / 'split'
    recorder = _recorder(spawn, bag, INCLUDE, 'flush_period:=0.5', 'max_bag_duration:=1.0')
    publisher.expect('SENT', timeout=120)
    publisher.expect('ACK', timeout=120)
    assert publisher.wait(timeout=60) == 0
    recorder.popen.send_signal(signal.SIGINT)
    assert recorder.wait(timeout=60) == 0, ''.join(recorder.stderr)

    info = _info(bag)
    names = info['relative_file_paths']
    assert len(names) >= 3 and names == [f'split_{n}.mcap' for n in range(len(names))]
    assert ''.join(recorder.stderr).count('bag split: ') == len(names) - 1
    assert info['message_count'] == 2 * count + 1
    # The mcap reader, file by file: each file's statistics are its metadata.yaml entry.
    for entry in info['files']:
        with open(bag / entry['path'], 'rb') as file:
            stats = make_reader(file).get_summary().statistics
        assert entry['message_count'] == stats.message_count
        assert entry['starting_time']['nanoseconds_since_epoch'] == stats.message_start_time
    assert sum(f['message_count'] for f in info['files']) == info['message_count']
    got = _read_bag(bag)
    assert _stream_indexes(got) == {topic: list(range(count)) for topic in STREAMS}
    assert len(got['/latched']) == 1
    # The rosbags reader on the directory.
    store = get_typestore(Stores.ROS2_JAZZY)
    indexes: Dict[str, List[int]] = {topic: [] for topic in STREAMS}
    with Rosbag2Reader(bag) as reader:
        assert reader.message_count == info['message_count']
        for connection, _, raw in reader.messages():
            if connection.topic in STREAMS:
                indexes[connection.topic].append(
                    _index(connection.topic, store.deserialize_cdr(raw, connection.msgtype)))
    assert {t: sorted(v) for t, v in indexes.items()} == \
        {topic: list(range(count)) for topic in STREAMS}


@pytest.mark.timeout(240)
def test_sigkill_in_the_third_file_leaves_two_complete_files(
        spawn: Spawner, tmp_path: Path) -> None:
    """SIGKILL while crash_2.mcap is written: _0 and _1 are complete, _2 a gap-free prefix."""
    spawn.domain(1)
    publisher = spawn(str(PUBLISHER), '--count', '3000', '--rate', '500', '--timeout', '90')
    publisher.expect('LATCHED', timeout=60)
    bag = tmp_path / 'crash'
    recorder = _recorder(spawn, bag, INCLUDE, 'flush_period:=0.2', 'max_bag_duration:=1.0')
    third = bag / 'crash_2.mcap'
    deadline = time.monotonic() + 120  # a bound on the wait, not a pass/fail criterion
    while not _has_flushed_messages(third):
        assert time.monotonic() < deadline, ''.join(recorder.stderr)
        assert recorder.popen.poll() is None, ''.join(recorder.stderr)
        time.sleep(0.05)
    os.kill(recorder.popen.pid, signal.SIGKILL)
    assert recorder.wait(timeout=60) == -signal.SIGKILL
    assert not (bag / 'metadata.yaml').exists()

    files = bag_files(bag)
    assert [p.name for p in files[:3]] == ['crash_0.mcap', 'crash_1.mcap', 'crash_2.mcap']
    indexes: Dict[str, List[int]] = {topic: [] for topic in STREAMS}
    latched = 0
    for path in files[:2]:  # complete: the seeking reader needs the summary and the footer
        with open(path, 'rb') as file:
            reader = make_reader(file, decoder_factories=[DecoderFactory()])
            statistics = reader.get_summary().statistics
            names = yaml.safe_load({m.name: m.metadata for m in reader.iter_metadata()}[
                'rosbag2']['serialized_metadata'])['relative_file_paths']
            read = 0
            for _, channel, _, decoded in reader.iter_decoded_messages(log_time_order=False):
                read += 1
                if channel.topic in STREAMS:
                    indexes[channel.topic].append(_index(channel.topic, decoded))
                else:
                    latched += 1
        assert read == statistics.message_count > 0
        assert names == [p.name for p in files[:files.index(path) + 1]]
    decoder = DecoderFactory()
    prefix = 0
    for schema, channel, message in iter_flushed_messages(files[2]):
        if channel.topic in STREAMS:
            indexes[channel.topic].append(
                _index(channel.topic, decoder.decoder_for('cdr', schema)(message.data)))
            prefix += 1
    assert prefix > 0 and latched == 1
    for topic in STREAMS:  # a gap-free prefix of each stream, across the three files
        assert indexes[topic] == list(range(len(indexes[topic]))), topic
    with pytest.raises(Exception):  # the third file has no footer
        with open(files[2], 'rb') as file:
            list(make_reader(file).iter_messages())


def _has_flushed_messages(path: Path) -> bool:
    try:
        return any(True for _ in iter_flushed_messages(path))
    except FileNotFoundError:
        return False


@pytest.mark.timeout(120)
def test_bad_bag_dir_exits_with_1(spawn: Spawner, tmp_path: Path) -> None:
    """A bag_dir below a regular file is a clear error and exit code 1, not a traceback."""
    spawn.domain(2)
    blocker = tmp_path / 'file'
    blocker.write_text('x')
    recorder = _recorder(spawn, blocker / 'bag')
    assert recorder.wait(timeout=60) == 1
    stderr = ''.join(recorder.stderr)
    assert 'cannot start' in stderr and str(blocker / 'bag') in stderr, stderr
    assert 'Not a directory' in stderr
    assert 'Traceback' not in stderr
    bad = _recorder(spawn, tmp_path / 'ok', 'compression:=brotli')
    assert bad.wait(timeout=60) == 1
    assert not (tmp_path / 'ok').exists()


@pytest.mark.timeout(120)
@pytest.mark.parametrize('param', ['max_bag_size:=-1', 'max_bag_size:=1.5',
                                   'max_bag_duration:=-2.0', 'max_bag_duration:=-2'])
def test_bad_split_limit_exits_with_1(spawn: Spawner, tmp_path: Path, param: str) -> None:
    """A negative or fractional split limit names the parameter and creates no bag."""
    spawn.domain(2)
    recorder = _recorder(spawn, tmp_path / 'bag', param)
    assert recorder.wait(timeout=60) == 1
    stderr = ''.join(recorder.stderr)
    assert 'cannot start' in stderr and param.split(':=')[0] in stderr, stderr
    assert 'Traceback' not in stderr
    assert not (tmp_path / 'bag').exists()


def _context(offset: int) -> Any:
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(_domain(offset)),
               signal_handler_options=SignalHandlerOptions.NO)
    return context


def _spin_until(executor: Any, condition: Any, timeout: float = 60.0) -> None:
    """Spin until ``condition()``; fail after ``timeout`` [s] (a bound, never expected)."""
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, 'condition not reached'
        executor.spin_once(timeout_sec=0.05)


@pytest.mark.timeout(120)
def test_graph_recorder_embedded_with_direct_writes(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """An embedded GraphRecorder records graph topics (log time from its clock) and /tf."""
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from std_msgs.msg import String

    from biped_gait.bag import encode_tf, TF_TYPE
    from biped_gait.ros.graph_recorder import GraphRecorder

    ticks = iter(range(10 ** 6))
    context = _context(3)
    try:
        node = Node('embedding_node', context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        writer = BagWriter(tmp_path / 'embedded', flush_period_s=0.2)
        recorder = GraphRecorder(node, writer, include=['/bench/.*'], discovery_period=0.1,
                                 clock=lambda: T0 + 1000 * next(ticks))
        publisher = node.create_publisher(String, '/bench/embedded', 10)
        unrelated = node.create_publisher(String, '/not_recorded', 10)
        _spin_until(executor, lambda: '/bench/embedded' in recorder.stats)
        _spin_until(executor, lambda: publisher.get_subscription_count() > 0)
        for i in range(20):
            publisher.publish(String(data=str(i)))
            unrelated.publish(String(data='x'))
            assert recorder.write_direct(
                '/tf', TF_TYPE, encode_tf([(T0 + i, 'world', 'base_link', (i, 0, 0),
                                            (0, 0, 0, 1))]), T0 + i)
        _spin_until(executor, lambda: recorder.stats['/bench/embedded'].received >= 20)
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
    got = _read_bag(writer.path)
    assert sorted(got) == ['/bench/embedded', '/tf']
    assert [m.data for _, m in got['/bench/embedded']] == [str(i) for i in range(20)]
    assert [t for t, _ in got['/bench/embedded']] == [T0 + 1000 * k for k in range(20)]
    assert [m.transforms[0].transform.translation.x for _, m in got['/tf']] == \
        [float(i) for i in range(20)]
    assert [t for t, _ in got['/tf']] == [T0 + i for i in range(20)]
    assert {k: v.snapshot() for k, v in recorder.stats.items()} == {
        '/bench/embedded': (20, 20, 0), '/tf': (20, 20, 0)}


@pytest.mark.timeout(120)
def test_default_clock_follows_sim_time(tmp_path: Path,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """Without a clock argument, log times are the node's clock: /clock with use_sim_time."""
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    from biped_gait.ros.graph_recorder import GraphRecorder

    sim_ns = 42_123_456_789  # [ns] of simulated time, far from the wall clock
    context = _context(3)
    try:
        node = Node('sim_time_node', context=context,
                    parameter_overrides=[Parameter('use_sim_time', value=True)])
        source = Node('clock_source', context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        executor.add_node(source)
        clock_pub = source.create_publisher(Clock, '/clock', 10)
        message = Clock()
        message.clock.sec, message.clock.nanosec = divmod(sim_ns, 10 ** 9)

        def on_sim_time() -> bool:
            clock_pub.publish(message)
            return node.get_clock().now().nanoseconds == sim_ns
        _spin_until(executor, on_sim_time)
        writer = BagWriter(tmp_path / 'sim')
        recorder = GraphRecorder(node, writer, include=['/bench/sim'], discovery_period=0.1)
        publisher = source.create_publisher(String, '/bench/sim', 10)
        _spin_until(executor, lambda: publisher.get_subscription_count() > 0)
        for i in range(5):
            publisher.publish(String(data=str(i)))
        _spin_until(executor, lambda: recorder.stats['/bench/sim'].received >= 5)
        recorder.finish()
        node.destroy_node()
        source.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    got = _read_bag(writer.path)
    assert [(t, m.data) for t, m in got['/bench/sim']] == [(sim_ns, str(i)) for i in range(5)]


@pytest.mark.timeout(120)
def test_full_queue_drops_and_counts(tmp_path: Path) -> None:
    """With a 1-message queue and a stuck writer, a burst loses messages; each is counted."""
    import rclpy
    from rclpy.node import Node
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from biped_gait.ros.graph_recorder import GraphRecorder

    context = _context(3)
    try:
        node = Node('queue_test', context=context)
        writer = BlockedWriter(tmp_path / 'burst')
        recorder = GraphRecorder(node, writer, include=['/none'], queue_size=1)
        data = serialize_message(String(data='x' * 100))
        queued = sum(recorder.write_direct('/burst', 'std_msgs/msg/String', data, T0 + i)
                     for i in range(3000))
        writer.release.set()
        recorder.finish()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    received, written, dropped = recorder.stats['/burst'].snapshot()
    # At most one message in the queue and one in the stuck writer's hands.
    assert 1 <= queued <= 2
    assert (received, written, dropped) == (3000, queued, 3000 - queued)
    assert recorder.diagnostics().status[0].level == b'\x01'  # WARN: messages dropped
    assert writer.topic_counts() == {'/burst': written}


@pytest.mark.timeout(120)
def test_counters_are_exact_under_threads(tmp_path: Path) -> None:
    """Concurrent write_direct callers and the writer thread lose no count.

    A read-modify-write with a thread switch point inside (a Python call) fails this
    test; CPython 3.11's bare ``+=`` on an attribute happens to have none, the lock
    makes the counts exact without relying on that.
    """
    import rclpy
    from rclpy.node import Node
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from biped_gait.ros.graph_recorder import GraphRecorder

    previous = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads as often as possible: races show
    context = _context(3)
    threads, per_thread = 4, 5000
    try:
        node = Node('counter_test', context=context)
        writer = BagWriter(tmp_path / 'threads')
        recorder = GraphRecorder(node, writer, include=['/none'], queue_size=100)
        data = serialize_message(String(data='x'))
        recorder.write_direct('/counted', 'std_msgs/msg/String', data, T0)
        queued: List[int] = []

        def burst(k: int) -> None:
            queued.append(sum(recorder.write_direct('/counted', 'std_msgs/msg/String', data,
                                                    T0 + k * per_thread + i + 1)
                              for i in range(per_thread)))
        workers = [threading.Thread(target=burst, args=(k,)) for k in range(threads)]
        for worker in workers:
            worker.start()
        for worker in workers:
            worker.join(timeout=60)
        recorder.finish()
        node.destroy_node()
    finally:
        sys.setswitchinterval(previous)
        rclpy.try_shutdown(context=context)
    received, written, dropped = recorder.stats['/counted'].snapshot()
    assert received == 1 + threads * per_thread
    assert written == 1 + sum(queued) == writer.topic_counts()['/counted']
    assert dropped == received - written


@pytest.mark.timeout(120)
def test_split_parameters_describe_their_ranges(tmp_path: Path) -> None:
    """ros2 param describe shows max_bag_duration [0, 1 year] s and max_bag_size >= 0."""
    import rclpy

    from biped_gait.bag import DEFAULT_MAX_BAG_DURATION, DEFAULT_MAX_BAG_SIZE
    from biped_gait.ros.recorder import Recorder

    # Recorder() uses the default context: init it for this test only.
    rclpy.init(args=['--ros-args', '-p', f'bag_dir:={tmp_path / "described"}'],
               domain_id=int(_domain(3)))
    try:
        node = Recorder()
        duration, size = node.describe_parameters(['max_bag_duration', 'max_bag_size'])
        values = node.get_parameters(['max_bag_duration', 'max_bag_size'])
        node.finish()
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
    assert [v.value for v in values] == [DEFAULT_MAX_BAG_DURATION, DEFAULT_MAX_BAG_SIZE]
    assert duration.read_only and size.read_only
    (span,) = duration.floating_point_range
    assert (span.from_value, span.to_value) == (0.0, 365 * 24 * 3600.0)
    (count,) = size.integer_range
    assert (count.from_value, count.to_value, count.step) == (0, 2 ** 63 - 1, 1)
    assert '0 = never' in duration.description and '0 = never' in size.description


@pytest.mark.timeout(120)
def test_recorder_publishes_its_bag_health_on_diagnostics(tmp_path: Path) -> None:
    """The recorder node reports its bag on /diagnostics: 'recorder: bag', OK, its path."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from biped_gait.ros.recorder import Recorder

    # Recorder() uses the default context: init it for this test only.
    rclpy.init(args=['--ros-args', '-p', f'bag_dir:={tmp_path / "health"}'],
               domain_id=int(_domain(3)))
    got: List[Any] = []
    try:
        node = Recorder()
        listener = Node('diagnostics_listener')
        listener.create_subscription(DiagnosticArray, '/diagnostics', got.append, 10)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        executor.add_node(listener)
        _spin_until(executor, lambda: bool(got))
        path = str(node.writer.path)
        node.finish()
        node.destroy_node()
        listener.destroy_node()
    finally:
        rclpy.try_shutdown()
    (status,) = got[0].status
    assert status.name == 'recorder: bag' and status.level == DiagnosticStatus.OK
    values = {kv.key: kv.value for kv in status.values}
    assert values['bag'] == path and values['dropped'] == '0'


@pytest.mark.timeout(240)
def test_exclude_keeps_a_topic_out_of_the_bag(spawn: Spawner, tmp_path: Path) -> None:
    """``exclude`` (as the README shows it): the excluded topic is not recorded, others are."""
    from diagnostic_msgs.msg import DiagnosticArray
    from helpers.bag_publisher import received_counts
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    spawn.domain(7)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(_domain(7)))
    node = Node('exclude_test_publisher', context=context)
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    kept = node.create_publisher(String, '/bench/kept', qos)
    left_out = node.create_publisher(String, '/bench/left_out', qos)
    received: Dict[str, int] = {}

    node.create_subscription(DiagnosticArray, '/recorder/stats',
                             lambda array: received.update(received_counts(array)), 10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    bag = tmp_path / 'run'
    try:
        recorder = _recorder(spawn, bag, "exclude:=['/bench/left_out', '/rosout']")
        end = time.monotonic() + 120
        while kept.get_subscription_count() == 0 and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        assert kept.get_subscription_count() == 1, ''.join(recorder.stderr)
        for i in range(20):
            kept.publish(String(data=str(i)))
            left_out.publish(String(data=str(i)))
        end = time.monotonic() + 120              # the recorder's counters saw them all
        while received.get('/bench/kept', 0) < 20 and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        assert received.get('/bench/kept') == 20, received
        assert left_out.get_subscription_count() == 0
        recorder.popen.send_signal(signal.SIGINT)
        assert recorder.wait(timeout=60) == 0, ''.join(recorder.stderr)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    got = _read_bag(bag)
    assert '/bench/left_out' not in got and '/rosout' not in got
    assert [m.data for _, m in got['/bench/kept']] == [str(i) for i in range(20)]
