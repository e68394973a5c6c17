"""``/clock`` without rclpy's second subscription: pre-serialised clocks, a driven node clock.

With ``use_sim_time`` true, rclpy's ``TimeSource`` subscribes every node to
``/clock`` and deserialises each message into Python objects to move the node's
ROS clock. At 1 kHz that is a thousand executor callbacks a second in a node that
already has the clock at hand: ``biped_sim`` publishes it, ``gait_server`` takes it
raw for its stream. :class:`DrivenClock` removes that subscription and sets the
node's ROS clocks from the caller's own clock values instead; :class:`ClockBytes`
serialises ``rosgraph_msgs/Clock`` messages by packing two integers.
"""

import struct
from typing import Any

from rclpy.clock import ClockType
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.time import Time
from rosgraph_msgs.msg import Clock

_NS = 1_000_000_000
_TIME = struct.Struct('<iI')
#: Byte offset of ``clock`` (sec, nanosec) in a serialised Clock (after the CDR header).
CLOCK_OFFSET = 4


def read_clock(data: bytes) -> int:
    """The time [ns] of a serialised ``rosgraph_msgs/Clock`` (a raw subscription's bytes)."""
    sec, nanosec = _TIME.unpack_from(data, CLOCK_OFFSET)
    return sec * _NS + nanosec


class ClockBytes:
    """Serialised ``rosgraph_msgs/Clock`` messages (what ``Publisher.publish`` takes).

    Raises:
        RuntimeError: the layout does not round-trip through rclpy (checked once).
    """

    def __init__(self) -> None:
        self._buffer = bytearray(serialize_message(Clock()))
        probe = deserialize_message(self.build(1_234 * _NS + 5), Clock)
        if (probe.clock.sec, probe.clock.nanosec) != (1_234, 5):
            raise RuntimeError('pre-serialised rosgraph_msgs/Clock does not round-trip')

    def build(self, ns: int) -> bytes:
        """The message of time ``ns`` [ns] (>= 0)."""
        _TIME.pack_into(self._buffer, CLOCK_OFFSET, *divmod(int(ns), _NS))
        return bytes(self._buffer)


class DrivenClock:
    """The ROS clocks of a ``use_sim_time`` node, set by the node instead of its /clock sub.

    Construction removes the node's ``TimeSource`` subscription to ``/clock`` (if it
    has one); :meth:`update` then does what that subscription's callback did, for every
    ROS clock attached to the node's time source. Without a ``TimeSource`` as rclpy
    7 has it, nothing is removed and :meth:`update` moves the node's own clock only.

    Args:
        node: an rclpy node with ``use_sim_time`` true.
    """

    def __init__(self, node: Any) -> None:
        self._node = node
        self._source = getattr(node, '_time_source', None)
        subscription = getattr(self._source, '_clock_sub', None)
        self.detached = subscription is not None
        if self.detached:
            node.destroy_subscription(subscription)
            self._source._clock_sub = None
        self._clocks = getattr(self._source, '_associated_clocks', None)

    def update(self, ns: int) -> None:
        """Make ``ns`` [ns] the node's ROS time (monotonic use: the newest clock)."""
        now = Time(nanoseconds=int(ns), clock_type=ClockType.ROS_TIME)
        if self._clocks is None:
            self._node.get_clock().set_ros_time_override(now)
            return
        self._source._last_time_set = now
        for clock in tuple(self._clocks):
            clock.set_ros_time_override(now)
