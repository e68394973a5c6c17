"""GraphRecorder: records the topics of the ROS graph into a bag, inside any node.

It discovers topics every ``discovery_period`` [s], subscribes to each wanted topic
(:class:`~biped_gait.ros.topic_filter.TopicFilter`) with raw (serialised)
subscriptions whose QoS is adapted to the publishers the way rosbag2 does it
(:mod:`biped_gait.ros.subscription_qos`), and hands ``(topic, bytes, receive time
[ns])`` through a bounded queue to a writer thread that owns the
:class:`~biped_gait.bag.BagWriter` calls. A full queue drops the message and counts
it (:class:`~biped_gait.ros.topic_stats.TopicStats`, exact under threads).
Pre-serialised messages of topics nobody publishes over DDS (``/tf``: there is no
``tf2_msgs`` Python package) go in with :meth:`GraphRecorder.write_direct`. The
``recorder`` node (:mod:`biped_gait.ros.recorder`) and ``biped_sim`` embed one.
"""

import importlib
import queue
import sys
import threading
import traceback
from typing import Any, Callable, Dict, Optional, Sequence, Set

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile

from biped_gait.bag import BagWriter
from biped_gait.exceptions import BagError
from biped_gait.ros.diagnostics import recorder_status
from biped_gait.ros.subscription_qos import (adapt_qos, DEFAULT_DEPTH, mixed_policies,
                                             qos_to_dict)
from biped_gait.ros.topic_filter import TopicFilter
from biped_gait.ros.topic_stats import counter_values, TopicStats, totals

#: Default bound of the callback -> writer-thread queue [messages].
DEFAULT_QUEUE_SIZE = 10000
#: QoS recorded for a ``write_direct`` topic by default (what a tf2 broadcaster offers).
DIRECT_QOS = [{'history': 'keep_last', 'depth': 100, 'reliability': 'reliable',
               'durability': 'volatile'}]
#: How often [s] the writer thread checks the flush deadline when idle.
_IDLE_POLL = 0.1
_STOP = object()


def message_class(type_name: str) -> Any:
    """The Python message class of ``pkg/msg/Name``.

    Raises:
        ImportError: the package has no Python module (e.g. tf2_msgs from the wheels).
    """
    package, _, name = type_name.rpartition('/')
    module = importlib.import_module(package.replace('/', '.'))
    try:
        return getattr(module, name)
    except AttributeError as err:
        raise ImportError(f'{module.__name__} has no {name}') from err


