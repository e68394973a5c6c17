"""The simulation runtime: the hybrid simulator advanced tick by tick against a stream.

This is the loop that ``biped_sim`` runs in a child process (numpy only, no rclpy):
it takes streamed setpoints, advances the simulator one control period per tick and
reports every tick's state. Messages in and out are the typed records of
:mod:`biped_gait.sim.runtime_messages` (they cross a process boundary by pickling).

Two clock modes (:class:`~biped_gait.sim.runtime_messages.ClockMode`):

* ``SIM`` (the node's ``use_sim_time`` true): **the simulation is the clock**. Tick
  ``k`` is simulated time ``k / control_rate`` exactly (the stream's
  :func:`~biped_gait.gait.stream.stamp_ns` from 0), reported with each tick and
  published as ``/clock``. Lockstep: a tick is integrated only once the stream has
  setpoints beyond its end; until then the loop waits (the last clock is repeated
  every :data:`CLOCK_REPEAT` s of wall time so that a late joiner learns it). The
  stream source paces itself on that clock and sends a lead of at least one tick
  beyond its horizon (``gait_server``: ticks up to clock + (horizon + 1) periods),
  so the wait always ends: the source never waits for a clock the simulator has
  not published, and the simulator never waits for a setpoint whose send condition
  has not been met. The wall clock only paces the loop at ``real_time_factor``
  (:class:`~biped_gait.sim.pacer.Pacer`; 0 = as fast as possible); a slow host makes
  simulated time run slower, it never jumps. The simulated walk is a function of
  the stream alone. Ticks leave in
  :class:`~biped_gait.sim.runtime_messages.TickBatch` es (``publish_batch`` ticks,
  at most :data:`BATCH_LATENCY` of wall time, always before a wait for the stream).
* ``WALL`` (``use_sim_time`` false; a live stream paced by a real-time source): the
  loop runs ``stream_delay`` behind the setpoint times on the wall clock and waits
  for a late stream. Falling behind by more than ``max_lag`` ends the simulation
  with an ``overrun`` event (the reference is never shifted).

In both modes, no setpoint for ``stream_timeout`` [s] of wall time while the loop
waits for one is a lost stream: the posture is held (damped) and the simulation
goes on; returning setpoints are blended in over ``resume_blend`` [s].
"""

import math
import queue
import time
from typing import Any, Callable, Dict, List, Optional

import numpy as np

from biped_gait.exceptions import SimulationError
from biped_gait.gait.stream import stamp_ns
from biped_gait.model.robot import load_robot
from biped_gait.sim.controller import TrackingController
from biped_gait.sim.engine import Engine, make_engine
from biped_gait.sim.pacer import Pacer
from biped_gait.sim.runtime_messages import (ClockMode, ClockRepeat, EventReport, GainsUpdate,
                                             LogRecord, RateReport, ResetRequest, RuntimeSettings,
                                             StartPermit, StreamPoints, TickBatch, TickReport)
from biped_gait.sim.setpoint_sources import BlendedSetpoints, SetpointTrack
from biped_gait.sim.sim_types import EventKind, SimEvent

NS = 1_000_000_000
#: While waiting (for the first setpoint, or for the stream in lockstep) the last
#: clock is sent again after this long [s] of wall time.
CLOCK_REPEAT = 0.1
#: Setpoint history kept in the track [s].
HISTORY = 1.1
#: A setpoint time must pass the end of the next tick by this much [s] to count.
_COVER_EPS = 1e-9
#: SIM mode: ticks are sent to the node in
#: :class:`~biped_gait.sim.runtime_messages.TickBatch` es of up to
#: ``publish_batch`` ticks, held at most this long [s] of wall time. A batch is sent
#: before every wait for the stream, so the lockstep never waits for a held tick.
BATCH_LATENCY = 0.005
#: Wall time [s] without a first setpoint after which the loop says, once, what it waits for.
WAIT_REPORT = 10.0


