"""A rosbag2-compatible bag writer (MCAP storage), with no ROS run-time dependency.

:class:`BagWriter` writes pre-serialised (CDR) messages into a bag directory the
way ``ros2 bag record -s mcap`` on Jazzy lays it out::

    <dir>/<dirname>_0.mcap     profile "ros2", zstd/lz4 chunks, full summary
    <dir>/metadata.yaml        rosbag2_bagfile_information, version 9

so that ``ros2 bag info/play``, Foxglove, ``mcap`` and ``rosbags`` read it.
Channels have ``message_encoding`` ``cdr``, schemas ``ros2msg`` texts from
:func:`biped_gait.bag.msgdefs.full_definition`, and channel metadata
``offered_qos_profiles`` (the YAML text rosbag2 writes) and ``topic_type_hash``.

Directory policy: the writer never overwrites or appends. If the requested path
exists (file or directory), it writes into a new sibling
``<path>_<YYYYmmdd-HHMMSS>`` (then ``..._1``, ``..._2``, ...); :attr:`BagWriter.path`
is where it actually writes. Creating the directory and the ``.mcap`` file
happens in the constructor, so an unusable path raises :class:`BagError` there.

Crash safety: an MCAP chunk is written to the file only when it is closed, and
the ``mcap`` library closes chunks only when they reach ``chunk_size``. The
writer also closes the current chunk (``mcap.writer.Writer.flush``) once its
oldest message is ``flush_period_s`` old, flushes the file to the kernel and
``os.fsync``-s it. That check runs in :meth:`BagWriter.write` and in
:meth:`BagWriter.flush_if_due`, which a caller with an idle stream should call
periodically (the recorder's writer thread does, every 0.1 s). After a
``SIGKILL`` (or a power loss after the ``fsync``) the file has no summary or
footer, but every closed chunk is intact: :func:`iter_flushed_messages` (a
streaming read that stops at the truncation) returns all messages up to the last
closed chunk. ``mcap.reader.make_reader(f)`` on a seekable truncated file does
*not* work: it looks for the footer at the end of the file and raises
(``McapError``/``EndOfFile``/``InvalidMagic``) or misreads; use
``mcap.reader.NonSeekingReader`` or :func:`iter_flushed_messages`.

Timestamps are nanoseconds since the Unix epoch (``time.time_ns()``), as rosbag2
records them.
"""

import enum
import errno
from importlib.metadata import PackageNotFoundError, version
import os
from pathlib import Path
import struct
import threading
import time
from typing import (Any, BinaryIO, Dict, Iterator, List, Mapping, Optional, Sequence, Tuple,
                    Union)

from mcap.exceptions import EndOfFile
from mcap.reader import NonSeekingReader
from mcap.records import Channel, Message, Schema
from mcap.writer import CompressionType, LIBRARY_IDENTIFIER, Writer
import yaml

from biped_gait.bag.msgdefs import full_definition, jazzy_typestore, SCHEMA_ENCODING
from biped_gait.exceptions import BagError

#: MCAP profile of ROS 2 bags.
PROFILE = 'ros2'
#: Message encoding of every channel (serialised ROS 2 messages).
MESSAGE_ENCODING = 'cdr'
#: rosbag2 metadata.yaml format version written by Jazzy.
METADATA_VERSION = 9
#: Default size [bytes] of the uncompressed chunk at which the mcap library closes it.
DEFAULT_CHUNK_SIZE = 1024 * 1024
#: ``rmw`` "infinite" duration [ns] (what Fast DDS reports for unset deadlines etc.).
INFINITE_DURATION_NS = 2 ** 63 - 1
#: rosbag2's starting time of a bag without messages (``time_point::max()``) [ns].
_EMPTY_START_NS = 2 ** 63 - 1
_MAGIC = b'\x89MCAP0\r\n'
#: Name of the MCAP metadata record into which rosbag2 copies metadata.yaml.
ROSBAG2_METADATA_NAME = 'rosbag2'

try:
    _VERSION = version('biped_gait')
except PackageNotFoundError:  # a source tree that was never installed
    _VERSION = '0.0.0'
#: Header ``library`` field of the MCAP files this module writes.
LIBRARY = f'biped_gait/{_VERSION}; {LIBRARY_IDENTIFIER}'


