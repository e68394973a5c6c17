"""The stream pacer of gait_server: which tick to send when, on /clock or to wall deadlines.

:class:`TickStreamer` sends tick after tick of a
:class:`~biped_gait.gait.stream.GaitStream` through an injected ``publish(tick, chunk,
row, restamp)`` callable, from pre-serialised :class:`~biped_gait.ros.stream_chunks.Chunk`
s that a producer thread builds :data:`LEAD_SECONDS` ahead into a ring. On simulated
time it follows a clock feed (:meth:`TickStreamer.clock`): tick 0 is anchored on the
first clock (once ``ready()``), tick ``k`` has the stamp ``t0 + k / rate`` and is sent
as soon as the clock is within :attr:`TickStreamer.lead_ticks` ticks (the horizon plus
one) of it; a clock that jumps back re-anchors ``t0`` and the stream goes on from the
tick it had reached; a stopped clock sends nothing more; nothing on that path reads
the wall clock. On the wall clock it paces ticks to absolute ``perf_counter``
deadlines (sleep, then spin the last :data:`SPIN_SECONDS`; SCHED_FIFO when
permitted) and keeps lateness statistics. No tick is ever skipped or repeated. It
needs no ROS node: the node injects its publishers, its subscriber count and its
logger.
"""

import collections
import os
import threading
import time
import traceback
from typing import Any, Callable, Deque, Dict, Optional, Tuple, TypeVar

import numpy as np

from biped_gait.gait.setpoints import Setpoints
from biped_gait.gait.stream import GaitStream, stamp_ns
from biped_gait.ros.stream_chunks import Chunk, CHUNK_TICKS

#: The pacing loop sleeps until this long before a deadline, then spins [s].
SPIN_SECONDS = 100e-6
#: The producer keeps this much pre-built ahead of the stream [s]: requests (switch,
#: stop, start) act on ticks after it. Off the stream thread, because a chunk costs
#: ~1 ms of Python when caches are cold (it does between ticks), 5x a hot loop.
LEAD_SECONDS = 0.1
#: Rate of the producer's rounds [Hz] (and so of the markers callback).
MARKER_RATE = 30.0
#: Delay between the construction of the streamer and tick 0 on the wall clock [s].
START_DELAY = 0.05
#: Latenesses kept for the statistics (p50/p99 of the last so many ticks).
STATS_WINDOW = 1000
#: How long a waiting thread sleeps before it looks at the halt flag again [s].
_POLL = 0.1
#: Wall time [s] before tick 0 after which the stream thread says, once, what it waits for.
_WAIT_REPORT = 10.0

#: ``publish(tick, chunk, row, restamp)``: send tick ``tick`` (row ``row`` of
#: ``chunk``); ``restamp`` is None when the chunk's stamps are right, else the stamp
#: [ns] the messages must carry (the chunk was built before a re-anchor).
Publish = Callable[[int, Chunk, int, Optional[int]], None]
#: ``build(first, window, t0) -> Chunk`` (:meth:`ChunkBuilder.build`).
Build = Callable[[int, Setpoints, int], Chunk]
#: ``markers(chunk, row, stamp)``: the setpoint published last, and its stamp [ns].
Markers = Callable[[Chunk, int, int], None]
T = TypeVar('T')


