"""Test helper process: publishes numbered messages for the recorder tests.

Run as ``python test/helpers/bag_publisher.py --count N --rate HZ [--ack]``:

1. publishes one transient-local ``std_msgs/String`` on ``/latched`` and prints
   ``LATCHED`` (the recorder is started after this, so it joins late);
2. waits until a subscriber (the recorder) is matched on each stream topic;
3. publishes ``N`` messages on ``/bench/chatter`` (String ``'<i>'``) and
   ``/bench/trajectory`` (JointTrajectory, ``positions[0] = i``) at ``HZ``, paced
   to absolute deadlines, then prints ``SENT {json}``;
4. with ``--ack``: waits until the recorder's ``/recorder/stats`` reports every
   message as received, and prints ``ACK {json}`` (or ``NOACK {json}`` on timeout).

Exit code 0 unless matching the recorder timed out (2).
"""

import argparse
import json
import sys
import time
from typing import Dict

from diagnostic_msgs.msg import DiagnosticArray
import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

STREAMS = {'/bench/chatter': String, '/bench/trajectory': JointTrajectory}
LATCHED = '/latched'
LATCHED_TEXT = 'late joiners get this'


def _message(topic: str, i: int) -> object:
    if topic == '/bench/chatter':
        return String(data=str(i))
    message = JointTrajectory(joint_names=['a', 'b'])
    message.header.frame_id = 'base_link'
    message.points = [JointTrajectoryPoint(positions=[float(i), 0.5])]
    return message


def received_counts(array: DiagnosticArray) -> Dict[str, int]:
    """Messages received per topic, from the recorder's ``~/stats`` (one status a topic)."""
    out = {}
    for status in array.status:
        if status.name.startswith('recorder: /'):
            values = {kv.key: kv.value for kv in status.values}
            out[status.name.removeprefix('recorder: ')] = int(values['received'])
    return out


def _spin_until(node: Node, condition: object, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        rclpy.spin_once(node, timeout_sec=0.05)
    return bool(condition())


def main() -> int:
    """Run the steps of the module docstring."""
    parser = argparse.ArgumentParser()
    parser.add_argument('--count', type=int, default=1000)
    parser.add_argument('--rate', type=float, default=500.0)
    parser.add_argument('--ack', action='store_true')
    parser.add_argument('--timeout', type=float, default=15.0)
    options = parser.parse_args()

    rclpy.init()
    node = Node('bag_test_publisher')
    latched_qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
    latched = node.create_publisher(String, LATCHED, latched_qos)
    latched.publish(String(data=LATCHED_TEXT))
    print('LATCHED', flush=True)

    stream_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                            reliability=ReliabilityPolicy.RELIABLE)
    publishers = {topic: node.create_publisher(cls, topic, stream_qos)
                  for topic, cls in STREAMS.items()}
    if not _spin_until(node, lambda: all(p.get_subscription_count() > 0
                                         for p in publishers.values()), options.timeout):
        print('NOMATCH', flush=True)
        return 2
    time.sleep(0.2)  # let the reliable writers finish matching (heartbeats, acks)

    messages = {topic: [_message(topic, i) for i in range(options.count)]
                for topic in publishers}
    period = 1.0 / options.rate
    start = time.perf_counter()
    first_ns = time.time_ns()
    for i in range(options.count):
        delay = start + i * period - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        for topic, publisher in publishers.items():
            publisher.publish(messages[topic][i])
    sent = {topic: options.count for topic in publishers}
    print('SENT ' + json.dumps({'sent': sent, 'first_ns': first_ns, 'last_ns': time.time_ns(),
                                'seconds': time.perf_counter() - start}), flush=True)

    if options.ack:
        received: Dict[str, int] = {}

        def on_stats(array: DiagnosticArray) -> None:
            received.update(received_counts(array))

        node.create_subscription(DiagnosticArray, '/recorder/stats', on_stats, 10)
        done = _spin_until(node, lambda: all(received.get(t, 0) >= n for t, n in sent.items())
                           and received.get(LATCHED, 0) >= 1, options.timeout)
        print(('ACK ' if done else 'NOACK ') + json.dumps(received), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