class Compression(enum.Enum):
    """Compression of the MCAP chunks."""

    NONE = 'none'
    LZ4 = 'lz4'
    ZSTD = 'zstd'

    @property
    def mcap_type(self) -> CompressionType:
        """The matching ``mcap.writer.CompressionType``."""
        return CompressionType[self.name]


# --- QoS profiles in rosbag2's version-9 form --------------------------------------------------

#: Key order of one offered QoS profile (rosbag2's, following rmw_qos_profile_t).
QOS_KEYS = ('history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
            'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions')
#: rmw enum values by index, as rosbag2 (version 9) spells them.
_POLICY_NAMES: Dict[str, Tuple[str, ...]] = {
    'history': ('system_default', 'keep_last', 'keep_all', 'unknown'),
    'reliability': ('system_default', 'reliable', 'best_effort', 'unknown', 'best_available'),
    'durability': ('system_default', 'transient_local', 'volatile', 'unknown',
                   'best_available'),
    'liveliness': ('system_default', 'automatic', 'manual_by_node', 'manual_by_topic',
                   'unknown', 'best_available'),
}
_DURATION_KEYS = ('deadline', 'lifespan', 'liveliness_lease_duration')

QosProfiles = Union[None, str, Sequence[Mapping[str, Any]]]


def qos_profile(*, history: str = 'keep_last', depth: int = 10, reliability: str = 'reliable',
                durability: str = 'volatile', deadline_ns: int = 0, lifespan_ns: int = 0,
                liveliness: str = 'system_default', liveliness_lease_duration_ns: int = 0,
                avoid_ros_namespace_conventions: bool = False) -> Dict[str, Any]:
    """One QoS profile as rosbag2 (metadata version 9) stores it.

    The defaults are rosbag2's default profile (``rmw_qos_profile_default``); a
    duration of 0 is "unspecified", :data:`INFINITE_DURATION_NS` is infinite.

    Args:
        history: ``keep_last``, ``keep_all``, ``system_default`` or ``unknown``.
        depth: history depth [messages].
        reliability: ``reliable``, ``best_effort``, ``system_default``, ...
        durability: ``volatile``, ``transient_local``, ``system_default``, ...
        deadline_ns: deadline [ns].
        lifespan_ns: lifespan [ns].
        liveliness: ``automatic``, ``manual_by_topic``, ``system_default``, ...
        liveliness_lease_duration_ns: lease duration [ns].
        avoid_ros_namespace_conventions: the rmw flag of that name.

    Returns:
        ``{'history': ..., 'depth': ..., ...}`` in rosbag2's key order, durations as
        ``{'sec': s, 'nsec': ns}``.
    """
    return normalize_qos_profile({
        'history': history, 'depth': depth, 'reliability': reliability,
        'durability': durability, 'deadline': deadline_ns, 'lifespan': lifespan_ns,
        'liveliness': liveliness, 'liveliness_lease_duration': liveliness_lease_duration_ns,
        'avoid_ros_namespace_conventions': avoid_ros_namespace_conventions})


def _policy_name(key: str, value: Any) -> str:
    names = _POLICY_NAMES[key]
    if isinstance(value, enum.Enum):  # e.g. rclpy.qos.ReliabilityPolicy.RELIABLE
        value = value.name
    if isinstance(value, bool) or not isinstance(value, (int, str)):
        raise ValueError(f'QoS {key}: {value!r} is neither an rmw enum value nor a name')
    if isinstance(value, int):
        if not 0 <= value < len(names):
            raise ValueError(f'QoS {key}: {value=} outside 0..{len(names) - 1}')
        return names[value]
    name = value.lower()
    if name not in names:
        raise ValueError(f'QoS {key}: {value!r} not one of {", ".join(names)}')
    return name


def _duration(key: str, value: Any) -> Dict[str, int]:
    if isinstance(value, Mapping):
        sec, nsec = int(value['sec']), int(value['nsec'])
    elif isinstance(value, int) and not isinstance(value, bool):
        if value < 0:
            raise ValueError(f'QoS {key}: negative duration {value} ns')
        sec, nsec = divmod(value, 1_000_000_000)
    else:
        raise ValueError(f'QoS {key}: {value!r} is neither nanoseconds nor {{sec, nsec}}')
    return {'sec': sec, 'nsec': nsec}