class SimulationLoop:
    """Simulate the stream tick by tick (module docstring).

    Threads: the loop, its simulator, controller, tracks and pacer belong to the
    thread that calls :meth:`run` (the simulation process's main thread). Other
    threads reach it only through ``inbox`` (a queue) and ``stop`` (an event).

    Args:
        settings: the runtime settings.
        inbox: queue of the messages into the loop
            (:mod:`~biped_gait.sim.runtime_messages`: stream points, gains, reset,
            start permit) from the node (``get(timeout)``/``get_nowait()``).
        send: called with every message out (tick reports, ...), in the loop's thread.
        stop: an event-like object; ``is_set()`` true ends the loop.
    """

    def __init__(self, settings: RuntimeSettings, inbox: Any, send: Callable[[Any], None],
                 stop: Any) -> None:
        self.settings = s = settings
        self.inbox = inbox
        self.send = send
        self.stop_event = stop
        robot = load_robot(s.robot)
        self.controller = TrackingController(robot, s.gains)
        self.sim: Engine = make_engine(s.engine, robot, self.controller, s.simulator)
        self.rate = float(s.control_rate)
        self.period = 1.0 / self.rate
        self.pacer = Pacer(s.real_time_factor, self.period)
        self.track = self._new_track()
        self.source: Any = self.track
        self.hold: Optional[SetpointTrack] = None
        self.lost = False
        self.origin_ns: Optional[int] = None           # ROS time of simulator time 0
        self.last_rx: Optional[float] = None           # monotonic time of the last points
        self.pending: List[StreamPoints] = []
        self.stop = False
        self.reset_requested = False
        self.permitted = False
        self._clock_sent = 0.0
        # SIM mode: ticks held for the next TickBatch, and when the first was held.
        self._batch = max(int(s.publish_batch), 1) if s.clock_mode == ClockMode.SIM else 1
        self._held: List[tuple] = []
        self._held_since = 0.0
        self.stats: Dict[str, Any] = {'ticks': 0, 'stream_waits': 0, 'messages': 0,
                                      'pacer_reanchors': 0, 'overrun': False}

    # -- inbox ------------------------------------------------------------------------
    def _new_track(self) -> SetpointTrack:
        return SetpointTrack(hold_time_constant=self.settings.hold_time_constant)

    def _log(self, severity: str, text: str) -> None:
        self.send(LogRecord(severity, text))

    def _poll(self, timeout: float = 0.0) -> None:
        """Take every message from the node (waiting up to ``timeout`` [s] for one)."""
        if self.stop_event.is_set():
            self.stop = True
        try:
            message = self.inbox.get(timeout=timeout) if timeout > 0 else \
                self.inbox.get_nowait()
        except queue.Empty:
            return
        while True:
            if isinstance(message, StreamPoints):
                self.pending.append(message)
                self.last_rx = message.received
                self.stats['messages'] += 1
            elif isinstance(message, GainsUpdate):
                self.controller.gains = message.gains
            elif isinstance(message, ResetRequest):
                self.reset_requested = True
            elif isinstance(message, StartPermit):
                self.permitted = True
            try:
                message = self.inbox.get_nowait()
            except queue.Empty:
                return

    def _merge(self) -> bool:
        """Add the pending points to the track (simulator seconds); True if there were any."""
        pending, self.pending = self.pending, []
        for points in pending:
            if self.origin_ns is None:
                self.origin_ns = int(points.times_ns[0])
            try:
                self.track.update((points.times_ns - self.origin_ns) * 1e-9, points.positions,
                                  points.velocities, points.accelerations, points.efforts,
                                  history=HISTORY)
            except ValueError as err:
                self._log('warning', f'joint_trajectory ignored: {err}')
        return bool(pending)

    # -- the loop ---------------------------------------------------------------------
    def run(self) -> None:
        """Simulate until told to stop (or, in WALL mode, until an overrun)."""
        try:
            if self.settings.clock_mode == ClockMode.SIM:
                self._run_lockstep()
            else:
                self._run_wall()
        finally:
            self.flush()

    def _run_lockstep(self) -> None:
        """SIM mode: the loop is the clock (tick k = k / control_rate)."""
        self.origin_ns = 0
        tick = self._wait_for_first_setpoint()
        if tick is None:
            return
        self.pacer.restart(tick)
        self._send_tick(tick, [], force_snapshot=True)     # the initial state, clock
        self.flush()
        while not self.stop:
            events = self._await_stream(tick)
            if self.stop:
                break
            if self._held and (time.monotonic() - self._held_since
                               + self.pacer.remaining(tick + 1) > BATCH_LATENCY):
                self.flush()
            self.pacer.wait(tick + 1, self._poll)
            self._poll()
            tick = self._advance(tick, events)

    def _wait_for_first_setpoint(self) -> Optional[int]:
        """SIM mode: publish clock 0 until setpoints arrive and the node permits; first tick.

        The clock is published only once the node has sent :class:`StartPermit` (its
        recorder receives the stream topic), so that the stream, which starts at the
        first clock, is recorded from its first tick. The simulation starts at the
        first tick at or after the first setpoint time (tick 0 when the stream
        anchors at this clock), ``start_delay`` [s] of wall time after the first
        setpoint (the clock stands still meanwhile: the recorder subscribes to the
        rest of the graph).
        """
        first_rx = None
        start = None
        self._clock_sent = -math.inf
        report_at = time.monotonic() + WAIT_REPORT
        while not self.stop:
            self._poll(0.01)
            if first_rx is None and time.monotonic() > report_at:
                report_at = math.inf
                self._log('info', f'no joint_trajectory setpoint after {WAIT_REPORT:g} s of '
                          f'wall time (start permitted: {self.permitted}; clock 0 published: '
                          f'{self._clock_sent > -math.inf}); still waiting')
            if self.pending and start is None:
                start = max(int(self.pending[0].times_ns[0]), 0)
            if self._merge() and first_rx is None:
                first_rx = time.monotonic()
            if self.permitted:
                self._repeat_clock(0)
            if (first_rx is not None and self.permitted
                    and time.monotonic() - first_rx >= self.settings.start_delay):
                tick = -(-start * int(round(self.rate)) // NS) if self.rate.is_integer() \
                    else int(math.ceil(start * 1e-9 * self.rate - 1e-9))
                t = stamp_ns(0, tick, self.rate) * 1e-9
                self.sim.reset_from_setpoint(self.track(t), time=t)
                self._log('info', f'simulating from the setpoint of t={t:.3f} s: '
                          f'{self.sim.mode.name.lower()} support, '
                          f'{self.sim.stance.name.lower()} stance (simulated time owns '
                          f'/clock, real_time_factor {self.settings.real_time_factor:g})')
                return tick
        return None

    def _repeat_clock(self, stamp: int) -> None:
        if time.monotonic() - self._clock_sent >= CLOCK_REPEAT:
            self.send(ClockRepeat(stamp))
            self._clock_sent = time.monotonic()

    def _covered(self, t_end: float) -> bool:
        return self.track.end_time > t_end + _COVER_EPS

    def _await_stream(self, tick: int) -> List[SimEvent]:
        """SIM mode, lockstep: wait until the stream has setpoints past the next tick."""
        events = self._update_stream(lockstep=True)
        t_end = stamp_ns(0, tick + 1, self.rate) * 1e-9
        if self.lost or self.sim.fallen or self._covered(t_end):
            return events
        self.stats['stream_waits'] += 1
        self.flush()                        # the clock of every tick, before waiting
        waited = time.monotonic()
        stamp = stamp_ns(0, tick, self.rate)
        while not self.stop:
            self._poll(0.0005)
            events += self._update_stream(waiting_since=waited, lockstep=True)
            if self.lost or self._covered(t_end):
                break
            self._repeat_clock(stamp)
        self.pacer.restart(tick)
        return events

    def _run_wall(self) -> None:
        """WALL mode: follow a real-time stream ``stream_delay`` behind its setpoint times."""
        m0 = self._wait_for_stream_wall()
        if m0 is None:
            return
        tick = int(round(self.sim.time / self.period))
        max_lag = self.settings.max_lag
        while not self.stop:
            deadline = m0 + (tick + 1) * self.period
            remaining = deadline - time.perf_counter()
            if remaining > 0:
                self._poll(remaining)
                remaining = deadline - time.perf_counter()
                if remaining > 0:
                    time.sleep(remaining)
            elif -remaining > max_lag:
                self._overrun(tick, -remaining)
                return
            self._poll()
            events = self._update_stream()
            while (not self.lost and not self.stop and not self.sim.fallen
                   and not self._covered(self.sim.time + self.period)):
                self.stats['stream_waits'] += 1
                self._poll(0.0005)
                events += self._update_stream()
            tick = self._advance(tick, events)

    def _advance(self, tick: int, events: List[SimEvent]) -> int:
        """Integrate tick ``tick``, send the state at its end and the events; next tick."""
        events += self._step(tick)
        tick += 1
        self._send_tick(tick, events)
        self._report_rate(tick)
        if self.settings.tick_sleep > 0:
            time.sleep(self.settings.tick_sleep)
        return tick

    def _overrun(self, tick: int, lag: float) -> None:
        """WALL mode: too far behind the stream; stop with an error, shift nothing."""
        self.stats['overrun'] = True
        text = (f'{lag * 1e3:.0f} ms behind the wall-clock stream (max_lag '
                f'{self.settings.max_lag:g} s): this host cannot simulate in real time; '
                'the simulation stopped (run it on simulated time: use_sim_time:=true)')
        event = SimEvent(EventKind.OVERRUN, self.sim.time, text,
                         values={'lag': lag, 'max_lag': self.settings.max_lag})
        self.send(EventReport(self.origin_ns + int(round(self.sim.time * NS)), self.sim.time,
                              [event]))
        self._log('error', text)

    def _wait_for_stream_wall(self) -> Optional[float]:
        """WALL mode: block until setpoints arrive (then ``start_delay``); perf_counter of t 0.

        The simulation starts at the newest setpoint.
        """
        first = None
        delay = self.settings.start_delay
        while not self.stop:
            self._poll(0.01)
            newest = int(self.pending[-1].times_ns[0]) if self.pending else None
            if self._merge():
                first = first if first is not None else time.monotonic()
            if (newest is not None and time.monotonic() - first >= delay
                    and time.monotonic() - self.last_rx < 0.05):
                start = (newest - self.origin_ns) * 1e-9
                self.sim.reset_from_setpoint(self.track(start), time=start)
                self._log('info', f'simulating from the setpoint of t={start:.3f} s: '
                          f'{self.sim.mode.name.lower()} support, '
                          f'{self.sim.stance.name.lower()} stance (wall clock)')
                return (time.perf_counter() - (time.time_ns() - self.origin_ns) * 1e-9
                        + self.settings.stream_delay)
        return None

    def _step(self, tick: int) -> List[SimEvent]:
        """Advance one control period (after a pending reset)."""
        events: List[SimEvent] = []
        if self.reset_requested:
            self.reset_requested = False
            self.sim.reset_from_setpoint(self.source(self.sim.time), self.sim.time,
                                         self.sim.stance_x)
            self._log('info', f'reset at t={self.sim.time:.3f} s')
        try:
            events += self.sim.advance(self.source, self.period)
        except SimulationError as err:
            events.append(SimEvent(EventKind.FALL, self.sim.time, str(err)))
            self.sim.fallen = True
        self.stats['ticks'] = tick + 1
        return events

    def _send_tick(self, tick: int, events: List[SimEvent],
                   force_snapshot: bool = False) -> None:
        sim_clock = self.settings.clock_mode == ClockMode.SIM
        stamp = stamp_ns(0, tick, self.rate) if sim_clock else \
            self.origin_ns + int(round(self.sim.time * NS))
        state = setpoint = None
        if force_snapshot or tick % self.settings.snapshot_every == 0:
            state = self.sim.snapshot()
            sp = self.source(state.time)
            setpoint = (np.asarray(sp.positions), np.asarray(sp.velocities))
        joints = np.concatenate(self.sim.joint_state())
        if self._batch <= 1:
            self.send(TickReport(tick, stamp, self.sim.time, joints, state, setpoint, events,
                                 sim_clock))
            self._clock_sent = time.monotonic()
            return
        if not self._held:
            self._held_since = time.monotonic()
        self._held.append((tick, stamp, self.sim.time, joints, state, setpoint, events))
        if len(self._held) >= self._batch:
            self.flush()

    def flush(self) -> None:
        """Send the held ticks (SIM mode) as one :class:`TickBatch`."""
        held, self._held = self._held, []
        if not held:
            return
        ticks, stamps, times, joints, states, setpoints, events = zip(*held)
        self.send(TickBatch(
            list(ticks), list(stamps), list(times), np.stack(joints),
            {i: (state, setpoints[i]) for i, state in enumerate(states) if state is not None},
            {i: e for i, e in enumerate(events) if e}, True))
        self._clock_sent = time.monotonic()

    def _report_rate(self, tick: int) -> None:
        achieved = self.pacer.achieved(tick)
        if achieved is not None:
            self.stats['pacer_reanchors'] = self.pacer.reanchors
            self.send(RateReport(achieved, self.settings.real_time_factor, self.sim.time))

    def _update_stream(self, waiting_since: Optional[float] = None,
                       lockstep: bool = False) -> List[SimEvent]:
        """Merge new setpoints; detect stream loss and resumption.

        The stream is lost when, with no setpoint past the next tick, none arrived
        for ``stream_timeout`` [s] of wall time; in lockstep only while waiting for
        one, counted from the start of the wait (``waiting_since``) too.
        """
        events: List[SimEvent] = []
        t = self.sim.time
        if self.pending:
            if self.lost:
                self.lost = False
                self.track = self._new_track()
                self._merge()
                blend = self.settings.resume_blend
                self.source = BlendedSetpoints(self.hold, self.track, t, blend)
                events.append(SimEvent(EventKind.STREAM_RESUMED, t,
                                       f'setpoints resumed: blending into them over {blend} s',
                                       values={'blend': blend}))
            else:
                self._merge()
        elif not self.lost and self.last_rx is not None \
                and (waiting_since is not None or not lockstep) \
                and not self._covered(t + self.period):
            now = time.monotonic()
            age = now - max(self.last_rx, waiting_since or -math.inf)
            if age > self.settings.stream_timeout:
                self.lost = True
                self.hold = self.track
                self.source = self.hold
                age = now - self.last_rx
                events.append(SimEvent(
                    EventKind.STREAM_LOST, t, f'no setpoint for {age:.3f} s: holding the posture',
                    values={'age': age, 'timeout': self.settings.stream_timeout}))
        if isinstance(self.source, BlendedSetpoints) and t >= self.source.end:
            self.source = self.track
        return events
