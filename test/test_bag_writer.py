"""BagWriter, full_definition and encode_tf against independent readers (mcap_ros2, rosbags)."""

import array
import dataclasses
import gc
import os
from pathlib import Path
import re
import shutil
import signal
import subprocess
import sys
import types
from typing import Any, Dict, List, Tuple

from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from mcap.reader import make_reader
from mcap.records import ChunkIndex
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader as Rosbag2Reader
from rosbags.typesys import get_typestore, Stores
from std_msgs.msg import Header, String
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
import yaml

from biped_gait.bag import (bag_files, BagWriter, Compression, encode_tf, full_definition,
                            iter_flushed_messages, qos_profile, qos_profiles_yaml, TF_TYPE)
from biped_gait.bag import writer as writer_module
from biped_gait.bag.msgdefs import dependencies, nested_types, PRIMITIVE_TYPES, SEPARATOR
from biped_gait.bag.qos import normalize_qos_profiles
from biped_gait.exceptions import BagError

T0 = 1_700_000_000_000_000_000  # [ns since the epoch]
N = 200                          # messages per topic
REPO = Path(__file__).resolve().parent.parent
JOINTS = ['left_hip', 'left_knee', 'left_ankle', 'right_hip', 'right_knee', 'right_ankle']


def _stamp(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _trajectory(i: int) -> JointTrajectory:
    point = JointTrajectoryPoint(positions=[0.1 * i + j for j in range(6)],
                                 velocities=[-0.5 * j for j in range(6)],
                                 accelerations=[float(i)] * 6, effort=[1.5] * 6,
                                 time_from_start=Duration(sec=0, nanosec=2_000_000))
    return JointTrajectory(header=Header(stamp=_stamp(T0 + i), frame_id='base_link'),
                           joint_names=JOINTS, points=[point])


def _diagnostics(i: int) -> DiagnosticArray:
    status = DiagnosticStatus(level=DiagnosticStatus.WARN, name='gait', message=f'tick {i}',
                              hardware_id='sim',
                              values=[KeyValue(key='zmp_margin', value=f'{0.01 * i:.3f}')])
    return DiagnosticArray(header=Header(stamp=_stamp(T0 + i)), status=[status])


def _tf(i: int) -> List[Tuple[int, str, str, Tuple[float, ...], Tuple[float, ...]]]:
    return [(T0 + i, 'world', 'base_link', (0.01 * i, 0.0, 0.9), (0.0, 0.0, 0.0, 1.0)),
            (T0 + i, 'base_link', 'left_thigh', (0.0, 0.1, -0.1), (0.0, 0.38268343, 0.0,
                                                                   0.92387953))]


TOPICS = {  # topic: (type, message factory)
    '/joint_trajectory': ('trajectory_msgs/msg/JointTrajectory', _trajectory),
    '/diagnostics': ('diagnostic_msgs/msg/DiagnosticArray', _diagnostics),
    '/chatter': ('std_msgs/msg/String', lambda i: String(data=f'message {i}')),
}


def _plain(value: Any) -> Any:
    """A message of rclpy, mcap_ros2 or rosbags as nested dicts/lists of Python scalars."""
    if hasattr(type(value), 'get_fields_and_field_types'):
        return {k: _plain(getattr(value, k)) for k in value.get_fields_and_field_types()}
    if dataclasses.is_dataclass(value):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)
                if f.name != '__msgtype__' and not f.name.isupper()}  # no constants
    if isinstance(value, types.SimpleNamespace):
        return {k: _plain(getattr(value, k)) for k in value.__slots__}
    if isinstance(value, bytes) and len(value) == 1:  # an rclpy 'byte' field
        return value[0]
    if isinstance(value, (list, tuple, array.array, np.ndarray, bytes)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


@pytest.fixture(scope='module')
def written(tmp_path_factory: pytest.TempPathFactory) -> Dict[str, Any]:
    """One bag per compression, plus what went into it."""
    bags = {}
    for compression in Compression:
        root = tmp_path_factory.mktemp(compression.value)
        sent: Dict[str, List[Tuple[int, Any]]] = {topic: [] for topic in [*TOPICS, '/tf']}
        with BagWriter(root / 'bag', compression=compression, chunk_size=16 * 1024) as writer:
            for topic, (type_name, _) in TOPICS.items():
                writer.add_topic(topic, type_name, [qos_profile(depth=10)])
            writer.add_topic('/tf', TF_TYPE, [qos_profile(depth=100)])
            for i in range(N):
                for k, (topic, (_, make)) in enumerate(TOPICS.items()):
                    message = make(i)
                    log_time = T0 + 1_000_000 * i + k
                    writer.write(topic, serialize_message(message), log_time)
                    sent[topic].append((log_time, _plain(message)))
                transforms = _tf(i)
                writer.write('/tf', encode_tf(transforms), T0 + 1_000_000 * i + 7)
                sent['/tf'].append((T0 + 1_000_000 * i + 7, transforms))
            writer.add_metadata('gait', {'step_length': '0.4', 'period': '0.8'})
            writer.add_attachment('robot.yaml', b'links: 5\n', 'application/yaml')
        bags[compression] = (writer, sent)
    return bags


def _tf_plain(transforms: List[Tuple]) -> List[Dict[str, Any]]:
    return [{'header': {'stamp': {'sec': s // 1_000_000_000, 'nanosec': s % 1_000_000_000},
                        'frame_id': parent},
             'child_frame_id': child,
             'transform': {'translation': dict(zip('xyz', map(float, t))),
                           'rotation': dict(zip('xyzw', map(float, q)))}}
            for s, parent, child, t, q in transforms]


def _expected(sent: Dict[str, List[Tuple[int, Any]]], topic: str) -> List[Any]:
    if topic == '/tf':
        return [{'transforms': _tf_plain(t)} for _, t in sent[topic]]
    return [m for _, m in sent[topic]]


@pytest.mark.parametrize('compression', list(Compression))
def test_mcap_ros2_reads_back_everything(written: Dict, compression: Compression) -> None:
    """The mcap + mcap_ros2 readers decode every message unchanged, in log-time order."""
    writer, sent = written[compression]
    with open(writer.mcap_path, 'rb') as file:
        reader = make_reader(file, decoder_factories=[DecoderFactory()])
        got: Dict[str, List[Tuple[int, Any]]] = {topic: [] for topic in sent}
        for schema, channel, message, decoded in reader.iter_decoded_messages(
                log_time_order=False):
            assert channel.message_encoding == 'cdr'
            assert schema.encoding == 'ros2msg'
            got[channel.topic].append((message.log_time, _plain(decoded)))
    for topic in sent:
        times = [t for t, _ in got[topic]]
        assert times == [t for t, _ in sent[topic]]
        assert times == sorted(times)
        assert [m for _, m in got[topic]] == _expected(sent, topic)


@pytest.mark.parametrize('compression', list(Compression))
def test_rosbags_reads_the_bag_directory(written: Dict, compression: Compression) -> None:
    """The rosbags AnyReader (metadata.yaml + schemas, no typestore) decodes the same."""
    writer, sent = written[compression]
    with AnyReader([writer.path]) as reader:  # also checks every RIHS01 hash of the schemas
        assert {c.topic: c.msgtype for c in reader.connections} == {
            **{t: v[0] for t, v in TOPICS.items()}, '/tf': TF_TYPE}
        got: Dict[str, List[Tuple[int, Any]]] = {topic: [] for topic in sent}
        for connection, timestamp, raw in reader.messages():
            got[connection.topic].append(
                (timestamp, _plain(reader.deserialize(raw, connection.msgtype))))
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    for topic in sent:
        assert [t for t, _ in got[topic]] == [t for t, _ in sent[topic]]
        assert [m for _, m in got[topic]] == _expected(sent, topic)
    assert qos['/tf'][0].depth == 100


def test_summary_chunks_metadata_and_attachments(written: Dict) -> None:
    """The summary has statistics and indexes; chunks are zstd; metadata/attachments exist."""
    writer, sent = written[Compression.ZSTD]
    with open(writer.mcap_path, 'rb') as file:
        reader = make_reader(file)
        header = reader.get_header()
        summary = reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = {a.name: (a.media_type, a.data) for a in reader.iter_attachments()}
    assert header.profile == 'ros2'
    assert header.library.startswith('biped_gait/')
    stats = summary.statistics
    assert stats.message_count == 4 * N
    assert stats.chunk_count == len(summary.chunk_indexes) > 1
    assert {c.compression for c in summary.chunk_indexes} == {'zstd'}
    assert all(c.message_index_offsets for c in summary.chunk_indexes)
    by_id = {c.id: c.topic for c in summary.channels.values()}
    assert {by_id[k]: v for k, v in stats.channel_message_counts.items()} == {
        topic: N for topic in sent}
    assert {s.name for s in summary.schemas.values()} == {
        *(v[0] for v in TOPICS.values()), TF_TYPE}
    assert metadata['gait'] == {'step_length': '0.4', 'period': '0.8'}
    assert attachments['robot.yaml'] == ('application/yaml', b'links: 5\n')
    for channel in summary.channels.values():
        assert set(channel.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
        assert channel.metadata['topic_type_hash'].startswith('RIHS01_')
        profiles = yaml.safe_load(channel.metadata['offered_qos_profiles'])
        assert profiles[0]['reliability'] == 'reliable'
    # rosbag2 copies metadata.yaml into a 'rosbag2' metadata record.
    assert yaml.safe_load(metadata['rosbag2']['serialized_metadata']) == \
        yaml.safe_load(writer.metadata_path.read_text())['rosbag2_bagfile_information']


@pytest.mark.parametrize('compression', [Compression.LZ4, Compression.NONE])
def test_other_compressions(written: Dict, compression: Compression) -> None:
    """The chunks carry the compression that was asked for."""
    writer, _ = written[compression]
    with open(writer.mcap_path, 'rb') as file:
        chunks = make_reader(file).get_summary().chunk_indexes
    expected = '' if compression is Compression.NONE else compression.value
    assert {c.compression for c in chunks} == {expected}


def test_metadata_yaml_matches_the_summary(written: Dict) -> None:
    """metadata.yaml (rosbag2 version 9) agrees with the MCAP statistics."""
    writer, sent = written[Compression.ZSTD]
    info = yaml.safe_load(writer.metadata_path.read_text())['rosbag2_bagfile_information']
    with open(writer.mcap_path, 'rb') as file:
        summary = make_reader(file).get_summary()
    stats = summary.statistics
    assert list(info) == ['version', 'storage_identifier', 'duration', 'starting_time',
                          'message_count', 'topics_with_message_count', 'compression_format',
                          'compression_mode', 'relative_file_paths', 'files', 'custom_data',
                          'ros_distro']
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    assert info['ros_distro'] == 'jazzy'
    assert info['relative_file_paths'] == [writer.mcap_path.name] == ['bag_0.mcap']
    assert info['message_count'] == stats.message_count
    assert info['starting_time']['nanoseconds_since_epoch'] == stats.message_start_time
    assert info['duration']['nanoseconds'] == stats.message_end_time - stats.message_start_time
    assert info['files'] == [{'path': 'bag_0.mcap',
                              'starting_time': info['starting_time'],
                              'duration': info['duration'],
                              'message_count': stats.message_count}]
    assert (info['compression_format'], info['compression_mode']) == ('', '')
    assert info['custom_data'] is None
    counts = {c.topic: stats.channel_message_counts[c.id] for c in summary.channels.values()}
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert {name: t['message_count'] for name, t in topics.items()} == counts
    for channel in summary.channels.values():
        meta = topics[channel.topic]['topic_metadata']
        assert meta['type'] == summary.schemas[channel.schema_id].name
        assert meta['serialization_format'] == 'cdr'
        assert meta['type_description_hash'] == channel.metadata['topic_type_hash']
        assert meta['offered_qos_profiles'] == yaml.safe_load(
            channel.metadata['offered_qos_profiles'])
        assert list(meta['offered_qos_profiles'][0]) == [
            'history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
            'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions']


def test_schemas_are_complete(written: Dict) -> None:
    """Every non-primitive field type of every block is defined by a block of the schema."""
    writer, _ = written[Compression.ZSTD]
    with open(writer.mcap_path, 'rb') as file:
        schemas = make_reader(file).get_summary().schemas.values()
    for schema in schemas:
        text = schema.data.decode()
        blocks = text.split(f'\n{SEPARATOR}\n')
        names = [schema.name] + [b.partition('\n')[0].removeprefix('MSG: ') for b in blocks[1:]]
        assert all(b.startswith('MSG: ') for b in blocks[1:])
        assert len(set(names)) == len(names)  # each type once
        defined = {_short(n) for n in names}
        for name, block in zip(names, blocks):
            body = block if name == schema.name else block.partition('\n')[2]
            for dep in dependencies(body, name.split('/')[0]):
                assert _short(dep) in defined, f'{schema.name}: {dep} missing'


def _short(name: str) -> str:
    package, *_, short = name.split('/')
    return f'{package}/{short}'


def test_full_definition_layout() -> None:
    """The schema is the .msg text verbatim, then depth-first sorted MSG: blocks."""
    text = full_definition('trajectory_msgs/msg/JointTrajectory')
    source = Path(__file__).resolve().parent.parent / '.venv' / 'share'
    msg = (source / 'trajectory_msgs' / 'msg' / 'JointTrajectory.msg')
    if msg.is_file():
        assert text.startswith(msg.read_text())
    assert re.findall(r'^MSG: (.*)$', text, flags=re.MULTILINE) == [
        'std_msgs/Header', 'builtin_interfaces/Time', 'trajectory_msgs/JointTrajectoryPoint',
        'builtin_interfaces/Duration']
    separators = [line for line in text.splitlines() if set(line) == {'='}]
    assert separators and all(line == '=' * 80 for line in separators)
    assert '\n\n' + '=' * 80 + '\nMSG: std_msgs/Header\n' in text  # the .msg's own newline
    assert full_definition('trajectory_msgs/JointTrajectory') == text
    assert list(nested_types('std_msgs/msg/String')) == ['std_msgs/msg/String']
    assert 'wstring' in PRIMITIVE_TYPES


def test_full_definition_falls_back_to_rosbags() -> None:
    """The TFMessage text (no tf2_msgs wheel) is from rosbags, nested types from .msg."""
    blocks = nested_types(TF_TYPE)
    assert blocks[TF_TYPE] == 'geometry_msgs/TransformStamped[] transforms\n'
    assert list(blocks)[1:] == [
        'geometry_msgs/TransformStamped', 'geometry_msgs/Transform', 'geometry_msgs/Quaternion',
        'geometry_msgs/Vector3', 'std_msgs/Header', 'builtin_interfaces/Time']
    with pytest.raises(BagError, match='no definition of nonexistent_msgs/msg/Foo'):
        full_definition('nonexistent_msgs/msg/Foo')
    with pytest.raises(BagError, match='not a message type name'):
        full_definition('not a type')


def test_encode_tf_round_trip() -> None:
    """encode_tf output decodes (rosbags and mcap_ros2) to the transforms it was given."""
    from mcap_ros2._dynamic import generate_dynamic
    from rosbags.typesys import get_typestore, Stores
    transforms = _tf(3)
    data = encode_tf(transforms)
    assert data[:4] == b'\x00\x01\x00\x00'  # CDR little endian encapsulation
    decoded = get_typestore(Stores.ROS2_JAZZY).deserialize_cdr(data, TF_TYPE)
    assert _plain(decoded) == {'transforms': _tf_plain(transforms)}
    decoder = generate_dynamic(TF_TYPE, full_definition(TF_TYPE))[TF_TYPE]
    assert _plain(decoder(data)) == {'transforms': _tf_plain(transforms)}
    with pytest.raises(ValueError, match='need 4'):
        encode_tf([(0, 'a', 'b', (0, 0, 0), (0, 0, 1))])


def test_finish_twice_is_harmless(tmp_path: Path) -> None:
    """A second finish() changes nothing; writing after finish is an error."""
    writer = BagWriter(tmp_path / 'bag')
    writer.start()
    writer.add_topic('/chatter', 'std_msgs/msg/String')
    writer.write('/chatter', serialize_message(String(data='x')), T0)
    writer.finish()
    before = (writer.mcap_path.read_bytes(), writer.metadata_path.read_bytes())
    writer.finish()
    assert (writer.mcap_path.read_bytes(), writer.metadata_path.read_bytes()) == before
    with pytest.raises(BagError, match='finished'):
        writer.write('/chatter', b'', T0)


def test_misuse_raises_bag_error(tmp_path: Path) -> None:
    """Unregistered topics, writes before start and type conflicts raise BagError."""
    writer = BagWriter(tmp_path / 'bag')
    with pytest.raises(BagError, match='start'):
        writer.add_topic('/chatter', 'std_msgs/msg/String')
    writer.start()
    with pytest.raises(BagError, match='start'):
        writer.start()
    assert writer.add_topic('/a', 'std_msgs/msg/String') == \
        writer.add_topic('/a', 'std_msgs/msg/String')
    with pytest.raises(BagError, match='already has type'):
        writer.add_topic('/a', 'std_msgs/msg/Header')
    with pytest.raises(BagError, match='unregistered topic /b'):
        writer.write('/b', b'', T0)
    with pytest.raises(BagError, match='no definition'):
        writer.add_topic('/c', 'nonexistent_msgs/msg/Foo')
    writer.finish()


def test_empty_bag_is_valid(tmp_path: Path) -> None:
    """A writer finished without start() or messages leaves a readable empty bag."""
    writer = BagWriter(tmp_path / 'bag')
    writer.finish()
    with open(writer.mcap_path, 'rb') as file:
        assert make_reader(file).get_summary().statistics.message_count == 0
    info = yaml.safe_load(writer.metadata_path.read_text())['rosbag2_bagfile_information']
    assert info['message_count'] == 0
    assert info['starting_time']['nanoseconds_since_epoch'] == 2 ** 63 - 1  # as rosbag2
    with AnyReader([writer.path]) as reader:
        assert list(reader.messages()) == []


def test_existing_directory_gets_a_new_sibling(tmp_path: Path) -> None:
    """An existing path (dir or file) is left untouched; the bag goes to <path>_<stamp>[_N]."""
    old = tmp_path / 'recording'
    old.mkdir()
    (old / 'keep.txt').write_text('old data')
    writers = [BagWriter(old) for _ in range(3)]
    paths = [w.path for w in writers]
    for writer in writers:
        writer.finish()
    assert [p.name for p in old.iterdir()] == ['keep.txt']
    assert (old / 'keep.txt').read_text() == 'old data'
    assert len(set(paths)) == 3 and old not in paths
    for path in paths:
        assert path.parent == tmp_path
        assert re.fullmatch(r'recording_\d{8}-\d{6}(_\d+)?', path.name)
        assert (path / f'{path.name}_0.mcap').is_file() and (path / 'metadata.yaml').is_file()
    as_file = tmp_path / 'plainfile'
    as_file.write_text('x')
    writer = BagWriter(as_file)
    writer.finish()
    assert as_file.read_text() == 'x' and writer.path != as_file


def test_new_directory_is_used_as_is(tmp_path: Path) -> None:
    """A path that does not exist (with missing parents) is created and used."""
    writer = BagWriter(tmp_path / 'a' / 'b' / 'run')
    writer.finish()
    assert writer.path == tmp_path / 'a' / 'b' / 'run'
    assert writer.mcap_path == writer.path / 'run_0.mcap'


def test_unwritable_path_raises_at_construction(tmp_path: Path) -> None:
    """A bag path below a regular file raises BagError naming the path and the OS error."""
    blocker = tmp_path / 'file'
    blocker.write_text('not a directory')
    with pytest.raises(BagError) as info:
        BagWriter(blocker / 'bag')
    assert str(blocker / 'bag') in str(info.value)
    assert 'Not a directory' in str(info.value)
    assert blocker.read_text() == 'not a directory'
    with pytest.raises(ValueError):
        BagWriter(tmp_path / 'x', flush_period_s=0)


class FakeClock:
    """A monotonic clock [s] that moves only when told to (replaces the writer's)."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        """The current time [s]."""
        return self.now


@pytest.fixture
def clock(monkeypatch: pytest.MonkeyPatch) -> FakeClock:
    """The writer's flush-deadline clock, under the test's control."""
    fake = FakeClock()
    monkeypatch.setattr(writer_module, '_monotonic', fake)
    return fake


def test_flush_period_makes_the_file_readable_without_finish(tmp_path: Path,
                                                             clock: FakeClock) -> None:
    """After flush_period_s, the chunk is on disk: a copy of the unfinished file reads back."""
    writer = BagWriter(tmp_path / 'bag', flush_period_s=0.25)
    writer.start()
    writer.add_topic('/chatter', 'std_msgs/msg/String')
    for i in range(50):
        writer.write('/chatter', serialize_message(String(data=f'{i}')), T0 + i)
    clock.now += 0.1875  # binary fractions: exact sums
    assert not writer.flush_if_due()  # the open chunk is younger than 0.25 s
    copy = tmp_path / 'crashed.mcap'
    shutil.copy(writer.mcap_path, copy)
    assert sum(1 for _ in iter_flushed_messages(copy)) == 0
    clock.now += 0.0625
    assert writer.flush_if_due()
    shutil.copy(writer.mcap_path, copy)
    messages = [m for _, _, m in iter_flushed_messages(copy)]
    assert [m.log_time for m in messages] == [T0 + i for i in range(50)]
    with pytest.raises(Exception):  # no footer: the seeking reader cannot read it
        with open(copy, 'rb') as file:
            list(make_reader(file).iter_messages())
    # Cut in the middle of the last record: the complete chunks are still read.
    data = copy.read_bytes()
    copy.write_bytes(data[:-3])
    assert sum(1 for _ in iter_flushed_messages(copy)) == 50
    writer.finish()
    assert sum(1 for _ in iter_flushed_messages(writer.mcap_path)) == 50


def test_qos_profiles_normalise() -> None:
    """The rmw enum integers (version 8) and YAML text become rosbag2 version-9 dicts."""
    v8 = [{'history': 1, 'depth': 5, 'reliability': 2, 'durability': 1,
           'deadline': {'sec': 9223372036, 'nsec': 854775807}, 'lifespan': 0,
           'liveliness': 1, 'liveliness_lease_duration': 2 ** 63 - 1,
           'avoid_ros_namespace_conventions': False}]
    profiles = normalize_qos_profiles(v8)
    assert profiles == [{'history': 'keep_last', 'depth': 5, 'reliability': 'best_effort',
                         'durability': 'transient_local',
                         'deadline': {'sec': 9223372036, 'nsec': 854775807},
                         'lifespan': {'sec': 0, 'nsec': 0}, 'liveliness': 'automatic',
                         'liveliness_lease_duration': {'sec': 9223372036, 'nsec': 854775807},
                         'avoid_ros_namespace_conventions': False}]
    assert normalize_qos_profiles(qos_profiles_yaml(profiles)) == profiles
    assert qos_profiles_yaml(None) == '[]'
    with pytest.raises(ValueError, match='reliability'):
        normalize_qos_profiles([{'reliability': 'sometimes'}])


def test_metadata_between_messages_keeps_the_flush_deadline(
        tmp_path: Path, clock: FakeClock) -> None:
    """A metadata record written while a chunk is open does not reset the chunk's age."""
    writer = BagWriter(tmp_path / 'bag', flush_period_s=0.25)
    writer.start()
    writer.add_topic('/chatter', 'std_msgs/msg/String')
    writer.write('/chatter', serialize_message(String(data='a')), T0)
    clock.now += 0.125  # binary fractions: exact sums
    writer.add_metadata('note', {'k': 'v'})
    writer.write('/chatter', serialize_message(String(data='b')), T0 + 1)
    clock.now += 0.125  # 0.25 s after the first message, 0.125 s after the metadata
    assert writer.flush_if_due()
    assert [m.log_time for _, _, m in iter_flushed_messages(writer.mcap_path)] == [T0, T0 + 1]
    writer.finish()


# --- splitting ---------------------------------------------------------------------------------

SPLIT_SIZE = 16 * 1024    # max_bag_size of the split fixture [bytes]
SPLIT_CHUNK = 8 * 1024    # its chunk size [bytes]
SPLIT_N = 600             # messages per topic


def _info(bag: Path) -> Dict[str, Any]:
    return yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']


@pytest.fixture(scope='module')
def split(tmp_path_factory: pytest.TempPathFactory) -> Dict[str, Any]:
    """A bag split by size into several files; metadata and an attachment before and during."""
    root = tmp_path_factory.mktemp('split')
    sent: Dict[str, List[Tuple[int, Any]]] = {topic: [] for topic in TOPICS}
    splits: List[Tuple[Path, Path]] = []
    writer = BagWriter(root / 'bag', chunk_size=SPLIT_CHUNK, max_bag_size=SPLIT_SIZE,
                       max_bag_duration=0, on_split=lambda a, b: splits.append((a, b)))
    added = False
    with writer:
        for topic, (type_name, _) in TOPICS.items():
            writer.add_topic(topic, type_name, [qos_profile(depth=10)])
        writer.add_metadata('gait', {'step_length': '0.4'})
        writer.add_attachment('robot.yaml', b'links: 5\n', 'application/yaml', log_time_ns=T0)
        for i in range(SPLIT_N):
            for k, (topic, (_, make)) in enumerate(TOPICS.items()):
                message = make(i)
                log_time = T0 + 1_000_000 * i + k
                writer.write(topic, serialize_message(message), log_time)
                sent[topic].append((log_time, _plain(message)))
            if len(writer.mcap_paths) == 2 and not added:
                writer.add_metadata('later', {'i': str(i)})
                added = True
    return {'writer': writer, 'sent': sent, 'splits': splits}


def test_split_bag_has_at_least_three_files_listed_in_metadata(split: Dict) -> None:
    """metadata.yaml lists every .mcap of the directory, in order, as relative_file_paths."""
    writer = split['writer']
    info = _info(writer.path)
    names = [f'bag_{n}.mcap' for n in range(len(info['files']))]
    assert len(names) >= 3
    assert info['relative_file_paths'] == [f['path'] for f in info['files']] == names
    assert sorted(p.name for p in writer.path.glob('*.mcap')) == sorted(names)
    assert writer.mcap_paths == [writer.path / n for n in names] == bag_files(writer.path)


def test_split_bag_reads_back_with_the_rosbags_directory_reader(split: Dict) -> None:
    """The rosbags rosbag2 Reader on the directory gets every message once, in order."""
    writer, sent = split['writer'], split['sent']
    store = get_typestore(Stores.ROS2_JAZZY)
    got: Dict[str, List[Tuple[int, Any]]] = {topic: [] for topic in sent}
    with Rosbag2Reader(writer.path) as reader:
        assert reader.message_count == _info(writer.path)['message_count'] == 3 * SPLIT_N
        assert reader.start_time == _info(writer.path)['starting_time'][
            'nanoseconds_since_epoch']
        for connection, timestamp, raw in reader.messages():
            got[connection.topic].append(
                (timestamp, _plain(store.deserialize_cdr(raw, connection.msgtype))))
    for topic in sent:
        assert got[topic] == [(t, m) for t, m in sent[topic]], topic


def test_split_files_read_one_by_one_with_mcap_match_metadata(split: Dict) -> None:
    """Each file is a complete MCAP; its statistics are its metadata.yaml entry; none is lost."""
    writer, sent = split['writer'], split['sent']
    info = _info(writer.path)
    got: Dict[str, List[Tuple[int, Any]]] = {topic: [] for topic in sent}
    for entry in info['files']:
        with open(writer.path / entry['path'], 'rb') as file:
            reader = make_reader(file, decoder_factories=[DecoderFactory()])
            stats = reader.get_summary().statistics
            for _, channel, message, decoded in reader.iter_decoded_messages(
                    log_time_order=False):
                got[channel.topic].append((message.log_time, _plain(decoded)))
        assert entry['message_count'] == stats.message_count > 0
        assert entry['starting_time']['nanoseconds_since_epoch'] == stats.message_start_time
        assert entry['duration']['nanoseconds'] == (stats.message_end_time
                                                    - stats.message_start_time)
    assert sum(f['message_count'] for f in info['files']) == info['message_count']
    assert {t['topic_metadata']['name']: t['message_count']
            for t in info['topics_with_message_count']} == {t: SPLIT_N for t in sent}
    for topic in sent:
        assert got[topic] == sent[topic], topic
    first = min(f['starting_time']['nanoseconds_since_epoch'] for f in info['files'])
    assert info['starting_time']['nanoseconds_since_epoch'] == first == \
        sent['/joint_trajectory'][0][0]


def test_split_files_are_self_contained(split: Dict) -> None:
    """Every file has all schemas and channels (same ids), and the metadata added so far."""
    writer = split['writer']
    names = _info(writer.path)['relative_file_paths']
    channels = []
    for n, name in enumerate(names):
        with open(writer.path / name, 'rb') as file:
            reader = make_reader(file)
            summary = reader.get_summary()
            metadata = {m.name: m.metadata for m in reader.iter_metadata()}
            attachments = [(a.name, a.data) for a in reader.iter_attachments()]
        channels.append({c.id: (c.topic, summary.schemas[c.schema_id].name)
                         for c in summary.channels.values()})
        assert metadata['gait'] == {'step_length': '0.4'}
        assert attachments == [('robot.yaml', b'links: 5\n')]
        embedded = yaml.safe_load(metadata['rosbag2']['serialized_metadata'])
        assert embedded['relative_file_paths'] == names[:n + 1]
    assert all(c == channels[0] for c in channels)
    assert sorted(t for t, _ in channels[0].values()) == sorted(TOPICS)
    # 'later' was added while the second file was written: there and in every later one.
    later = []
    for name in names:
        with open(writer.path / name, 'rb') as file:
            later.append('later' in {m.name for m in make_reader(file).iter_metadata()})
    assert later == [False] + [True] * (len(names) - 1)


def test_split_by_size_follows_the_limit(split: Dict) -> None:
    """Every file but the last reached max_bag_size; none exceeds it by more than a chunk."""
    writer = split['writer']
    sizes = [p.stat().st_size for p in writer.mcap_paths]
    assert all(size >= SPLIT_SIZE for size in sizes[:-1])
    summary_allowance = 16 * 1024  # summary, footer, metadata and attachment records
    assert all(size <= SPLIT_SIZE + SPLIT_CHUNK + summary_allowance for size in sizes)


def test_on_split_reports_each_split(split: Dict) -> None:
    """on_split is called once per split with the finished file and the next one."""
    paths = split['writer'].mcap_paths
    assert split['splits'] == list(zip(paths, paths[1:]))


def test_split_by_duration_follows_rosbag2s_rule(tmp_path: Path) -> None:
    """A file ends before the first message more than max_bag_duration after its first one."""
    writer = BagWriter(tmp_path / 'bag', max_bag_duration=0.25, max_bag_size=0)
    period = 1_000_000  # [ns]
    with writer:
        writer.add_topic('/chatter', 'std_msgs/msg/String')
        for i in range(1000):
            writer.write('/chatter', serialize_message(String(data=str(i))), T0 + i * period)
    spans = []
    for path in writer.mcap_paths:
        with open(path, 'rb') as file:
            spans.append([m.log_time for _, _, m in make_reader(file).iter_messages()])
    assert [t for span in spans for t in span] == [T0 + i * period for i in range(1000)]
    limit = 250_000_000
    for span, following in zip(spans, spans[1:]):
        assert span[-1] - span[0] <= limit < following[0] - span[0]
    assert spans[-1][-1] - spans[-1][0] <= limit


def test_no_split_when_both_limits_are_zero(tmp_path: Path) -> None:
    """max_bag_duration = max_bag_size = 0 keeps one file, however long and large."""
    writer = BagWriter(tmp_path / 'bag', chunk_size=4096, max_bag_duration=0, max_bag_size=0)
    with writer:
        writer.add_topic('/chatter', 'std_msgs/msg/String')
        for i in range(3000):
            writer.write('/chatter', serialize_message(String(data='x' * 100)),
                         T0 + i * 10 ** 9)  # 50 min of log time
    assert [p.name for p in writer.mcap_paths] == ['bag_0.mcap']
    with open(writer.mcap_path, 'rb') as file:
        stats = make_reader(file).get_summary().statistics
    assert stats.message_count == 3000 and stats.chunk_count > 10


@pytest.mark.parametrize('option, value', [
    ('max_bag_size', -1), ('max_bag_size', 1.5), ('max_bag_size', True),
    ('max_bag_duration', -0.5), ('max_bag_duration', float('nan')),
    ('max_bag_duration', float('inf'))])
def test_invalid_split_limits_raise(tmp_path: Path, option: str, value: Any) -> None:
    """A negative, non-finite or wrongly typed split limit is a ValueError naming it."""
    with pytest.raises(ValueError, match=f'{option}=.*>= 0'):
        BagWriter(tmp_path / 'bag', **{option: value})
    assert not (tmp_path / 'bag').exists()


def test_writer_keeps_the_chunk_indexes_of_one_file_only(tmp_path: Path) -> None:
    """The summary indexes of finished files are released (memory stays flat when splitting)."""
    writer = BagWriter(tmp_path / 'bag', compression=Compression.NONE, chunk_size=1024,
                       max_bag_size=16 * 1024, max_bag_duration=0)
    data = serialize_message(String(data='x' * 200))
    live = []
    gc.collect()
    before = sum(isinstance(o, ChunkIndex) for o in gc.get_objects())  # other tests' readers
    with writer:
        writer.add_topic('/chatter', 'std_msgs/msg/String')
        for i in range(4000):
            writer.write('/chatter', data, T0 + i)
            if i % 500 == 499:
                gc.collect()
                live.append(sum(isinstance(o, ChunkIndex) for o in gc.get_objects()) - before)
    files = len(writer.mcap_paths)
    chunks = []
    for path in writer.mcap_paths:
        with open(path, 'rb') as file:
            chunks.append(len(make_reader(file).get_summary().chunk_indexes))
    assert files >= 10
    assert max(live) <= max(chunks) < sum(chunks) / 5


def test_bag_files_orders_a_crashed_bag_numerically(tmp_path: Path) -> None:
    """Without metadata.yaml, bag_files sorts <name>_<N>.mcap by N (_10 after _9)."""
    bag = tmp_path / 'crashed'
    bag.mkdir()
    for n in (0, 10, 2, 1, 11, 9):
        (bag / f'crashed_{n}.mcap').write_bytes(b'')
    assert [p.name for p in bag_files(bag)] == [
        f'crashed_{n}.mcap' for n in (0, 1, 2, 9, 10, 11)]
    (tmp_path / 'empty').mkdir()
    with pytest.raises(BagError, match='no .mcap'):
        bag_files(tmp_path / 'empty')


def test_sigkill_in_the_third_file_leaves_two_complete_files(tmp_path: Path) -> None:
    """A writer process killed while writing _2.mcap leaves _0 and _1 complete and readable."""
    bag = tmp_path / 'killed'
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [
        str(REPO), os.environ.get('PYTHONPATH')])))
    child = subprocess.Popen([sys.executable, str(REPO / 'test' / 'helpers' /
                                                  'bag_split_writer.py'), str(bag)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             env=env)
    try:
        lines = []
        for line in child.stdout:  # ends when the child exits; bounded by the test timeout
            lines.append(line.split())
            if line.startswith('FLUSHED'):
                break
        assert lines and lines[-1][0] == 'FLUSHED', child.stderr.read()
        child.send_signal(signal.SIGKILL)
        assert child.wait(timeout=30) == -signal.SIGKILL
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(timeout=30)
        child.stdout.close()
        child.stderr.close()
    written = int(lines[-1][1])
    assert [line[1:] for line in lines if line[0] == 'SPLIT'] == [
        ['killed_0.mcap', 'killed_1.mcap'], ['killed_1.mcap', 'killed_2.mcap']]
    assert not (bag / 'metadata.yaml').exists()
    files = bag_files(bag)
    assert [p.name for p in files] == ['killed_0.mcap', 'killed_1.mcap', 'killed_2.mcap']
    numbers = []
    for path in files[:2]:  # complete: the seeking reader (summary, footer) works
        with open(path, 'rb') as file:
            reader = make_reader(file, decoder_factories=[DecoderFactory()])
            count = reader.get_summary().statistics.message_count
            got = [int(m.data.split()[0]) for *_, m in reader.iter_decoded_messages()]
            embedded = {m.name: m.metadata for m in reader.iter_metadata()}
        assert len(got) == count > 0
        assert embedded['run'] == {'helper': 'bag_split_writer'}
        numbers += got
    decoder = DecoderFactory()
    third = [int(decoder.decoder_for('cdr', schema)(m.data).data.split()[0])
             for schema, _, m in iter_flushed_messages(files[2])]
    assert third  # the flushed part of the file being written when it died
    assert numbers + third == list(range(written))
