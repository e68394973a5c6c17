"""Pacing simulated ticks to the wall clock at a real-time factor, without ever jumping.

The simulation loop (:mod:`biped_gait.sim.sim_runtime`) asks a :class:`Pacer` when
each tick is due and waits for it; a host that cannot keep up makes the simulated
clock run slower (the pacer re-anchors), never burst to catch up. The pacer also
measures the achieved real-time factor. The wall clock and the sleep are injected
(``time.perf_counter`` and ``time.sleep`` by default), so that the pacing rules are
testable without waiting. Times are seconds.
"""

import math
import time
from typing import Callable, Optional

#: Wall-clock lateness [s] beyond which the :class:`Pacer` re-anchors (runs slower)
#: instead of catching up.
PACER_SLACK = 0.05
#: Achieved real-time factor is reported after at least this much wall time [s].
RATE_WINDOW = 1.0


class Pacer:
    """Paces ticks to the wall clock at ``factor`` x real time, without ever jumping.

    Tick ``k`` is due ``(k - k_a) * period / factor`` after the anchor (wall time
    ``m_a`` of tick ``k_a``). A tick more than :data:`PACER_SLACK` late re-anchors at
    itself: the simulated clock then simply runs slower than requested, and no
    burst of catch-up ticks follows. ``factor`` 0 runs unpaced.

    Threads: owned by one thread (the simulation loop's); not thread-safe.

    Args:
        factor: requested real-time factor (>= 0, finite).
        period: control period [s] of simulated time.
        now: wall clock [s] (``time.perf_counter``).
        sleep: sleeps for the given seconds (``time.sleep``).

    Raises:
        ValueError: ``factor`` negative or not finite.
    """

    def __init__(self, factor: float, period: float,
                 now: Callable[[], float] = time.perf_counter,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        if not factor >= 0 or not math.isfinite(factor):
            raise ValueError(f'real_time_factor: {factor} must be a finite number >= 0')
        self.factor = float(factor)
        self.period = float(period)
        self._now = now
        self._sleep = sleep
        self._anchor_wall = now()
        self._anchor_tick = 0
        self._window_wall = self._anchor_wall
        self._window_tick = 0
        self.reanchors = 0

    def remaining(self, tick: int) -> float:
        """Wall time [s] until ``tick`` is due (0 when unpaced or due already)."""
        if self.factor <= 0:
            return 0.0
        due = self._anchor_wall + (tick - self._anchor_tick) * self.period / self.factor
        return max(due - self._now(), 0.0)

    def restart(self, tick: int) -> None:
        """Make ``tick`` due now (start, or after a wait for the stream)."""
        self._anchor_wall, self._anchor_tick = self._now(), tick

    def wait(self, tick: int, idle: Callable[[float], None]) -> None:
        """Return when ``tick`` is due; ``idle(seconds)`` spends the time until then.

        What ``idle`` leaves of the time is slept. A tick found more than
        :data:`PACER_SLACK` late re-anchors (counted in ``reanchors``).
        """
        if self.factor <= 0:
            return
        due = self._anchor_wall + (tick - self._anchor_tick) * self.period / self.factor
        remaining = due - self._now()
        if remaining > 0:
            idle(remaining)
            remaining = due - self._now()
            if remaining > 0:
                self._sleep(remaining)
        elif -remaining > PACER_SLACK:
            self.reanchors += 1
            self.restart(tick)

    def achieved(self, tick: int) -> Optional[float]:
        """Simulated over wall time since the last report, once per :data:`RATE_WINDOW`."""
        now = self._now()
        wall = now - self._window_wall
        if wall < RATE_WINDOW:
            return None
        factor = (tick - self._window_tick) * self.period / wall
        self._window_wall, self._window_tick = now, tick
        return factor
