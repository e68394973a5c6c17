"""biped_sim's embedded recording: its bag, graph recorder, metadata and attachments.

:class:`SimRecording` creates the :class:`~biped_gait.bag.BagWriter` in ``bag_dir``
and a :class:`~biped_gait.ros.graph_recorder.GraphRecorder` that records every other
topic of the graph raw; the node's own topics are written directly (excluded from the
graph). The gait server's report goes in as MCAP metadata (``gait_parameters``,
``gait_report``, numbered from the second one on) and ``/robot_description`` as the
attachment ``biped.urdf`` (each distinct text once).
"""

from pathlib import Path
from typing import Callable, Mapping, Optional, Sequence, Set, Tuple

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node

from biped_gait.bag import BagWriter
from biped_gait.exceptions import BagError
from biped_gait.ros.graph_recorder import GraphRecorder


class SimRecording:
    """The bag of biped_sim and the graph recorder that fills it.

    Args:
        node: the node (graph queries, subscriptions, timers, logging).
        bag_dir: the bag directory (a new sibling if it exists).
        max_bag_duration: split after this long [s] of log time (0 = never).
        max_bag_size: split at this size [bytes] (0 = never).
        own_topics: topics the node writes directly (never subscribed).
        clock: log time [ns] of recorded messages (None: the node's clock).
        dropped_warn: the recorder's status is WARN above this many dropped messages.
        dropped_error: ... and ERROR above this many.

    Raises:
        BagError: ``bag_dir`` cannot be created or written.
    """

    def __init__(self, node: Node, bag_dir: str, max_bag_duration: float, max_bag_size: int,
                 own_topics: Sequence[str], clock: Optional[Callable[[], int]],
                 dropped_warn: int, dropped_error: int) -> None:
        self._node = node
        self.writer = BagWriter(bag_dir, max_bag_duration=max_bag_duration,
                                max_bag_size=max_bag_size, on_split=self._on_split)
        self.writer.start()
        # Own topics are written directly (write_direct): the bag gets exactly what was
        # published, without a DDS round trip into this process's executor.
        self.recorder = GraphRecorder(node, self.writer, exclude=list(own_topics),
                                      clock=clock, dropped_warn=dropped_warn,
                                      dropped_error=dropped_error)
        self._attached: Set[Tuple[str, int]] = set()
        self._reports = 0

    @property
    def path(self) -> Path:
        """The bag directory."""
        return self.writer.path

    def _on_split(self, closed: Path, opened: Path) -> None:
        self._node.get_logger().info(
            f'bag split: {closed.name} complete, recording into {opened.name}')

    def receives(self, topic: str) -> bool:
        """Whether ``topic`` is recorded from the graph already (or not wanted at all)."""
        return not self.recorder.wanted(topic) or self.recorder.receiving(topic)

    def attach(self, name: str, data: bytes, media_type: str) -> None:
        """Attach ``data`` as ``name`` unless the same data was attached already."""
        key = (name, hash(data))
        if key in self._attached:
            return
        self._attached.add(key)
        try:
            self.recorder.add_attachment(name, data, media_type)
        except BagError as err:
            self._node.get_logger().warning(f'cannot attach {name}: {err}')

    def add_report(self, parameters: Mapping[str, str], report: Mapping[str, str]) -> None:
        """Store a gait report (and its parameters, if any) as metadata records."""
        suffix = '' if self._reports == 0 else f'_{self._reports}'
        self._reports += 1
        try:
            if parameters:
                self.recorder.add_metadata(f'gait_parameters{suffix}', dict(parameters))
            self.recorder.add_metadata(f'gait_report{suffix}', dict(report))
        except (BagError, ValueError) as err:
            self._node.get_logger().warning(f'cannot store the gait report: {err}')

    def health(self, name: str, hardware_id: str) -> DiagnosticStatus:
        """The recorder's status (see :meth:`GraphRecorder.health`)."""
        return self.recorder.health(name, hardware_id)

    def finish(self) -> None:
        """Finish the recorder and the bag (raises BagError if it cannot)."""
        self.recorder.finish()
