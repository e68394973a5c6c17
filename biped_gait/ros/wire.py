"""The wire format of the hot topics: serialised CDR filled from numpy, and read into numpy.

One mechanism for every hot topic (``joint_trajectory``, ``~/zmp``, ``~/com``,
biped_sim's ``joint_states`` and auxiliary topics, ``/clock``): rclpy's own serialiser
gives the bytes and the layout. A prototype message is serialised by
``rclpy.serialization.serialize_message`` with sentinel values in its float64 fields
and header stamp, and the offsets of those values are found in the bytes
(:func:`locate`); :class:`FieldOffsets` says which bytes are alignment padding (rclpy
leaves them uninitialised, they are zeroed) and must agree with the sentinels. A
template then fills many messages at once with one numpy assignment (the gait server
builds 64 ticks per chunk); each template checks its output with
``deserialize_message`` once. Decoding checks the CDR encapsulation header
(:func:`check_encapsulation`). ``JointTrajectory``, whose number of points varies, is
built on this in :mod:`biped_gait.ros.trajectory_wire`. Times in ns; the stamp
helpers apply to messages whose first field is a ``Header`` (or a ``Time``, as
``rosgraph_msgs/Clock``).
"""

import re
import struct
import threading
from typing import Any, Dict, List, Optional, Tuple

from geometry_msgs.msg import PointStamped
import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock

_NS = 1_000_000_000
_TIME = struct.Struct('<iI')
#: Byte offset of header.stamp in a serialised message whose first field is a Header
#: (and of ``clock`` in a serialised Clock): right after the encapsulation header.
STAMP_OFFSET = 4
#: The encapsulation header's representation identifier we write and read: plain CDR,
#: little endian (``00 01``; the two option bytes that follow are not interpreted).
CDR_LE = b'\x00\x01'
# The encapsulation header's first two bytes read as one little-endian word, then the
# stamp (sec, nanosec): what read_stamp unpacks at once.
_HEADER_STAMP = struct.Struct('<H2xiI')
_CDR_LE_WORD = int.from_bytes(CDR_LE, 'little')
_SIZES = {'boolean': 1, 'octet': 1, 'char': 1, 'uint8': 1, 'int8': 1, 'int16': 2,
          'uint16': 2, 'int32': 4, 'uint32': 4, 'float': 4, 'int64': 8, 'uint64': 8,
          'double': 8}
_SEQUENCE = re.compile(r'sequence<(.+?)(?:, ?\d+)?>\Z')
_ARRAY = re.compile(r'(.+)\[(\d+)\]\Z')
_TIME_TYPE = 'builtin_interfaces/Time'


def check_encapsulation(data: bytes, type_name: str) -> None:
    """Raise ValueError unless ``data`` starts with the CDR little-endian header (00 01).

    Args:
        data: a serialised message (encapsulation header, then the CDR body).
        type_name: the expected message type, for the error message.
    """
    if len(data) < 4 or data[0] != 0 or data[1] != 1:
        raise ValueError(f'{type_name}: CDR encapsulation header {bytes(data[:4]).hex(" ")!r} '
                         'is not plain little-endian CDR (00 01 00 00); only that is read')


def set_stamp(buffer: bytearray, ns: int) -> None:
    """Write ``header.stamp`` = ``ns`` [ns since the epoch] into a serialised message."""
    _TIME.pack_into(buffer, STAMP_OFFSET, *divmod(ns, _NS))


def read_stamp(data: bytes) -> int:
    """``header.stamp`` [ns] of a serialised message (raw subscriptions).

    Raises:
        ValueError: not little-endian CDR (the encapsulation header), or too short.
    """
    try:
        kind, sec, nanosec = _HEADER_STAMP.unpack_from(data)
    except struct.error:
        raise ValueError(f'a header-first message has at least 12 bytes, not {len(data)}'
                         ) from None
    if kind != _CDR_LE_WORD:
        check_encapsulation(data, 'header-first message')
    return sec * _NS + nanosec


#: The time [ns] of a serialised ``rosgraph_msgs/Clock`` (its ``clock`` is first).
read_clock = read_stamp


def restamp(data: bytes, ns: int) -> bytes:
    """A serialised message with ``header.stamp`` set to ``ns`` [ns] (header first)."""
    return b''.join((data[:STAMP_OFFSET], _TIME.pack(*divmod(int(ns), _NS)),
                     data[STAMP_OFFSET + 8:]))


