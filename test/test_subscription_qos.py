"""A recording subscription's QoS from the publishers' (``biped_gait.ros.subscription_qos``)."""

import pytest

pytest.importorskip('rclpy')

from rclpy.duration import Duration  # noqa: E402
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,  # noqa: E402
                       ReliabilityPolicy)

from biped_gait.ros.subscription_qos import adapt_qos, mixed_policies, qos_to_dict  # noqa: E402

RELIABLE_LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.TRANSIENT_LOCAL)
RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
BEST_EFFORT = QoSProfile(depth=2000, reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.VOLATILE)


def test_reliable_and_transient_local_when_every_publisher_is():
    """Every publisher reliable and transient local: so is the subscription."""
    qos = adapt_qos([RELIABLE_LATCHED, RELIABLE_LATCHED])
    assert qos.reliability == ReliabilityPolicy.RELIABLE
    assert qos.durability == DurabilityPolicy.TRANSIENT_LOCAL


def test_one_best_effort_publisher_makes_the_subscription_best_effort():
    """One best-effort publisher: a best-effort subscription (else it would not match)."""
    assert adapt_qos([RELIABLE, BEST_EFFORT]).reliability == ReliabilityPolicy.BEST_EFFORT


def test_one_volatile_publisher_makes_the_subscription_volatile():
    """One volatile publisher: a volatile subscription."""
    assert adapt_qos([RELIABLE_LATCHED, RELIABLE]).durability == DurabilityPolicy.VOLATILE


def test_depth_is_the_largest_of_the_minimum_and_the_publishers():
    """The depth is the largest of the minimum and the publishers' depths."""
    assert adapt_qos([RELIABLE], depth=10).depth == 50
    assert adapt_qos([RELIABLE, BEST_EFFORT], depth=10).depth == 2000
    assert adapt_qos([RELIABLE], depth=100).depth == 100


def test_keep_last_always():
    """The subscription keeps the last messages (a bounded history)."""
    assert adapt_qos([RELIABLE]).history == HistoryPolicy.KEEP_LAST


def test_mixed_policies_names_what_only_some_publishers_offer():
    """Policies that only some publishers offer are named with their count."""
    assert mixed_policies([RELIABLE_LATCHED, BEST_EFFORT]) == [
        ('reliability', 'reliable', 1), ('durability', 'transient_local', 1)]
    assert mixed_policies([RELIABLE, RELIABLE]) == []


def test_offered_entry_carries_the_enum_values_and_nanoseconds():
    """The offered-QoS entry has the rmw enum values and durations in ns."""
    profile = QoSProfile(depth=7, reliability=ReliabilityPolicy.RELIABLE,
                         deadline=Duration(seconds=2))
    entry = qos_to_dict(profile)
    assert entry['depth'] == 7 and entry['reliability'] == int(ReliabilityPolicy.RELIABLE)
    assert entry['deadline'] == 2_000_000_000
