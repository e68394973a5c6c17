"""Record ROS 2 topics into a rosbag2 (MCAP) bag: a ``recorder`` node, and an embeddable part.

:class:`GraphRecorder` works inside any node (the simulator embeds one): it
discovers topics every ``discovery_period`` [s], subscribes to each wanted topic
with raw (serialised) subscriptions whose QoS is adapted to the publishers the
way rosbag2 does it, and hands ``(topic, bytes, receive time [ns])`` through a
bounded queue to a writer thread that owns the :class:`~biped_gait.bag.BagWriter`
calls. A full queue drops the message and counts it. Pre-serialised messages of
topics nobody publishes over DDS (``/tf``: there is no ``tf2_msgs`` Python
package) go in with :meth:`GraphRecorder.write_direct`.

:class:`Recorder` is the ``recorder`` node around it. Parameters (read-only):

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
============================  ==================================================

Receive times (the bag's log times) come from the node's clock, which follows
``/clock`` when ``use_sim_time`` is true; an embedding node can pass its own
``clock``. The two split limits work like rosbag2's ``--max-bag-duration`` and
``--max-bag-size`` (see :class:`~biped_gait.bag.BagWriter`); each split is logged.

Counts per topic (received/written/dropped) go to ``~/stats``
(``diagnostic_msgs/DiagnosticArray``, 1 Hz) and to the log at the end.
SIGINT/SIGTERM end the node cleanly and finish the bag (summary and
metadata.yaml); a bad ``bag_dir`` is logged and the process exits with 1.
"""

import importlib
import math
from pathlib import Path
import queue
import re
import sys
import threading
from typing import Any, Callable, Dict, List, Optional, Sequence, Set, Tuple

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from biped_gait.bag.writer import (BagWriter, Compression, DEFAULT_MAX_BAG_DURATION,
                                   DEFAULT_MAX_BAG_SIZE, QosProfiles)
from biped_gait.exceptions import BagError
from biped_gait.ros.diagnostics import recorder_status

#: Minimum history depth of the recording subscriptions: the headroom [messages] a
#: topic has while the executor is busy (keep_last drops the oldest beyond it).
DEFAULT_DEPTH = 1000
#: Default bound of the callback -> writer-thread queue [messages].
DEFAULT_QUEUE_SIZE = 10000
#: Upper limits of the split parameters (ranges of their descriptors): one year [s], and
#: the largest int64 [bytes] (no practical limit).
MAX_BAG_DURATION_LIMIT = 365 * 24 * 3600.0
MAX_BAG_SIZE_LIMIT = 2 ** 63 - 1
#: How often [s] the writer thread checks the flush deadline when idle.
_IDLE_POLL = 0.1
_STOP = object()


class TopicStats:
    """Counters of one topic, exact under concurrent updates (one lock).

    The subscription callbacks (executor threads), ``write_direct`` callers and the
    writer thread all count; read the three together with :meth:`snapshot`.

    Attributes:
        received: messages taken from DDS (or passed to ``write_direct``).
        written: messages written to the bag.
        dropped: messages lost because the queue was full or a write failed.
    """

    __slots__ = ('_received', '_written', '_dropped', '_lock')

    def __init__(self) -> None:
        self._received = 0
        self._written = 0
        self._dropped = 0
        self._lock = threading.Lock()

    def add(self, received: int = 0, written: int = 0, dropped: int = 0) -> None:
        """Add to the counters (one atomic update)."""
        with self._lock:
            self._received += received
            self._written += written
            self._dropped += dropped

    def snapshot(self) -> Tuple[int, int, int]:
        """``(received, written, dropped)``, read together."""
        with self._lock:
            return self._received, self._written, self._dropped

    @property
    def received(self) -> int:
        """Messages received."""
        return self._received

    @property
    def written(self) -> int:
        """Messages written."""
        return self._written

    @property
    def dropped(self) -> int:
        """Messages dropped."""
        return self._dropped


def _totals(stats: Sequence[TopicStats]) -> TopicStats:
    """One TopicStats with the sums of ``stats``."""
    total = TopicStats()
    for one in stats:
        received, written, dropped = one.snapshot()
        total.add(received, written, dropped)
    return total


def compile_patterns(patterns: Sequence[str]) -> List['re.Pattern[str]']:
    """Topic patterns: each matches its exact name or as a full regular expression.

    Raises:
        ValueError: a pattern is not a valid regular expression.
    """
    compiled = []
    for pattern in patterns:
        try:
            compiled.append(re.compile(f'(?:{pattern})'))
        except re.error as err:
            raise ValueError(f'topic pattern {pattern!r}: {err}') from err
    return compiled


def _matches(name: str, patterns: Sequence['re.Pattern[str]']) -> bool:
    return any(p.pattern == f'(?:{name})' or p.fullmatch(name) for p in patterns)


