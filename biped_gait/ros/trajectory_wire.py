"""``trajectory_msgs/JointTrajectory`` on the wire: the stream's pre-serialised blocks, decoding.

The gait server's stream carries one JointTrajectory per control tick (setpoint plus
horizon). :class:`TrajectoryTemplate` fills a whole chunk of ticks in one numpy
assignment; its layout is :func:`biped_gait.ros.wire.locate`'s (rclpy's serialiser) of
a prototype of up to three points, extended to any number of points in numpy: from
the second point on every point has the same bytes but its ``time_from_start``.
:class:`TrajectoryDecoder` reads a raw message into arrays with the layout of rclpy's
deserialised message, cached while the message shape stays. Times in ns.
"""

import functools
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
from rclpy.serialization import deserialize_message
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from biped_gait.arrays import readonly
from biped_gait.gait.setpoints import Setpoints
from biped_gait.ros.conversions import duration, POINT_FIELDS, STREAM_PARAMETERS, time_msg
from biped_gait.ros.wire import (check_encapsulation, FieldOffsets, Layout, locate,
                                 MessageBlock, with_stamps)

_NS = 1_000_000_000
_TYPE = 'trajectory_msgs/msg/JointTrajectory'
# The Setpoints attribute (biped_gait.gait.setpoints) that fills each field.
_SETPOINT_ATTRIBUTES = {'positions': 'positions', 'velocities': 'velocities',
                        'accelerations': 'accelerations', 'effort': 'efforts'}


def _time_from_start(j: int, rate: float) -> int:
    """``time_from_start`` [ns] of point ``j`` at ``rate`` [Hz]."""
    return int(round(j * 1e9 / rate))


def _prototype(joint_names: Sequence[str], points: int, frame_id: str,
               fields: Sequence[str]) -> JointTrajectory:
    """A JointTrajectory of zeros with ``points`` points of the chosen fields."""
    msg = JointTrajectory(joint_names=list(joint_names))
    msg.header.frame_id = frame_id
    for _ in range(points):
        point = JointTrajectoryPoint()
        for name in fields:
            setattr(point, name, [0.0] * len(joint_names))
        msg.points.append(point)
    return msg


def _offsets(layout: Layout, points: int, fields: Sequence[str]) -> np.ndarray:
    """Byte offsets (points, fields) of the first value of each chosen field."""
    return np.array([[layout.walk.first[('points', j, name)] for name in fields]
                     for j in range(points)], dtype=np.intp).reshape(points, len(fields))


def _with_times(data: np.ndarray, times: np.ndarray, rate: float) -> np.ndarray:
    """``data`` with point j's ``time_from_start`` (at byte ``times[j]``) for ``rate``."""
    ns = np.round(np.arange(len(times), dtype=np.float64) * 1e9 / rate).astype(np.int64)
    words = np.empty((len(times), 2), dtype='<u4')
    words[:, 0], words[:, 1] = np.divmod(ns, _NS)
    data[times[:, None] + np.arange(8)] = words.view(np.uint8).reshape(len(times), 8)
    return data


def _trajectory_layout_reference(joint_names: Sequence[str], points: int, rate: float,
                                 frame_id: str, fields: Sequence[str]
                                 ) -> Tuple[np.ndarray, np.ndarray]:
    """Serialised JointTrajectory (zero values, stamp 0) and field offsets, all by rclpy.

    The whole message is serialised by rclpy (:func:`locate`), point by point; the test
    oracle of :func:`_trajectory_layout`, and its fallback.
    """
    layout = locate(_prototype(joint_names, points, frame_id, fields))
    times = np.array([layout.walk.at[('points', j, 'time_from_start', 'sec')]
                      for j in range(points)], dtype=np.intp)
    return (_with_times(layout.data.copy(), times, rate),
            _offsets(layout, points, fields))


@functools.lru_cache(maxsize=16)
def _head(joint_names: Tuple[str, ...], points: int, frame_id: str,
          fields: Tuple[str, ...]
          ) -> Optional[Tuple[np.ndarray, np.ndarray, np.ndarray, int, Tuple[int, int]]]:
    """The layout of a message of <= 3 points, rclpy's (cached).

    Returns (bytes, field offsets, time offsets, offset of the points' count, (start,
    stop) of the second point), or None when the second and third point differ (then
    the message is not periodic).
    """
    layout = locate(_prototype(joint_names, points, frame_id, fields))
    times = np.array([layout.walk.at[('points', j, 'time_from_start', 'sec')]
                      for j in range(points)], dtype=np.intp)
    second = (0, 0)
    if points == 3:             # the prototype's times are 0: points 1 and 2 must be equal
        second = (layout.walk.at[('points', 1, 'positions')],
                  layout.walk.at[('points', 2, 'positions')])
        data = layout.data
        if (second[1] - second[0]) % 8 or (data[second[1]:].tobytes()
                                           != data[second[0]:second[1]].tobytes()):
            return None
    return (readonly(layout.data), readonly(_offsets(layout, points, fields)),
            readonly(times), layout.walk.at[('points',)], second)


