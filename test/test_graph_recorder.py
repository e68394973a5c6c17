"""GraphRecorder's counters and its writer thread, in-process (``biped_gait.ros.graph_recorder``).

The graph side (discovery, QoS, embedded recording, exact counts under a blocked
writer) is tested through real DDS in test_recorder_node.py and test_diagnostics.py.
"""

import os
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
import pytest

rclpy = pytest.importorskip('rclpy')

from rclpy.serialization import serialize_message  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from biped_gait.bag import BagWriter  # noqa: E402
from biped_gait.exceptions import BagError  # noqa: E402
from biped_gait.ros.graph_recorder import GraphRecorder, message_class  # noqa: E402
from biped_gait.ros.topic_stats import counter_values, TopicStats, totals  # noqa: E402

T0 = 1_700_000_000_000_000_000  # [ns since the epoch]
GOOD = serialize_message(String(data='good'))
BAD = serialize_message(String(data='bad'))


class FailingWriter(BagWriter):
    """A BagWriter whose write() raises ``error`` for the message ``BAD``."""

    error: Exception = RuntimeError('broken')

    def write(self, topic: str, data: bytes, *args: Any, **kwargs: Any) -> None:
        """Raise for BAD, else write."""
        if data == BAD:
            raise self.error
        super().write(topic, data, *args, **kwargs)


@pytest.fixture
def node():
    """A node in a context of its own, destroyed afterwards."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=200 + os.getpid() % 30)
    from rclpy.node import Node
    node = Node('graph_recorder_test', context=context)
    yield node
    node.destroy_node()
    rclpy.try_shutdown(context=context)


def test_totals_add_up_every_topic():
    """The totals are the sums of every topic's counters."""
    a, b = TopicStats(), TopicStats()
    a.add(received=3, written=2, dropped=1)
    b.add(received=5, written=5)
    assert totals([a, b]).snapshot() == (8, 7, 1)


def test_counter_values_name_the_three_counts():
    """The counters as key-values: received, written, dropped."""
    stats = TopicStats()
    stats.add(received=4, written=3, dropped=1)
    assert [(kv.key, kv.value) for kv in counter_values(stats)] == [
        ('received', '4'), ('written', '3'), ('dropped', '1')]


def test_message_class_of_a_type_without_python_module_is_an_import_error():
    """A known type gives its class; an unknown one an ImportError."""
    assert message_class('std_msgs/msg/String') is String
    with pytest.raises(ImportError):
        message_class('std_msgs/msg/NoSuchMessage')


@pytest.mark.parametrize('error', [BagError('bag', 'disk full'), RuntimeError('broken')],
                         ids=['BagError', 'other'])
def test_a_failed_write_is_counted_and_the_writer_thread_goes_on(
        node, tmp_path: Path, error: Exception) -> None:
    """A write that raises drops that message only: the ones after it are written."""
    writer = FailingWriter(tmp_path / 'bag')
    writer.error = error
    recorder = GraphRecorder(node, writer, include=['/none'])
    for i, data in enumerate([GOOD, GOOD, BAD, GOOD, GOOD]):
        assert recorder.write_direct('/t', 'std_msgs/msg/String', data, T0 + i)
    recorder.finish()
    assert recorder.stats['/t'].snapshot() == (5, 4, 1)
    assert writer.topic_counts() == {'/t': 4}
    status = recorder.health()
    assert status.level == DiagnosticStatus.ERROR and 'write failed' in status.message


def test_write_direct_to_a_graph_topic_name_registers_it_once(node, tmp_path: Path) -> None:
    """A direct topic is never subscribed from the graph afterwards."""
    recorder = GraphRecorder(node, BagWriter(tmp_path / 'bag'))
    recorder.write_direct('/direct', 'std_msgs/msg/String', GOOD, T0)
    wanted = recorder.wanted('/direct')
    recorder.finish()
    assert not wanted and recorder.wanted('/other')
