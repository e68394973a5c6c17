"""A test's own simulator: ``/clock`` one control tick at a time, in lockstep with a stream.

The thread publishes ``start_ns``, then ``start_ns + period``, ... and advances only
once the stream has delivered the setpoint it needs for the next tick (as a lockstep
simulator does), so the walk never depends on how fast the host is: a slower host
only takes longer. While it waits, the same clock is sent again every
:data:`REPEAT` s (a server that subscribed late still learns it). The wall clock only
paces the loop (at most ``real_time_factor`` x real time); nothing is judged by it.
"""

import threading
import time
from typing import Callable, Optional, Set

from builtin_interfaces.msg import Time
from rosgraph_msgs.msg import Clock

#: The clock is sent again after this long [s] while the stream is awaited.
REPEAT = 0.2


class SimClock:
    """``/clock`` of a test: runs in lockstep, pauses, publishes chosen values.

    Args:
        publisher: a ``rosgraph_msgs/msg/Clock`` publisher on ``/clock``.
        period_ns: one control tick [ns].
        start_ns: the first clock [ns].
        delivered: ``delivered(stamp_ns, timeout_s)``: wait (bounded) until the stream
            holds a message stamped ``stamp_ns`` or later; True if it does.
        real_time_factor: upper bound of the pace (sim time per wall time), > 0.
    """

    def __init__(self, publisher, period_ns: int, start_ns: int,
                 delivered: Callable[[int, float], bool],
                 real_time_factor: float = 1.0) -> None:
        """Set up (not started: :meth:`start`)."""
        self._publisher = publisher
        self.period_ns = int(period_ns)
        self.start_ns = int(start_ns)
        self._delivered = delivered
        self._factor = float(real_time_factor)
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._paused = False
        self._idle = threading.Event()      # set while the thread publishes nothing
        self._halt = threading.Event()
        self._next_ns = self.start_ns       # the clock the loop sends next
        #: Every clock value sent [ns].
        self.published: Set[int] = set()
        #: The newest clock sent [ns] (None before the first).
        self.newest: Optional[int] = None
        #: The highest clock sent [ns] (None before the first).
        self.highest: Optional[int] = None
        self._thread = threading.Thread(target=self._run, name='sim_clock', daemon=True)

    def start(self) -> None:
        """Start the lockstep thread at ``start_ns``."""
        self._thread.start()

    def publish(self, ns: int) -> None:
        """Send ``ns`` as ``/clock`` (recorded before it is sent)."""
        ns = int(ns)
        with self._lock:
            self.published.add(ns)
            self.newest = ns
            self.highest = ns if self.highest is None else max(self.highest, ns)
        self._publisher.publish(Clock(clock=_time(ns)))

    def pause(self, timeout: float = 30.0) -> int:
        """Stop advancing: the clock stands; returns the value it stands at [ns]."""
        with self._lock:
            self._paused = True
            self._wake.notify_all()
        assert self._idle.wait(timeout), f'the clock thread did not pause within {timeout} s'
        assert self.newest is not None, 'paused before the first clock'
        return self.newest

    def resume(self, from_ns: Optional[int] = None) -> None:
        """Advance again, from ``from_ns`` [ns] or the next tick of the grid.

        ``from_ns`` starts a new grid there (a restarted simulator); without it the
        loop goes on from the first tick of its grid after the newest clock sent.
        """
        with self._lock:
            if from_ns is not None:
                self.start_ns = self._next_ns = int(from_ns)
            elif self.newest is not None:
                ticks = (self.newest - self.start_ns) // self.period_ns + 1
                self._next_ns = self.start_ns + ticks * self.period_ns
            self._paused = False
            self._idle.clear()
            self._wake.notify_all()

    def stop(self, timeout: float = 5.0) -> None:
        """End the thread."""
        self._halt.set()
        with self._lock:
            self._wake.notify_all()
        if self._thread.is_alive():
            self._thread.join(timeout)

    def _run(self) -> None:
        wall0, sim0 = time.monotonic(), self._next_ns
        while not self._halt.is_set():
            with self._lock:
                if self._paused:
                    self._idle.set()
                    self._wake.wait(0.5)
                    wall0, sim0 = time.monotonic(), self._next_ns
                    continue
                ns = self._next_ns
            self.publish(ns)
            # Lockstep: integrating past ``ns`` needs the setpoint of the next tick.
            while not self._halt.is_set() and not self._paused:
                if self._delivered(ns + self.period_ns, REPEAT):
                    break
                self.publish(ns)
            else:
                continue
            # Pace (never faster than the factor); a late loop does not catch up.
            ahead = (ns - sim0) * 1e-9 / self._factor - (time.monotonic() - wall0)
            if ahead > 0:
                time.sleep(ahead)
            elif ahead < -0.05:
                wall0, sim0 = time.monotonic(), ns
            with self._lock:
                if self._next_ns == ns:
                    self._next_ns = ns + self.period_ns


def _time(ns: int) -> Time:
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)