def _trajectory_layout(joint_names: Sequence[str], points: int, rate: float, frame_id: str,
                       fields: Sequence[str]) -> Tuple[np.ndarray, np.ndarray]:
    """Serialised JointTrajectory (zero values, stamp 0) and field offsets (points, fields).

    The same bytes as :func:`_trajectory_layout_reference`, without a Python loop over
    the points: a point's bytes depend only on its alignment phase (its offset mod 8)
    and its ``time_from_start``, and a point ends in the same phase whatever phase it
    starts in (its positions are a non-empty double sequence, aligned to 8), so from
    the second point on every point has the same bytes but its time. rclpy serialises
    (at most) three points, once per names, frame and fields (cached); the rest copy
    the second, then every time is written at once (no Python loop over the points:
    the ~/gait cycle of 1400 points is built on the service path).
    """
    head = _head(tuple(joint_names), min(points, 3), frame_id, tuple(fields))
    if head is None:                                    # (cannot happen: see above)
        return _trajectory_layout_reference(joint_names, points, rate, frame_id, fields)
    data, offsets, times, count_at, (start, stop) = head
    if points <= 3:
        return _with_times(data.copy(), times, rate), offsets.copy()
    size = stop - start
    shift = np.arange(points - 1, dtype=np.intp) * size
    out = np.concatenate([data[:start], np.tile(data[start:stop], points - 1)])
    out[count_at:count_at + 4] = np.array([points], dtype='<u4').view(np.uint8)
    full = np.empty((points, len(fields)), dtype=np.intp)
    full[0] = offsets[0]
    full[1:] = offsets[1] + shift[:, None]
    return _with_times(out, np.concatenate([times[:1], times[1] + shift]), rate), full


class TrajectoryTemplate(MessageBlock):
    """Serialised JointTrajectory with ``points`` points of the chosen ``fields``.

    Point ``j`` has ``time_from_start`` = round(j * 1e9 / rate) ns; fields not chosen
    are empty sequences. The header stamp is written per message by :meth:`stamped`
    (setpoint mode) or stays 0 (zero mode).

    Args:
        joint_names: joint names (the arrays' column order).
        points: points per message (>= 1).
        rate: spacing of the points [Hz].
        frame_id: header.frame_id ('' for joint space).
        fields: any subset of :data:`~biped_gait.ros.conversions.POINT_FIELDS` holding
            'positions' (``stream_fields``).
        stamp_mode: a key of :data:`~biped_gait.ros.conversions.STAMP_MODES`
            (``stamp_mode``).

    Raises:
        InvalidParameterError: ``fields`` or ``stamp_mode`` is not accepted by
            :data:`~biped_gait.ros.conversions.STREAM_PARAMETERS`.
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
        # Index (in doubles after the header) of every value, (point, field, joint) order.
        super().__init__(data, ((offsets[:, :, None] - 4) // 8
                                + np.arange(len(self.joint_names))).reshape(-1))
        self._rows: Dict[int, np.ndarray] = {}        # build_window's rows by tick count

    def build(self, positions: np.ndarray, velocities: Optional[np.ndarray] = None,
              accelerations: Optional[np.ndarray] = None,
              efforts: Optional[np.ndarray] = None) -> np.ndarray:
        """Serialised messages (K, size) uint8 from arrays (K, points, joints).

        Arrays of fields not in :attr:`fields` are ignored (they may be None).
        """
        given = dict(zip(POINT_FIELDS, (positions, velocities, accelerations, efforts)))
        return self._fill(np.stack([given[name] for name in self.fields], axis=2))

    def build_window(self, window: Setpoints, count: int) -> np.ndarray:
        """Messages of the first ``count`` ticks of ``window`` (rows i .. i + points - 1)."""
        fields = np.stack([getattr(window, _SETPOINT_ATTRIBUTES[name]) for name in self.fields],
                          axis=1)
        rows = self._rows.get(count)
        if rows is None:
            rows = self._rows[count] = np.arange(count)[:, None] + np.arange(self.points)
        return self._fill(fields[rows])

    def stamped(self, block: np.ndarray, stamps: np.ndarray) -> np.ndarray:
        """Messages (K, size) with the ``header.stamp`` of :attr:`stamp_mode`.

        Args:
            block: serialised messages (K, size) of this template.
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
            point = JointTrajectoryPoint(time_from_start=duration(
                _time_from_start(j, self.rate)))
            for name in self.fields:
                setattr(point, name, given[name][j].tolist())
            msg.points.append(point)
        return msg

    def verify(self) -> None:
        """Check the whole message against rclpy's deserialiser (raises RuntimeError)."""
        rng = np.random.default_rng(0)
        arrays = [rng.normal(size=(self.points, len(self.joint_names))) for _ in range(4)]
        stamp = 1_234_567_890_123
        data = self.stamped(self.build(*(a[None] for a in arrays)), np.array([stamp]))
        if deserialize_message(data[0].tobytes(), JointTrajectory) != self.message(
                *arrays, stamp=stamp):
            raise RuntimeError('pre-serialised JointTrajectory layout does not match rclpy')


