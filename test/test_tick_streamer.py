"""The stream pacer in-process, without DDS: a scripted clock feed and a recording publish.

Each test runs a :class:`biped_gait.ros.tick_streamer.TickStreamer` over the default
gait with real chunks; ``publish`` records what would be sent. Waits are bounded and
generous (they end as soon as the awaited ticks arrive); nothing asserts a time.
"""

import logging
import threading
import time
from typing import Callable, List, Optional, Tuple

import numpy as np
import pytest

pytest.importorskip('rclpy')

from biped_gait.gait.parameters import default_parameters  # noqa: E402
from biped_gait.gait.setpoints import PreparedGait  # noqa: E402
from biped_gait.gait.stream import GaitStream, stamp_ns  # noqa: E402
from biped_gait.gait.synthesis import synthesize  # noqa: E402
from biped_gait.model.joints import JOINT_NAMES  # noqa: E402
from biped_gait.model.robot import load_robot  # noqa: E402
from biped_gait.ros.stream_chunks import CHUNK_TICKS, ChunkBuilder  # noqa: E402
from biped_gait.ros.tick_streamer import START_DELAY, TickStreamer  # noqa: E402
from biped_gait.ros.trajectory_wire import TrajectoryTemplate  # noqa: E402
from biped_gait.ros.wire import PointTemplate  # noqa: E402

RATE = 500
HORIZON = 4
PERIOD_NS = 10 ** 9 // RATE
LEAD_NS = (HORIZON + 1) * PERIOD_NS
START_NS = 7 * 10 ** 9
#: Bound of every wait [s]: ample on a loaded machine; a passing test waits far less.
WAIT = 20.0


@pytest.fixture(scope='module')
def prepared() -> PreparedGait:
    """The default gait of the paper robot at RATE."""
    return PreparedGait(synthesize(default_parameters(), load_robot('paper')).gait, RATE)


@pytest.fixture(scope='module')
def builder() -> ChunkBuilder:
    """Chunks of HORIZON + 1 points."""
    return ChunkBuilder(TrajectoryTemplate(JOINT_NAMES, HORIZON + 1, RATE),
                        PointTemplate('odom'), RATE)


def wait_for(condition: Callable[[], bool], timeout: float = WAIT) -> bool:
    """Poll ``condition`` until it holds or ``timeout`` [s] passed; its last value."""
    end = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > end:
            return False
        time.sleep(0.002)
    return True


class Recorder:
    """A scripted clock feed and a publish callable that records (tick, stamp, clock)."""

    def __init__(self) -> None:
        self.sent: List[Tuple[int, int, Optional[int]]] = []
        self.rows_ok = True
        self.clock: Optional[int] = None
        self.fail_at: Optional[int] = None

    def publish(self, tick: int, chunk, row: int, restamp: Optional[int]) -> None:
        """Record tick, stamp sent and the newest clock fed (raise at ``fail_at``)."""
        if tick == self.fail_at:
            raise RuntimeError(f'publisher gone at tick {tick}')
        self.rows_ok &= chunk.first + row == tick
        stamp = restamp if restamp is not None else stamp_ns(chunk.t0, tick, RATE)
        self.sent.append((tick, stamp, self.clock))

    def ticks(self) -> np.ndarray:
        """The ticks sent, in order."""
        return np.array([t for t, _, _ in self.sent], dtype=np.int64)

    def stamps(self) -> np.ndarray:
        """The stamps sent [ns], in order."""
        return np.array([s for _, s, _ in self.sent], dtype=np.int64)


def streamer(prepared: PreparedGait, builder: ChunkBuilder, recorder: Recorder,
             sim_time: bool = True, **kwargs) -> TickStreamer:
    """A streamer of ``prepared`` at RATE, HORIZON, publishing into ``recorder``."""
    return TickStreamer(GaitStream(prepared, HORIZON), builder.build, recorder.publish, RATE,
                        HORIZON, sim_time=sim_time, logger=logging.getLogger('test'), **kwargs)


def feed(s: TickStreamer, recorder: Recorder, ns: int) -> None:
    """One /clock: remember it (for the lead check), then feed it."""
    recorder.clock = ns
    s.clock(ns)


