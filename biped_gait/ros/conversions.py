"""numpy arrays and reports -> ROS 2 message objects (the paths that are not hot).

The stream-format parameters of ``gait_server`` (:data:`STREAM_PARAMETERS`: which
fields a streamed point carries, what its header stamp is), ROS times and
durations, world points in ROS axes, the ``~/report`` and statistics
DiagnosticArrays and the ``~/markers`` MarkerArray. The hot topics are serialised
by :mod:`biped_gait.ros.wire` and :mod:`biped_gait.ros.trajectory_wire` instead.

Frames: points in the node's ``frame_id`` with ROS axes (x forward, y left, z up);
the gait's world (x forward, y up) maps to ROS (x, 0, y).
"""

from dataclasses import dataclass
from typing import Any, Dict, List, Mapping, Tuple, Union

from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point
import numpy as np
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from biped_gait.exceptions import InvalidParameterError
from biped_gait.gait import report_payload

_NS = 1_000_000_000


def duration(ns: int) -> Duration:
    """A Duration message of ``ns`` nanoseconds (>= 0)."""
    sec, nanosec = divmod(int(ns), _NS)
    return Duration(sec=sec, nanosec=nanosec)


def time_msg(ns: int) -> Time:
    """A Time message of ``ns`` nanoseconds since the epoch."""
    sec, nanosec = divmod(int(ns), _NS)
    return Time(sec=sec, nanosec=nanosec)


def stamp_header(msg: Any, ns: int) -> None:
    """Set ``msg.header.stamp`` to ``ns`` [ns since the epoch]."""
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(ns), _NS)


#: Fields of a JointTrajectoryPoint in message order: the values ``stream_fields`` takes.
POINT_FIELDS = ('positions', 'velocities', 'accelerations', 'effort')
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


def ros_points(points: np.ndarray) -> np.ndarray:
    """World (x forward, y up) points (N, 2) -> ROS (x, 0, z) (N, 3)."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    return np.column_stack([points[:, 0], np.zeros(len(points)), points[:, 1]])


def zmp_points(zmp: np.ndarray) -> np.ndarray:
    """ZMP x (N,) on the ground -> ROS points (N, 3)."""
    zmp = np.asarray(zmp, dtype=float)
    return np.column_stack([zmp, np.zeros((len(zmp), 2))])


def _format(value: object) -> str:
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return ', '.join(_format(v) for v in value)
    return str(value)


def flatten(values: Mapping[str, object], prefix: str = '') -> List[KeyValue]:
    """Nested dict -> KeyValue list with dotted keys (floats in full precision).

    For statistics, whose strings may be anything; the report, which is read back,
    goes through :func:`biped_gait.gait.report_payload.encode`.
    """
    out = []
    for key, value in values.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            out.extend(flatten(value, f'{name}.'))
        else:
            out.append(KeyValue(key=name, value=_format(value)))
    return out


def _status(name: str, level: int, message: str, hardware_id: str,
            values: List[KeyValue]) -> DiagnosticStatus:
    return DiagnosticStatus(level=bytes([level]), name=name, message=message,
                            hardware_id=hardware_id, values=values)


def report_array(stamp: int, report: Mapping[str, object], requested: Mapping[str, object],
                 stream: Mapping[str, object], hardware_id: str) -> DiagnosticArray:
    """The ~/report message: every report field, the requested parameters, the switch.

    The values are :func:`biped_gait.gait.report_payload.encode`'s: readers get the
    nested mapping back with :func:`~biped_gait.gait.report_payload.decode`.

    Raises:
        ValueError: a value the payload cannot carry (the message names its key).
    """
    values: Dict[str, object] = dict(report)
    values['requested'] = dict(requested)
    values['stream'] = dict(stream)
    msg = DiagnosticArray()
    msg.header.stamp = time_msg(stamp)
    msg.status.append(_status('gait_server: synthesis', 0, 'gait synthesised', hardware_id,
                              [KeyValue(key=key, value=text)
                               for key, text in report_payload.encode(values)]))
    return msg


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