def normalize_qos_profile(profile: Mapping[str, Any]) -> Dict[str, Any]:
    """One offered QoS profile in rosbag2's version-9 form (names, ``{sec, nsec}``).

    Args:
        profile: any subset of :data:`QOS_KEYS`; policies as rmw enum integers (the
            version 8 form), names (``'reliable'``), or enums with those names;
            durations as ``{'sec', 'nsec'}`` or integer nanoseconds. Missing keys
            take the defaults of :func:`qos_profile`.

    Returns:
        A new dict with every key of :data:`QOS_KEYS`, in that order.

    Raises:
        ValueError: an unknown key or an invalid value.
    """
    unknown = set(profile) - set(QOS_KEYS)
    if unknown:
        raise ValueError(f'QoS profile: unknown keys {", ".join(sorted(unknown))}')
    defaults = {'history': 'keep_last', 'depth': 10, 'reliability': 'reliable',
                'durability': 'volatile', 'deadline': 0, 'lifespan': 0,
                'liveliness': 'system_default', 'liveliness_lease_duration': 0,
                'avoid_ros_namespace_conventions': False}
    merged = {**defaults, **profile}
    result: Dict[str, Any] = {}
    for key in QOS_KEYS:
        value = merged[key]
        if key in _POLICY_NAMES:
            result[key] = _policy_name(key, value)
        elif key in _DURATION_KEYS:
            result[key] = _duration(key, value)
        elif key == 'depth':
            result[key] = int(value)
        else:
            result[key] = bool(value)
    return result


def normalize_qos_profiles(offered: QosProfiles) -> List[Dict[str, Any]]:
    """Offered QoS profiles (a list of dicts, or rosbag2's YAML text) as a list of dicts.

    Raises:
        ValueError: the YAML does not parse to a list of mappings, or a profile is invalid.
    """
    if offered is None:
        return []
    if isinstance(offered, str):
        try:
            loaded = yaml.safe_load(offered) if offered.strip() else []
        except yaml.YAMLError as err:
            raise ValueError(f'offered QoS profiles: not YAML: {err}') from err
        offered = loaded if loaded is not None else []
        if not isinstance(offered, list):
            raise ValueError('offered QoS profiles: the YAML is not a list')
    profiles = []
    for profile in offered:
        if not isinstance(profile, Mapping):
            raise ValueError(f'offered QoS profiles: {profile!r} is not a mapping')
        profiles.append(normalize_qos_profile(profile))
    return profiles


class _Dumper(yaml.SafeDumper):
    """PyYAML dumper that indents sequences and writes null as ``~``, like yaml-cpp."""

    def increase_indent(self, flow: bool = False, indentless: bool = False) -> None:
        return super().increase_indent(flow, False)


_Dumper.add_representer(type(None),
                        lambda dumper, _: dumper.represent_scalar('tag:yaml.org,2002:null', '~'))


def dump_yaml(data: Any) -> str:
    """YAML text in rosbag2's layout (block style, insertion order, indented lists)."""
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=False,
                     allow_unicode=True, width=1 << 16)


def qos_profiles_yaml(profiles: QosProfiles) -> str:
    """The ``offered_qos_profiles`` channel-metadata text rosbag2 (Jazzy) writes.

    Args:
        profiles: as for :func:`normalize_qos_profiles`.

    Returns:
        A YAML list of profiles (``[]`` for none).
    """
    normalized = normalize_qos_profiles(profiles)
    return dump_yaml(normalized).rstrip('\n') if normalized else '[]'


def _type_hash(type_name: str) -> str:
    """RIHS01 hash of a type from the rosbags Jazzy typestore, or '' if it is unknown."""
    store = jazzy_typestore()
    if store is None or type_name not in store.fielddefs:
        return ''
    try:
        return store.hash_rihs01(type_name)
    except Exception:  # rosbags raises KeyError or its TypesysError for unknown nested types
        return ''


# --- The writer --------------------------------------------------------------------------------

class _CountingStream:
    """A binary file wrapper that counts the bytes the mcap Writer hands it."""

    def __init__(self, file: BinaryIO) -> None:
        self.file = file
        self.written = 0

    def write(self, data: bytes) -> int:
        self.written += len(data)
        return self.file.write(data)

    def tell(self) -> int:
        return self.file.tell()

    def flush(self) -> None:
        self.file.flush()


class _Topic:
    """One registered topic (channel)."""

    __slots__ = ('name', 'type_name', 'serialization_format', 'offered_qos', 'type_hash',
                 'channel_id', 'count')

    def __init__(self, name: str, type_name: str, serialization_format: str,
                 offered_qos: List[Dict[str, Any]], type_hash: str, channel_id: int) -> None:
        self.name = name
        self.type_name = type_name
        self.serialization_format = serialization_format
        self.offered_qos = offered_qos
        self.type_hash = type_hash
        self.channel_id = channel_id
        self.count = 0


