"""Blending one setpoint source into another: a difference that decays to zero, C2 at both ends.

When the joint setpoints change source (a gait switch or a stop in the stream, a
resumed stream in the simulator), the new source is followed from the switch on
with the difference old - new added, decaying to zero over the blend duration T
[s] with position, velocity and acceleration continuous at both ends. The decay is
the quintic Hermite interpolant of that difference's state at the switch; s in
[0, T] is the time since the switch [s] and u = s / T:

    b(s) = d0 H0(u) + T d1 H1(u) + T^2 d2 H2(u),
    H0 = 1 - h(u) = (1 - u)^3 (1 + 3 u + 6 u^2),
    H1 = u (1 - u)^3 (1 + 3 u),     H2 = u^2 (1 - u)^3 / 2,

with h the quintic smoothstep (:func:`~biped_gait.model.polynomial.smoothstep`), so that
b, b', b'' are (d0, d1, d2) at s = 0 and exactly zero from s = T on. :class:`Blend`
decays a difference frozen at the switch (the stream); :func:`crossfade` decays the
live difference of two sources that both go on (the simulator's hold into a resumed
stream) with the same weight H0 = 1 - h. Units are the caller's: d0 in the value's
unit, d1 and d2 per s and per s^2.
"""

from typing import Optional, Tuple

import numpy as np

from biped_gait.arrays import readonly
from biped_gait.model.polynomial import smoothstep

Triple = Tuple[np.ndarray, np.ndarray, np.ndarray]

#: Ascending coefficients in u of H0, H1, H2 (columns): 1 - h(u), and the quintics of
#: a unit rate and a unit curvature at u = 0, all three with a triple zero at u = 1.
_BASIS = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.5], [-10.0, -6.0, -1.5],
                   [15.0, 8.0, 1.5], [-6.0, -3.0, -0.5]])
_BASIS_RATE = np.vstack([_BASIS[1:] * np.arange(1.0, 6.0)[:, None], np.zeros((1, 3))])
_BASIS_CURVATURE = np.vstack([_BASIS_RATE[1:] * np.arange(1.0, 6.0)[:, None], np.zeros((1, 3))])
_POWERS = np.arange(6)


def _duration(duration: float) -> float:
    duration = float(duration)
    if not (duration > 0 and np.isfinite(duration)):
        raise ValueError(f'blend duration: {duration} must be a finite number of seconds > 0')
    return duration


class Blend:
    """A difference (d0, d1, d2) at the switch, decaying to zero over ``duration`` (module doc).

    Immutable after construction, so any thread may evaluate it.

    Attributes:
        duration: T [s].
        d0, d1, d2: the difference, its rate and curvature at the switch (read-only).

    Args:
        duration: T [s], finite and > 0.
        d0: the difference old - new at the switch (M,) (value units).
        d1: its rate (M,) [per s]; None: zero.
        d2: its second derivative (M,) [per s^2]; None: zero.

    Raises:
        ValueError: ``duration`` not > 0, or d1/d2 not of d0's shape.
    """

    def __init__(self, duration: float, d0: np.ndarray, d1: Optional[np.ndarray] = None,
                 d2: Optional[np.ndarray] = None) -> None:
        self.duration = _duration(duration)
        d0 = np.atleast_1d(np.asarray(d0, dtype=float))
        rows = [d0]
        for name, value in (('d1', d1), ('d2', d2)):
            value = np.zeros_like(d0) if value is None else np.asarray(value, dtype=float)
            if value.shape != d0.shape:
                raise ValueError(f'blend {name}: shape {value.shape} but d0 has {d0.shape}')
            rows.append(value)
        t = self.duration
        d0, d1, d2 = (readonly(row) for row in rows)
        self.d0, self.d1, self.d2 = d0, d1, d2
        #: (6, M) ascending coefficients in u = s / T of b, b' and b''.
        self._coefficients = tuple(
            readonly(basis @ np.stack(weights)) for basis, weights in (
                (_BASIS, (d0, t * d1, t * t * d2)),
                (_BASIS_RATE, (d0 / t, d1, t * d2)),
                (_BASIS_CURVATURE, (d0 / (t * t), d1 / t, d2))))

    def evaluate(self, s: np.ndarray) -> Triple:
        """b, b', b'' (N, M) at times ``s`` (N,) [s] since the switch.

        ``s`` below 0 counts as 0 (the values at the switch); from ``duration`` on
        every value is exactly 0.
        """
        s = np.asarray(s, dtype=float)
        t = self.duration
        width = self._coefficients[0].shape[1]
        if not len(s) or s.min() >= t:
            zero = np.zeros((len(s), width))
            return zero, zero.copy(), zero.copy()
        powers = np.clip(s / t, 0.0, 1.0)[:, None] ** _POWERS
        active = (s < t)[:, None]
        value, rate, curvature = (np.where(active, powers @ c, 0.0) for c in self._coefficients)
        return value, rate, curvature


def crossfade(s: float, duration: float, old: Triple, new: Triple) -> Triple:
    """Position, velocity, acceleration passing from source ``old`` to ``new``.

    ``new + H0(s / T) (old - new)`` with the product rule for the derivatives: the
    live difference of the two sources decays with the weight of :class:`Blend`'s
    d0, 1 - h; computed as ``old + h (new - old)``. Exactly ``old`` at s <= 0 and
    ``new`` at s >= T.

    Args:
        s: time since the start of the crossfade [s].
        duration: T [s], finite and > 0.
        old: (position, velocity, acceleration) of the old source at this time.
        new: the same of the new source.

    Returns:
        (position, velocity, acceleration), arrays of the sources' shape.
    """
    t = _duration(duration)
    if s <= 0:
        return old
    if s >= t:
        return new
    u = s / t
    w = smoothstep(u)
    dw = smoothstep(u, 1) / t
    ddw = smoothstep(u, 2) / (t * t)
    dp, dv = new[0] - old[0], new[1] - old[1]
    return (old[0] + w * dp, old[1] + w * dv + dw * dp,
            old[2] + w * (new[2] - old[2]) + 2 * dw * dv + ddw * dp)
