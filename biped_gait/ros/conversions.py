"""numpy arrays -> ROS 2 messages of the gait server (pre-serialized where it is hot).

The stream publishes a JointTrajectory and two PointStamped per control tick. Building
them as Python message objects costs about 10 us per trajectory point plus the
conversion to C on every publish (``../shared/rclpy-timing-facts.md``), so the hot
messages are built here directly as serialized CDR bytes, vectorized with numpy for
a whole chunk of ticks: a :class:`TrajectoryTemplate` knows the byte offset of every
value, fills many messages in one fancy-index assignment, and the stream thread
only writes ``header.stamp`` (bytes 4..12, :func:`set_stamp`) before
``Publisher.publish(bytes)``. :meth:`TrajectoryTemplate.verify` checks the layout
against ``rclpy.serialization`` once at start-up.

Frames: PointStamped in the node's ``frame_id`` with ROS axes (x forward, y left,
z up); the gait's world (x forward, y up) maps to ROS (x, 0, y).
"""

from dataclasses import dataclass
import struct
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple, Union

from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PointStamped
import numpy as np
from rclpy.serialization import deserialize_message
from std_msgs.msg import ColorRGBA
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from biped_gait.exceptions import InvalidParameterError
from biped_gait.gait.setpoints import Setpoints

_STAMP = struct.Struct('<iI')
#: Byte offset of header.stamp in a serialized message whose first field is a Header.
STAMP_OFFSET = 4
_NS = 1_000_000_000


class _CdrWriter:
    """Minimal little-endian classic-CDR writer (what rmw_fastrtps_cpp produces)."""

    def __init__(self) -> None:
        self.data = bytearray(b'\x00\x01\x00\x00')     # encapsulation: CDR_LE

    def align(self, size: int) -> None:
        self.data += b'\x00' * ((-(len(self.data) - 4)) % size)

    def u32(self, value: int) -> int:
        self.align(4)
        offset = len(self.data)
        self.data += struct.pack('<I', value)
        return offset

    def time(self, ns: int) -> int:
        self.align(4)
        offset = len(self.data)
        self.data += _STAMP.pack(*divmod(int(ns), _NS))
        return offset

    def string(self, text: str) -> None:
        raw = text.encode('utf-8') + b'\x00'
        self.u32(len(raw))
        self.data += raw

    def doubles(self, count: int) -> int:
        self.u32(count)
        if count:                   # an empty sequence has no padding (Fast-CDR)
            self.align(8)
        offset = len(self.data)
        self.data += b'\x00' * (8 * count)
        return offset

    def header(self, frame_id: str) -> None:
        self.time(0)
        self.string(frame_id)


def set_stamp(buffer: bytearray, ns: int) -> None:
    """Write ``header.stamp`` = ``ns`` [ns since the epoch] into a serialized message."""
    _STAMP.pack_into(buffer, STAMP_OFFSET, *divmod(ns, _NS))


def with_stamps(block: np.ndarray, stamps: np.ndarray) -> np.ndarray:
    """Serialized messages (K, size) with ``header.stamp`` of row k = ``stamps[k]`` [ns]."""
    out = np.ascontiguousarray(block).copy()
    fields = np.empty((len(stamps), 2), dtype='<u4')
    fields[:, 0], fields[:, 1] = np.divmod(np.asarray(stamps, dtype=np.int64), _NS)
    out[:, STAMP_OFFSET:STAMP_OFFSET + 8] = fields.view(np.uint8).reshape(len(stamps), 8)
    return out


def split(block: np.ndarray) -> List[bytes]:
    """One ``bytes`` per row of serialized messages (K, size), what publish() takes."""
    raw = block.tobytes()
    size = block.shape[1]
    return [raw[i:i + size] for i in range(0, len(raw), size)]


def read_stamp(data: bytes) -> int:
    """``header.stamp`` [ns] of a serialized message (raw subscriptions)."""
    sec, nanosec = _STAMP.unpack_from(data, STAMP_OFFSET)
    return sec * _NS + nanosec


def restamp(data: bytes, ns: int) -> bytes:
    """A serialized message with ``header.stamp`` set to ``ns`` [ns] (header first)."""
    return b''.join((data[:STAMP_OFFSET], _STAMP.pack(*divmod(int(ns), _NS)),
                     data[STAMP_OFFSET + 8:]))