def with_stamps(block: np.ndarray, stamps: np.ndarray) -> np.ndarray:
    """Serialised messages (K, size) with ``header.stamp`` of row k = ``stamps[k]`` [ns]."""
    out = block.copy(order='C')                     # one copy, contiguous
    fields = np.empty((len(stamps), 2), dtype='<u4')
    fields[:, 0], fields[:, 1] = np.divmod(np.asarray(stamps, dtype=np.int64), _NS)
    out[:, STAMP_OFFSET:STAMP_OFFSET + 8] = fields.view(np.uint8).reshape(len(stamps), 8)
    return out


def split(block: np.ndarray) -> List[bytes]:
    """One ``bytes`` per row of serialised messages (K, size), what publish() takes."""
    raw = block.tobytes()
    size = block.shape[1]
    return [raw[i:i + size] for i in range(0, len(raw), size)]


def type_name(msg_type: Any) -> str:
    """``pkg/msg/Name`` of a rosidl message class."""
    module = msg_type.__module__.split('.')
    return f'{module[0]}/{module[1]}/{msg_type.__name__}'


class FieldOffsets:
    """Where rclpy's serialiser puts each field of a message object (XCDR1, little endian).

    Fields are aligned to their size relative to the CDR body (after the 4-byte
    encapsulation header); an empty sequence has no padding for its (absent)
    elements. The walk only computes positions, the bytes come from rclpy:
    :func:`locate` checks that the two agree.

    Attributes:
        end: size of the serialised message [bytes], encapsulation header included.
        content: (start, stop) byte ranges holding data; the rest is padding.
        doubles: (owner, field, offset, count) of every float64 field in order
            (count None for a scalar field).
        at: byte offset of every field by path (field names, sequence indices); of a
            sequence's length word for a sequence.
        first: byte offset of the first element of every sequence or array by path.
        time: (Time object, byte offset) of the first ``builtin_interfaces/Time``.
    """

    def __init__(self, msg: Any) -> None:
        self.end = 4
        self.content: List[Tuple[int, int]] = []
        self.doubles: List[Tuple[Any, str, int, Optional[int]]] = []
        self.at: Dict[Tuple, int] = {}
        self.first: Dict[Tuple, int] = {}
        self.time: Optional[Tuple[Any, int]] = None
        self._message(msg, ())

    def _take(self, size: int, count: int = 1) -> int:
        self.end += (4 - self.end) % size
        start = self.end
        self.end += size * count
        self.content.append((start, self.end))
        return start

    def _message(self, msg: Any, path: Tuple) -> None:
        for name, kind in msg.get_fields_and_field_types().items():
            self._field(msg, name, kind, getattr(msg, name), path + (name,))

    def _field(self, owner: Any, name: Optional[str], kind: str, value: Any,
               path: Tuple) -> None:
        sequence, array = _SEQUENCE.match(kind), _ARRAY.match(kind)
        if sequence or array:
            if sequence:
                self.at[path] = self._take(4)
            self._items(owner, name, (sequence or array).group(1), value, path)
        elif kind in _SIZES:
            self.at[path] = self._take(_SIZES[kind])
            if kind == 'double':
                self.doubles.append((owner, name, self.at[path], None))
        elif kind.startswith('string'):
            self.at[path] = self._take(4)
            self._take(1, len(value.encode('utf-8')) + 1)
        elif '/' in kind:
            self.at[path] = self.end
            if kind == _TIME_TYPE and self.time is None:
                self.time = (value, self.end + (4 - self.end) % 4)
            self._message(value, path)
        else:
            raise TypeError(f'{path}: the wire layer has no layout for {kind!r}')

    def _items(self, owner: Any, name: Optional[str], kind: str, values: Any,
               path: Tuple) -> None:
        self.first[path] = self.end
        if kind in _SIZES:
            if len(values):                 # an empty sequence has no padding (Fast-CDR)
                self.first[path] = self._take(_SIZES[kind], len(values))
                if kind == 'double':
                    self.doubles.append((owner, name, self.first[path], len(values)))
            return
        for i, value in enumerate(values):
            self._field(None, None, kind, value, path + (i,))
        if values and path + (0,) in self.at:
            self.first[path] = self.at[path + (0,)]


def _assign(walk: FieldOffsets, values: np.ndarray) -> None:
    """Set the float64 fields found by ``walk`` (in order) from ``values`` (all of them)."""
    k = 0
    for owner, name, _, count in walk.doubles:
        if count is None:
            setattr(owner, name, float(values[k]))
            k += 1
        else:
            setattr(owner, name, values[k:k + count].tolist())
            k += count


