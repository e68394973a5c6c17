"""biped_sim's publishers and the fan-out of a tick (``biped_gait.ros.sim_publishers``).

In-process, with a node of its own context and a recorder stand-in that keeps what is
written into the bag directly.
"""

import os
from typing import Any, List, Tuple

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from rclpy.serialization import deserialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from biped_gait.model.robot import load_robot  # noqa: E402
from biped_gait.ros.diagnostics import SimulationHealth  # noqa: E402
from biped_gait.ros.sim_publishers import LEVELS, SimPublishers  # noqa: E402
from biped_gait.sim.runtime_messages import (ClockRepeat, EventReport, LogRecord,  # noqa: E402
                                             TickReport)
from biped_gait.sim.sim_types import EventKind, SimEvent  # noqa: E402

STAMP = 2_000_000_000  # [ns] of simulated time


class Written:
    """Stands in for the GraphRecorder: keeps (topic, type, data, log time) per write."""

    def __init__(self) -> None:
        """Nothing written yet."""
        self.items: List[Tuple[str, str, bytes, int]] = []

    def write_direct(self, topic: str, type_name: str, data: bytes, log_time: int,
                     offered: Any = None) -> bool:
        """Keep the message."""
        self.items.append((topic, type_name, data, log_time))
        return True


@pytest.fixture
def publishers():
    """A SimPublishers on simulated time, every tick, with a Written recorder."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=200 + os.getpid() % 30)
    from rclpy.node import Node
    node = Node('biped_sim', context=context)
    health = SimulationHealth()
    topics = SimPublishers(node, load_robot('paper'), 'odom', True, 1, 1, health)
    topics.recorder = Written()
    yield topics, health
    node.destroy_node()
    rclpy.try_shutdown(context=context)


def _tick(stamp: int, events: List[SimEvent] = ()) -> TickReport:
    joints = np.arange(18, dtype=float)
    return TickReport(7, stamp, stamp * 1e-9, joints, None, None, list(events), True)


def test_own_topics_are_the_resolved_names_of_every_publisher(publishers):
    """The node's own topics (recorded directly) include /clock, /tf and the ~/ topics."""
    topics, _ = publishers
    assert {'/clock', '/tf', '/joint_states', '/biped_sim/tracking',
            '/biped_sim/events'} <= set(topics.own_topics)


def test_a_tick_writes_its_state_before_its_clock_at_the_simulated_time(publishers):
    """joint_states, then /clock; both with the tick's stamp as log time; now_ns follows."""
    topics, _ = publishers
    assert topics.handle(_tick(STAMP))
    written = topics.recorder.items
    assert [(topic, log) for topic, _, _, log in written] == [
        ('/joint_states', STAMP), ('/clock', STAMP)]
    state = deserialize_message(written[0][2], JointState)
    assert list(state.position) == list(range(6)) and list(state.effort) == \
        list(range(12, 18))
    assert topics.now_ns == STAMP


def test_a_repeated_clock_never_moves_time_back(publishers):
    """A ClockRepeat of an older stamp leaves now_ns at the newest tick."""
    topics, _ = publishers
    topics.handle(_tick(STAMP))
    topics.handle(ClockRepeat(STAMP - 10))
    assert topics.now_ns == STAMP


def test_events_go_to_the_health_and_the_bag_with_their_level(publishers):
    """A fall: an ~/events status at ERROR, and the simulation health turns ERROR."""
    topics, health = publishers
    fall = SimEvent(EventKind.FALL, 2.0, 'hip too low')
    topics.handle(EventReport(STAMP, 2.0, [fall]))
    (topic, _, _, log), = topics.recorder.items
    assert topic == '/biped_sim/events' and log == STAMP
    message = topics.events_message([fall], STAMP, 2.0)
    assert message.status[0].level == LEVELS[EventKind.FALL]
    assert health.status('s', 'r', 2.0, True).level == LEVELS[EventKind.FALL]


def test_a_log_record_is_not_a_publishing_message(publishers):
    """handle() takes only what it publishes; a log line is the node's."""
    topics, _ = publishers
    assert not topics.handle(LogRecord('info', 'x')) and not topics.recorder.items
