"""recorder: record ROS 2 topics into a rosbag2 (MCAP) bag, as a node of its own.

:class:`Recorder` wires its parameters to a
:class:`~biped_gait.ros.graph_recorder.GraphRecorder` (graph discovery, QoS
adaptation, the writer thread and its counters) and a
:class:`~biped_gait.bag.BagWriter`. Parameters (read-only, :data:`PARAMETERS`):

============================  ==================================================
``bag_dir``                   bag directory (``bags/recording``); an existing one
                              is never touched: a new ``<bag_dir>_<stamp>`` is used
``include`` / ``exclude``     topic names or regular expressions (full match);
                              empty ``include`` = every topic; exclude wins
``discovery_period``          graph polling period [s] (0.5)
``flush_period``              max. age [s] of unflushed messages (1.0)
``queue_size``                messages between callbacks and the writer (10000)
``qos_depth``                 minimum history depth of the subscriptions (1000)
``compression``               ``zstd``, ``lz4`` or ``none``
``max_bag_duration``          start a new ``<name>_<N>.mcap`` after this span of
                              log time [s]; 0 = never (600)
``max_bag_size``              start a new file once one has this many bytes; 0 =
                              never (67108864 = 64 MiB)
``diagnostics.dropped_warn``  ``/diagnostics`` WARN above this many dropped (0),
``diagnostics.dropped_error`` ERROR above this many (1000)
============================  ==================================================

Receive times (the bag's log times) come from the node's clock, which follows
``/clock`` when ``use_sim_time`` is true. The two split limits work like rosbag2's
``--max-bag-duration`` and ``--max-bag-size`` (see :class:`~biped_gait.bag.BagWriter`);
each split is logged.

Counts per topic (received/written/dropped) go to ``~/stats``
(``diagnostic_msgs/DiagnosticArray``, 1 Hz) and to the log at the end; the bag's
health (``recorder: bag``) to ``/diagnostics`` (1 Hz of wall time,
:mod:`biped_gait.ros.diagnostics`). SIGINT/SIGTERM end the node cleanly and finish
the bag (summary and metadata.yaml); a bad ``bag_dir`` or parameter value is logged
and the process exits with 1.
"""

from pathlib import Path
import sys
from typing import Any, Dict, List, Optional

from diagnostic_msgs.msg import DiagnosticStatus
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.node import Node

from biped_gait.bag import BagWriter, Compression
from biped_gait.exceptions import BagError
from biped_gait.ros import diagnostics
from biped_gait.ros.executor import run_until_shutdown
from biped_gait.ros.graph_recorder import DEFAULT_QUEUE_SIZE, GraphRecorder
from biped_gait.ros.param_specs import (BAG_DIR, check_parameters, declare_parameters,
                                        MAX_BAG_DURATION, MAX_BAG_SIZE, NodeParameter)
from biped_gait.ros.subscription_qos import DEFAULT_DEPTH
from biped_gait.ros.topic_filter import compile_patterns

#: name -> declaration (all read-only: set at launch).
PARAMETERS: Dict[str, NodeParameter] = {
    'bag_dir': BAG_DIR,
    'include': NodeParameter((), 'topics (names or regexes) to record; empty = all'),
    'exclude': NodeParameter((), 'topics (names or regexes) never recorded'),
    'discovery_period': NodeParameter(0.5, 'graph polling period [s]', limits=(1e-3, 3600.0)),
    'flush_period': NodeParameter(1.0, 'max. age of unflushed messages [s]',
                                  limits=(1e-3, 3600.0)),
    'queue_size': NodeParameter(DEFAULT_QUEUE_SIZE, 'callback -> writer queue bound '
                                                    '[messages]', limits=(1, 10 ** 8)),
    'qos_depth': NodeParameter(DEFAULT_DEPTH, 'minimum subscription history depth '
                                              '[messages]', limits=(1, 10 ** 6)),
    'compression': NodeParameter('zstd', 'chunk compression',
                                 choices=tuple(c.value for c in Compression)),
    'max_bag_duration': MAX_BAG_DURATION,
    'max_bag_size': MAX_BAG_SIZE,
    **diagnostics.RECORDER_THRESHOLDS,
}


class Recorder(Node):
    """The ``recorder`` node: a :class:`GraphRecorder` configured by parameters.

    Raises:
        BagError: ``bag_dir`` cannot be created or written.
        ValueError: an invalid topic pattern.
        rclpy.exceptions.ParameterException: a parameter value of the wrong type or
            outside its range (the message names the parameter and the limit).
    """

    def __init__(self) -> None:
        super().__init__('recorder')
        self.add_on_set_parameters_callback(lambda ps: check_parameters(PARAMETERS, ps))
        p = declare_parameters(self, PARAMETERS)
        compile_patterns([*p['include'], *p['exclude']])  # fail before creating the bag
        self.writer = BagWriter(p['bag_dir'], compression=Compression(p['compression']),
                                flush_period_s=float(p['flush_period']),
                                max_bag_duration=float(p['max_bag_duration']),
                                max_bag_size=int(p['max_bag_size']), on_split=self._on_split)
        self.graph = GraphRecorder(self, self.writer, include=p['include'],
                                   exclude=p['exclude'],
                                   discovery_period=float(p['discovery_period']),
                                   queue_size=int(p['queue_size']), depth=int(p['qos_depth']),
                                   stats_topic='~/stats',
                                   dropped_warn=int(p['diagnostics.dropped_warn']),
                                   dropped_error=int(p['diagnostics.dropped_error']))
        self._finished = False
        diagnostics.publish_periodically(self, self.diagnostic_statuses,
                                         lambda: self.get_clock().now().nanoseconds)
        self.get_logger().info(f'recording into {self.writer.path}')

    def _on_split(self, closed: Path, opened: Path) -> None:
        self.get_logger().info(f'bag split: {closed.name} finished, writing {opened.name}')

    def diagnostic_statuses(self) -> List[DiagnosticStatus]:
        """The node's statuses now: the bag's health (none once finishing)."""
        return [] if self._finished else [self.graph.health('recorder: bag')]

    def finish(self) -> None:
        """Finish the recording (safe to call twice)."""
        self._finished = True
        self.graph.finish()


def main(args: Optional[List[str]] = None) -> int:
    """Run the recorder until SIGINT/SIGTERM; return the exit code.

    Returns:
        0 after a clean stop, 1 if the parameters or ``bag_dir`` are unusable or the
        bag could not be finished.
    """
    rclpy.init(args=args)  # installs rclpy's SIGINT and SIGTERM handlers (shut down)
    logger = rclpy.logging.get_logger('recorder')
    node: Any
    try:
        node = Recorder()
    except (BagError, ValueError, ParameterException) as err:
        logger.fatal(f'cannot start: {err}')
        rclpy.try_shutdown()
        return 1
    return run_until_shutdown(node)


if __name__ == '__main__':
    sys.exit(main())
