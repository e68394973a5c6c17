"""The QoS of a recording subscription, adapted to the topic's publishers as rosbag2 does.

:func:`adapt_qos` picks the profile that matches every publisher of a topic (reliable
and transient local only when all of them are), :func:`mixed_policies` names the
policies some publishers offer and others do not (the recorder warns about them), and
:func:`qos_to_dict` writes a publisher's profile as the bag's offered-QoS entry.
"""

from typing import Any, Dict, List, Sequence, Tuple

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: Minimum history depth of the recording subscriptions: the headroom [messages] a
#: topic has while the executor is busy (keep_last drops the oldest beyond it).
DEFAULT_DEPTH = 1000


def qos_to_dict(profile: QoSProfile) -> Dict[str, Any]:
    """An rclpy QoS profile as rosbag2's offered-QoS entry (rmw enum values, ns)."""
    return {
        'history': int(profile.history),
        'depth': int(profile.depth),
        'reliability': int(profile.reliability),
        'durability': int(profile.durability),
        'deadline': int(profile.deadline.nanoseconds),
        'lifespan': int(profile.lifespan.nanoseconds),
        'liveliness': int(profile.liveliness),
        'liveliness_lease_duration': int(profile.liveliness_lease_duration.nanoseconds),
        'avoid_ros_namespace_conventions': bool(profile.avoid_ros_namespace_conventions),
    }


def adapt_qos(offered: Sequence[QoSProfile], depth: int = DEFAULT_DEPTH) -> QoSProfile:
    """The subscription QoS that receives from every publisher (rosbag2's rule).

    Reliable only if every publisher is reliable (a reliable subscription does not
    match a best-effort publisher); transient local only if every publisher is
    (then late joiners get the latched messages); keep-last with depth
    ``max(depth, publisher depths)``. Deadline and liveliness stay unspecified,
    which matches any offer.

    Args:
        offered: the publishers' QoS profiles.
        depth: minimum history depth [messages].

    Returns:
        The subscription's profile.
    """
    reliable = bool(offered) and all(
        p.reliability == ReliabilityPolicy.RELIABLE for p in offered)
    transient = bool(offered) and all(
        p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=max([depth] + [int(p.depth) for p in offered]),
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if transient
                    else DurabilityPolicy.VOLATILE))


def mixed_policies(offered: Sequence[QoSProfile]) -> List[Tuple[str, str, int]]:
    """The policies only some publishers offer (the subscription goes without them).

    Args:
        offered: the publishers' QoS profiles.

    Returns:
        ``(policy, value, publishers offering it)`` for reliable reliability and
        transient-local durability when offered by some but not all publishers.
    """
    out = []
    for policy, value in (('reliability', ReliabilityPolicy.RELIABLE),
                          ('durability', DurabilityPolicy.TRANSIENT_LOCAL)):
        count = sum(getattr(p, policy) == value for p in offered)
        if 0 < count < len(offered):
            out.append((policy, value.name.lower(), count))
    return out