class Layout:
    """A serialised message and where its values are, taken from rclpy (see :func:`locate`).

    Attributes:
        data: the message's bytes (uint8), padding zeroed, exact size, stamp 0.
        index: position of every float64 value (in message order) in doubles after the
            4-byte encapsulation header.
        stamp: byte offset of the first ``builtin_interfaces/Time`` (header.stamp).
        walk: the field positions.
    """

    def __init__(self, data: np.ndarray, index: np.ndarray, stamp: Optional[int],
                 walk: FieldOffsets) -> None:
        self.data, self.index, self.stamp, self.walk = data, index, stamp, walk


def locate(msg: Any) -> Layout:
    """The layout of ``msg`` from rclpy's serialiser, its values and stamp as in ``msg``.

    The message is serialised once as it is (the template bytes) and once with
    sentinel values (1e9 + 0.5 + i) in its float64 fields and in its first ``Time``;
    the sentinels are searched for in the bytes and must be exactly where
    :class:`FieldOffsets` puts them.

    Raises:
        RuntimeError: rclpy's bytes do not have the expected layout.
    """
    copy = deserialize_message(serialize_message(msg), type(msg))
    walk = FieldOffsets(copy)
    name = type_name(type(msg))
    raw = serialize_message(copy)
    stamp = None if walk.time is None else walk.time[1]
    expected = np.concatenate([(start - 4) // 8 + np.arange(1 if n is None else n)
                               for _, _, start, n in walk.doubles] or [np.zeros(0, int)])
    sentinels = 1.0e9 + 0.5 + np.arange(len(expected))
    _assign(walk, sentinels)
    if walk.time is not None:
        walk.time[0].sec, walk.time[0].nanosec = 1_234_567_891, 987_654_321
    probe = serialize_message(copy)
    # Only up to the message's end: rclpy's buffer can hold stale bytes after it.
    words = np.frombuffer(probe, dtype='<f8', count=(min(walk.end, len(probe)) - 4) // 8,
                          offset=4)
    found = np.flatnonzero(np.isin(words, sentinels))
    if (len(raw) < walk.end or raw[:2] != CDR_LE or not np.array_equal(found, expected)
            or not np.array_equal(words[found], sentinels)
            or any(start % 8 != 4 for _, _, start, _ in walk.doubles)
            or (stamp is not None and probe.find(_TIME.pack(1_234_567_891, 987_654_321))
                != stamp)):
        raise RuntimeError(f"cannot locate the fields of {name} in rclpy's serialisation")
    data = np.frombuffer(raw, dtype=np.uint8, count=walk.end).copy()
    mask = np.zeros(walk.end, dtype=bool)
    mask[:4] = True
    for start, stop in walk.content:
        mask[start:stop] = True
    data[~mask] = 0
    if stamp is not None:
        data[stamp:stamp + 8] = 0
    return Layout(data, expected.astype(np.intp), stamp, walk)