def _is_hidden(name: str) -> bool:
    return any(part.startswith('_') for part in name.split('/'))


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
        self._include = compile_patterns(include)
        self._exclude = compile_patterns(exclude)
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
        if name in self._direct or _matches(name, self._exclude):
            return False
        if self._include:
            return _matches(name, self._include)
        return not _is_hidden(name)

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
        for policy, value in (('reliability', ReliabilityPolicy.RELIABLE),
                              ('durability', DurabilityPolicy.TRANSIENT_LOCAL)):
            count = sum(getattr(p, policy) == value for p in offered)
            if 0 < count < len(offered):
                self.node.get_logger().warning(
                    f'{name}: only {count} of {len(offered)} publishers offer '
                    f'{value.name.lower()} {policy}; subscribing without it')

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.node.get_logger().warning(text)

    # -- direct writes and pass-throughs --------------------------------------------------------

    def write_direct(self, topic: str, type_name: str, data: bytes,
                     log_time_ns: Optional[int] = None,
                     offered_qos: QosProfiles = None) -> bool:
        """Record one pre-serialised message of a topic that is not subscribed.

        For messages a node computes but does not (or cannot) publish over DDS, e.g.
        ``/tf`` from :func:`biped_gait.bag.encode_tf`. The topic is registered on
        first use and is then never subscribed from the graph.

        Args:
            topic: topic name.
            type_name: ``pkg/msg/Name``.
            data: CDR bytes.
            log_time_ns: [ns since the epoch]; None: now on the recorder's ``clock``.
            offered_qos: QoS recorded for the topic (default: reliable, volatile,
                keep-last 100, as a tf2 broadcaster offers).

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
                if offered_qos is None:
                    offered_qos = [{'history': 'keep_last', 'depth': 100,
                                    'reliability': 'reliable', 'durability': 'volatile'}]
                self.writer.add_topic(topic, type_name, offered_qos)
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
            except Exception as err:  # BagError (I/O), or anything: keep draining the queue
                self.stats[topic].add(dropped=1)
                if self._write_error is None:
                    self._write_error = err if isinstance(err, BagError) else BagError(
                        str(self.writer.path), f'write failed: {err!r}')
                    self.node.get_logger().error(f'bag write failed, dropping: {err}')
                continue
            self.stats[topic].add(written=1)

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
        totals = _totals([s for _, s in stats])
        path = str(self.writer.path)
        return recorder_status(
            name, path if hardware_id is None else hardware_id, totals.snapshot(),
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
                values=_counter_values(stats)))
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
                except Exception:  # the context may be shut down already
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


def _counter_values(stats: TopicStats) -> List[KeyValue]:
    return [KeyValue(key=key, value=str(value))
            for key, value in zip(('received', 'written', 'dropped'), stats.snapshot())]


class Recorder(Node):
    """The ``recorder`` node: a :class:`GraphRecorder` configured by parameters.

    Raises:
        BagError: ``bag_dir`` cannot be created or written.
        ValueError: an invalid parameter value.
        rclpy.exceptions.ParameterException: a parameter override of the wrong type.
    """

    def __init__(self) -> None:
        super().__init__('recorder')
        bag_dir = self._declare('bag_dir', 'bags/recording',
                                'bag directory (a new sibling if it exists)')
        include = self._declare_list('include',
                                     'topics (names or regexes) to record; empty = all')
        exclude = self._declare_list('exclude', 'topics (names or regexes) never recorded')
        discovery = self._declare_number('discovery_period', 0.5, 'graph polling period [s]')
        flush = self._declare_number('flush_period', 1.0, 'max. age of unflushed messages [s]')
        queue_size = self._declare_number('queue_size', DEFAULT_QUEUE_SIZE,
                                          'callback -> writer queue bound [messages]')
        depth = self._declare_number('qos_depth', DEFAULT_DEPTH,
                                     'minimum subscription history depth [messages]')
        compression = self._declare('compression', 'zstd', 'zstd, lz4 or none')
        max_duration = self._declare_number(
            'max_bag_duration', DEFAULT_MAX_BAG_DURATION,
            'start a new .mcap file after this span of log time [s]; 0 = never',
            floating_range=(0.0, MAX_BAG_DURATION_LIMIT))
        max_size = self._declare_number(
            'max_bag_size', DEFAULT_MAX_BAG_SIZE,
            'start a new .mcap file once one has this many bytes; 0 = never',
            integer_range=(0, MAX_BAG_SIZE_LIMIT))
        try:
            compression_value = Compression(str(compression).lower())
        except ValueError:
            raise ValueError(f'compression: {compression!r} is not one of '
                             f'{", ".join(c.value for c in Compression)}') from None
        for name, value in (('discovery_period', discovery), ('flush_period', flush)):
            if not value > 0:
                raise ValueError(f'{name}: {value} must be > 0 s')
        for name, value in (('queue_size', queue_size), ('qos_depth', depth)):
            if value != int(value) or value < 1:
                raise ValueError(f'{name}: {value} must be an integer >= 1')
        if not (math.isfinite(max_duration) and 0 <= max_duration <= MAX_BAG_DURATION_LIMIT):
            raise ValueError(f'max_bag_duration: {max_duration} must be in 0 .. '
                             f'{MAX_BAG_DURATION_LIMIT:g} s (0 = no split by duration)')
        if (not math.isfinite(max_size) or max_size != int(max_size)
                or not 0 <= max_size <= MAX_BAG_SIZE_LIMIT):
            raise ValueError(f'max_bag_size: {max_size} must be an integer in 0 .. '
                             f'{MAX_BAG_SIZE_LIMIT} bytes (0 = no split by size)')
        compile_patterns([*include, *exclude])  # fail before creating the bag directory
        self.writer = BagWriter(bag_dir, compression=compression_value,
                                flush_period_s=float(flush),
                                max_bag_duration=float(max_duration),
                                max_bag_size=int(max_size), on_split=self._on_split)
        self.graph = GraphRecorder(self, self.writer, include=include, exclude=exclude,
                                   discovery_period=float(discovery),
                                   queue_size=int(queue_size), depth=int(depth),
                                   stats_topic='~/stats')
        self.get_logger().info(f'recording into {self.writer.path}')

    def _on_split(self, closed: Path, opened: Path) -> None:
        self.get_logger().info(f'bag split: {closed.name} finished, writing {opened.name}')

    def _declare(self, name: str, default: Any, description: str) -> Any:
        descriptor = ParameterDescriptor(description=description, read_only=True)
        return self.declare_parameter(name, default, descriptor).value

    def _declare_number(self, name: str, default: float, description: str,
                        floating_range: Optional[Tuple[float, float]] = None,
                        integer_range: Optional[Tuple[int, int]] = None) -> float:
        """A numeric parameter that accepts integer and floating-point overrides.

        The ranges go into the descriptor (``ros2 param describe`` shows them; rclpy
        checks a double against ``floating_range``, an integer against
        ``integer_range``); the caller validates the value for both types.
        """
        descriptor = ParameterDescriptor(description=description, read_only=True,
                                         dynamic_typing=True)
        if floating_range is not None:
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=floating_range[0], to_value=floating_range[1], step=0.0)]
        if integer_range is not None:
            descriptor.integer_range = [IntegerRange(
                from_value=integer_range[0], to_value=integer_range[1], step=1)]
        value = self.declare_parameter(name, default, descriptor).value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f'{name}: {value!r} is not a number')
        return value

    def _declare_list(self, name: str, description: str) -> List[str]:
        """A string-array parameter, empty when not given."""
        descriptor = ParameterDescriptor(description=description, read_only=True,
                                         type=ParameterType.PARAMETER_STRING_ARRAY)
        value = self.declare_parameter(name, rclpy.Parameter.Type.STRING_ARRAY,
                                       descriptor).value
        return list(value or [])

    def finish(self) -> None:
        """Finish the recording (safe to call twice)."""
        self.graph.finish()


def make_executor() -> Any:
    """An rclpy ``EventsExecutor`` (far cheaper per message), else a single-threaded one."""
    try:
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    except (ImportError, AttributeError, RuntimeError):
        return SingleThreadedExecutor()


def spin_until_shutdown(executor: Any) -> None:
    """Spin until the context shuts down (SIGINT/SIGTERM raise as usual).

    Not ``executor.spin()``: rclpy 7.1's EventsExecutor.spin() does not return when a
    signal shuts the context down (it busy-loops); spin_once raises as it should.
    """
    while rclpy.ok():
        executor.spin_once(timeout_sec=0.1)


def main(args: Optional[List[str]] = None) -> int:
    """Run the recorder until SIGINT/SIGTERM; return the exit code.

    Returns:
        0 after a clean stop, 1 if the parameters or ``bag_dir`` are unusable or the
        bag could not be finished.
    """
    rclpy.init(args=args)  # installs rclpy's SIGINT and SIGTERM handlers (shut down)
    logger = rclpy.logging.get_logger('recorder')
    try:
        node = Recorder()
    except (BagError, ValueError, ParameterException) as err:
        logger.fatal(f'cannot start: {err}')
        rclpy.try_shutdown()
        return 1
    executor = make_executor()
    executor.add_node(node)
    code = 0
    try:
        spin_until_shutdown(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        try:
            node.finish()
        except BagError:
            code = 1  # already logged
        node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
