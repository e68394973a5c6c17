"""Streaming a gait at a fixed control rate: which setpoint at which tick (numpy only).

The ``gait_server`` node publishes one setpoint per control tick ``k``; the
setpoint time of tick ``k`` is ``t0 + k / rate`` exactly. This module decides,
without any ROS, what the setpoint of every tick is:

* a :class:`GaitTrack` lays a :class:`~biped_gait.gait.gait.Gait` on the tick grid:
  tick ``k`` is gait time ``start_time + (k - start_tick) / rate`` [s], and world
  x is shifted by ``x_offset`` [m] so that the body keeps advancing;
* a :class:`Hold` is a static double-support posture (the node's stopped state);
* a :class:`GaitStream` is the schedule of segments (one source each, starting at
  a tick) with the requests that edit it: :meth:`GaitStream.switch_gait` (at the
  next step boundary), :meth:`GaitStream.stop` (finish the step, then hold) and
  :meth:`GaitStream.start`.

Every change of source is made continuous in joint position, velocity and
acceleration (and the planned CoM in position) by a
:class:`~biped_gait.gait.blend.Blend`: the difference between what the stream would
have been and the new source at the switch tick decays to zero over the first
single-support phase of the new gait (or :data:`HOLD_SETTLE_TIME` when stopping).
No tick is ever dropped or repeated: switches only re-map ticks that have not been
produced yet. The per-tick records are :class:`~biped_gait.gait.setpoints.Setpoints`
of a :class:`~biped_gait.gait.setpoints.PreparedGait`.

Frames and units: joint arrays are radians (rad/s, rad/s^2, N m) in
:data:`biped_gait.model.joints.JOINT_NAMES` order; points are world (x forward, y up,
origin at the stance tip of the first step) [m]; times [s].
"""

from dataclasses import dataclass
import math
from typing import Dict, List, Optional, Tuple, Union

import numpy as np

from biped_gait.gait.blend import Blend
from biped_gait.gait.gait import Gait, GaitSamples
from biped_gait.gait.setpoints import PreparedGait, SETPOINT_FIELDS, setpoint_fields, Setpoints
from biped_gait.model.joints import Phase

#: Duration [s] over which the joint velocities are brought to zero when stopping.
HOLD_SETTLE_TIME = 0.2
_EPS = 1e-9