def _claim_directory(requested: Path) -> Path:
    """Create the bag directory: ``requested`` if new, else a new timestamped sibling.

    Raises:
        BagError: the directory cannot be created.
    """
    if not requested.name or requested.name in ('.', '..'):
        raise BagError(str(requested), 'the bag path needs a final directory name')
    candidates = [requested]
    stamp = time.strftime('%Y%m%d-%H%M%S')
    sibling = requested.with_name(f'{requested.name}_{stamp}')
    candidates.append(sibling)
    candidates += [sibling.with_name(f'{sibling.name}_{n}') for n in range(1, 1000)]
    for candidate in candidates:
        if os.path.lexists(candidate):
            continue
        try:
            candidate.mkdir(parents=True)
        except FileExistsError as err:
            if os.path.lexists(candidate):  # created by someone else meanwhile
                continue
            raise BagError(str(candidate), f'cannot create the directory: {err.strerror} '
                           f'({err.filename})') from err
        except OSError as err:
            raise BagError(str(candidate), f'cannot create the directory: {err.strerror} '
                           f'({err.filename})') from err
        return candidate
    raise BagError(str(requested), 'no free sibling directory name (tried 1000)')


class BagWriter:
    """Writes serialised ROS 2 messages into a new rosbag2 (MCAP) bag directory.

    Lifecycle: construct (creates the directory and the file), :meth:`start`,
    :meth:`add_topic` per topic, :meth:`write` per message, :meth:`finish` (safe to
    call again). Also a context manager (``start`` on enter, ``finish`` on exit).
    All methods are thread-safe (one lock).

    Args:
        path: requested bag directory; see the module doc for the new-sibling rule.
        compression: chunk compression.
        chunk_size: uncompressed chunk size [bytes] at which a chunk is closed.
        flush_period_s: maximum age [s] of the oldest message in the open chunk before
            the chunk is written and the file is fsync-ed.

    Attributes:
        requested_path: the path asked for.
        path: the bag directory actually written (== ``requested_path`` or a sibling).
        mcap_path: ``<path>/<path.name>_0.mcap``.
        metadata_path: ``<path>/metadata.yaml``.

    Raises:
        BagError: the directory or file cannot be created (at construction).
        ValueError: an invalid option.
    """

    def __init__(self, path: Union[str, os.PathLike], *,
                 compression: Compression = Compression.ZSTD,
                 chunk_size: int = DEFAULT_CHUNK_SIZE,
                 flush_period_s: float = 1.0) -> None:
        if not isinstance(compression, Compression):
            raise ValueError(f'{compression=} is not a biped_gait.bag.Compression')
        if chunk_size <= 0:
            raise ValueError(f'{chunk_size=} must be > 0 bytes')
        if not flush_period_s > 0:
            raise ValueError(f'{flush_period_s=} must be > 0 s')
        self.compression = compression
        self.chunk_size = int(chunk_size)
        self.flush_period_s = float(flush_period_s)
        self.requested_path = Path(path)
        self.path = _claim_directory(self.requested_path)
        self.mcap_path = self.path / f'{self.path.name}_0.mcap'
        self.metadata_path = self.path / 'metadata.yaml'
        try:
            file = open(self.mcap_path, 'xb')  # closed by finish()
        except OSError as err:
            raise BagError(str(self.mcap_path),
                           f'cannot create the file: {err.strerror}') from err
        self._file = file
        self._stream = _CountingStream(file)
        self._mcap = Writer(self._stream, chunk_size=self.chunk_size,
                            compression=compression.mcap_type)
        self._lock = threading.RLock()
        self._started = False
        self._finished = False
        self._topics: Dict[str, _Topic] = {}
        self._schemas: Dict[str, int] = {}
        self._custom_data: Dict[str, str] = {}
        self.message_count = 0
        self._start_ns: Optional[int] = None
        self._end_ns: Optional[int] = None
        # Crash safety bookkeeping (monotonic clock [s]).
        self._pending = 0                    # messages in the open chunk
        self._oldest_pending = 0.0           # when the first of them was written
        self._synced_bytes = 0               # stream bytes at the last file flush
        self._last_fsync = time.monotonic()

    # -- lifecycle ------------------------------------------------------------------------------

    def start(self) -> None:
        """Write the MCAP header (profile ``ros2``). Called by ``__enter__``; once only.

        Raises:
            BagError: already started or finished, or the file cannot be written.
        """
        with self._lock:
            if self._finished:
                raise BagError(str(self.path), 'start() after finish()')
            if self._started:
                raise BagError(str(self.path), 'start() called twice')
            self._io(lambda: self._mcap.start(profile=PROFILE, library=LIBRARY))
            self._sync(fsync=True)
            self._started = True

    def __enter__(self) -> 'BagWriter':
        if not self._started:
            self.start()
        return self

    def __exit__(self, *exc_info: Any) -> None:
        self.finish()

    @property
    def started(self) -> bool:
        """Whether :meth:`start` has run."""
        return self._started

    @property
    def finished(self) -> bool:
        """Whether :meth:`finish` has run."""
        return self._finished

    # -- content --------------------------------------------------------------------------------

    def add_topic(self, name: str, type_name: str, offered_qos: QosProfiles = None,
                  serialization_format: str = MESSAGE_ENCODING,
                  type_hash: Optional[str] = None) -> int:
        """Register a topic (an MCAP channel), and its type's schema on first use.

        Registering the same topic again with the same type returns the same channel.

        Args:
            name: topic name, e.g. ``/joint_trajectory``.
            type_name: ``pkg/msg/Name``.
            offered_qos: QoS profiles the publishers offer (see :func:`normalize_qos_profiles`).
            serialization_format: rosbag2's serialisation format (``cdr``).
            type_hash: RIHS01 type hash; None looks it up in the rosbags typestore
                (``''`` if unknown there).

        Returns:
            The MCAP channel id.

        Raises:
            BagError: not started, finished, the topic exists with another type, or the
                type has no message definition.
            ValueError: invalid QoS profiles.
        """
        with self._lock:
            self._check_open()
            topic = self._topics.get(name)
            if topic is not None:
                if topic.type_name != type_name:
                    raise BagError(str(self.path), f'topic {name} already has type '
                                   f'{topic.type_name}, not {type_name}')
                return topic.channel_id
            profiles = normalize_qos_profiles(offered_qos)
            schema_id = self._schemas.get(type_name)
            if schema_id is None:
                text = full_definition(type_name)
                schema_id = self._io(lambda: self._mcap.register_schema(
                    name=type_name, encoding=SCHEMA_ENCODING, data=text.encode('utf-8')))
                self._schemas[type_name] = schema_id
            if type_hash is None:
                type_hash = _type_hash(type_name)
            metadata = {'offered_qos_profiles': qos_profiles_yaml(profiles),
                        'topic_type_hash': type_hash}
            channel_id = self._io(lambda: self._mcap.register_channel(
                topic=name, message_encoding=serialization_format, schema_id=schema_id,
                metadata=metadata))
            self._topics[name] = _Topic(name, type_name, serialization_format, profiles,
                                        type_hash, channel_id)
            return channel_id

    def has_topic(self, name: str) -> bool:
        """Whether ``name`` is registered."""
        return name in self._topics

    def topic_counts(self) -> Dict[str, int]:
        """Messages written so far, per topic."""
        with self._lock:
            return {name: topic.count for name, topic in self._topics.items()}

    def write(self, topic: str, data: bytes, log_time_ns: int,
              publish_time_ns: Optional[int] = None) -> None:
        """Write one serialised message.

        Args:
            topic: a topic registered with :meth:`add_topic`.
            data: the serialised message (CDR with encapsulation header).
            log_time_ns: receive time [ns since the epoch] (rosbag2's ``recv_timestamp``).
            publish_time_ns: send time [ns]; defaults to ``log_time_ns``.

        Raises:
            BagError: unknown topic, not started, finished, or an I/O error.
        """
        with self._lock:
            self._check_open()
            entry = self._topics.get(topic)
            if entry is None:
                raise BagError(str(self.path), f'write to unregistered topic {topic}')
            log_time_ns = int(log_time_ns)
            publish = log_time_ns if publish_time_ns is None else int(publish_time_ns)
            try:  # not self._io(): this is the hot path
                self._mcap.add_message(channel_id=entry.channel_id, log_time=log_time_ns,
                                       data=data, publish_time=publish)
            except OSError as err:
                raise BagError(str(self.mcap_path),
                               f'write failed: {err.strerror or err}') from err
            entry.count += 1
            self.message_count += 1
            if self._start_ns is None or log_time_ns < self._start_ns:
                self._start_ns = log_time_ns
            if self._end_ns is None or log_time_ns > self._end_ns:
                self._end_ns = log_time_ns
            now = time.monotonic()
            if self._stream.written != self._synced_bytes:
                # The mcap Writer closed a full chunk (this message is in it).
                self._pending = 0
                self._sync(fsync=now - self._last_fsync >= self.flush_period_s)
            else:
                if self._pending == 0:
                    self._oldest_pending = now
                self._pending += 1
                if now - self._oldest_pending >= self.flush_period_s:
                    self._flush_chunk()

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Add an MCAP metadata record (string keys and values).

        Raises:
            BagError: not started or finished.
            ValueError: a key or value is not a string.
        """
        bad = [k for k, v in data.items() if not isinstance(k, str) or not isinstance(v, str)]
        if bad:
            raise ValueError(f'metadata {name}: keys and values must be str ({bad[0]!r})')
        with self._lock:
            self._check_open()
            self._io(lambda: self._mcap.add_metadata(name=name, data=dict(data)))
            self._sync(fsync=False)  # the record is written outside the open chunk

    def add_attachment(self, name: str, data: bytes, media_type: str,
                       log_time_ns: Optional[int] = None, create_time_ns: int = 0) -> None:
        """Add an MCAP attachment (a file, e.g. the URDF or the gait parameters).

        Args:
            name: attachment name, e.g. ``biped.urdf``.
            data: its content.
            media_type: e.g. ``application/xml``, ``application/yaml``, ``text/plain``.
            log_time_ns: when it was recorded [ns]; defaults to now.
            create_time_ns: when it was created [ns], 0 if unknown.

        Raises:
            BagError: not started or finished.
        """
        log_time = time.time_ns() if log_time_ns is None else int(log_time_ns)
        with self._lock:
            self._check_open()
            self._io(lambda: self._mcap.add_attachment(
                create_time=int(create_time_ns), log_time=log_time, name=name,
                media_type=media_type, data=bytes(data)))
            self._sync(fsync=False)

    def set_custom_data(self, key: str, value: str) -> None:
        """Set a ``custom_data`` entry of metadata.yaml (written by :meth:`finish`)."""
        if not isinstance(key, str) or not isinstance(value, str):
            raise ValueError(f'custom_data needs str key and value ({key!r}: {value!r})')
        with self._lock:
            self._custom_data[key] = value

    # -- crash safety ---------------------------------------------------------------------------

    def flush(self) -> None:
        """Close the open chunk (if it has messages), write it out and fsync the file."""
        with self._lock:
            if self._started and not self._finished:
                self._flush_chunk()

    def flush_if_due(self) -> bool:
        """:meth:`flush` if the oldest unwritten message is ``flush_period_s`` old.

        Call it periodically when messages may stop arriving (``write`` checks too).

        Returns:
            Whether a chunk was written.
        """
        with self._lock:
            if (not self._started or self._finished or self._pending == 0
                    or time.monotonic() - self._oldest_pending < self.flush_period_s):
                return False
            self._flush_chunk()
            return True

    def _flush_chunk(self) -> None:
        self._io(self._mcap.flush)
        self._pending = 0
        self._sync(fsync=True)

    def _sync(self, fsync: bool) -> None:
        def sync() -> None:
            self._file.flush()
            if fsync:
                os.fsync(self._file.fileno())
        self._io(sync)
        self._synced_bytes = self._stream.written
        if fsync:
            self._last_fsync = time.monotonic()

    # -- finish ---------------------------------------------------------------------------------

    def metadata(self) -> Dict[str, Any]:
        """The ``rosbag2_bagfile_information`` content of metadata.yaml (version 9), now."""
        with self._lock:
            count = self.message_count
            start = self._start_ns if count else _EMPTY_START_NS
            duration = self._end_ns - self._start_ns if count else 0
            name = self.mcap_path.name
            return {
                'version': METADATA_VERSION,
                'storage_identifier': 'mcap',
                'duration': {'nanoseconds': duration},
                'starting_time': {'nanoseconds_since_epoch': start},
                'message_count': count,
                'topics_with_message_count': [{
                    'topic_metadata': {
                        'name': t.name,
                        'type': t.type_name,
                        'serialization_format': t.serialization_format,
                        'offered_qos_profiles': [dict(p) for p in t.offered_qos],
                        'type_description_hash': t.type_hash,
                    },
                    'message_count': t.count,
                } for t in self._topics.values()],
                'compression_format': '',
                'compression_mode': '',
                'relative_file_paths': [name],
                'files': [{
                    'path': name,
                    'starting_time': {'nanoseconds_since_epoch': start},
                    'duration': {'nanoseconds': duration},
                    'message_count': count,
                }],
                'custom_data': dict(self._custom_data) or None,
                'ros_distro': 'jazzy',
            }

    def finish(self) -> None:
        """Write the MCAP summary (statistics, indexes) and footer, then metadata.yaml.

        Starts the file first if :meth:`start` was never called, so the result is always
        a valid (possibly empty) bag. Safe to call more than once.

        Raises:
            BagError: an I/O error (the bag may then be incomplete).
        """
        with self._lock:
            if self._finished:
                return
            self._finished = True
            try:
                if not self._started:
                    self._io(lambda: self._mcap.start(profile=PROFILE, library=LIBRARY))
                    self._started = True
                info = self.metadata()
                self._io(lambda: self._mcap.add_metadata(
                    name=ROSBAG2_METADATA_NAME,
                    data={'serialized_metadata': dump_yaml(info)}))
                self._io(self._mcap.finish)
                self._sync(fsync=True)
            finally:
                self._file.close()
            text = dump_yaml({'rosbag2_bagfile_information': info})
            tmp = self.metadata_path.with_name('.metadata.yaml.tmp')
            try:
                with open(tmp, 'w', encoding='utf-8') as out:
                    out.write(text)
                    out.flush()
                    os.fsync(out.fileno())
                os.replace(tmp, self.metadata_path)
                _fsync_directory(self.path)
            except OSError as err:
                raise BagError(str(self.metadata_path),
                               f'cannot write metadata.yaml: {err.strerror}') from err

    # -- helpers --------------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._finished:
            raise BagError(str(self.path), 'the bag is finished')
        if not self._started:
            raise BagError(str(self.path), 'start() has not been called')

    def _io(self, operation: Any) -> Any:
        """Run ``operation()``, turning OS errors into BagError."""
        try:
            return operation()
        except OSError as err:
            raise BagError(str(self.mcap_path), f'write failed: {err.strerror or err}') from err


def _fsync_directory(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError as err:
        if err.errno not in (errno.EINVAL, errno.EBADF):  # file systems without dir fsync
            raise
    finally:
        os.close(fd)


class _Prefix:
    """Read-only view of the first ``limit`` bytes of a binary file."""

    def __init__(self, file: BinaryIO, limit: int) -> None:
        self._file = file
        self._left = limit

    def read(self, size: int = -1) -> bytes:
        if size < 0 or size > self._left:
            size = self._left
        data = self._file.read(size)
        self._left -= len(data)
        return data


def complete_prefix_size(file: BinaryIO) -> int:
    """Bytes of an MCAP file up to the end of its last complete record.

    Walks the record headers (1-byte opcode, 8-byte length) from after the magic; a
    record that extends past the end of the file (a crashed writer) is not counted.
    """
    size = file.seek(0, os.SEEK_END)
    offset = len(_MAGIC)
    while offset + 9 <= size:
        file.seek(offset + 1)
        (length,) = struct.unpack('<Q', file.read(8))
        end = offset + 9 + length
        if end > size:
            break
        offset = end
    file.seek(0)
    return min(offset, size)


def iter_flushed_messages(mcap_path: Union[str, os.PathLike]
                          ) -> Iterator[Tuple[Optional[Schema], Channel, Message]]:
    """Messages of an MCAP file in file order, also if it was cut off (a crashed writer).

    Reads the complete records only (see :func:`complete_prefix_size`) with
    ``mcap.reader.NonSeekingReader`` and stops quietly where they end: it yields
    every message of the chunks written before a crash, and every message of a
    complete file.

    Args:
        mcap_path: the ``.mcap`` file.

    Yields:
        ``(schema, channel, message)`` tuples, as ``iter_messages`` does.

    Raises:
        McapError: not an MCAP file, or corrupt data inside the complete records.
    """
    with open(mcap_path, 'rb') as file:
        reader = NonSeekingReader(_Prefix(file, complete_prefix_size(file)))
        try:
            yield from reader.iter_messages(log_time_order=False)
        except EndOfFile:
            return
