"""Reading a bag back, also after a crash: its files in order, and the messages flushed to disk.

:func:`bag_files` lists the ``.mcap`` files of a bag directory in recording order:
from metadata.yaml's ``relative_file_paths`` when the writer finished, else
(a writer that was killed writes no metadata.yaml) by the number N of
``<name>_<N>.mcap``. After a ``SIGKILL`` (or a power loss after the writer's
``fsync``) every earlier file of a split bag is complete, and the last one has no
summary or footer but every chunk the writer closed is intact:
:func:`iter_flushed_messages` (a streaming read of the complete records, see
:func:`complete_prefix_size`) returns every message up to the last closed chunk.
``mcap.reader.make_reader(f)`` on a seekable truncated file does *not* work: it
looks for the footer at the end of the file and raises
(``McapError``/``EndOfFile``/``InvalidMagic``) or misreads; use
``mcap.reader.NonSeekingReader`` or :func:`iter_flushed_messages`.
"""

import os
from pathlib import Path
import re
import struct
from typing import BinaryIO, Iterator, List, Optional, Tuple, Union

from mcap.exceptions import EndOfFile
from mcap.reader import NonSeekingReader
from mcap.records import Channel, Message, Schema
import yaml

from biped_gait.exceptions import BagError

_MAGIC = b'\x89MCAP0\r\n'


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