class TickStreamer:
    """Sends every tick of a gait stream once, in order, paced by a clock.

    Threads and what each owns:

    * the **stream thread** (``gait_stream``, started by :meth:`start`) calls
      ``publish``; it alone writes the progress (the last tick sent and its chunk,
      the anchor ``t0``, the lateness window and counters, ``realtime``,
      ``stream_error``), always under ``_state_lock``, which every reader takes too
      (:meth:`statistics`, :meth:`current`, :attr:`t0`, the producer);
    * the **producer thread** (``gait_producer``) builds chunks ahead, calls
      ``markers`` and prefetches; it appends chunks to the ring under
      ``_produce_lock`` (chunks in order) and the stream thread takes them from the
      left (a deque: a hand-over queue, append and popleft are atomic); the stream
      thread builds one itself only if the ring ran dry;
    * the **caller's threads** (the node's executor) feed the clock (:meth:`clock`,
      under the ``_clock_cond`` condition, which wakes the stream thread) and edit
      the schedule through :meth:`schedule`; the :class:`GaitStream` and the count
      of ticks pre-built are guarded by ``_lock``.

    Lock order: ``_produce_lock`` before ``_lock`` before ``_state_lock``.

    Args:
        stream: the schedule of setpoints (edited only through :meth:`schedule`).
        build: builds a chunk (:meth:`~biped_gait.ros.stream_chunks.ChunkBuilder.build`).
        publish: sends one tick (:data:`Publish`).
        rate: control rate [Hz].
        horizon: look-ahead points per message (requests act after them).
        sim_time: follow :meth:`clock` (True) or the wall clock (False).
        now_ns: wall clock: the node's clock [ns]; tick 0 is stamped ``now_ns()`` +
            :data:`START_DELAY` and sent :data:`START_DELAY` after construction (both
            read at one moment, so a stamp is its tick's deadline).
        realtime_priority: wall clock: SCHED_FIFO priority of the stream thread
            (0: normal scheduling).
        ready: simulated time: whether tick 0 may be anchored (someone listens).
        markers: called by the producer about :data:`MARKER_RATE` times a second.
        context_ok: False once the publishers' context is shut down (an error then
            is the shutdown, not a failure).
        logger: ``warning``/``error``/``fatal`` methods taking a text (an rclpy or
            ``logging`` logger).
    """

    def __init__(self, stream: GaitStream, build: Build, publish: Publish, rate: int,
                 horizon: int, *, sim_time: bool, now_ns: Callable[[], int] = time.time_ns,
                 realtime_priority: int = 0, ready: Callable[[], bool] = lambda: True,
                 markers: Optional[Markers] = None,
                 context_ok: Callable[[], bool] = lambda: True, logger: Any = None) -> None:
        self._stream = stream
        self._build = build
        self._publish = publish
        self._rate = int(rate)
        self._horizon = int(horizon)
        self._sim_time = sim_time
        self._priority = int(realtime_priority)
        self._ready = ready
        self._markers = markers
        self._context_ok = context_ok
        self._logger = logger
        # the schedule (_lock): the stream and the first tick not yet pre-built
        self._lock = threading.Lock()
        self._produced = 0
        # the ring (_produce_lock for appending): chunks in tick order
        self._produce_lock = threading.Lock()
        self._ring: Deque[Chunk] = collections.deque()
        # the clock feed (_clock_cond): newest clock [ns], jumped back since last read
        self._clock_cond = threading.Condition()
        self._clock_ns: Optional[int] = None
        self._clock_back = False
        self._clock_wall: Optional[float] = None
        # the progress, written by the stream thread (_state_lock)
        self._state_lock = threading.Lock()
        self._tick = -1
        self._current: Optional[Tuple[Chunk, int]] = None
        self._lateness = np.zeros(STATS_WINDOW)
        self._late_ticks = 0
        self._max_lateness = 0.0
        self._realtime = False
        self._stream_error = ''
        self._m0 = time.perf_counter() + START_DELAY     # deadline of tick 0 [s]
        self._t0 = 0 if sim_time else now_ns() + int(START_DELAY * 1e9)     # its stamp [ns]
        self._halt = threading.Event()
        self._threads = [threading.Thread(target=self._stream_loop, name='gait_stream',
                                          daemon=True),
                         threading.Thread(target=self._producer_loop, name='gait_producer',
                                          daemon=True)]

    # -- the caller's side ----------------------------------------------------------
    @property
    def lead_ticks(self) -> int:
        """Ticks sent ahead of the clock on simulated time: the horizon plus one (>= 2).

        The newest message then reaches at least two ticks past the clock, beyond the
        end of the tick a lockstep simulator integrates next.
        """
        return max(self._horizon, 1) + 1

    @property
    def t0(self) -> int:
        """The stamp of tick 0 [ns] (0 on simulated time before the first clock)."""
        with self._state_lock:
            return self._t0

    @property
    def gait_stream(self) -> GaitStream:
        """The schedule, for what needs no lock (:meth:`GaitStream.prepare_stop`)."""
        return self._stream

    def stamp(self, tick: int) -> int:
        """The stamp of ``tick`` [ns] on the current anchor."""
        return stamp_ns(self.t0, tick, self._rate)

    def start(self) -> None:
        """Pre-build the first chunk, then start the stream and producer threads."""
        self._produce()
        for thread in self._threads:
            thread.start()

    def close(self, timeout: float = 1.0) -> None:
        """Stop both threads (each joined for up to ``timeout`` [s])."""
        self._halt.set()
        with self._clock_cond:
            self._clock_cond.notify_all()
        for thread in self._threads:
            if thread.is_alive() and thread is not threading.current_thread():
                thread.join(timeout=timeout)

    def clock(self, ns: int) -> None:
        """Feed the newest simulated time [ns]; a time before the last one is a jump back."""
        self._clock_wall = time.monotonic()
        with self._clock_cond:
            if self._clock_ns is not None and ns < self._clock_ns:
                self._clock_back = True
            self._clock_ns = ns
            self._clock_cond.notify()

    def clock_age(self, now: float) -> Optional[float]:
        """Seconds of ``time.monotonic`` since the last :meth:`clock`, or None (none yet)."""
        fed = self._clock_wall
        return None if fed is None else now - fed

    def schedule(self, request: Callable[[GaitStream, int], T]) -> T:
        """Edit the schedule: ``request(stream, earliest)`` under the schedule lock.

        Args:
            request: e.g. ``GaitStream.start``; ``earliest`` is the first tick a
                request may change: past the pre-built ticks and the horizon that
                messages already sent look ahead over.

        Returns:
            What ``request`` returns (the tick a switch, stop or start happens at).
        """
        with self._lock:
            return request(self._stream, self._produced + self._horizon)

    def current(self) -> Optional[Tuple[Chunk, int, int]]:
        """The setpoint sent last: (chunk, row, stamp [ns]), or None before tick 0."""
        with self._state_lock:
            current, t0 = self._current, self._t0
        if current is None:
            return None
        chunk, row = current
        return chunk, row, stamp_ns(t0, chunk.first + row, self._rate)

    def statistics(self) -> Dict[str, object]:
        """Ticks published, late ticks, lateness statistics and the stream's state.

        Latenesses [s] are those of the last :data:`STATS_WINDOW` ticks (wall clock;
        zero on simulated time).
        """
        with self._state_lock:
            tick, late, worst = self._tick, self._late_ticks, self._max_lateness
            realtime, error, t0 = self._realtime, self._stream_error, self._t0
            count = min(tick + 1, STATS_WINDOW)
            recent = np.sort(self._lateness[:count]) if count > 0 else np.zeros(1)
        with self._lock:
            state = self._stream.state(max(tick, 0))
        return {'ticks_published': tick + 1, 'late_ticks': late,
                'max_lateness_s': worst,
                'lateness_p50_s': float(recent[len(recent) // 2]),
                'lateness_p99_s': float(recent[min(int(0.99 * len(recent)),
                                                   len(recent) - 1)]),
                'control_rate_hz': self._rate, 'horizon': self._horizon,
                'realtime': realtime, 'stream_error': error, 'start_stamp_ns': t0,
                'tick': tick, **state}

    # -- the ring -------------------------------------------------------------------
    def _produce(self) -> Chunk:
        """Pre-build the next CHUNK_TICKS ticks (producer; stream thread if the ring ran dry)."""
        with self._produce_lock:
            with self._lock:
                first = self._produced
                window = self._stream.window(first, CHUNK_TICKS)
                self._produced = first + CHUNK_TICKS
                with self._state_lock:
                    sent = self._tick
                self._stream.prune(max(min(first, sent), 0))
            chunk = self._build(first, window, self.t0)
            self._ring.append(chunk)
            return chunk

    def _locate(self, tick: int) -> Tuple[Chunk, int]:
        """The chunk holding ``tick`` and the row in it (drops chunks already sent).

        Always the oldest chunk of the ring: when it ran dry, the chunk that
        :meth:`_produce` returns here may be a later one than ``tick`` needs (the
        producer thread may have built the next one first, under the same lock).
        """
        while True:
            if not self._ring:
                self._produce()
                continue
            chunk = self._ring[0]
            if tick < chunk.first + CHUNK_TICKS:
                return chunk, tick - chunk.first
            self._ring.popleft()

    # -- the threads ----------------------------------------------------------------
    def _failed(self, thread: str, err: BaseException) -> None:
        """Record and log (with the traceback) the exception ``err`` that ended ``thread``."""
        if self._halt.is_set() or not self._context_ok():
            return                      # shutting down: publishers fail, no fault
        error = f'{type(err).__name__}: {err}'
        if thread != 'stream':
            error = f'{thread}: {error}'
        with self._state_lock:
            self._stream_error = error
        if self._logger is not None:
            report = self._logger.fatal if thread == 'stream' else self._logger.error
            report(f'{thread} thread stopped: {error}\n'
                   + ''.join(traceback.format_exception(err)))

    def _stream_loop(self) -> None:
        """Stream thread: publish tick after tick; on /clock, or to wall-clock deadlines."""
        try:
            if self._sim_time:
                self._follow_clock()
            else:
                self._follow_wall_clock()
        except Exception as err:    # noqa: B902 -- the thread's boundary: whatever a
            self._failed('stream', err)     # publish or build raised ends it; log, record

    def _follow_clock(self) -> None:
        """Publish every tick whose stamp is within the lead of the clock; never skip one."""
        lead_ns = stamp_ns(0, self.lead_ticks, self._rate)
        rate = self._rate
        tick, t0, anchored = 0, 0, False
        report_at = time.monotonic() + _WAIT_REPORT
        while not self._halt.is_set():
            with self._clock_cond:
                while not self._halt.is_set() and (
                        self._clock_ns is None or (not anchored and not self._ready()) or (
                            not self._clock_back and anchored
                            and stamp_ns(t0, tick, rate) - lead_ns > self._clock_ns)):
                    self._clock_cond.wait(_POLL)
                    if not anchored and time.monotonic() > report_at:
                        report_at = float('inf')
                        self._report_waiting()
                if self._halt.is_set():
                    break
                clock = self._clock_ns
                if self._clock_back or not anchored:
                    # Tick ``tick`` is sent at this clock: re-anchor tick 0's stamp.
                    t0 = clock - stamp_ns(0, tick, rate)
                    with self._state_lock:
                        self._t0 = t0
                    if anchored and self._logger is not None:
                        self._logger.warning(
                            f'/clock jumped back to {clock * 1e-9:.3f} s (a restarted '
                            f'simulator?): the stream goes on from tick {tick} there')
                    self._clock_back = False
                    anchored = True
            limit = clock + lead_ns
            while True:
                stamp = stamp_ns(t0, tick, rate)
                if stamp > limit:
                    break
                chunk, row = self._locate(tick)
                # Messages pre-built before the stream (re-)anchored carry another t0.
                self._publish(tick, chunk, row, None if chunk.t0 == t0 else stamp)
                with self._state_lock:
                    self._current = (chunk, row)
                    self._tick = tick
                tick += 1

    def _report_waiting(self) -> None:
        """Say, once, why tick 0 has not been sent yet (under ``_clock_cond``)."""
        if self._logger is not None:
            self._logger.info(
                f'tick 0 not sent after {_WAIT_REPORT:g} s of wall time: /clock '
                f'{"seen" if self._clock_ns is not None else "not seen"}, stream subscriber '
                f'{"present" if self._ready() else "absent"}; still waiting')

    def _follow_wall_clock(self) -> None:
        """Publish tick after tick at absolute deadlines; never skip one."""
        self._set_realtime(self._priority)
        period = 1.0 / self._rate
        tick = 0
        while not self._halt.is_set():
            deadline = self._m0 + tick * period
            remaining = deadline - time.perf_counter()
            if remaining > SPIN_SECONDS:
                time.sleep(remaining - SPIN_SECONDS)
            while time.perf_counter() < deadline:
                pass
            lateness = time.perf_counter() - deadline
            chunk, row = self._locate(tick)
            self._publish(tick, chunk, row, None)
            with self._state_lock:
                self._current = (chunk, row)
                self._tick = tick
                self._lateness[tick % STATS_WINDOW] = lateness
                if lateness > period:
                    self._late_ticks += 1
                self._max_lateness = max(self._max_lateness, lateness)
            tick += 1

    def _producer_loop(self) -> None:
        """Producer thread: keep LEAD_SECONDS pre-built ahead, markers, sample ahead."""
        lead = max(2 * CHUNK_TICKS, int(round(LEAD_SECONDS * self._rate)))
        try:
            while not self._halt.wait(1.0 / MARKER_RATE):
                while self._ahead() < lead:
                    self._produce()
                current = self.current()
                if current is not None and self._markers is not None:
                    self._markers(*current)
                with self._state_lock:
                    sent = self._tick
                self._stream.prefetch(max(sent, 0) + 2 * self._rate)
        except Exception as err:        # noqa: B902 -- the thread's boundary: whatever a
            self._failed('producer', err)   # build or markers raised ends it; log, record

    def _ahead(self) -> int:
        """Ticks pre-built beyond the last one sent."""
        with self._lock:
            produced = self._produced
        with self._state_lock:
            return produced - max(self._tick, 0)

    def _set_realtime(self, priority: int) -> None:
        """Make the calling (stream) thread SCHED_FIFO at ``priority`` if permitted."""
        if priority <= 0:
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except (AttributeError, OSError) as err:
            if self._logger is not None:
                self._logger.warning(
                    f'stream thread keeps normal scheduling (SCHED_FIFO {priority}: {err}); '
                    'expect ms-level jitter on a loaded machine')
            return
        with self._state_lock:
            self._realtime = True