def sent_through(recorder: Recorder, t0: int, clock: int) -> int:
    """The number of ticks sent once the clock is ``clock`` (anchor ``t0``)."""
    return (clock + LEAD_NS - t0) // PERIOD_NS + 1


def test_lead_is_the_horizon_plus_one(prepared, builder):
    """lead_ticks = horizon + 1."""
    assert streamer(prepared, builder, Recorder()).lead_ticks == HORIZON + 1


def test_tick_zero_anchors_on_the_first_clock(prepared, builder):
    """The first tick sent is tick 0 and carries the first clock's time."""
    recorder = Recorder()
    s = streamer(prepared, builder, recorder)
    s.start()
    try:
        feed(s, recorder, START_NS)
        assert wait_for(lambda: len(recorder.sent) >= HORIZON + 2)
    finally:
        s.close()
    assert recorder.sent[0][:2] == (0, START_NS)
    assert s.t0 == START_NS and s.statistics()['start_stamp_ns'] == START_NS


def test_ticks_never_run_more_than_the_lead_ahead_of_the_clock(prepared, builder):
    """Every tick is sent with a stamp at most lead_ticks periods past the newest clock."""
    recorder = Recorder()
    s = streamer(prepared, builder, recorder)
    s.start()
    try:
        for k in range(3 * CHUNK_TICKS):
            clock = START_NS + k * PERIOD_NS
            feed(s, recorder, clock)
            assert wait_for(lambda: len(recorder.sent)
                            >= sent_through(recorder, START_NS, clock))
    finally:
        s.close()
    ahead = [stamp - clock for _, stamp, clock in recorder.sent]
    assert max(ahead) == LEAD_NS
    assert recorder.rows_ok


def test_no_tick_is_skipped_or_repeated(prepared, builder):
    """Clocks in uneven jumps: the ticks sent are 0, 1, 2, ... and stamped t0 + k/rate."""
    recorder = Recorder()
    s = streamer(prepared, builder, recorder)
    s.start()
    clock = START_NS
    try:
        for jump in (0, 1, 0, 3, 70, 1, 200, 5, 64, 2):
            clock += jump * PERIOD_NS
            feed(s, recorder, clock)
            assert wait_for(lambda: len(recorder.sent)
                            >= sent_through(recorder, START_NS, clock))
    finally:
        s.close()
    ticks = recorder.ticks()
    assert np.array_equal(ticks, np.arange(len(ticks)))
    assert np.array_equal(recorder.stamps(), START_NS + ticks * PERIOD_NS)


def test_a_stopped_clock_sends_nothing_more(prepared, builder):
    """Once the clock stops, the ticks within the lead are sent and then no more."""
    recorder = Recorder()
    s = streamer(prepared, builder, recorder)
    s.start()
    try:
        clock = START_NS + 10 * PERIOD_NS
        feed(s, recorder, START_NS)
        assert wait_for(lambda: bool(recorder.sent))
        feed(s, recorder, clock)
        expected = sent_through(recorder, START_NS, clock)
        assert wait_for(lambda: len(recorder.sent) >= expected)
        # longer than the producer's round and the stream's poll: it would have sent
        wait_for(lambda: len(recorder.sent) > expected, timeout=0.5)
    finally:
        s.close()
    assert len(recorder.sent) == expected


def test_a_clock_jumping_back_re_anchors(prepared, builder):
    """After a jump back, the next tick carries the new clock and the ticks go on."""
    recorder = Recorder()
    s = streamer(prepared, builder, recorder)
    s.start()
    restart = 10 ** 9
    try:
        feed(s, recorder, START_NS)
        assert wait_for(lambda: bool(recorder.sent))
        for k in range(1, 100):
            feed(s, recorder, START_NS + k * PERIOD_NS)
        reached = sent_through(recorder, START_NS, START_NS + 99 * PERIOD_NS)
        assert wait_for(lambda: len(recorder.sent) >= reached)
        feed(s, recorder, restart)
        assert wait_for(lambda: len(recorder.sent) > reached)
        for k in range(1, 100):
            feed(s, recorder, restart + k * PERIOD_NS)
        assert wait_for(lambda: len(recorder.sent) >= reached + 99 + HORIZON + 1)
    finally:
        s.close()
    ticks, stamps = recorder.ticks(), recorder.stamps()
    assert np.array_equal(ticks, np.arange(len(ticks)))
    after = ticks >= reached
    assert stamps[reached] == restart
    assert np.array_equal(stamps[after], restart + (ticks[after] - reached) * PERIOD_NS)
    assert s.t0 == restart - reached * PERIOD_NS