class GaitTrack:
    """A prepared gait laid on the tick grid.

    Tick ``k`` is gait time ``start_time + (k - start_tick) / rate`` [s] (gait time
    0 is the start of a left-stance step); world x is the gait's plus
    ``x_offset`` [m].

    Threads: read by the holder of :class:`GaitStream`'s lock and, through
    :meth:`prefetch`, by ``gait_server``'s producer thread without it. Only the
    window cache of a non-periodic gait changes; its entries are computed from
    the immutable gait (a race computes one twice, the same), inserted and evicted
    one dict operation at a time, and evicted from a copy of the keys.

    Args:
        prepared: the gait and its cached samples.
        start_tick: first tick of the track.
        start_time: gait time of ``start_tick`` [s], a step start (0 or T_S + T_D).
        x_offset: world x shift [m].
    """

    #: Ticks per sampled window when the cycle is not a whole number of ticks.
    WINDOW_SECONDS = 1.0

    def __init__(self, prepared: PreparedGait, start_tick: int, start_time: float = 0.0,
                 x_offset: float = 0.0) -> None:
        self.prepared = prepared
        self.gait = prepared.gait
        self.rate = prepared.rate
        self.start_tick = int(start_tick)
        self.start_time = float(start_time)
        self.x_offset = float(x_offset)
        lead = self.start_time * self.rate
        self._lead = int(math.floor(lead + _EPS))
        self._fraction = max(lead - self._lead, 0.0)
        self._window = max(int(round(self.WINDOW_SECONDS * self.rate)), 1)
        self._windows: Dict[int, GaitSamples] = {}

    def time(self, ticks: np.ndarray) -> np.ndarray:
        """Gait times [s] of ``ticks``."""
        return self.start_time + (np.asarray(ticks) - self.start_tick) / self.rate

    def values(self, ticks: np.ndarray) -> Dict[str, np.ndarray]:
        """Setpoint fields (see :class:`Setpoints`) of ``ticks`` (>= start_tick)."""
        ticks = np.asarray(ticks, dtype=np.int64)
        rel = ticks - self.start_tick
        if self.prepared.periodic:
            n = self.prepared.cycle_ticks
            cycles, rows = np.divmod(self._lead + rel, n)
            shift = cycles * self.gait.parameters.step_length + self.x_offset
            return setpoint_fields(self.prepared.cycle_at(self._fraction), rows, shift)
        return self._windowed(rel)

    def _windowed(self, rel: np.ndarray) -> Dict[str, np.ndarray]:
        if len(rel) < 16 and any(int(w) not in self._windows
                                 for w in np.unique(rel // self._window)):
            samples = self.gait.sample(self.start_time + rel / self.rate)
            return setpoint_fields(samples, np.arange(len(rel)), np.full(len(rel), self.x_offset))
        parts = []
        windows = rel // self._window
        for w in np.unique(windows):
            samples = self.window(int(w))
            rows = rel[windows == w] - w * self._window
            parts.append(setpoint_fields(samples, rows, np.full(len(rows), self.x_offset)))
        return {name: np.concatenate([p[name] for p in parts]) for name in SETPOINT_FIELDS}

    def window(self, index: int) -> GaitSamples:
        """Samples of window ``index`` (ticks start_tick + index * window ...), cached."""
        samples = self._windows.get(index)
        if samples is None:
            rel = index * self._window + np.arange(self._window)
            samples = self.gait.sample(self.start_time + rel / self.rate)
            self._windows[index] = samples
            for old in [w for w in list(self._windows) if w < index - 4]:
                self._windows.pop(old, None)       # list(): another thread may insert
        return samples

    def prefetch(self, until_tick: int) -> None:
        """Sample ahead up to ``until_tick`` (no-op for a periodic gait)."""
        if self.prepared.periodic:
            return
        last = (int(until_tick) - self.start_tick) // self._window
        for index in range(max(last - 2, 0), last + 1):
            self.window(index)

    def next_boundary(self, tick: int) -> Tuple[int, int]:
        """The first tick >= ``tick`` at or after a step boundary, and that step's index.

        Returns:
            (k, n): tick ``k`` is the first tick whose gait time is >= n (T_S + T_D),
            the start of step ``n`` of the gait (left stance when n is even).
        """
        step = self.gait.step_duration
        n = max(math.ceil(float(self.time(tick)) / step - _EPS), 0)
        while True:
            k = self.start_tick + math.ceil((n * step - self.start_time) * self.rate - _EPS)
            if k >= tick:
                return int(k), int(n)
            n += 1

    def stance_origin(self, step: int) -> float:
        """World x [m] of the stance tip during step ``step`` of the gait."""
        return self.x_offset + step * self.gait.step_advance


@dataclass(frozen=True)
class Hold:
    """A static posture held with zero velocity (the stopped stream).

    Attributes:
        positions: joint positions (6,) [rad].
        efforts: static joint torques (6,) [N m].
        com: centre of mass (2,), world [m]; the ZMP is its x.
        step_parity: stance leg of the step that comes next (0: left, 1: right).
        stance_tip: world x of that step's stance tip [m].
    """

    positions: np.ndarray
    efforts: np.ndarray
    com: np.ndarray
    step_parity: int
    stance_tip: float

    def values(self, ticks: np.ndarray) -> Dict[str, np.ndarray]:
        """Setpoint fields (see :class:`Setpoints`) of ``ticks``: constant."""
        n = len(ticks)
        zero = np.zeros((n, 6))
        return {'positions': np.broadcast_to(self.positions, (n, 6)).copy(),
                'velocities': zero, 'accelerations': zero.copy(),
                'efforts': np.broadcast_to(self.efforts, (n, 6)).copy(),
                'com': np.broadcast_to(self.com, (n, 2)).copy(),
                'zmp': np.full(n, self.com[0]),
                'stance': np.full(n, self.step_parity, dtype=np.int8),
                'phase': np.full(n, Phase.DOUBLE_SUPPORT, dtype=np.int8),
                'stance_tip': np.full(n, self.stance_tip)}


Source = Union[GaitTrack, Hold]


@dataclass(frozen=True)
class Segment:
    """One entry of the schedule: ``source`` from ``start_tick`` on, with an optional blend.

    Attributes:
        start_tick: first tick of the segment.
        source: what the ticks follow.
        blend: the offset added to ``source`` over the joints (columns 0-5:
            position, velocity, acceleration) and the CoM (columns 6-7, position
            only), at s = (k - start_tick) / rate [s]; the ZMP is not blended.
        blend_end: with a blend, the first tick after it.
    """

    start_tick: int
    source: Source
    blend: Optional[Blend] = None
    blend_end: int = 0

    @classmethod
    def blended(cls, start_tick: int, source: Source, rate: float, duration: float,
                d0: np.ndarray, d1: np.ndarray, d2: np.ndarray,
                com0: np.ndarray) -> 'Segment':
        """A segment whose joint and CoM offsets (d0, d1, d2) and com0 decay over ``duration``.

        Args:
            start_tick: first tick (s = 0 of the blend).
            source: the new source.
            rate: control rate [Hz].
            duration: blend duration [s] (> 0).
            d0: joint position difference old - new (6,) [rad] at the switch.
            d1: joint velocity difference (6,) [rad/s].
            d2: joint acceleration difference (6,) [rad/s^2].
            com0: CoM difference (2,) [m] at the switch (decays with zero rate).
        """
        zero = np.zeros(2)
        blend = Blend(duration, np.concatenate([d0, com0]), np.concatenate([d1, zero]),
                      np.concatenate([d2, zero]))
        end = int(start_tick) + int(math.ceil(blend.duration * rate - _EPS))
        return cls(int(start_tick), source, blend, end)

    def offsets(self, ticks: np.ndarray, rate: float) -> Tuple[np.ndarray, ...]:
        """Blend offsets of ``ticks``: joints (pos, vel, acc) (N, 6) and CoM (N, 2)."""
        pos, vel, acc = self.blend.evaluate((np.asarray(ticks) - self.start_tick) / rate)
        return pos[:, :6], vel[:, :6], acc[:, :6], pos[:, 6:]


class GaitStream:
    """The schedule of what the node streams, tick by tick.

    Requests take ``earliest``, the first tick they may change; the caller passes
    the first tick not yet used in any published message (its own tick plus its
    look-ahead), so a request never alters a setpoint already sent.

    Threads: not thread-safe; its owner serialises every call under one lock
    (``gait_server``'s ``_lock``: the executor's requests, the producer's and the
    stream thread's :meth:`window` and :meth:`prune`). Only :meth:`prefetch` and
    :meth:`prepare_stop` are meant to be called without it: they read a copy of
    the segment list and fill caches (see :class:`GaitTrack`,
    :class:`~biped_gait.gait.setpoints.PreparedGait`).

    Args:
        prepared: the initial gait (started at tick 0, gait time 0, world x 0).
        horizon: look-ahead points per message (rows added by :meth:`window`).
        running: walk from tick 0 (True) or hold the gait's initial posture (False).
    """

    def __init__(self, prepared: PreparedGait, horizon: int = 0, running: bool = True) -> None:
        self.rate = prepared.rate
        self.horizon = int(horizon)
        self.prepared = prepared
        self.running = bool(running)
        track = GaitTrack(prepared, 0)
        if running:
            self.segments: List[Segment] = [Segment(0, track)]
        else:
            self.segments = [Segment(0, self._hold(track, 0, 0, track.values([0])))]

    # -- queries ---------------------------------------------------------------
    @property
    def gait(self) -> Gait:
        """The gait of the last request (walked now or after the next start)."""
        return self.prepared.gait

    def segment_at(self, tick: int) -> Segment:
        """The segment that produces ``tick``."""
        for segment in reversed(self.segments):
            if segment.start_tick <= tick:
                return segment
        return self.segments[0]

    def setpoints(self, first: int, count: int) -> Setpoints:
        """Setpoints of ticks ``first .. first + count - 1``."""
        ticks = np.arange(first, first + count, dtype=np.int64)
        out = {name: [] for name in SETPOINT_FIELDS}
        for i, segment in enumerate(self.segments):
            end = self.segments[i + 1].start_tick if i + 1 < len(self.segments) else None
            mask = ticks >= segment.start_tick
            if end is not None:
                mask &= ticks < end
            if i == 0:
                mask |= ticks < segment.start_tick
            if not np.any(mask):
                continue
            part = ticks[mask]
            values = segment.source.values(np.maximum(part, segment.start_tick))
            if segment.blend is not None:
                dp, dv, da, dc = segment.offsets(part, self.rate)
                values['positions'] = values['positions'] + dp
                values['velocities'] = values['velocities'] + dv
                values['accelerations'] = values['accelerations'] + da
                values['com'] = values['com'] + dc
            for name in SETPOINT_FIELDS:
                out[name].append(values[name])
        return Setpoints(tick=ticks, **{name: np.concatenate(out[name])
                                        for name in SETPOINT_FIELDS})

    def window(self, first: int, count: int) -> Setpoints:
        """Setpoints of ticks ``first .. first + count + horizon - 1``.

        Row ``i .. i + horizon`` is the message of tick ``first + i``.
        """
        return self.setpoints(first, count + self.horizon)

    def state(self, tick: int) -> Dict[str, object]:
        """What the stream does at ``tick`` and what is scheduled after it."""
        segment = self.segment_at(tick)
        upcoming = [s.start_tick for s in self.segments if s.start_tick > tick]
        return {'walking': isinstance(segment.source, GaitTrack), 'running': self.running,
                'segment_start_tick': segment.start_tick,
                'blending': segment.blend is not None and tick < segment.blend_end,
                'next_change_tick': upcoming[0] if upcoming else None}

    def prefetch(self, until_tick: int) -> None:
        """Sample non-periodic gaits ahead up to ``until_tick`` (outside any lock)."""
        for segment in list(self.segments):
            if isinstance(segment.source, GaitTrack):
                segment.source.prefetch(until_tick)

    def prepare_stop(self) -> None:
        """Compute what :meth:`stop` needs (static torques), so that it is cheap."""
        for segment in list(self.segments):
            if isinstance(segment.source, GaitTrack):
                segment.source.prepared.hold_efforts

    # -- requests --------------------------------------------------------------
    def switch_gait(self, prepared: PreparedGait, earliest: int) -> Optional[int]:
        """Walk ``prepared`` from the first step boundary at or after ``earliest``.

        When stopped, the gait is only remembered for the next :meth:`start`.

        Returns:
            the tick of the switch, or None when stopped.
        """
        if prepared.rate != self.rate:
            raise ValueError(f'{prepared.rate=} but {self.rate=}')
        self.prepared = prepared
        if not self.running:
            return None
        self._cut(earliest)
        track = self.segments[-1].source
        if isinstance(track, Hold):            # a start at ``earliest`` was just cut
            self._append(earliest, self._resume(prepared, earliest, track.step_parity,
                                                track.stance_tip))
            return earliest
        tick, step = track.next_boundary(earliest)
        self._append(tick, self._resume(prepared, tick, step % 2, track.stance_origin(step)))
        return tick

    def stop(self, earliest: int) -> Optional[int]:
        """Finish the current step, then hold its final double-support posture.

        Returns:
            the first held tick, or None when already stopped (or stopping).
        """
        if not self.running:
            return None
        self.running = False
        self._cut(earliest)
        track = self.segments[-1].source
        if isinstance(track, Hold):            # a start at ``earliest`` was just cut
            return self.segments[-1].start_tick
        tick, step = track.next_boundary(earliest)
        before = self.setpoints(tick, 1)
        hold = self._hold(track, tick, step, before)
        self.segments.append(Segment.blended(tick, hold, self.rate, HOLD_SETTLE_TIME,
                                             np.zeros(6), before.velocities[0],
                                             before.accelerations[0], np.zeros(2)))
        return tick

    def start(self, earliest: int) -> Optional[int]:
        """Walk again (the last requested gait) from ``earliest``, or cancel a pending stop.

        Returns:
            the first walking tick of the new segment, ``earliest`` if a pending stop
            was cancelled, or None when already walking.
        """
        if self.running:
            return None
        self.running = True
        self._cut(earliest)
        hold = self.segments[-1].source
        if isinstance(hold, GaitTrack):
            return earliest
        self._append(earliest, self._resume(self.prepared, earliest, hold.step_parity,
                                            hold.stance_tip))
        return earliest

    def prune(self, before: int) -> None:
        """Forget segments that end before tick ``before``."""
        while len(self.segments) > 1 and self.segments[1].start_tick <= before:
            self.segments.pop(0)

    # -- helpers ---------------------------------------------------------------
    def _cut(self, earliest: int) -> None:
        keep = [s for s in self.segments if s.start_tick < earliest]
        self.segments = keep or self.segments[:1]

    def _resume(self, prepared: PreparedGait, tick: int, parity: int,
                stance_tip: float) -> GaitTrack:
        gait = prepared.gait
        return GaitTrack(prepared, tick, parity * gait.step_duration,
                         stance_tip - parity * gait.step_advance)

    def _append(self, tick: int, track: GaitTrack) -> None:
        """Append ``track`` at ``tick``, blended from what the stream was there."""
        before = self.setpoints(tick, 1)
        new = track.values(np.array([tick]))
        self.segments.append(Segment.blended(
            tick, track, self.rate, track.gait.parameters.single_support_duration,
            before.positions[0] - new['positions'][0],
            before.velocities[0] - new['velocities'][0],
            before.accelerations[0] - new['accelerations'][0],
            before.com[0] - new['com'][0]))

    def _hold(self, track: GaitTrack, tick: int, step: int, at) -> Hold:
        """Hold the posture of ``at`` (row 0), reached at the start of step ``step``."""
        get = (lambda name: at[name]) if isinstance(at, dict) else (lambda name: getattr(at, name))
        parity = step % 2
        return Hold(positions=np.array(get('positions')[0]),
                    efforts=track.prepared.hold_efforts[1 - parity].copy(),
                    com=np.array(get('com')[0]), step_parity=parity,
                    stance_tip=track.stance_origin(step))


def stamp_ns(start_ns: int, tick: int, rate: float) -> int:
    """Setpoint time [ns] of ``tick``: ``start_ns + tick / rate`` rounded to 1 ns."""
    if float(rate).is_integer():
        rate = int(rate)
        return start_ns + (tick * 1_000_000_000 + rate // 2) // rate
    return start_ns + int(round(tick * 1e9 / rate))
