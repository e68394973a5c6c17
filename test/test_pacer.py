"""The simulation loop's pacer on an injected clock: real-time factor, re-anchoring, rate."""

import math

import pytest

from biped_gait.sim.pacer import Pacer, PACER_SLACK, RATE_WINDOW

PERIOD = 0.002          # 500 Hz


class FakeClock:
    """A wall clock that only moves when slept on (or pushed by a test)."""

    def __init__(self, start: float = 100.0) -> None:
        self.t = start
        self.slept = []

    def now(self) -> float:
        """The time [s]."""
        return self.t

    def sleep(self, seconds: float) -> None:
        """Advance by ``seconds`` and remember the sleep."""
        self.slept.append(seconds)
        self.t += seconds


def _pacer(factor: float, clock: FakeClock) -> Pacer:
    return Pacer(factor, PERIOD, now=clock.now, sleep=clock.sleep)


@pytest.mark.parametrize('factor', [0.5, 1.0, 4.0])
def test_ticks_are_due_at_the_real_time_factor(factor):
    """Waiting for ticks 1..N on an idle host takes N periods / factor of wall time."""
    clock = FakeClock()
    pacer = _pacer(factor, clock)
    start = clock.t
    for tick in range(1, 201):
        pacer.wait(tick, clock.sleep)
        assert clock.t - start == pytest.approx(tick * PERIOD / factor, abs=1e-9)
    assert pacer.reanchors == 0


def test_idle_spends_the_wait_and_the_rest_is_slept():
    """``idle`` is offered the whole wait; only what it leaves is slept."""
    clock = FakeClock()
    pacer = _pacer(1.0, clock)
    offered = []

    def idle(seconds):
        offered.append(seconds)
        clock.t += 0.25 * seconds        # polls a queue for a quarter of it
    pacer.wait(1, idle)
    assert offered == [pytest.approx(PERIOD)]
    assert clock.slept == [pytest.approx(0.75 * PERIOD)]
    assert pacer.remaining(1) == 0.0


def test_a_host_that_cannot_keep_up_reanchors_instead_of_bursting():
    """A tick later than the slack re-anchors at itself: the next is a full period later.

    No catch-up burst: the clock then runs slower than requested, it never jumps.
    """
    clock = FakeClock()
    pacer = _pacer(1.0, clock)
    pacer.wait(1, clock.sleep)
    clock.t += 10 * PACER_SLACK          # a long stall of the host
    before = len(clock.slept)
    pacer.wait(2, clock.sleep)           # late: returns at once, re-anchored
    assert len(clock.slept) == before and pacer.reanchors == 1
    assert pacer.remaining(3) == pytest.approx(PERIOD)
    stalled = clock.t
    pacer.wait(3, clock.sleep)
    assert clock.t - stalled == pytest.approx(PERIOD)


def test_lateness_within_the_slack_is_caught_up():
    """A tick late by less than the slack keeps the anchor: later ticks keep the old schedule."""
    clock = FakeClock()
    pacer = _pacer(1.0, clock)
    start = clock.t
    clock.t += 0.5 * PACER_SLACK
    pacer.wait(1, clock.sleep)
    assert pacer.reanchors == 0
    tick = int(math.ceil(0.5 * PACER_SLACK / PERIOD)) + 5
    pacer.wait(tick, clock.sleep)
    assert clock.t - start == pytest.approx(tick * PERIOD)


def test_restart_makes_a_tick_due_now():
    """After a wait for the stream the loop restarts the pacer: that tick is due now."""
    clock = FakeClock()
    pacer = _pacer(2.0, clock)
    clock.t += 3.0
    pacer.restart(40)
    assert pacer.remaining(40) == 0.0
    assert pacer.remaining(41) == pytest.approx(PERIOD / 2.0)
    assert pacer.reanchors == 0


def test_unpaced_never_waits():
    """Factor 0 runs as fast as possible: nothing is due later, nothing idles or sleeps."""
    clock = FakeClock()
    pacer = _pacer(0.0, clock)

    def idle(seconds):
        raise AssertionError('unpaced pacer idled')
    for tick in (1, 10, 10 ** 6):
        pacer.wait(tick, idle)
        assert pacer.remaining(tick) == 0.0
    assert clock.slept == []


def test_achieved_factor_is_reported_once_per_window():
    """The achieved factor is simulated over wall time, reported once RATE_WINDOW has passed."""
    clock = FakeClock()
    pacer = _pacer(1.0, clock)
    clock.t += 0.5 * RATE_WINDOW
    assert pacer.achieved(100) is None
    clock.t += 0.5 * RATE_WINDOW
    ticks = 250                          # 0.5 s simulated in 1 window of wall time
    assert pacer.achieved(ticks) == pytest.approx(ticks * PERIOD / RATE_WINDOW)
    clock.t += 2 * RATE_WINDOW
    assert pacer.achieved(ticks + 2000) == pytest.approx(2000 * PERIOD / (2 * RATE_WINDOW))


@pytest.mark.parametrize('factor', [-1.0, float('nan'), float('inf')])
def test_bad_factor_is_refused(factor):
    """A factor that is not a finite number >= 0 is an error naming real_time_factor."""
    with pytest.raises(ValueError, match='real_time_factor'):
        Pacer(factor, PERIOD)
