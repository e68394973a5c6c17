"""A rosbag2-compatible bag writer (MCAP storage), with no ROS run-time dependency.

:class:`BagWriter` writes pre-serialised (CDR) messages into a bag directory the
way ``ros2 bag record -s mcap`` on Jazzy lays it out::

    <dir>/<dirname>_0.mcap     profile "ros2", zstd/lz4 chunks, full summary
    <dir>/<dirname>_1.mcap     ... one more per split (max_bag_duration / max_bag_size)
    <dir>/metadata.yaml        rosbag2_bagfile_information, version 9

so that ``ros2 bag info/play``, Foxglove, ``mcap`` and ``rosbags`` read it.

Splitting works like rosbag2's ``--max-bag-duration`` / ``--max-bag-size``: the
writer finishes the current file and starts ``<dirname>_<N+1>.mcap`` when it holds
``max_bag_size`` bytes or spans ``max_bag_duration`` of log time (0 disables
either). Every file is a complete MCAP on its own: header, the schemas and
channels of every topic registered so far (same ids in every file), the metadata
records and attachments added so far, its messages, a ``rosbag2`` metadata record
(the bag's metadata.yaml content at the time the file was finished, as rosbag2's
MCAP plugin writes it), summary and footer. metadata.yaml, written by
:meth:`BagWriter.finish`, lists every file in ``relative_file_paths`` and ``files``
(each with its own starting time, duration and message count). The default
limits (:data:`DEFAULT_MAX_BAG_SIZE`, :data:`DEFAULT_MAX_BAG_DURATION`) split by
default, because an mcap Writer keeps an index entry per chunk until its file is
finished: a single file of a long recording grows the writer's memory without
bound, a file per 64 MiB keeps it flat. :func:`bag_files` lists a bag's files in
order (also of a crashed recording, which has no metadata.yaml).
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
``os.fsync``-s it; a file finished by a split is fsync-ed with its summary before
the next one is started. That check runs in :meth:`BagWriter.write` and in
:meth:`BagWriter.flush_if_due`, which a caller with an idle stream should call
periodically (the recorder's writer thread does, every 0.1 s). After a
``SIGKILL`` (or a power loss after the ``fsync``) the file has no summary or
footer (and there is no metadata.yaml), but every earlier file of a split bag is
complete and every closed chunk of the last one is intact: :func:`iter_flushed_messages` (a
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
import math
import os
from pathlib import Path
import re
import struct
import threading
import time
from typing import (Any, BinaryIO, Callable, Dict, Iterator, List, Mapping, Optional, Sequence,
                    Tuple, Union)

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
#: Default ``max_bag_size`` [bytes]: a new file every 64 MiB on disk. It bounds the chunk
#: indexes an mcap Writer keeps for its summary (memory that grows with the chunks of one
#: file): at 1 kHz the simulator's recording (about 0.5 MB/s) starts a file every 2 min.
DEFAULT_MAX_BAG_SIZE = 64 * 1024 * 1024
#: Default ``max_bag_duration`` [s]: a new file every 10 min of log time. It bounds the chunk
#: count of slow recordings, which the crash-safety flush closes once per ``flush_period_s``
#: without ever reaching ``max_bag_size``.
DEFAULT_MAX_BAG_DURATION = 600.0
#: ``rmw`` "infinite" duration [ns] (what Fast DDS reports for unset deadlines etc.).
INFINITE_DURATION_NS = 2 ** 63 - 1
#: rosbag2's starting time of a bag without messages (``time_point::max()``) [ns].
_EMPTY_START_NS = 2 ** 63 - 1
_MAGIC = b'\x89MCAP0\r\n'
#: The clock [s] of the flush deadlines (a module attribute, so tests can replace it).
_monotonic = time.monotonic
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
    except KeyError:  # a nested type (or a primitive) the typestore does not know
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


class _File:
    """One ``.mcap`` file of the bag: its file object, mcap Writer and message span."""

    __slots__ = ('path', 'file', 'stream', 'mcap', 'count', 'first_ns', 'start_ns', 'end_ns')

    def __init__(self, path: Path, compression: Compression, chunk_size: int) -> None:
        try:
            file = open(path, 'xb')  # closed by BagWriter._close_file
        except OSError as err:
            raise BagError(str(path), f'cannot create the file: {err.strerror}') from err
        self.path = path
        self.file = file
        self.stream = _CountingStream(file)
        self.mcap = Writer(self.stream, chunk_size=chunk_size,
                           compression=compression.mcap_type)
        self.count = 0
        self.first_ns = 0                    # log time of the first message (the split rule)
        self.start_ns: Optional[int] = None  # earliest log time
        self.end_ns: Optional[int] = None    # latest log time

    def entry(self) -> Dict[str, Any]:
        """This file's item of metadata.yaml's ``files`` list."""
        return _file_entry(self.path.name, self.count, self.start_ns, self.end_ns)


def _file_entry(name: str, count: int, start_ns: Optional[int],
                end_ns: Optional[int]) -> Dict[str, Any]:
    start = start_ns if count else _EMPTY_START_NS
    duration = end_ns - start_ns if count else 0
    return {'path': name,
            'starting_time': {'nanoseconds_since_epoch': start},
            'duration': {'nanoseconds': duration},
            'message_count': count}


def _check_split_limits(max_bag_duration: float, max_bag_size: int) -> None:
    if (isinstance(max_bag_duration, bool) or not isinstance(max_bag_duration, (int, float))
            or not math.isfinite(max_bag_duration) or max_bag_duration < 0):
        raise ValueError(f'max_bag_duration={max_bag_duration!r} must be a finite number '
                         '>= 0 s (0 = no split by duration)')
    if isinstance(max_bag_size, bool) or not isinstance(max_bag_size, int) or max_bag_size < 0:
        raise ValueError(f'max_bag_size={max_bag_size!r} must be an integer >= 0 bytes '
                         '(0 = no split by size)')


SplitCallback = Callable[[Path, Path], None]


class BagWriter:
    """Writes serialised ROS 2 messages into a new rosbag2 (MCAP) bag directory.

    Lifecycle: construct (creates the directory and the first file), :meth:`start`,
    :meth:`add_topic` per topic, :meth:`write` per message, :meth:`finish` (safe to
    call again). Also a context manager (``start`` on enter, ``finish`` on exit).
    All methods are thread-safe (one lock).

    Splitting (rosbag2's ``max_bagfile_duration`` / ``max_bagfile_size``): before a
    message is written, the current file is finished and ``<name>_<N+1>.mcap`` is
    started if the file holds at least one message and either its closed chunks on
    disk are ``max_bag_size`` bytes or more, or the message's log time is more than
    ``max_bag_duration`` after the file's first message. A file therefore ends up
    larger than ``max_bag_size`` by at most the chunk that crossed the limit (about
    ``chunk_size``, less if compressed) and its summary.

    Args:
        path: requested bag directory; see the module doc for the new-sibling rule.
        compression: chunk compression.
        chunk_size: uncompressed chunk size [bytes] at which a chunk is closed.
        flush_period_s: maximum age [s] of the oldest message in the open chunk before
            the chunk is written and the file is fsync-ed.
        max_bag_duration: split after this span of log time [s] per file; 0 = never
            by duration. Default :data:`DEFAULT_MAX_BAG_DURATION`.
        max_bag_size: split once a file has this many bytes on disk; 0 = never by
            size. Default :data:`DEFAULT_MAX_BAG_SIZE`.
        on_split: called as ``on_split(closed_file, opened_file)`` by the :meth:`write`
            that split the bag, after its message is written (in that thread, holding
            the writer's lock).

    Attributes:
        requested_path: the path asked for.
        path: the bag directory actually written (== ``requested_path`` or a sibling).
        mcap_path: the file being written (``<path>/<path.name>_<N>.mcap``, N from 0);
            after :meth:`finish`, the last file.
        metadata_path: ``<path>/metadata.yaml``.
        message_count: messages written, all files.

    Raises:
        BagError: the directory or file cannot be created (at construction).
        ValueError: an invalid option (the message names it and its limit).
    """

    def __init__(self, path: Union[str, os.PathLike], *,
                 compression: Compression = Compression.ZSTD,
                 chunk_size: int = DEFAULT_CHUNK_SIZE,
                 flush_period_s: float = 1.0,
                 max_bag_duration: float = DEFAULT_MAX_BAG_DURATION,
                 max_bag_size: int = DEFAULT_MAX_BAG_SIZE,
                 on_split: Optional[SplitCallback] = None) -> None:
        if not isinstance(compression, Compression):
            raise ValueError(f'{compression=} is not a biped_gait.bag.Compression')
        if chunk_size <= 0:
            raise ValueError(f'{chunk_size=} must be > 0 bytes')
        if not flush_period_s > 0:
            raise ValueError(f'{flush_period_s=} must be > 0 s')
        _check_split_limits(max_bag_duration, max_bag_size)
        self.compression = compression
        self.chunk_size = int(chunk_size)
        self.flush_period_s = float(flush_period_s)
        self.max_bag_duration = float(max_bag_duration)
        self.max_bag_size = int(max_bag_size)
        self._max_duration_ns = round(self.max_bag_duration * 1e9)
        self._on_split = on_split
        self.requested_path = Path(path)
        self.path = _claim_directory(self.requested_path)
        self.metadata_path = self.path / 'metadata.yaml'
        self._current: Optional[_File] = _File(self._file_path(0), compression,
                                               self.chunk_size)
        self.mcap_path = self._current.path
        self._closed: List[Dict[str, Any]] = []      # metadata.yaml entries of done files
        self._lost: Optional[str] = None             # why there is no current file
        self._lock = threading.RLock()
        self._started = False
        self._finished = False
        self._topics: Dict[str, _Topic] = {}
        self._schemas: Dict[str, int] = {}
        self._schema_data: Dict[str, bytes] = {}
        self._records: List[Callable[[Writer], Any]] = []  # metadata/attachments to repeat
        self._custom_data: Dict[str, str] = {}
        self.message_count = 0
        self._start_ns: Optional[int] = None
        self._end_ns: Optional[int] = None
        # Crash safety bookkeeping (monotonic clock [s]), for the current file.
        self._pending = 0                    # messages in the open chunk
        self._oldest_pending = 0.0           # when the first of them was written
        self._synced_bytes = 0               # stream bytes at the last file flush
        self._last_fsync = _monotonic()

    def _file_path(self, index: int) -> Path:
        return self.path / f'{self.path.name}_{index}.mcap'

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
            self._begin_file(self._current)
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

    @property
    def mcap_paths(self) -> List[Path]:
        """Every file of the bag so far, in order (the last one is being written)."""
        with self._lock:
            paths = [self.path / entry['path'] for entry in self._closed]
            if self._current is not None:
                paths.append(self._current.path)
            return paths

    # -- content --------------------------------------------------------------------------------

    def add_topic(self, name: str, type_name: str, offered_qos: QosProfiles = None,
                  serialization_format: str = MESSAGE_ENCODING,
                  type_hash: Optional[str] = None) -> int:
        """Register a topic (an MCAP channel), and its type's schema on first use.

        Registering the same topic again with the same type returns the same channel.
        Every later file of a split bag repeats the schemas and channels (same ids).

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
            mcap = self._current.mcap
            schema_id = self._schemas.get(type_name)
            if schema_id is None:
                data = full_definition(type_name).encode('utf-8')
                schema_id = self._io(lambda: mcap.register_schema(
                    name=type_name, encoding=SCHEMA_ENCODING, data=data))
                self._schemas[type_name] = schema_id
                self._schema_data[type_name] = data
            if type_hash is None:
                type_hash = _type_hash(type_name)
            topic = _Topic(name, type_name, serialization_format, profiles, type_hash, 0)
            topic.channel_id = self._io(lambda: self._register_channel(mcap, topic))
            self._topics[name] = topic
            return topic.channel_id

    def _register_channel(self, mcap: Writer, topic: _Topic) -> int:
        metadata = {'offered_qos_profiles': qos_profiles_yaml(topic.offered_qos),
                    'topic_type_hash': topic.type_hash}
        return mcap.register_channel(topic=topic.name,
                                     message_encoding=topic.serialization_format,
                                     schema_id=self._schemas[topic.type_name],
                                     metadata=metadata)

    def has_topic(self, name: str) -> bool:
        """Whether ``name`` is registered."""
        return name in self._topics

    def topic_counts(self) -> Dict[str, int]:
        """Messages written so far, per topic (all files)."""
        with self._lock:
            return {name: topic.count for name, topic in self._topics.items()}

    def write(self, topic: str, data: bytes, log_time_ns: int,
              publish_time_ns: Optional[int] = None) -> None:
        """Write one serialised message (into a new file first if a split limit is reached).

        Args:
            topic: a topic registered with :meth:`add_topic`.
            data: the serialised message (CDR with encapsulation header).
            log_time_ns: receive time [ns since the epoch] (rosbag2's ``recv_timestamp``).
            publish_time_ns: send time [ns]; defaults to ``log_time_ns``.

        Raises:
            BagError: unknown topic, not started, finished, or an I/O error (also one
                while splitting: then the bag has no current file, and every later
                write raises too).
        """
        with self._lock:
            self._check_open()
            entry = self._topics.get(topic)
            if entry is None:
                raise BagError(str(self.path), f'write to unregistered topic {topic}')
            log_time_ns = int(log_time_ns)
            publish = log_time_ns if publish_time_ns is None else int(publish_time_ns)
            current = self._current
            split = None
            if current.count and self._split_due(current, log_time_ns):
                split = current.path
                current = self._split()
            try:  # not self._io(): this is the hot path
                current.mcap.add_message(channel_id=entry.channel_id, log_time=log_time_ns,
                                         data=data, publish_time=publish)
            except OSError as err:
                raise BagError(str(current.path),
                               f'write failed: {err.strerror or err}') from err
            entry.count += 1
            self.message_count += 1
            if not current.count:
                current.first_ns = log_time_ns
            current.count += 1
            if current.start_ns is None or log_time_ns < current.start_ns:
                current.start_ns = log_time_ns
            if current.end_ns is None or log_time_ns > current.end_ns:
                current.end_ns = log_time_ns
            if self._start_ns is None or log_time_ns < self._start_ns:
                self._start_ns = log_time_ns
            if self._end_ns is None or log_time_ns > self._end_ns:
                self._end_ns = log_time_ns
            now = _monotonic()
            if current.stream.written != self._synced_bytes:
                # The mcap Writer closed a full chunk (this message is in it).
                self._pending = 0
                self._sync(current, fsync=now - self._last_fsync >= self.flush_period_s)
            else:
                if self._pending == 0:
                    self._oldest_pending = now
                self._pending += 1
                if now - self._oldest_pending >= self.flush_period_s:
                    self._flush_chunk()
            if split is not None and self._on_split is not None:
                self._on_split(split, current.path)

    def _split_due(self, current: _File, log_time_ns: int) -> bool:
        """Whether ``current`` (which has messages) ends before a message at ``log_time_ns``."""
        if self.max_bag_size and current.stream.written >= self.max_bag_size:
            return True
        return bool(self._max_duration_ns
                    and log_time_ns - current.first_ns > self._max_duration_ns)

    def _split(self) -> _File:
        """Finish the current file and start the next; return the new one."""
        old = self._current
        self._current = None
        self._lost = f'splitting after {old.path.name} failed'
        try:
            self._close_file(old, self._info(files=[*self._closed, old.entry()]))
        finally:  # listed also if it could not be finished (its flushed chunks are readable)
            self._closed.append(old.entry())
        new = _File(self._file_path(len(self._closed)), self.compression, self.chunk_size)
        self.mcap_path = new.path
        try:
            self._begin_file(new)
        except BagError:
            new.file.close()
            raise
        _fsync_directory(self.path)
        self._current = new
        self._lost = None
        return new

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Add an MCAP metadata record (string keys and values).

        The record goes into the current file and is repeated in every later file of
        a split bag, so that each file carries it.

        Raises:
            BagError: not started or finished.
            ValueError: a key or value is not a string.
        """
        bad = [k for k, v in data.items() if not isinstance(k, str) or not isinstance(v, str)]
        if bad:
            raise ValueError(f'metadata {name}: keys and values must be str ({bad[0]!r})')
        copy = dict(data)
        self._add_record(lambda mcap: mcap.add_metadata(name=name, data=copy))

    def add_attachment(self, name: str, data: bytes, media_type: str,
                       log_time_ns: Optional[int] = None, create_time_ns: int = 0) -> None:
        """Add an MCAP attachment (a file, e.g. the URDF or the gait parameters).

        Like metadata, the attachment is repeated in every later file of a split bag
        (its bytes are kept in memory until :meth:`finish`).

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
        content = bytes(data)
        create_time = int(create_time_ns)
        self._add_record(lambda mcap: mcap.add_attachment(
            create_time=create_time, log_time=log_time, name=name, media_type=media_type,
            data=content))

    def _add_record(self, record: Callable[[Writer], Any]) -> None:
        with self._lock:
            self._check_open()
            current = self._current
            self._io(lambda: record(current.mcap))
            self._records.append(record)
            self._sync(current, fsync=False)  # the record is written outside the open chunk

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
            if self._started and not self._finished and self._current is not None:
                self._flush_chunk()

    def flush_if_due(self) -> bool:
        """:meth:`flush` if the oldest unwritten message is ``flush_period_s`` old.

        Call it periodically when messages may stop arriving (``write`` checks too).

        Returns:
            Whether a chunk was written.
        """
        with self._lock:
            if (not self._started or self._finished or self._current is None
                    or self._pending == 0
                    or _monotonic() - self._oldest_pending < self.flush_period_s):
                return False
            self._flush_chunk()
            return True

    def _flush_chunk(self) -> None:
        current = self._current
        self._io(current.mcap.flush)
        self._pending = 0
        self._sync(current, fsync=True)

    def _sync(self, current: _File, fsync: bool) -> None:
        def sync() -> None:
            current.file.flush()
            if fsync:
                os.fsync(current.file.fileno())
        self._io(sync)
        self._synced_bytes = current.stream.written
        if fsync:
            self._last_fsync = _monotonic()

    # -- files ----------------------------------------------------------------------------------

    def _begin_file(self, new: _File) -> None:
        """Header, then the schemas, channels, metadata and attachments so far; fsync."""
        mcap = new.mcap
        self._io(lambda: mcap.start(profile=PROFILE, library=LIBRARY))
        for type_name, data in self._schema_data.items():
            schema_id = self._io(lambda: mcap.register_schema(
                name=type_name, encoding=SCHEMA_ENCODING, data=data))
            if schema_id != self._schemas[type_name]:  # the mcap Writer numbers from 1
                raise BagError(str(new.path), f'schema id {schema_id} of {type_name} is not '
                               f'{self._schemas[type_name]}')
        for topic in self._topics.values():
            channel_id = self._io(lambda: self._register_channel(mcap, topic))
            if channel_id != topic.channel_id:
                raise BagError(str(new.path), f'channel id {channel_id} of {topic.name} is '
                               f'not {topic.channel_id}')
        for record in self._records:
            self._io(lambda: record(mcap))
        self._pending = 0
        self._sync(new, fsync=True)

    def _close_file(self, current: _File, info: Dict[str, Any]) -> None:
        """Embed ``info`` (rosbag2 does), write summary and footer, fsync, close."""
        try:
            self._io(lambda: current.mcap.add_metadata(
                name=ROSBAG2_METADATA_NAME, data={'serialized_metadata': dump_yaml(info)}))
            self._io(current.mcap.finish)
            self._sync(current, fsync=True)
        finally:
            current.file.close()

    # -- finish ---------------------------------------------------------------------------------

    def metadata(self) -> Dict[str, Any]:
        """The ``rosbag2_bagfile_information`` content of metadata.yaml (version 9), now."""
        with self._lock:
            return self._info()

    def _info(self, files: Optional[List[Dict[str, Any]]] = None) -> Dict[str, Any]:
        if files is None:
            files = list(self._closed)
            if self._current is not None:
                files.append(self._current.entry())
        whole = _file_entry('', self.message_count, self._start_ns, self._end_ns)
        return {
            'version': METADATA_VERSION,
            'storage_identifier': 'mcap',
            'duration': whole['duration'],
            'starting_time': whole['starting_time'],
            'message_count': self.message_count,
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
            'relative_file_paths': [f['path'] for f in files],
            'files': files,
            'custom_data': dict(self._custom_data) or None,
            'ros_distro': 'jazzy',
        }

    def finish(self) -> None:
        """Finish the current file (MCAP summary, footer), then write metadata.yaml.

        Starts the file first if :meth:`start` was never called, so the result is always
        a valid (possibly empty) bag. Safe to call more than once.

        Raises:
            BagError: an I/O error (the bag may then be incomplete).
        """
        with self._lock:
            if self._finished:
                return
            self._finished = True
            current = self._current
            if current is not None:
                self._current = None
                self._lost = 'the bag is finished'
                try:
                    if not self._started:
                        self._io(lambda: current.mcap.start(profile=PROFILE, library=LIBRARY))
                        self._started = True
                    info = self._info(files=[*self._closed, current.entry()])
                    self._close_file(current, info)
                finally:
                    current.file.close()
                    self._closed.append(current.entry())
            else:
                info = self._info()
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
        if self._current is None:
            raise BagError(str(self.path), f'no file to write into: {self._lost}')

    def _io(self, operation: Callable[[], Any]) -> Any:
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


_FILE_NUMBER = re.compile(r'_(\d+)\.mcap$')


def bag_files(bag: Union[str, os.PathLike]) -> List[Path]:
    """The ``.mcap`` files of a bag directory, in recording order.

    A finished bag lists them in metadata.yaml (``relative_file_paths``); a bag whose
    writer was killed has none, and its ``<name>_<N>.mcap`` files are sorted by N
    (numerically: ``_10`` after ``_9``).

    Args:
        bag: the bag directory, or one ``.mcap`` file (returned alone).

    Returns:
        Paths of the files, in order (those listed in metadata.yaml even if missing).

    Raises:
        BagError: ``bag`` is neither a directory nor a file, its metadata.yaml is not
            a rosbag2 one, or it has no ``.mcap`` file.
    """
    bag = Path(bag)
    if bag.is_file():
        return [bag]
    if not bag.is_dir():
        raise BagError(str(bag), 'not a bag directory or file')
    metadata = bag / 'metadata.yaml'
    if metadata.is_file():
        try:
            info = yaml.safe_load(metadata.read_text(encoding='utf-8'))
            names = info['rosbag2_bagfile_information']['relative_file_paths']
        except (OSError, yaml.YAMLError, KeyError, TypeError) as err:
            raise BagError(str(metadata), f'not a rosbag2 metadata.yaml: {err}') from err
        return [bag / name for name in names]
    numbered = []
    for path in bag.glob('*.mcap'):
        match = _FILE_NUMBER.search(path.name)
        numbered.append((int(match.group(1)) if match else -1, path.name, path))
    if not numbered:
        raise BagError(str(bag), 'no .mcap file in the bag directory')
    return [path for *_, path in sorted(numbered)]