def test_nothing_is_sent_before_ready(prepared, builder):
    """Clocks before ``ready()`` anchor nothing; tick 0 is the clock current when ready."""
    recorder = Recorder()
    listening = threading.Event()
    s = streamer(prepared, builder, recorder, ready=listening.is_set)
    s.start()
    try:
        feed(s, recorder, START_NS)
        wait_for(lambda: bool(recorder.sent), timeout=0.5)
        early = len(recorder.sent)
        feed(s, recorder, START_NS + 3 * PERIOD_NS)
        listening.set()
        assert wait_for(lambda: bool(recorder.sent))
    finally:
        s.close()
    assert early == 0 and recorder.sent[0][:2] == (0, START_NS + 3 * PERIOD_NS)


def test_requests_act_after_the_ticks_sent_and_their_horizon(prepared, builder):
    """schedule() hands a request a tick past every tick sent plus the horizon."""
    recorder = Recorder()
    s = streamer(prepared, builder, recorder)
    s.start()
    try:
        for k in range(0, 300, 7):
            clock = START_NS + k * PERIOD_NS
            feed(s, recorder, clock)
            assert wait_for(lambda: len(recorder.sent)
                            >= sent_through(recorder, START_NS, clock))
            earliest = s.schedule(lambda stream, tick: tick)
            assert earliest > recorder.ticks()[-1] + HORIZON
    finally:
        s.close()


def test_wall_clock_sends_consecutive_ticks_from_the_given_stamp(prepared, builder):
    """use_sim_time false: ticks 0, 1, ... stamped now + delay + k/rate; statistics count them."""
    recorder = Recorder()
    s = streamer(prepared, builder, recorder, sim_time=False,
                 now_ns=lambda: START_NS - int(START_DELAY * 1e9))
    s.start()
    try:
        assert wait_for(lambda: len(recorder.sent) >= 100)
    finally:
        s.close()
    ticks = recorder.ticks()
    assert np.array_equal(ticks, np.arange(len(ticks)))
    assert np.array_equal(recorder.stamps(), START_NS + ticks * PERIOD_NS)
    stats = s.statistics()
    assert stats['ticks_published'] == len(ticks)
    assert 0.0 <= stats['lateness_p50_s'] <= stats['lateness_p99_s'] <= stats['max_lateness_s']


def test_a_failing_publish_stops_the_stream_and_is_recorded(prepared, builder):
    """An exception in publish ends the stream thread; stream_error names it."""
    recorder = Recorder()
    recorder.fail_at = 5
    s = streamer(prepared, builder, recorder)
    s.start()
    try:
        feed(s, recorder, START_NS)
        feed(s, recorder, START_NS + 50 * PERIOD_NS)
        assert wait_for(lambda: bool(s.statistics()['stream_error']))
    finally:
        s.close()
    assert 'RuntimeError' in s.statistics()['stream_error']
    assert recorder.ticks().tolist() == list(range(5))


def test_markers_get_the_setpoint_sent_last(prepared, builder):
    """The markers callback sees a sent tick's chunk, row and stamp."""
    recorder = Recorder()
    seen = []
    s = streamer(prepared, builder, recorder,
                 markers=lambda chunk, row, stamp: seen.append((chunk.first + row, stamp)))
    s.start()
    try:
        feed(s, recorder, START_NS)
        assert wait_for(lambda: bool(seen))
    finally:
        s.close()
    sent = {tick: stamp for tick, stamp, _ in recorder.sent}
    assert all(sent.get(tick) == stamp for tick, stamp in seen)