class GraphRecorder:
    """Records the topics of the ROS graph into a :class:`BagWriter`, inside any node.

    Args:
        node: the node whose graph queries, subscriptions and timers are used (its
            executor must spin).
        writer: the bag; started here if it was not. :meth:`finish` finishes it.
        include: topic names or regular expressions to record; empty = every topic.
            Hidden topics (a ``/_...`` part) are recorded only when included.
        exclude: names or regular expressions never recorded (wins over include).
        discovery_period: graph polling period [s].
        queue_size: bound of the queue between callbacks and the writer thread.
        depth: minimum history depth of the subscriptions.
        stats_topic: where to publish the counters as a DiagnosticArray every
            ``stats_period`` [s]; None publishes nothing (see :meth:`diagnostics`).
        stats_period: [s].
        clock: the receive time [ns] of recorded messages (their log time in the bag);
            default: the node's clock, ``node.get_clock().now().nanoseconds``, which
            follows ``/clock`` when ``use_sim_time`` is true.
        dropped_warn: the bag's status is WARN above this many dropped messages.
        dropped_error: ... and ERROR above this many (None: never; a write error is).

    Raises:
        ValueError: an invalid pattern or period.
        BagError: the writer cannot be started.
    """

    def __init__(self, node: Node, writer: BagWriter, *, include: Sequence[str] = (),
                 exclude: Sequence[str] = (), discovery_period: float = 0.5,
                 queue_size: int = DEFAULT_QUEUE_SIZE, depth: int = DEFAULT_DEPTH,
                 stats_topic: Optional[str] = None, stats_period: float = 1.0,
                 clock: Optional[Callable[[], int]] = None, dropped_warn: int = 0,
                 dropped_error: Optional[int] = None) -> None:
        if not discovery_period > 0:
            raise ValueError(f'{discovery_period=} must be > 0 s')
        if queue_size < 1:
            raise ValueError(f'{queue_size=} must be >= 1')
        if depth < 1:
            raise ValueError(f'{depth=} must be >= 1')
        self.node = node
        self.writer = writer
        self.dropped_warn = int(dropped_warn)
        self.dropped_error = None if dropped_error is None else int(dropped_error)
        if clock is None:
            node_clock = node.get_clock()

            def clock() -> int:
                return node_clock.now().nanoseconds
        self.clock: Callable[[], int] = clock
        self._filter = TopicFilter(include, exclude)
        self._depth = int(depth)
        self._queue: 'queue.Queue[Any]' = queue.Queue(maxsize=int(queue_size))
        self.stats: Dict[str, TopicStats] = {}
        self._subscriptions: Dict[str, Any] = {}
        self._direct: Set[str] = set()
        self._ignored: Set[str] = set()
        self._warned: Set[str] = set()
        self._lock = threading.Lock()
        self._finished = False
        self._write_error: Optional[BagError] = None
        if not writer.started:
            writer.start()
        self._thread = threading.Thread(target=self._write_loop, name='bag_writer',
                                        daemon=True)
        self._thread.start()
        # Graph polling and statistics run on the wall clock: with use_sim_time, a node
        # clock that waits for /clock would not fire before the simulation starts.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._discovery_timer = node.create_timer(discovery_period, self.discover,
                                                  clock=steady)
        self._stats_publisher = None
        self._stats_timer = None
        if stats_topic is not None:
            self._stats_publisher = node.create_publisher(DiagnosticArray, stats_topic, 10)
            self._stats_timer = node.create_timer(stats_period, self._publish_stats,
                                                  clock=steady)

    # -- discovery ------------------------------------------------------------------------------

    def wanted(self, name: str) -> bool:
        """Whether topic ``name`` is to be recorded from the graph."""
        return name not in self._direct and self._filter.wanted(name)

    def discover(self) -> None:
        """Subscribe to every wanted topic that has publishers (the timer's callback)."""
        if self._finished:
            return
        for name, type_names in self.node.get_topic_names_and_types():
            if name in self._subscriptions or name in self._ignored or name in self._direct:
                continue
            if not self.wanted(name):
                self._ignored.add(name)
                continue
            if len(type_names) != 1:
                self._warn_once(name, f'{name} has several types ({", ".join(type_names)}): '
                                'not recorded until it has one')
                continue
            self._subscribe(name, type_names[0])

    def receiving(self, name: str) -> bool:
        """Whether topic ``name`` is subscribed and matched with at least one publisher."""
        subscription = self._subscriptions.get(name)
        return subscription is not None and subscription.get_publisher_count() > 0

    def _subscribe(self, name: str, type_name: str) -> None:
        publishers = self.node.get_publishers_info_by_topic(name)
        if not publishers:
            return  # only subscribers so far: nothing to adapt the QoS to yet
        try:
            msg_class = message_class(type_name)
        except ImportError as err:
            self._ignored.add(name)
            self.node.get_logger().warning(
                f'not recording {name}: no Python module for {type_name} ({err})')
            return
        offered = [p.qos_profile for p in publishers]
        qos = adapt_qos(offered, self._depth)
        self._warn_mixed(name, offered)
        type_hash = str(publishers[0].topic_type_hash)
        try:
            with self._lock:
                self.writer.add_topic(name, type_name, [qos_to_dict(p) for p in offered],
                                      type_hash=None if type_hash == 'INVALID' else type_hash)
                stats = self.stats.setdefault(name, TopicStats())
        except (BagError, ValueError) as err:
            self._ignored.add(name)
            self.node.get_logger().warning(f'not recording {name}: {err}')
            return
        self._subscriptions[name] = self.node.create_subscription(
            msg_class, name, self._make_callback(name, stats), qos, raw=True)
        self.node.get_logger().info(
            f'recording {name} [{type_name}] ({qos.reliability.name.lower()}, '
            f'{qos.durability.name.lower()}, depth {qos.depth})')

    def _make_callback(self, name: str, stats: TopicStats) -> Any:
        put = self._queue.put_nowait
        now = self.clock
        count = stats.add

        def callback(data: bytes) -> None:
            count(received=1)
            try:
                put((name, data, now()))
            except queue.Full:
                count(dropped=1)
        return callback

    def _warn_mixed(self, name: str, offered: Sequence[QoSProfile]) -> None:
        for policy, value, count in mixed_policies(offered):
            self.node.get_logger().warning(
                f'{name}: only {count} of {len(offered)} publishers offer '
                f'{value} {policy}; subscribing without it')

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.node.get_logger().warning(text)

    # -- direct writes and pass-throughs --------------------------------------------------------

    def write_direct(self, topic: str, type_name: str, data: bytes,
                     log_time_ns: Optional[int] = None,
                     offered_qos: Optional[Sequence[Dict[str, Any]]] = None) -> bool:
        """Record one pre-serialised message of a topic that is not subscribed.

        For messages a node computes but does not (or cannot) publish over DDS, e.g.
        ``/tf`` from :func:`biped_gait.bag.encode_tf`. The topic is registered on
        first use and is then never subscribed from the graph.

        Args:
            topic: topic name.
            type_name: ``pkg/msg/Name``.
            data: CDR bytes.
            log_time_ns: [ns since the epoch]; None: now on the recorder's ``clock``.
            offered_qos: QoS recorded for the topic (default: :data:`DIRECT_QOS`,
                reliable, volatile, keep-last 100, as a tf2 broadcaster offers).

        Returns:
            Whether the message was queued (False: queue full, counted as dropped).

        Raises:
            BagError: the topic is recorded from the graph already, has another type, or
                its type has no definition; or the recorder is finished.
        """
        if self._finished:
            raise BagError(str(self.writer.path), 'the recorder is finished')
        if topic not in self._direct:
            with self._lock:
                if self._finished:
                    raise BagError(str(self.writer.path), 'the recorder is finished')
                if topic in self._subscriptions:
                    raise BagError(str(self.writer.path),
                                   f'{topic} is already recorded from the graph')
                self.writer.add_topic(topic, type_name,
                                      DIRECT_QOS if offered_qos is None else offered_qos)
                self.stats.setdefault(topic, TopicStats())
                self._direct.add(topic)
        stats = self.stats[topic]
        stats.add(received=1)
        log_time = self.clock() if log_time_ns is None else int(log_time_ns)
        try:
            self._queue.put_nowait((topic, data, log_time))
        except queue.Full:
            stats.add(dropped=1)
            return False
        return True

    def add_metadata(self, name: str, data: Dict[str, str]) -> None:
        """Add an MCAP metadata record (see :meth:`BagWriter.add_metadata`)."""
        self.writer.add_metadata(name, data)

    def add_attachment(self, name: str, data: bytes, media_type: str) -> None:
        """Add an MCAP attachment (see :meth:`BagWriter.add_attachment`)."""
        self.writer.add_attachment(name, data, media_type)

    # -- writer thread --------------------------------------------------------------------------

    def _write_loop(self) -> None:
        get = self._queue.get
        write = self.writer.write
        while True:
            try:
                item = get(timeout=_IDLE_POLL)
            except queue.Empty:
                self._flush_if_due()
                continue
            if item is _STOP:
                return
            topic, data, log_time = item
            try:
                write(topic, data, log_time)
            except BagError as err:                  # I/O: count it, keep draining
                self._write_failed(topic, err)
                continue
            except Exception as err:  # noqa: B902 -- the writer thread's boundary: a write
                # failing in any way counts as a drop and the thread goes on draining the
                # queue, so that the counts stay exact and finish() can end it.
                self._write_failed(topic, BagError(str(self.writer.path),
                                                   f'write failed: {err!r}'),
                                   traceback.format_exc())
                continue
            self.stats[topic].add(written=1)

    def _write_failed(self, topic: str, err: BagError, trace: str = '') -> None:
        """Count a failed write as dropped; log the first failure (with its traceback)."""
        self.stats[topic].add(dropped=1)
        if self._write_error is None:
            self._write_error = err
            self.node.get_logger().error(f'bag write failed, dropping: {err}'
                                         + (f'\n{trace}' if trace else ''))

    def _flush_if_due(self) -> None:
        try:
            self.writer.flush_if_due()
        except BagError as err:
            if self._write_error is None:
                self._write_error = err
                self.node.get_logger().error(f'bag flush failed: {err}')

    # -- statistics -----------------------------------------------------------------------------

    def final_counts(self) -> Dict[str, str]:
        """Totals and per-topic counts as MCAP metadata (``recorder_stats``) strings."""
        received = written = dropped = 0
        out: Dict[str, str] = {}
        for topic, stats in sorted(self.stats.items()):
            r, w, d = stats.snapshot()
            received, written, dropped = received + r, written + w, dropped + d
            out[f'{topic}.received'] = str(r)
            out[f'{topic}.dropped'] = str(d)
        out.update(received=str(received), written=str(written), dropped=str(dropped))
        return out

    def health(self, name: str = 'recorder: bag', hardware_id: Optional[str] = None
               ) -> DiagnosticStatus:
        """The totals as one status, levelled by ``dropped_warn`` / ``dropped_error``.

        Args:
            name: the status name.
            hardware_id: default: the bag's path.

        Returns:
            ERROR after a write error or above ``dropped_error`` dropped messages, WARN
            above ``dropped_warn``, else OK; values: received, written, dropped (also
            per topic that dropped any), bag, topics, queue.
        """
        stats = list(self.stats.items())
        total = totals([s for _, s in stats])
        path = str(self.writer.path)
        return recorder_status(
            name, path if hardware_id is None else hardware_id, total.snapshot(),
            {topic: s.dropped for topic, s in stats if s.dropped}, self.dropped_warn,
            self.dropped_error, '' if self._write_error is None else str(self._write_error),
            {'bag': path, 'topics': len(stats), 'queue': self._queue.qsize()})

    def diagnostics(self) -> DiagnosticArray:
        """The counters as a DiagnosticArray: :meth:`health` of the bag, one status per topic."""
        array = DiagnosticArray()
        array.header.stamp = self.node.get_clock().now().to_msg()
        array.status.append(self.health())
        for topic, stats in sorted(self.stats.items()):
            array.status.append(DiagnosticStatus(
                level=DiagnosticStatus.WARN if stats.dropped else DiagnosticStatus.OK,
                name=f'recorder: {topic}', message=topic, hardware_id=str(self.writer.path),
                values=counter_values(stats)))
        return array

    def _publish_stats(self) -> None:
        if self._stats_publisher is not None and not self._finished:
            self._stats_publisher.publish(self.diagnostics())

    def summary(self) -> str:
        """One line per topic: received, written and dropped counts."""
        lines = [f'{topic}: received {r}, written {w}, dropped {d}'
                 for topic, (r, w, d) in sorted((t, s.snapshot())
                                                for t, s in self.stats.items())]
        return '\n'.join(lines) if lines else '(no topics)'

    # -- end ------------------------------------------------------------------------------------

    def finish(self) -> None:
        """Stop subscribing, write what is queued, finish the bag, log the counts.

        Safe to call more than once, also after ``rclpy.shutdown``.
        """
        with self._lock:
            if self._finished:
                return
            self._finished = True
        for entity, destroy in ((self._discovery_timer, self.node.destroy_timer),
                                (self._stats_timer, self.node.destroy_timer),
                                *((s, self.node.destroy_subscription)
                                  for s in self._subscriptions.values())):
            if entity is not None:
                try:
                    destroy(entity)
                except RuntimeError:  # rclpy's InvalidHandle/RCLError: the node is gone
                    pass
        while self._thread.is_alive():
            try:
                self._queue.put(_STOP, timeout=0.5)
                break
            except queue.Full:
                continue
        self._thread.join()
        try:
            if self.writer.started and not self.writer.finished:
                self.writer.add_metadata('recorder_stats', self.final_counts())
            self.writer.finish()
        except BagError as err:
            self._log('error', f'cannot finish the bag: {err}')
            raise
        finally:
            self._log('info', f'bag {self.writer.path}:\n{self.summary()}')

    def _log(self, severity: str, text: str) -> None:
        """Log through the node, or to stderr once the context is shut down (no /rosout)."""
        if self.node.context.ok():
            getattr(self.node.get_logger(), severity)(text)
        else:
            print(f'[{severity.upper()}] [{self.node.get_name()}]: {text}', file=sys.stderr,
                  flush=True)
