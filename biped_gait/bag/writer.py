"""A rosbag2-compatible bag writer (MCAP storage), with no ROS run-time dependency.

:class:`BagWriter` writes pre-serialised (CDR) messages into a bag directory the
way ``ros2 bag record -s mcap`` on Jazzy lays it out::

    <dir>/<dirname>_0.mcap     profile "ros2", zstd/lz4 chunks, full summary
    <dir>/<dirname>_1.mcap     ... one more per split (max_bag_duration / max_bag_size)
    <dir>/metadata.yaml        rosbag2_bagfile_information, version 9

so that ``ros2 bag info/play``, Foxglove, ``mcap`` and ``rosbags`` read it. Every
file is a complete MCAP on its own (:mod:`biped_gait.bag.content`: what each one
repeats); when the writer starts the next file is :mod:`biped_gait.bag.split`;
metadata.yaml, written by :meth:`BagWriter.finish`, lists every file
(:mod:`biped_gait.bag.metadata`). The writer never overwrites or appends: if the
requested path exists, it writes into a new timestamped sibling
(:func:`biped_gait.bag.files.claim_directory`); :attr:`BagWriter.path` is where it
actually writes. The directory and the first ``.mcap`` file are created in the
constructor, so an unusable path raises :class:`BagError` there.

Crash safety: an MCAP chunk is written to the file only when it is closed, and
the ``mcap`` library closes chunks only when they reach ``chunk_size``. The
writer also closes the current chunk (``mcap.writer.Writer.flush``) once its
oldest message is ``flush_period_s`` old, flushes the file to the kernel and
``os.fsync``-s it; a file finished by a split is fsync-ed with its summary before
the next one is started. That check runs in :meth:`BagWriter.write` and in
:meth:`BagWriter.flush_if_due`, which a caller with an idle stream should call
periodically (the recorder's writer thread does, every 0.1 s). What a killed
writer leaves is read with :func:`biped_gait.bag.recovery.iter_flushed_messages`.

Timestamps are nanoseconds since the Unix epoch (``time.time_ns()``), as rosbag2
records them.
"""

import os
from pathlib import Path
import threading
import time
from typing import Any, Callable, Dict, List, Mapping, Optional, Union

from biped_gait.bag.content import (attachment_record, BagContent, lookup_type_hash,
                                    MESSAGE_ENCODING, metadata_record, Record)
from biped_gait.bag.files import BagFile, claim_directory, Compression, fsync_directory
from biped_gait.bag.metadata import bag_information, write_metadata_yaml
from biped_gait.bag.qos import normalize_qos_profiles, QosProfiles
from biped_gait.bag.split import DEFAULT_MAX_BAG_DURATION, DEFAULT_MAX_BAG_SIZE, SplitLimits
from biped_gait.exceptions import BagError

#: Default size [bytes] of the uncompressed chunk at which the mcap library closes it.
DEFAULT_CHUNK_SIZE = 1024 * 1024
#: The clock [s] of the flush deadlines (a module attribute, so tests can replace it).
_monotonic = time.monotonic


SplitCallback = Callable[[Path, Path], None]


class BagWriter:
    """Writes serialised ROS 2 messages into a new rosbag2 (MCAP) bag directory.

    Lifecycle: construct (creates the directory and the first file), :meth:`start`,
    :meth:`add_topic` per topic, :meth:`write` per message, :meth:`finish` (safe to
    call again). Also a context manager (``start`` on enter, ``finish`` on exit).
    All methods are thread-safe (one lock).

    Splitting (rosbag2's ``max_bagfile_duration`` / ``max_bagfile_size``): before a
    message, the current file is finished and the next one started when a limit is
    reached (the rule: :class:`~biped_gait.bag.split.SplitLimits`).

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
        self._limits = SplitLimits(max_bag_duration, max_bag_size)
        self.compression = compression
        self.chunk_size = int(chunk_size)
        self.flush_period_s = float(flush_period_s)
        self.max_bag_duration = self._limits.max_bag_duration
        self.max_bag_size = self._limits.max_bag_size
        self._on_split = on_split
        self.requested_path = Path(path)
        self.path = claim_directory(self.requested_path)
        self.metadata_path = self.path / 'metadata.yaml'
        self._current: Optional[BagFile] = BagFile(self._file_path(0), compression,
                                                   self.chunk_size)
        self.mcap_path = self._current.path
        self._closed: List[Dict[str, Any]] = []      # metadata.yaml entries of done files
        self._lost: Optional[str] = None             # why there is no current file
        self._lock = threading.RLock()
        self._started = False
        self._finished = False
        self._content = BagContent()
        self._topics = self._content.topics          # name -> Topic (the same dict)
        self._custom_data: Dict[str, str] = {}
        self.message_count = 0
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

    def _begin_file(self, new: BagFile) -> None:
        """Header, then the schemas, channels, metadata and attachments so far; fsync."""
        new.start()
        self._content.replay(new)
        self._pending = 0
        self._sync(new, fsync=True)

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
            offered_qos: QoS profiles the publishers offer (see
                :func:`~biped_gait.bag.qos.normalize_qos_profiles`).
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
            if type_hash is None:
                type_hash = lookup_type_hash(type_name)
            return self._content.add_topic(self._current, name, type_name, profiles,
                                           serialization_format, type_hash).channel_id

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
            if current.count and self._limits.due(current, log_time_ns):
                split = current.path
                current = self._split()
            try:  # not current.io(): this is the hot path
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

    def _split(self) -> BagFile:
        """Finish the current file and start the next; return the new one."""
        old = self._current
        self._current = None
        self._lost = f'splitting after {old.path.name} failed'
        try:
            old.close(self._info(files=[*self._closed, old.entry()]))
        finally:  # listed also if it could not be finished (its flushed chunks are readable)
            self._closed.append(old.entry())
        new = BagFile(self._file_path(len(self._closed)), self.compression,
                      self.chunk_size)
        self.mcap_path = new.path
        try:
            self._begin_file(new)
        except BagError:
            new.file.close()
            raise
        fsync_directory(self.path)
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
        self._add_record(metadata_record(name, data))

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
        self._add_record(attachment_record(name, data, media_type, log_time, create_time_ns))

    def _add_record(self, record: Record) -> None:
        with self._lock:
            self._check_open()
            current = self._current
            self._content.add_record(current, record)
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
        current.io(current.mcap.flush)
        self._pending = 0
        self._sync(current, fsync=True)

    def _sync(self, current: BagFile, fsync: bool) -> None:
        current.sync(fsync)
        self._synced_bytes = current.stream.written
        if fsync:
            self._last_fsync = _monotonic()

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
        return bag_information(self._topics.values(), files, self._custom_data)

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
                        current.start()
                        self._started = True
                    info = self._info(files=[*self._closed, current.entry()])
                    current.close(info)
                finally:
                    current.file.close()
                    self._closed.append(current.entry())
            else:
                info = self._info()
            write_metadata_yaml(self.metadata_path, info)

    # -- helpers --------------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._finished:
            raise BagError(str(self.path), 'the bag is finished')
        if not self._started:
            raise BagError(str(self.path), 'start() has not been called')
        if self._current is None:
            raise BagError(str(self.path), f'no file to write into: {self._lost}')
