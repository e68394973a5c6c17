"""BagWriter, full_definition and encode_tf against independent readers (mcap_ros2, rosbags)."""

import array
import dataclasses
from pathlib import Path
import re
import shutil
import time
import types
from typing import Any, Dict, List, Tuple

from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from std_msgs.msg import Header, String
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
import yaml

from biped_gait.bag import (BagWriter, Compression, encode_tf, full_definition,
                            iter_flushed_messages, qos_profile, qos_profiles_yaml, TF_TYPE)
from biped_gait.bag.msgdefs import dependencies, nested_types, PRIMITIVE_TYPES, SEPARATOR
from biped_gait.bag.writer import normalize_qos_profiles
from biped_gait.exceptions import BagError

T0 = 1_700_000_000_000_000_000  # [ns since the epoch]
N = 200                          # messages per topic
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


def test_flush_period_makes_the_file_readable_without_finish(tmp_path: Path) -> None:
    """After flush_period_s, the chunk is on disk: a copy of the unfinished file reads back."""
    writer = BagWriter(tmp_path / 'bag', flush_period_s=0.2)
    writer.start()
    writer.add_topic('/chatter', 'std_msgs/msg/String')
    for i in range(50):
        writer.write('/chatter', serialize_message(String(data=f'{i}')), T0 + i)
    assert not writer.flush_if_due()  # the open chunk is younger than 0.2 s
    copy = tmp_path / 'crashed.mcap'
    shutil.copy(writer.mcap_path, copy)
    assert sum(1 for _ in iter_flushed_messages(copy)) == 0
    time.sleep(0.25)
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


def test_metadata_between_messages_keeps_the_flush_deadline(tmp_path: Path) -> None:
    """A metadata record written while a chunk is open does not reset the chunk's age."""
    writer = BagWriter(tmp_path / 'bag', flush_period_s=0.2)
    writer.start()
    writer.add_topic('/chatter', 'std_msgs/msg/String')
    writer.write('/chatter', serialize_message(String(data='a')), T0)
    writer.add_metadata('note', {'k': 'v'})
    writer.write('/chatter', serialize_message(String(data='b')), T0 + 1)
    time.sleep(0.25)
    assert writer.flush_if_due()
    assert [m.log_time for _, _, m in iter_flushed_messages(writer.mcap_path)] == [T0, T0 + 1]
    writer.finish()