def duration(ns: int) -> Duration:
    """A Duration message of ``ns`` nanoseconds (>= 0)."""
    sec, nanosec = divmod(int(ns), _NS)
    return Duration(sec=sec, nanosec=nanosec)


def time_msg(ns: int) -> Time:
    """A Time message of ``ns`` nanoseconds since the epoch."""
    sec, nanosec = divmod(int(ns), _NS)
    return Time(sec=sec, nanosec=nanosec)


#: Fields of a JointTrajectoryPoint in message order: the values ``stream_fields`` takes.
POINT_FIELDS = ('positions', 'velocities', 'accelerations', 'effort')
# The Setpoints attribute (biped_gait.gait.stream) that fills each field.
_SETPOINT_ATTRIBUTES = {'positions': 'positions', 'velocities': 'velocities',
                        'accelerations': 'accelerations', 'effort': 'efforts'}
#: ``stamp_mode`` values: what ``header.stamp`` of a streamed message is, and when to use it.
STAMP_MODES = {
    'setpoint': 'header.stamp = setpoint time of the first point; a JointTrajectoryController '
                'then plays every point at its planned time, skipping what a late message '
                'missed (needs the controller and the server on the same clock)',
    'zero': 'header.stamp = 0; a JointTrajectoryController starts each message on receipt '
            '(any clock, but every message is played late by its delivery latency)',
}


@dataclass(frozen=True)
class StreamParameter:
    """Declaration of a read-only stream-format parameter of ``gait_server``.

    The node's descriptor, the README table and the validation all come from here.

    Attributes:
        name: parameter name.
        description: one sentence.
        default: default value (a string, or a tuple of strings for an array).
        choices: accepted values (of each element, for an array).
        array: whether the value is a string array (any subset of ``choices``).
    """

    name: str
    description: str
    default: Union[str, Tuple[str, ...]]
    choices: Tuple[str, ...]
    array: bool = False

    @property
    def constraint(self) -> str:
        """The accepted values, in words."""
        if self.array:
            return f'any subset of {", ".join(self.choices)}; {self.choices[0]} required'
        return f'one of {", ".join(self.choices)}'

    def check(self, value: Any) -> Union[str, Tuple[str, ...]]:
        """Return ``value`` validated (an array in the order of ``choices``), or raise.

        Raises:
            InvalidParameterError: wrong type, unknown or repeated value, or (array) the
                first choice missing; the message names the parameter and the limit.
        """
        if not self.array:
            if not isinstance(value, str):
                raise InvalidParameterError([self.name], 'must be a string', repr(value),
                                            self.constraint)
            if value not in self.choices:
                raise InvalidParameterError([self.name], f'must be {self.constraint}',
                                            repr(value))
            return value
        if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)) \
                or not all(isinstance(v, str) for v in value):
            raise InvalidParameterError([self.name], 'must be a string array', repr(value),
                                        self.constraint)
        for item in value:
            if item not in self.choices:
                raise InvalidParameterError([self.name], f'unknown field {item!r}: must be '
                                            f'{self.constraint}', list(value))
        if len(set(value)) != len(value):
            raise InvalidParameterError([self.name], 'must not repeat a field', list(value))
        if self.choices[0] not in value:
            raise InvalidParameterError([self.name], f'must include {self.choices[0]} '
                                        '(JointTrajectoryController requires them)',
                                        list(value))
        return tuple(c for c in self.choices if c in value)


#: The stream-format node parameters of ``gait_server``, declared once.
STREAM_PARAMETERS: Dict[str, StreamParameter] = {spec.name: spec for spec in (
    StreamParameter(
        'stream_fields', 'Fields of every joint_trajectory point; biped_sim uses all four, a '
        'position/velocity JointTrajectoryController refuses effort', POINT_FIELDS,
        POINT_FIELDS, array=True),
    StreamParameter(
        'stamp_mode', "header.stamp of joint_trajectory: 'setpoint' (time of the first point) "
        "or 'zero' (a JointTrajectoryController starts it on receipt)", 'setpoint',
        tuple(STAMP_MODES)),
)}