class MessageBlock:
    """Serialised messages of one layout, many at once: values written through a view.

    Every double sits at 4 + 8 i (the CDR body is aligned after the 4-byte
    encapsulation header), so the values are written through a float64 view of a
    buffer padded to whole doubles.
    """

    def __init__(self, data: np.ndarray, index: np.ndarray) -> None:
        self.template = data
        self.size = len(data)
        self._width = 4 + 8 * -(-(self.size - 4) // 8)
        self._padded = np.zeros(self._width, dtype=np.uint8)
        self._padded[:self.size] = data
        self._index = index
        # Consecutive doubles (a Point, a Pose) are written as one run of bytes (faster).
        contiguous = 0 < len(index) <= 64 and bool(np.all(np.diff(index) == 1))
        self._run = slice(4 + 8 * int(index[0]), 4 + 8 * (int(index[0]) + len(index))) \
            if contiguous else None

    def _fill(self, values: np.ndarray) -> np.ndarray:
        """Messages (K, size) uint8 from values (K, ...) (flattened in message order)."""
        out = np.empty((len(values), self._width), dtype=np.uint8)
        out[:] = self._padded
        if self._run is not None:
            out[:, self._run] = np.ascontiguousarray(values, dtype='<f8').view(
                np.uint8).reshape(len(values), -1)
        else:
            out[:, 4:].view('<f8')[:, self._index] = values.reshape(len(values), -1)
        return out if self._width == self.size else out[:, :self.size]


class MessageTemplate(MessageBlock):
    """Serialised messages of one type and fixed layout, filled from numpy (hot path).

    The layout comes from rclpy's own serialiser (:func:`locate`); :meth:`build` copies
    the bytes and writes the values and the stamp, :meth:`block` fills many messages at
    once. The constructor checks the result with :meth:`verify`. About 3 us per message
    instead of ~35 us for a message object.

    Args:
        msg: a message whose first ``count`` float64 values (in serialisation order)
            are to be filled; its other fields are fixed. Its stamp is its first
            ``builtin_interfaces/Time`` (``header.stamp``).
        count: number of values.

    Raises:
        RuntimeError: the layout cannot be determined or does not round-trip.
    """

    def __init__(self, msg: Any, count: int) -> None:
        self.msg_type = type(msg)
        self.type_name = type_name(self.msg_type)
        layout = locate(msg)
        if layout.stamp is None or not 0 <= count <= len(layout.index):
            raise RuntimeError(f'cannot template {self.type_name} with {count} values: it '
                               f'has {len(layout.index)} float64 values and needs a stamp')
        super().__init__(layout.data, layout.index[:count])
        self.stamp_offset = layout.stamp
        self.count = int(count)
        self._lock = threading.Lock()
        self._scratch = self._padded.copy()
        self._values = self._scratch[4:].view('<f8')
        self._prototype = serialize_message(msg)
        self.verify()

    def build(self, stamp_ns: int, values: np.ndarray) -> bytes:
        """Serialised message with ``values`` and the stamp ``stamp_ns`` [ns].

        Thread-safe: the message is built in one buffer under a lock (every call
        writes all the values and the stamp, the other bytes never change).
        """
        with self._lock:
            self._values[self._index] = values
            _TIME.pack_into(self._scratch, self.stamp_offset, *divmod(int(stamp_ns), _NS))
            return self._scratch[:self.size].tobytes()

    def block(self, values: np.ndarray) -> np.ndarray:
        """Serialised messages (K, size) uint8 from values (K, count), stamps 0."""
        return self._fill(np.asarray(values))

    def verify(self) -> None:
        """Check that a built message deserialises (rclpy) to the message it stands for.

        Raises:
            RuntimeError: it does not.
        """
        check = np.linspace(-3.0, 3.0, self.count)
        expected = deserialize_message(self._prototype, self.msg_type)
        walk = FieldOffsets(expected)
        given = np.array([v for owner, name, _, n in walk.doubles
                          for v in ([getattr(owner, name)] if n is None
                                    else getattr(owner, name))], dtype=float)
        _assign(walk, np.concatenate([check, given[self.count:]]))
        walk.time[0].sec, walk.time[0].nanosec = 1_234, 5
        # Compare messages, not bytes: rclpy does not initialise CDR padding bytes.
        if deserialize_message(self.build(1_234 * _NS + 5, check), self.msg_type) != expected:
            raise RuntimeError(f'template of {self.type_name} does not round-trip')


class ClockBytes:
    """Serialised ``rosgraph_msgs/Clock`` messages (what ``Publisher.publish`` takes).

    The layout is :class:`MessageTemplate`'s (checked through rclpy once); a message
    is one ``struct.pack`` of the bytes before the time, the time and the bytes after.

    Raises:
        RuntimeError: the layout cannot be determined or does not round-trip.
    """

    def __init__(self) -> None:
        template = MessageTemplate(Clock(), 0)
        data = template.template.tobytes()
        offset = template.stamp_offset
        self._fixed = (data[:offset],) + ((data[offset + 8:],) if len(data) > offset + 8
                                          else ())
        self._struct = struct.Struct(f'<{offset}siI' + ''.join(
            f'{len(part)}s' for part in self._fixed[1:]))

    def build(self, ns: int) -> bytes:
        """The message of time ``ns`` [ns] (>= 0)."""
        return self._struct.pack(self._fixed[0], *divmod(int(ns), _NS), *self._fixed[1:])


class PointTemplate:
    """Serialised ``geometry_msgs/PointStamped`` messages in ``frame_id``, many at once.

    Args:
        frame_id: header.frame_id.

    Raises:
        RuntimeError: the layout cannot be determined or does not round-trip.
    """

    def __init__(self, frame_id: str) -> None:
        msg = PointStamped()
        msg.header.frame_id = frame_id
        self.frame_id = frame_id
        self._template = MessageTemplate(msg, 3)
        self.size = self._template.size

    def build(self, xyz: np.ndarray) -> np.ndarray:
        """Serialised messages (K, size) uint8 from points (K, 3) [m], stamps 0."""
        return self._template._fill(xyz)

    def verify(self) -> None:
        """Check the layout against rclpy's deserialiser (raises RuntimeError)."""
        self._template.verify()