def gait_trajectory(template: TrajectoryTemplate, positions: np.ndarray,
                    velocities: np.ndarray, accelerations: np.ndarray, efforts: np.ndarray,
                    stamp: int) -> bytes:
    """One serialised JointTrajectory of a whole sampled cycle (arrays (points, 6)).

    ``stamp`` [ns] is the time of the first point (the template's stamp mode applies).
    """
    block = template.build(positions[None], velocities[None], accelerations[None],
                           efforts[None])
    return template.stamped(block, np.array([stamp], dtype=np.int64))[0].tobytes()


class _Shape:
    """Where the values of one shape of JointTrajectory are (from rclpy's deserialiser)."""

    def __init__(self, data: bytes) -> None:
        try:
            msg = deserialize_message(data, JointTrajectory)
        except RuntimeError as err:           # rclpy's RMWError: not a JointTrajectory
            raise ValueError(f'malformed {_TYPE}: {err}') from err
        walk = FieldOffsets(msg)
        joints, points = len(msg.joint_names), len(msg.points)
        self.size = len(data)
        self.names = tuple(msg.joint_names)
        # From header.frame_id's length to the points' count: frame, names, count.
        self._fixed = (walk.at[('header', 'frame_id')], walk.at[('points',)] + 4)
        self._fixed_bytes = data[self._fixed[0]:self._fixed[1]]
        lengths = [walk.at[('points', j, name)] for j in range(points) for name in POINT_FIELDS]
        self.lengths = np.array(lengths, dtype=np.intp) // 4
        self.counts = np.array([len(getattr(p, name)) for p in msg.points
                                for name in POINT_FIELDS], dtype='<u4').tobytes()
        # The words (sec, nanosec) of every point's time_from_start, (points, 2).
        self.times = np.array([walk.at[('points', j, 'time_from_start', 'sec')]
                               for j in range(points)], dtype=np.intp)[:, None] // 4 + [0, 1]
        doubles = np.frombuffer(data, dtype='<f8', count=(len(data) - 4) // 8, offset=4)
        full = [points > 0 and all(len(getattr(p, name)) == joints for p in msg.points)
                for name in POINT_FIELDS]
        #: The fields every point fills, and the index of their values (points, fields,
        #: joints) in doubles after the encapsulation header.
        self.full = [name for name, ok in zip(POINT_FIELDS, full) if ok]
        self.index = (np.array([[walk.first[('points', j, name)] for name in self.full]
                                for j in range(points)], dtype=np.intp).reshape(
                                    points, len(self.full), 1) - 4) // 8 + np.arange(joints)
        rclpy_values = np.array([[getattr(p, name) for name in self.full] for p in msg.points],
                                dtype=np.float64).reshape(self.index.shape)
        if not np.array_equal(doubles[self.index].view('<u8'), rclpy_values.view('<u8')):
            raise ValueError(f'{_TYPE}: the bytes do not hold the values rclpy reads '
                             '(not the CDR layout of rmw_fastrtps)')
        self.slot = [self.full.index(name) if ok else None
                     for name, ok in zip(POINT_FIELDS, full)]

    def matches(self, data: bytes, words: np.ndarray) -> bool:
        """Whether ``data`` has this shape (size, sequence lengths, names, frame)."""
        return (len(data) == self.size and words[self.lengths].tobytes() == self.counts
                and data[self._fixed[0]:self._fixed[1]] == self._fixed_bytes)


class TrajectoryDecoder:
    """Decode serialised (CDR) ``trajectory_msgs/JointTrajectory`` messages into arrays.

    A raw subscription plus this decoder costs a few microseconds per message where
    rclpy's deserialisation of an 11-point message costs ~160 us (Python objects per
    point). The encapsulation header is checked on every message. The layout of a new
    shape (size, sequence lengths, joint names, frame) is taken from rclpy's
    deserialised message (once, ~0.3 ms) and checked against the bytes; messages of
    the same shape are then read from it.
    """

    def __init__(self) -> None:
        self._shape: Optional[_Shape] = None

    def decode(self, data: bytes) -> Tuple[int, Tuple[str, ...], np.ndarray,
                                           List[Optional[np.ndarray]]]:
        """(header stamp [ns], joint names, point times [ns] (N,), [pos, vel, acc, eff]).

        Each array is (N, joints), or None for a field some point leaves empty.

        Raises:
            ValueError: a malformed message, or one not in little-endian CDR.
        """
        if len(data) < 4 or data[0] != 0 or data[1] != 1:
            check_encapsulation(data, _TYPE)
        shape = self._shape
        words = np.frombuffer(data, dtype='<u4', count=len(data) // 4)
        if shape is None or not shape.matches(data, words):
            shape = self._shape = _Shape(data)
        doubles = np.frombuffer(data, dtype='<f8', count=(len(data) - 4) // 8, offset=4)
        stamp = int(words[1]) * _NS + int(words[2])
        time = words[shape.times].astype(np.int64)
        times = stamp + time[:, 0] * _NS + time[:, 1]
        values = doubles[shape.index]
        arrays = [None if k is None else values[:, k] for k in shape.slot]
        return stamp, shape.names, times, arrays
