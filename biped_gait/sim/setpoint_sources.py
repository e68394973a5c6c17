"""Setpoint sources of the simulator: the streamed track, and the blend of one into another.

A setpoint source is a callable of the simulator's time t [s] returning the
:class:`~biped_gait.sim.controller.Setpoint` the controller tracks at t.
:class:`SetpointTrack` interpolates the streamed points (and holds the posture with
damping when they stop); :class:`BlendedSetpoints` passes from one source to another
with the crossfade of :mod:`biped_gait.gait.blend` (the simulator's resume from a
hold into a returning stream). Joint arrays are in
:data:`~biped_gait.model.joints.JOINT_NAMES` order [rad, rad/s, rad/s^2, N m].
"""

import math
from typing import Optional

import numpy as np

from biped_gait.gait.blend import crossfade
from biped_gait.model.jit import kernels
from biped_gait.sim.controller import Setpoint
from biped_gait.sim.sim_types import SetpointSource


class SetpointTrack:
    """Setpoints at increasing times, interpolated at any time (the streamed trajectory).

    Positions are cubic Hermite splines of (position, velocity) between points (their
    derivative gives the velocity); accelerations and efforts are linear. Before the
    first point, the first point is held. After the last point (the stream stopped
    or is late) the setpoint comes to rest with damping, continuously: from the
    last point (p, v) at t_N, q_d = p + v T (1 - exp(-(t - t_N) / T)) with
    T = ``hold_time_constant`` [s], no effort (the model's feedforward) and
    ``planned`` False.

    Points live in preallocated buffers, so that :meth:`update` with a streamed
    message (the current setpoint plus a few look-ahead points, mostly the same
    times as before) costs a few slice assignments. Not thread-safe: one thread
    owns a track (in ``biped_sim``, the simulation process's loop).

    Args:
        times: point times (N,) [s] on the simulator's clock, increasing.
        positions, velocities, accelerations: (N, 6) [rad, rad/s, rad/s^2].
        efforts: (N, 6) [N m], or None (the model computes the feedforward).
        hold_time_constant: T [s] of the hold after the last point.
        fast: interpolate in the compiled kernel (None: when numba is available,
            False: the numpy code, see :func:`biped_gait.model.jit.kernels`).
    """

    def __init__(self, times: Optional[np.ndarray] = None,
                 positions: Optional[np.ndarray] = None,
                 velocities: Optional[np.ndarray] = None,
                 accelerations: Optional[np.ndarray] = None,
                 efforts: Optional[np.ndarray] = None,
                 hold_time_constant: float = 0.05, fast: Optional[bool] = None) -> None:
        if not hold_time_constant > 0:
            raise ValueError(f'{hold_time_constant=} must be > 0 s')
        self.hold_time_constant = float(hold_time_constant)
        self._kern = kernels(fast)
        self._lo = self._hi = 0
        self._allocate(1024)
        self._has_effort = efforts is not None
        if self._kern is not None:          # compile (or load) now, not at the first call
            self._kern.hermite(self._t, self._q, self._v, self._a, self._e, 0, 0, False, 0.0,
                               np.empty((4, 6)))
        if times is not None and len(times):
            n = len(times)
            zeros = np.zeros((n, 6))
            self.update(times, positions, zeros if velocities is None else velocities,
                        zeros if accelerations is None else accelerations, efforts,
                        history=0.0)

    def _allocate(self, capacity: int) -> None:
        old = [getattr(self, name, None) for name in ('_t', '_q', '_v', '_a', '_e')]
        self._t = np.zeros(capacity)
        self._q, self._v, self._a, self._e = (np.zeros((capacity, 6)) for _ in range(4))
        n = self._hi - self._lo
        if n and old[0] is not None:
            for new, buf in zip((self._t, self._q, self._v, self._a, self._e), old):
                new[:n] = buf[self._lo:self._hi]
        self._lo, self._hi = 0, n

    def __len__(self) -> int:
        """Number of points."""
        return self._hi - self._lo

    @property
    def times(self) -> np.ndarray:
        """Point times [s], shape (N,), a read-only view."""
        return self._view(self._t)

    @property
    def positions(self) -> np.ndarray:
        """Joint positions [rad], shape (N, 6)."""
        return self._view(self._q)

    @property
    def velocities(self) -> np.ndarray:
        """Joint velocities [rad/s], shape (N, 6)."""
        return self._view(self._v)

    @property
    def accelerations(self) -> np.ndarray:
        """Joint accelerations [rad/s^2], shape (N, 6)."""
        return self._view(self._a)

    @property
    def efforts(self) -> Optional[np.ndarray]:
        """Feedforward torques [N m], shape (N, 6), or None."""
        return self._view(self._e) if self._has_effort else None

    def _view(self, buffer: np.ndarray) -> np.ndarray:
        view = buffer[self._lo:self._hi]
        view.setflags(write=False)
        return view

    @property
    def end_time(self) -> float:
        """Time of the last point [s] (-inf when empty)."""
        return float(self._t[self._hi - 1]) if self._hi > self._lo else -np.inf

    def shift(self, dt: float) -> None:
        """Move every point by ``dt`` [s] (a change of the time base)."""
        self._t[self._lo:self._hi] += dt

    def update(self, times: np.ndarray, positions: np.ndarray, velocities: np.ndarray,
               accelerations: np.ndarray, efforts: Optional[np.ndarray],
               history: float = 0.05) -> None:
        """Replace the points from ``times[0]`` on; keep ``history`` [s] of older ones.

        Raises:
            ValueError: times not strictly increasing or shapes inconsistent.
        """
        times = np.asarray(times, dtype=float)
        m = len(times)
        if m == 0:
            return
        if m > 1 and np.any(np.diff(times) <= 0):
            raise ValueError('setpoint times must increase strictly')
        if (efforts is not None) != self._has_effort:
            self._lo = self._hi                      # effort channel changed: start afresh
            self._has_effort = efforts is not None
        lo, hi = self._lo, self._hi
        k = lo + int(np.searchsorted(self._t[lo:hi], times[0], side='left'))
        lo += int(np.searchsorted(self._t[lo:k], times[0] - history, side='left'))
        self._lo = lo
        if k + m > len(self._t):
            self._hi = k
            self._allocate(max(len(self._t), 2 * (k - lo + m)))
            k = self._hi
        end = k + m
        self._t[k:end] = times
        self._q[k:end] = positions
        self._v[k:end] = velocities
        self._a[k:end] = accelerations
        if efforts is not None:
            self._e[k:end] = efforts
        self._hi = end

    def __call__(self, t: float) -> Setpoint:
        """The setpoint at time ``t`` [s].

        Raises:
            ValueError: the track is empty.
        """
        lo, hi = self._lo, self._hi
        if hi == lo:
            raise ValueError('no setpoints')
        kern = self._kern
        if kern is not None:                 # the interpolation below, compiled
            out = np.empty((4, 6))
            if kern.hermite(self._t, self._q, self._v, self._a, self._e, lo, hi,
                            self._has_effort, float(t), out) == 0:
                out.setflags(write=False)
                return Setpoint._trusted(out[0], out[1], out[2],
                                         out[3] if self._has_effort else None, True)
        i = lo + int(self._t[lo:hi].searchsorted(t, side='right')) - 1
        if i < lo:
            return Setpoint.make(self._q[lo].copy(), self._v[lo].copy(), self._a[lo].copy(),
                                 self._e[lo].copy() if self._has_effort else None)
        if i >= hi - 1:
            return self.hold(t)
        t0 = self._t[i]
        h = self._t[i + 1] - t0
        s = (t - t0) / h
        s2 = s * s
        s3 = s2 * s
        q, v = self._q[i:i + 2], self._v[i:i + 2] * h
        pos = ((2 * s3 - 3 * s2 + 1) * q[0] + (s3 - 2 * s2 + s) * v[0]
               + (3 * s2 - 2 * s3) * q[1] + (s3 - s2) * v[1])
        vel = ((6 * s2 - 6 * s) * (q[0] - q[1]) + (3 * s2 - 4 * s + 1) * v[0]
               + (3 * s2 - 2 * s) * v[1]) / h
        a = self._a[i:i + 2]
        acc = a[0] + s * (a[1] - a[0])
        eff = None
        if self._has_effort:
            e = self._e[i:i + 2]
            eff = e[0] + s * (e[1] - e[0])
        return Setpoint.make(pos, vel, acc, eff)

    def hold(self, t: float) -> Setpoint:
        """The damped hold after the last point, at time ``t`` [s] (class docstring)."""
        tc = self.hold_time_constant
        last = self._hi - 1
        decay = math.exp(-max(t - self._t[last], 0.0) / tc)
        v = self._v[last]
        return Setpoint.make(self._q[last] + v * tc * (1.0 - decay), v * decay,
                             -v * decay / tc, None, planned=False)

    @classmethod
    def from_gait(cls, gait, duration: float, rate: float = 500.0,
                  start: float = 0.0) -> 'SetpointTrack':
        """The planned setpoints of a :class:`~biped_gait.gait.gait.Gait` at ``rate`` [Hz].

        Times run from ``start`` [s] (gait time 0) over ``duration`` [s], as the
        gait server streams them (positions, velocities, accelerations, efforts).
        """
        t = np.arange(int(np.ceil(duration * rate)) + 1) / rate
        s = gait.sample(t)
        return cls(t + start, np.array(s.positions), np.array(s.velocities),
                   np.array(s.accelerations), np.array(s.efforts))


