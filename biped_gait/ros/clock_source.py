"""``/clock`` without rclpy's second subscription: a node clock driven by the node.

With ``use_sim_time`` true, rclpy's ``TimeSource`` subscribes every node to
``/clock`` and deserialises each message into Python objects to move the node's
ROS clock. At 1 kHz that is a thousand executor callbacks a second in a node that
already has the clock at hand: ``biped_sim`` publishes it, ``gait_server`` takes it
raw for its stream. :class:`DrivenClock` removes that subscription and sets the
node's ROS clocks from the caller's own clock values instead (the serialised
``/clock`` itself is :class:`biped_gait.ros.wire.ClockBytes`).
"""

from typing import Any

from rclpy.clock import ClockType
from rclpy.time import Time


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