class TrajectoryTemplate:
    """Serialized JointTrajectory with ``points`` points of the chosen ``fields``.

    Point ``j`` has ``time_from_start`` = round(j * 1e9 / rate) ns; fields not chosen
    are empty sequences. The header stamp is written per message by :meth:`stamped`
    (setpoint mode) or stays 0 (zero mode).

    Args:
        joint_names: joint names (the arrays' column order).
        points: points per message (>= 1).
        rate: spacing of the points [Hz].
        frame_id: header.frame_id ('' for joint space).
        fields: any subset of :data:`POINT_FIELDS` holding 'positions'
            (``stream_fields``).
        stamp_mode: a key of :data:`STAMP_MODES` (``stamp_mode``).

    Raises:
        InvalidParameterError: ``fields`` or ``stamp_mode`` is not accepted by
            :data:`STREAM_PARAMETERS`.
    """

    def __init__(self, joint_names: Sequence[str], points: int, rate: float,
                 frame_id: str = '', fields: Sequence[str] = POINT_FIELDS,
                 stamp_mode: str = 'setpoint') -> None:
        self.fields: Tuple[str, ...] = STREAM_PARAMETERS['stream_fields'].check(fields)
        self.stamp_mode: str = STREAM_PARAMETERS['stamp_mode'].check(stamp_mode)
        self.joint_names = tuple(joint_names)
        self.points = int(points)
        self.rate = float(rate)
        self.frame_id = frame_id
        data, offsets = _trajectory_layout(self.joint_names, self.points, self.rate,
                                           frame_id, self.fields)
        self.template = data
        self.size = len(data)
        # Every double sits at 4 + 8 i (the CDR body is aligned after the 4-byte
        # encapsulation header): fill them through a float64 view of a padded buffer.
        self._width = 4 + 8 * -(-(self.size - 4) // 8)
        self._padded = np.zeros(self._width, dtype=np.uint8)
        self._padded[:self.size] = data
        # Index (in doubles after the header) of every value, (point, field, joint) order.
        self._index = ((offsets[:, :, None] - 4) // 8
                       + np.arange(len(self.joint_names))).reshape(-1)

    def _time_ns(self, j: int) -> int:
        return _time_from_start(j, self.rate)

    def build(self, positions: np.ndarray, velocities: Optional[np.ndarray] = None,
              accelerations: Optional[np.ndarray] = None,
              efforts: Optional[np.ndarray] = None) -> np.ndarray:
        """Serialized messages (K, size) uint8 from arrays (K, points, joints).

        Arrays of fields not in :attr:`fields` are ignored (they may be None).
        """
        given = dict(zip(POINT_FIELDS, (positions, velocities, accelerations, efforts)))
        return self._fill(np.stack([given[name] for name in self.fields], axis=2))

    def _fill(self, values: np.ndarray) -> np.ndarray:
        """Messages from values (K, points, len(fields), joints)."""
        out = np.empty((len(values), self._width), dtype=np.uint8)
        out[:] = self._padded
        out[:, 4:].view('<f8')[:, self._index] = values.reshape(len(values), -1)
        return out[:, :self.size]

    def build_window(self, window: Setpoints, count: int) -> np.ndarray:
        """Messages of the first ``count`` ticks of ``window`` (rows i .. i + points - 1)."""
        fields = np.stack([getattr(window, _SETPOINT_ATTRIBUTES[name]) for name in self.fields],
                          axis=1)
        rows = np.arange(count)[:, None] + np.arange(self.points)
        return self._fill(fields[rows])

    def stamped(self, block: np.ndarray, stamps: np.ndarray) -> np.ndarray:
        """Messages (K, size) with the ``header.stamp`` of :attr:`stamp_mode`.

        Args:
            block: serialized messages (K, size) of this template.
            stamps: setpoint time of each message's first point (K,) [ns]; written in
                'setpoint' mode, ignored in 'zero' mode (the stamp stays 0).
        """
        if self.stamp_mode == 'zero':
            return block
        return with_stamps(block, stamps)

    def message(self, positions: np.ndarray, velocities: np.ndarray,
                accelerations: np.ndarray, efforts: np.ndarray,
                stamp: int = 0) -> JointTrajectory:
        """The same message as a Python object, arrays (points, joints) (slow path).

        ``stamp`` [ns] is the setpoint time of the first point (ignored in 'zero' mode).
        """
        msg = JointTrajectory(joint_names=list(self.joint_names))
        msg.header.frame_id = self.frame_id
        msg.header.stamp = time_msg(stamp if self.stamp_mode == 'setpoint' else 0)
        given = dict(zip(POINT_FIELDS, (positions, velocities, accelerations, efforts)))
        for j in range(self.points):
            point = JointTrajectoryPoint(time_from_start=duration(self._time_ns(j)))
            for name in self.fields:
                setattr(point, name, given[name][j].tolist())
            msg.points.append(point)
        return msg

    def verify(self) -> None:
        """Check the byte layout against rclpy's deserializer (raises RuntimeError)."""
        rng = np.random.default_rng(0)
        arrays = [rng.normal(size=(1, self.points, len(self.joint_names))) for _ in range(4)]
        data = bytearray(self.build(*arrays)[0].tobytes())
        set_stamp(data, 1_234_567_890_123)
        msg = deserialize_message(bytes(data), JointTrajectory)
        ok = (msg.header.stamp.sec == 1234 and msg.header.stamp.nanosec == 567_890_123
              and msg.header.frame_id == self.frame_id
              and tuple(msg.joint_names) == self.joint_names
              and len(msg.points) == self.points)
        for j, point in enumerate(msg.points if ok else []):
            for name, array in zip(POINT_FIELDS, arrays):
                expected = array[0, j] if name in self.fields else np.zeros(0)
                ok &= np.array_equal(np.asarray(getattr(point, name)), expected)
            ns = point.time_from_start.sec * _NS + point.time_from_start.nanosec
            ok &= ns == self._time_ns(j)
        if not ok:
            raise RuntimeError('pre-serialized JointTrajectory layout does not match rclpy')


def _time_from_start(j: int, rate: float) -> int:
    """``time_from_start`` [ns] of point ``j`` at ``rate`` [Hz]."""
    return int(round(j * 1e9 / rate))


def _write_point(writer: _CdrWriter, joints: int, fields: Sequence[str], j: int,
                 rate: float) -> Tuple[int, List[int], int]:
    """Append point ``j``; (its start, the offsets of its chosen fields, of its time)."""
    start = len(writer.data)
    row = []
    for name in POINT_FIELDS:
        if name in fields:
            row.append(writer.doubles(joints))
        else:
            writer.doubles(0)
    return start, row, writer.time(_time_from_start(j, rate))


def _trajectory_layout_reference(joint_names: Sequence[str], points: int, rate: float,
                                 frame_id: str, fields: Sequence[str]
                                 ) -> Tuple[np.ndarray, np.ndarray]:
    """Serialized JointTrajectory (zero values, stamp 0) and field offsets, point by point.

    The plain CDR walk that :func:`_trajectory_layout` reproduces in numpy (the test
    oracle: the two agree byte for byte).
    """
    writer = _CdrWriter()
    writer.header(frame_id)
    writer.u32(len(joint_names))
    for name in joint_names:
        writer.string(name)
    writer.u32(points)
    offsets = [_write_point(writer, len(joint_names), fields, j, rate)[1]
               for j in range(points)]
    return (np.frombuffer(bytes(writer.data), dtype=np.uint8),
            np.asarray(offsets, dtype=np.intp).reshape(points, len(fields)))


def _trajectory_layout(joint_names: Sequence[str], points: int, rate: float, frame_id: str,
                       fields: Sequence[str]) -> Tuple[np.ndarray, np.ndarray]:
    """Serialized JointTrajectory (zero values, stamp 0) and field offsets (points, fields).

    The same bytes as :func:`_trajectory_layout_reference`, without a Python loop over
    the points: a point's bytes depend only on its alignment phase (its offset mod 8)
    and its ``time_from_start``, and a point ends in the same phase whatever phase it
    starts in (its positions are a non-empty double sequence, aligned to 8), so from
    the second point on every point has the same bytes but its time. The first three
    points are written by the CDR walk, the rest copy the second, then every time is
    written at once. A 1400-point cycle takes ~0.1 ms instead of ~10 ms.
    """
    joints = len(joint_names)
    writer = _CdrWriter()
    writer.header(frame_id)
    writer.u32(joints)
    for name in joint_names:
        writer.string(name)
    writer.u32(points)
    written = [_write_point(writer, joints, fields, j, rate) for j in range(min(points, 3))]
    starts = [start for start, _, _ in written]
    if points <= 3 or (starts[2] - starts[1]) % 8:      # (the second case cannot happen)
        return _trajectory_layout_reference(joint_names, points, rate, frame_id, fields)
    size = starts[2] - starts[1]
    head = np.frombuffer(bytes(writer.data[:starts[1]]), dtype=np.uint8)
    point = np.frombuffer(bytes(writer.data[starts[1]:starts[2]]), dtype=np.uint8)
    data = np.concatenate([head, np.tile(point, points - 1)])
    shift = np.arange(points - 1, dtype=np.intp) * size
    offsets = np.empty((points, len(fields)), dtype=np.intp)
    offsets[0] = written[0][1]
    offsets[1:] = np.asarray(written[1][1], dtype=np.intp) + shift[:, None]
    # time_from_start of every point: int(round(j * 1e9 / rate)) (the same doubles).
    ns = np.round(np.arange(1, points, dtype=np.float64) * 1e9 / rate).astype(np.int64)
    times = np.empty((points - 1, 2), dtype='<u4')
    times[:, 0], times[:, 1] = np.divmod(ns, _NS)
    where = (written[1][2] + shift)[:, None] + np.arange(8)
    data[where] = times.view(np.uint8).reshape(points - 1, 8)
    return data, offsets


class PointTemplate:
    """Serialized PointStamped messages in ``frame_id``.

    Args:
        frame_id: header.frame_id.
    """

    def __init__(self, frame_id: str) -> None:
        self.frame_id = frame_id
        writer = _CdrWriter()
        writer.header(frame_id)
        writer.align(8)                          # Point: x, y, z doubles (a struct)
        self._offset = len(writer.data)
        writer.data += b'\x00' * 24
        self.template = np.frombuffer(bytes(writer.data), dtype=np.uint8)
        self.size = len(self.template)

    def build(self, xyz: np.ndarray) -> np.ndarray:
        """Serialized messages (K, size) uint8 from points (K, 3) [m]."""
        xyz = np.ascontiguousarray(xyz, dtype='<f8')
        out = np.empty((len(xyz), self.size), dtype=np.uint8)
        out[:] = self.template
        out[:, self._offset:self._offset + 24] = xyz.view(np.uint8).reshape(len(xyz), 24)
        return out

    def verify(self) -> None:
        """Check the byte layout against rclpy's deserializer (raises RuntimeError)."""
        data = bytearray(self.build(np.array([[1.5, -2.25, 3.125]]))[0].tobytes())
        set_stamp(data, 7 * _NS + 11)
        msg = deserialize_message(bytes(data), PointStamped)
        if not (msg.header.frame_id == self.frame_id and msg.header.stamp.sec == 7
                and msg.header.stamp.nanosec == 11
                and (msg.point.x, msg.point.y, msg.point.z) == (1.5, -2.25, 3.125)):
            raise RuntimeError('pre-serialized PointStamped layout does not match rclpy')


def ros_points(points: np.ndarray) -> np.ndarray:
    """World (x forward, y up) points (N, 2) -> ROS (x, 0, z) (N, 3)."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    return np.column_stack([points[:, 0], np.zeros(len(points)), points[:, 1]])


def zmp_points(zmp: np.ndarray) -> np.ndarray:
    """ZMP x (N,) on the ground -> ROS points (N, 3)."""
    zmp = np.asarray(zmp, dtype=float)
    return np.column_stack([zmp, np.zeros((len(zmp), 2))])


def gait_trajectory(template: TrajectoryTemplate, positions: np.ndarray,
                    velocities: np.ndarray, accelerations: np.ndarray, efforts: np.ndarray,
                    stamp: int) -> bytes:
    """One serialized JointTrajectory of a whole sampled cycle (arrays (points, 6)).

    ``stamp`` [ns] is the time of the first point (the template's stamp mode applies).
    """
    block = template.build(positions[None], velocities[None], accelerations[None],
                           efforts[None])
    return template.stamped(block, np.array([stamp], dtype=np.int64))[0].tobytes()


def _format(value: object) -> str:
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return ', '.join(_format(v) for v in value)
    return str(value)


def flatten(values: Mapping[str, object], prefix: str = '') -> List[KeyValue]:
    """Nested dict -> KeyValue list with dotted keys (floats in full precision)."""
    out = []
    for key, value in values.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            out.extend(flatten(value, f'{name}.'))
        else:
            out.append(KeyValue(key=name, value=_format(value)))
    return out


def diagnostic_array(stamp: int, statuses: Iterable[Tuple[str, int, str, str,
                                                          Mapping[str, object]]]
                     ) -> DiagnosticArray:
    """Build a DiagnosticArray of (name, level, message, hardware_id, values) statuses."""
    msg = DiagnosticArray()
    msg.header.stamp = time_msg(stamp)
    for name, level, message, hardware_id, values in statuses:
        msg.status.append(DiagnosticStatus(level=bytes([level]), name=name, message=message,
                                           hardware_id=hardware_id, values=flatten(values)))
    return msg


def report_array(stamp: int, report: Mapping[str, object], requested: Mapping[str, object],
                 stream: Mapping[str, object], hardware_id: str) -> DiagnosticArray:
    """The ~/report message: every report field, the requested parameters, the switch."""
    values: Dict[str, object] = dict(report)
    values['requested'] = dict(requested)
    values['stream'] = dict(stream)
    return diagnostic_array(stamp, [('gait_server: synthesis', 0, 'gait synthesised',
                                     hardware_id, values)])


_COLOURS = {'stick': (0.9, 0.9, 0.9, 1.0), 'torso': (0.35, 0.45, 0.75, 1.0),
            'zmp': (0.9, 0.1, 0.1, 1.0), 'com': (0.1, 0.6, 0.9, 1.0),
            'support': (0.1, 0.8, 0.2, 1.0)}


def _marker(kind: int, ns: str, frame_id: str, scale: float, points: int = 0) -> Marker:
    marker = Marker(type=kind, ns=ns, id=0, action=Marker.ADD)
    marker.header.frame_id = frame_id
    marker.pose.orientation.w = 1.0
    marker.scale.x = marker.scale.y = marker.scale.z = scale
    r, g, b, a = _COLOURS[ns]
    marker.color = ColorRGBA(r=r, g=g, b=b, a=a)
    marker.points = [Point() for _ in range(points)]
    return marker


class MarkerBuilder:
    """~/markers: stick figure, torso, ZMP and CoM spheres, support segment.

    One MarkerArray is built once and updated in place (creating rosidl message
    objects is what costs in Python: 0.4 ms per array): :meth:`update` takes ~5 us.

    Args:
        frame_id: frame of every marker (ROS axes: x forward, z up).
    """

    _CHAIN = ('stance_tip', 'stance_knee', 'hip', 'swing_knee', 'swing_tip')

    def __init__(self, frame_id: str) -> None:
        self.legs = _marker(Marker.LINE_STRIP, 'stick', frame_id, 0.02, len(self._CHAIN))
        self.torso = _marker(Marker.LINE_STRIP, 'torso', frame_id, 0.04, 2)
        self.zmp = _marker(Marker.SPHERE, 'zmp', frame_id, 0.04)
        self.com = _marker(Marker.SPHERE, 'com', frame_id, 0.05)
        self.support = _marker(Marker.LINE_STRIP, 'support', frame_id, 0.015, 2)
        self.array = MarkerArray(markers=[self.legs, self.torso, self.zmp, self.com,
                                          self.support])

    def update(self, figure: Mapping[str, np.ndarray], zmp: float, com: np.ndarray,
               support: Tuple[float, float], stamp: int) -> MarkerArray:
        """The markers of one posture (the same MarkerArray object, updated).

        Args:
            figure: world points (2,) of 'stance_tip', 'stance_knee', 'hip', 'head',
                'swing_knee', 'swing_tip' [m] (x forward, y up).
            zmp: ZMP x [m] (on the ground).
            com: CoM (2,) world [m].
            support: (rear, front) world x of the support segment [m].
            stamp: header stamp [ns].
        """
        sec, nanosec = divmod(int(stamp), _NS)
        for marker in self.array.markers:
            marker.header.stamp.sec = sec
            marker.header.stamp.nanosec = nanosec
        for point, name in zip(self.legs.points, self._CHAIN):
            point.x, point.z = float(figure[name][0]), float(figure[name][1])
        for point, name in zip(self.torso.points, ('hip', 'head')):
            point.x, point.z = float(figure[name][0]), float(figure[name][1])
        self.zmp.pose.position.x = float(zmp)
        self.com.pose.position.x, self.com.pose.position.z = float(com[0]), float(com[1])
        self.support.points[0].x, self.support.points[1].x = float(support[0]), \
            float(support[1])
        return self.array
