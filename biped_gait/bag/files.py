"""The files of a bag directory: claiming the directory, and one ``.mcap`` file of a split bag.

:func:`claim_directory` creates the bag directory, never reusing an existing path
(it takes a new timestamped sibling instead). A :class:`BagFile` is one
``<name>_<N>.mcap`` file: its file object (created exclusively), the
``mcap.writer.Writer`` on it, the bytes written so far (what ``max_bag_size``
counts) and the span of log times of its messages, which is its item of
metadata.yaml's ``files`` list (:func:`file_entry`). Closing a file embeds the
bag's metadata.yaml content at that moment as the ``rosbag2`` metadata record
(as rosbag2's MCAP storage plugin does), writes the summary and footer and
fsyncs it. I/O errors become :class:`~biped_gait.exceptions.BagError` naming the file.
"""

import enum
import errno
from importlib.metadata import PackageNotFoundError, version
import os
from pathlib import Path
import time
from typing import Any, BinaryIO, Callable, Dict, Optional, TypeVar

from mcap.writer import CompressionType, LIBRARY_IDENTIFIER, Writer

from biped_gait.bag.rosbag2_yaml import dump_yaml
from biped_gait.exceptions import BagError

#: MCAP profile of ROS 2 bags.
PROFILE = 'ros2'
#: Name of the MCAP metadata record into which rosbag2 copies metadata.yaml.
ROSBAG2_METADATA_NAME = 'rosbag2'
#: rosbag2's starting time of a bag (or file) without messages (``time_point::max()``) [ns].
EMPTY_START_NS = 2 ** 63 - 1

try:
    _VERSION = version('biped_gait')
except PackageNotFoundError:  # a source tree that was never installed
    _VERSION = '0.0.0'
#: Header ``library`` field of the MCAP files this package writes.
LIBRARY = f'biped_gait/{_VERSION}; {LIBRARY_IDENTIFIER}'

_T = TypeVar('_T')


class Compression(enum.Enum):
    """Compression of the MCAP chunks."""

    NONE = 'none'
    LZ4 = 'lz4'
    ZSTD = 'zstd'

    @property
    def mcap_type(self) -> CompressionType:
        """The matching ``mcap.writer.CompressionType``."""
        return CompressionType[self.name]


def claim_directory(requested: Path) -> Path:
    """Create the bag directory: ``requested`` if new, else a new timestamped sibling.

    Args:
        requested: the directory asked for; if it exists (file or directory), the
            first free one of ``<requested>_<YYYYmmdd-HHMMSS>``, then ``..._1``,
            ``..._2``, ... (up to ``_999``) is created instead.

    Returns:
        The directory created.

    Raises:
        BagError: ``requested`` has no final name, the directory cannot be created,
            or no sibling name is free.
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


def fsync_directory(path: Path) -> None:
    """Fsync a directory (its new entries), where the file system supports it.

    Raises:
        OSError: the fsync failed for another reason than no support (EINVAL, EBADF);
            a directory that cannot be opened is skipped.
    """
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # nothing to make durable that this process could see
        return
    try:
        os.fsync(fd)
    except OSError as err:
        if err.errno not in (errno.EINVAL, errno.EBADF):  # file systems without dir fsync
            raise
    finally:
        os.close(fd)


def file_entry(name: str, count: int, start_ns: Optional[int],
               end_ns: Optional[int]) -> Dict[str, Any]:
    """One item of metadata.yaml's ``files`` list (also the whole bag's span, name '').

    Args:
        name: the file name relative to the bag directory.
        count: messages in it.
        start_ns, end_ns: earliest and latest log time [ns since the epoch]; ignored
            (may be None) when ``count`` is 0.

    Returns:
        ``{'path', 'starting_time': {'nanoseconds_since_epoch'}, 'duration':
        {'nanoseconds'}, 'message_count'}``; without messages, rosbag2's
        :data:`EMPTY_START_NS` and duration 0.
    """
    start = start_ns if count else EMPTY_START_NS
    duration = end_ns - start_ns if count else 0
    return {'path': name,
            'starting_time': {'nanoseconds_since_epoch': start},
            'duration': {'nanoseconds': duration},
            'message_count': count}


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


class BagFile:
    """One ``.mcap`` file of the bag: its file object, mcap Writer and message span.

    Args:
        path: the file to create (it must not exist).
        compression: chunk compression.
        chunk_size: uncompressed chunk size [bytes] at which the mcap Writer closes a chunk.

    Attributes:
        path: the file.
        file: its binary file object (closed by :meth:`close`).
        stream: the byte-counting wrapper the mcap Writer writes to
            (``stream.written``: bytes handed to the file so far).
        mcap: the ``mcap.writer.Writer``.
        count: messages written into this file.
        first_ns: log time [ns] of its first message (the duration-split rule).
        start_ns, end_ns: earliest and latest log time [ns], None before a message.

    Raises:
        BagError: the file cannot be created.
    """

    __slots__ = ('path', 'file', 'stream', 'mcap', 'count', 'first_ns', 'start_ns', 'end_ns')

    def __init__(self, path: Path, compression: Compression, chunk_size: int) -> None:
        try:
            file = open(path, 'xb')  # closed by close()
        except OSError as err:
            raise BagError(str(path), f'cannot create the file: {err.strerror}') from err
        self.path = path
        self.file = file
        self.stream = _CountingStream(file)
        self.mcap = Writer(self.stream, chunk_size=chunk_size,
                           compression=compression.mcap_type)
        self.count = 0
        self.first_ns = 0
        self.start_ns: Optional[int] = None
        self.end_ns: Optional[int] = None

    def io(self, operation: Callable[[], _T]) -> _T:
        """Run ``operation()`` (an operation on this file), turning OS errors into BagError.

        Raises:
            BagError: ``operation`` raised an OSError (the message names this file).
        """
        try:
            return operation()
        except OSError as err:
            raise BagError(str(self.path), f'write failed: {err.strerror or err}') from err

    def start(self) -> None:
        """Write the MCAP header (profile ``ros2``).

        Raises:
            BagError: an I/O error.
        """
        self.io(lambda: self.mcap.start(profile=PROFILE, library=LIBRARY))

    def sync(self, fsync: bool) -> None:
        """Flush what the mcap Writer handed over to the kernel; also fsync if ``fsync``.

        Raises:
            BagError: an I/O error.
        """
        def sync() -> None:
            self.file.flush()
            if fsync:
                os.fsync(self.file.fileno())
        self.io(sync)

    def entry(self) -> Dict[str, Any]:
        """This file's item of metadata.yaml's ``files`` list."""
        return file_entry(self.path.name, self.count, self.start_ns, self.end_ns)

    def close(self, info: Dict[str, Any]) -> None:
        """Embed ``info`` as the ``rosbag2`` record, write summary and footer, fsync, close.

        Args:
            info: the bag's ``rosbag2_bagfile_information`` content now (rosbag2's MCAP
                plugin stores it YAML-serialised in each file it finishes).

        Raises:
            BagError: an I/O error (the file object is closed anyway).
        """
        try:
            self.io(lambda: self.mcap.add_metadata(
                name=ROSBAG2_METADATA_NAME, data={'serialized_metadata': dump_yaml(info)}))
            self.io(self.mcap.finish)
            self.sync(fsync=True)
        finally:
            self.file.close()
