"""Record the gait server's stream in its own process (a helper of bench_gait_server).

Subscribes with a raw (serialized) subscription, so the measurement costs no
deserialization, and writes an ``.npz`` with, per received message, the header
stamp [ns] and the receive time [ns, CLOCK_REALTIME, the clock of ROS time], plus
the server's last ``~/stream_stats`` as JSON::

    python benchmarks/stream_subscriber.py --duration 5 --out /tmp/stream.npz

Prints ``recording`` ``--settle`` seconds after the first message arrived (then
records ``--duration`` seconds) and ``done`` at the end. Exit status 0, or 1 when
nothing arrived within ``--wait`` seconds.
"""

import argparse
import json
import os
import sys
import threading
import time
from typing import Dict, List, Optional

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from trajectory_msgs.msg import JointTrajectory

from biped_gait.ros.wire import read_stamp


def main(argv: Optional[List[str]] = None) -> int:
    """Record stamps and receive times of ``--topic`` into ``--out``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--topic', default='/joint_trajectory')
    parser.add_argument('--stats', default='/gait_server/stream_stats')
    parser.add_argument('--duration', type=float, default=5.0, help='[s]')
    parser.add_argument('--wait', type=float, default=20.0, help='[s]')
    parser.add_argument('--settle', type=float, default=1.0,
                        help='[s] between the first message and the recording (backlog)')
    parser.add_argument('--out', required=True)
    parser.add_argument('--realtime-priority', type=int, default=0,
                        help='SCHED_FIFO priority of this process and the threads it starts '
                             '(DDS, executor) as a real-time controller would run; 0: normal')
    args = parser.parse_args(argv)
    if args.realtime_priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.realtime_priority))
        except (AttributeError, OSError) as err:
            print(f'normal scheduling ({err})', file=sys.stderr)

    rclpy.init()
    node = Node('stream_subscriber')
    stamps: List[int] = []
    received: List[int] = []
    stats: Dict[str, str] = {}
    first = threading.Event()

    def on_stream(data: bytes) -> None:
        received.append(time.time_ns())
        stamps.append(read_stamp(data))
        first.set()

    def on_stats(msg: DiagnosticArray) -> None:
        if msg.status:
            stats.clear()
            stats.update({kv.key: kv.value for kv in msg.status[0].values})

    node.create_subscription(JointTrajectory, args.topic, on_stream,
                             QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE),
                             raw=True)
    node.create_subscription(DiagnosticArray, args.stats, on_stats, 10)
    executor = EventsExecutor()
    executor.add_node(node)

    def spin() -> None:
        # EventsExecutor.spin() does not return on shutdown (rclpy 7.1): spin_once.
        try:
            while rclpy.ok():
                executor.spin_once(timeout_sec=0.1)
        except Exception:       # noqa: B902 -- ExternalShutdownException at the end
            pass

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    ok = first.wait(args.wait)
    if ok:
        time.sleep(args.settle)
        start = len(stamps)
        print('recording', flush=True)
        time.sleep(args.duration)
        end = len(stamps)
        time.sleep(1.1)             # one more ~/stream_stats, covering the window
        np.savez(args.out, stamp=np.array(stamps[start:end], dtype=np.int64),
                 received=np.array(received[start:end], dtype=np.int64),
                 stats=np.array(json.dumps(stats)))
        print('done', flush=True)
    rclpy.try_shutdown()
    thread.join(timeout=2.0)
    node.destroy_node()
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