class BlendedSetpoints:
    """A smooth switch from one setpoint source to another (e.g. hold -> resumed stream).

    Over ``[start, start + duration]`` the setpoint passes from ``first`` to
    ``second`` by :func:`~biped_gait.gait.blend.crossfade`: the weight of
    ``second`` rises as the quintic smoothstep h (position ``(1 - h) a + h b``;
    velocity and acceleration include the derivatives of h). Meanwhile it has no
    effort (the model's feedforward) and is not ``planned``; before the blend it is
    ``first``, after it ``second``, as they are.

    Args:
        first: source before the switch.
        second: source after it.
        start: start of the blend [s].
        duration: blend duration [s] (> 0).
    """

    def __init__(self, first: SetpointSource, second: SetpointSource, start: float,
                 duration: float) -> None:
        if not duration > 0:
            raise ValueError(f'{duration=} must be > 0 s')
        self.first, self.second = first, second
        self.start, self.duration = float(start), float(duration)

    @property
    def end(self) -> float:
        """End of the blend [s]."""
        return self.start + self.duration

    def __call__(self, t: float) -> Setpoint:
        """The blended setpoint at time ``t`` [s]."""
        if t >= self.end:
            return self.second(t)
        a = self.first(t)
        if t <= self.start:
            return a
        b = self.second(t)
        pos, vel, acc = crossfade(t - self.start, self.duration,
                                  (a.positions, a.velocities, a.accelerations),
                                  (b.positions, b.velocities, b.accelerations))
        return Setpoint.make(pos, vel, acc, None, planned=False)
