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
acceleration by a :class:`Blend`: the difference between what the stream would
have been and the new source, (pos, vel, acc) at the switch tick, decays to zero
with a quintic over the first single-support phase of the new gait (or
:data:`HOLD_SETTLE_TIME` when stopping). No tick is ever dropped or repeated:
switches only re-map ticks that have not been produced yet.

Frames and units: joint arrays are radians (rad/s, rad/s^2, N m) in
:data:`biped_gait.model.joints.JOINT_NAMES` order; points are world (x forward, y up,
origin at the stance tip of the first step) [m]; times [s].
"""

from dataclasses import dataclass
import math
from typing import Dict, List, Optional, Tuple, Union

import numpy as np

from biped_gait.gait.gait import Gait, GaitSamples
from biped_gait.model import inverse_dynamics
from biped_gait.model.joints import absolute_angles, MIRROR, Phase, SupportLeg
from biped_gait.model.kinematics import points
from biped_gait.model.polynomial import smoothstep

#: Duration [s] over which the joint velocities are brought to zero when stopping.
HOLD_SETTLE_TIME = 0.2
_EPS = 1e-9


@dataclass(frozen=True)
class Setpoints:
    """Setpoints of consecutive ticks (all arrays have N rows).

    Attributes:
        tick: tick indices (N,).
        positions: joint positions (N, 6) [rad].
        velocities: joint velocities (N, 6) [rad/s].
        accelerations: joint accelerations (N, 6) [rad/s^2].
        efforts: feed-forward joint torques (N, 6) [N m].
        com: planned centre of mass (N, 2), world x forward, y up [m].
        zmp: planned ZMP x (N,), world [m] (on the ground, y = 0).
        stance: stance leg (N,) (:class:`SupportLeg` values).
        phase: phase (N,) (:class:`Phase` values).
        stance_tip: world x of the stance tip (N,) [m].
    """

    tick: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    efforts: np.ndarray
    com: np.ndarray
    zmp: np.ndarray
    stance: np.ndarray
    phase: np.ndarray
    stance_tip: np.ndarray

    def __len__(self) -> int:
        """Number of ticks."""
        return len(self.tick)

    def row(self, i: int) -> 'Setpoints':
        """The setpoints of row ``i`` only (arrays with one row)."""
        return Setpoints(**{name: value[i:i + 1] for name, value in self.__dict__.items()})


_FIELDS = ('positions', 'velocities', 'accelerations', 'efforts', 'com', 'zmp', 'stance',
           'phase', 'stance_tip')


def _from_samples(samples: GaitSamples, rows: np.ndarray, shift: np.ndarray) -> Dict:
    """Arrays of the Setpoints fields from gait samples, world x shifted by ``shift``."""
    com = samples.com[rows].copy()
    com[:, 0] += shift
    return {'positions': samples.positions[rows], 'velocities': samples.velocities[rows],
            'accelerations': samples.accelerations[rows], 'efforts': samples.efforts[rows],
            'com': com, 'zmp': samples.zmp[rows] + shift,
            'stance': samples.stance[rows].astype(np.int8),
            'phase': samples.phase[rows].astype(np.int8),
            'stance_tip': samples.stance_tip[rows, 0] + shift}


class PreparedGait:
    """A gait with what streaming it at ``rate`` needs, computed once (not under a lock).

    Attributes:
        gait: the synthesised gait.
        rate: control rate [Hz].
        cycle_ticks: ticks per cycle (rounded when not an integer).
        periodic: whether a cycle is a whole number of ticks (then a cached cycle
            of samples is reused forever; otherwise the gait is sampled in windows).
        cycle: the gait sampled at ``arange(cycle_ticks) / rate`` (Gait.sample_cycle).
        hold_efforts: static double-support joint torques (2, 6) [N m] of the
            postures ending step 0 (row 0) and step 1 (row 1), computed on first use
            (:meth:`GaitStream.prepare_stop` does it outside any lock).
    """

    def __init__(self, gait: Gait, rate: float, cycle: Optional[GaitSamples] = None) -> None:
        self.gait = gait
        self.rate = float(rate)
        ticks = gait.cycle_duration * self.rate
        self.cycle_ticks = int(round(ticks))
        self.periodic = abs(ticks - self.cycle_ticks) < 1e-6
        if cycle is None or len(cycle) != self.cycle_ticks:
            cycle = gait.sample_cycle(self.rate)
        self.cycle = cycle
        self._shifted: Dict[float, GaitSamples] = {0.0: cycle}
        self._hold_efforts: Optional[np.ndarray] = None

    @property
    def hold_efforts(self) -> np.ndarray:
        """Static torques (2, 6) [N m] of the postures ending steps 0 and 1 (computed once)."""
        if self._hold_efforts is None:
            self._hold_efforts = static_double_support_efforts(self.gait)
        return self._hold_efforts

    def cycle_at(self, fraction: float) -> GaitSamples:
        """The cycle sampled at ``(arange(cycle_ticks) + fraction) / rate`` (cached)."""
        key = round(fraction, 9)
        if key not in self._shifted:
            times = (np.arange(self.cycle_ticks) + key) / self.rate
            self._shifted[key] = self.gait.sample(times)
        return self._shifted[key]


def static_double_support_efforts(gait: Gait) -> np.ndarray:
    """Joint torques (2, 6) [N m] holding still the postures that end steps 0 and 1.

    The rule of :func:`biped_gait.model.inverse_dynamics.double_support` with zero joint
    velocities and accelerations (both ankles free, minimum-norm hips and knees).
    """
    end = gait.step_duration - min(1e-6, 0.5 * gait.parameters.double_support_duration)
    samples = gait.sample(np.array([end, end + gait.step_duration]))
    zero = np.zeros_like(samples.theta)
    tau, _, _ = inverse_dynamics.double_support(gait.dynamics, samples.theta, zero, zero,
                                                SupportLeg.LEFT)
    tau[1] = tau[1][MIRROR]
    return tau


class GaitTrack:
    """A prepared gait laid on the tick grid.

    Tick ``k`` is gait time ``start_time + (k - start_tick) / rate`` [s] (gait time
    0 is the start of a left-stance step); world x is the gait's plus
    ``x_offset`` [m].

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
            return _from_samples(self.prepared.cycle_at(self._fraction), rows, shift)
        return self._windowed(rel)

    def _windowed(self, rel: np.ndarray) -> Dict[str, np.ndarray]:
        if len(rel) < 16 and any(int(w) not in self._windows
                                 for w in np.unique(rel // self._window)):
            samples = self.gait.sample(self.start_time + rel / self.rate)
            return _from_samples(samples, np.arange(len(rel)), np.full(len(rel), self.x_offset))
        parts = []
        windows = rel // self._window
        for w in np.unique(windows):
            samples = self.window(int(w))
            rows = rel[windows == w] - w * self._window
            parts.append(_from_samples(samples, rows, np.full(len(rows), self.x_offset)))
        return {name: np.concatenate([p[name] for p in parts]) for name in _FIELDS}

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


class Blend:
    """Joint-space offset b(s) added to a new source, decaying to zero.

    b is the quintic with b(0) = d0, b'(0) = d1, b''(0) = d2 and b = b' = b'' = 0
    at s = ``duration``, where s = (k - start_tick) / rate [s]; it is zero after.
    The CoM offset decays as com0 (1 - h(s / duration)) with the smoothstep
    h(u) = 10 u^3 - 15 u^4 + 6 u^5 (:func:`~biped_gait.model.polynomial.smoothstep`). The ZMP
    is not blended.

    Args:
        start_tick: tick where s = 0.
        rate: control rate [Hz].
        duration: blend duration [s] (> 0).
        d0, d1, d2: joint position [rad], velocity [rad/s] and acceleration
            [rad/s^2] differences (6,) at s = 0.
        com0: CoM difference (2,) at s = 0 [m].
    """

    def __init__(self, start_tick: int, rate: float, duration: float, d0: np.ndarray,
                 d1: np.ndarray, d2: np.ndarray, com0: np.ndarray) -> None:
        self.start_tick = int(start_tick)
        self.rate = float(rate)
        self.duration = float(duration)
        t = self.duration
        c0, c1, c2 = np.asarray(d0, float), np.asarray(d1, float), 0.5 * np.asarray(d2, float)
        lhs = np.array([[t ** 3, t ** 4, t ** 5],
                        [3 * t ** 2, 4 * t ** 3, 5 * t ** 4],
                        [6 * t, 12 * t ** 2, 20 * t ** 3]])
        rhs = -np.stack([c0 + c1 * t + c2 * t ** 2, c1 + 2 * c2 * t, 2 * c2])
        self.coefficients = np.vstack([c0, c1, c2, np.linalg.solve(lhs, rhs)])   # (6, 6)
        self.com0 = np.asarray(com0, float)
        self.end_tick = self.start_tick + int(math.ceil(t * self.rate - _EPS))

    def evaluate(self, ticks: np.ndarray) -> Tuple[np.ndarray, ...]:
        """Offsets (pos, vel, acc) (N, 6) and CoM offset (N, 2) at ``ticks``."""
        s = np.clip((np.asarray(ticks) - self.start_tick) / self.rate, 0.0, self.duration)
        active = (s < self.duration)[:, None]
        powers = s[:, None] ** np.arange(6)
        c = self.coefficients
        pos = np.where(active, powers @ c, 0.0)
        vel = np.where(active, powers[:, :5] @ (c[1:] * np.arange(1, 6)[:, None]), 0.0)
        acc = np.where(active, powers[:, :4] @ (c[2:] * np.array([2.0, 6.0, 12.0, 20.0])[:, None]),
                       0.0)
        u = s / self.duration
        com = np.where(active, (1.0 - smoothstep(u))[:, None] * self.com0, 0.0)
        return pos, vel, acc, com


Source = Union[GaitTrack, Hold]


@dataclass(frozen=True)
class Segment:
    """One entry of the schedule: ``source`` from ``start_tick`` on, with an optional blend."""

    start_tick: int
    source: Source
    blend: Optional[Blend] = None


class GaitStream:
    """The schedule of what the node streams, tick by tick.

    Requests take ``earliest``, the first tick they may change; the caller passes
    the first tick not yet used in any published message (its own tick plus its
    look-ahead), so a request never alters a setpoint already sent.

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
        out = {name: [] for name in _FIELDS}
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
                dp, dv, da, dc = segment.blend.evaluate(part)
                values['positions'] = values['positions'] + dp
                values['velocities'] = values['velocities'] + dv
                values['accelerations'] = values['accelerations'] + da
                values['com'] = values['com'] + dc
            for name in _FIELDS:
                out[name].append(values[name])
        return Setpoints(tick=ticks, **{name: np.concatenate(out[name]) for name in _FIELDS})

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
                'blending': segment.blend is not None and tick < segment.blend.end_tick,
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
        blend = Blend(tick, self.rate, HOLD_SETTLE_TIME, np.zeros(6), before.velocities[0],
                      before.accelerations[0], np.zeros(2))
        self.segments.append(Segment(tick, hold, blend))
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
        blend = Blend(tick, self.rate, track.gait.parameters.single_support_duration,
                      before.positions[0] - new['positions'][0],
                      before.velocities[0] - new['velocities'][0],
                      before.accelerations[0] - new['accelerations'][0],
                      before.com[0] - new['com'][0])
        self.segments.append(Segment(tick, track, blend))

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


def stick_figure(positions: np.ndarray, stance: int, stance_tip: float,
                 robot) -> Dict[str, np.ndarray]:
    """World points (2,) of the stick figure for joint positions (6,) [rad].

    Args:
        positions: joint positions in JOINT_NAMES order [rad] (ankles unused).
        stance: stance leg (:class:`SupportLeg` value).
        stance_tip: world x of the stance tip [m] (on the ground).
        robot: the :class:`~biped_gait.model.robot.RobotModel` (link lengths).

    Returns:
        dict with 'stance_tip', 'stance_knee', 'hip', 'head', 'swing_knee', 'swing_tip'
        (upright torso, x forward, y up) [m].
    """
    theta = absolute_angles(np.asarray(positions, dtype=float), 0.0, SupportLeg(int(stance)))
    return points(theta, robot, origin=np.array([float(stance_tip), 0.0]))
