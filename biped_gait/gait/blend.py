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

from biped_gait.model.polynomial import smoothstep

Triple = Tuple[np.ndarray, np.ndarray, np.ndarray]


def _duration(duration: float) -> float:
    duration = float(duration)
    if not (duration > 0 and np.isfinite(duration)):
        raise ValueError(f'blend duration: {duration} must be a finite number of seconds > 0')
    return duration


class Blend:
    """A difference (d0, d1, d2) at the switch, decaying to zero over ``duration`` (module doc).

    Immutable after construction, so any thread may evaluate it.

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
        self._weights = np.stack(rows)          # (3, M): d0, d1, d2
        self._weights.setflags(write=False)

    @property
    def d0(self) -> np.ndarray:
        """The difference at the switch (M,)."""
        return self._weights[0]

    def evaluate(self, s: np.ndarray) -> Triple:
        """b, b', b'' (N, M) at times ``s`` (N,) [s] since the switch.

        ``s`` below 0 counts as 0 (the values at the switch); from ``duration`` on
        every value is exactly 0.
        """
        s = np.asarray(s, dtype=float)
        t = self.duration
        u = np.clip(s / t, 0.0, 1.0)
        active = s < t
        w = self._weights
        value = np.zeros((len(u), w.shape[1]))
        rate, curvature = value.copy(), value.copy()
        if np.any(active):
            u = u[active]
            v = 1.0 - u
            v2 = v * v
            v3 = v2 * v
            h = np.stack([1.0 - smoothstep(u), t * u * v3 * (1.0 + 3.0 * u),
                          0.5 * t * t * u * u * v3], 1)
            dh = np.stack([-smoothstep(u, 1) / t, v2 * (1.0 + u * (2.0 - 15.0 * u)),
                           0.5 * t * u * v2 * (2.0 - 5.0 * u)], 1)
            ddh = np.stack([-smoothstep(u, 2) / (t * t), -12.0 * u * v * (3.0 - 5.0 * u) / t,
                            v * (1.0 + u * (10.0 * u - 8.0))], 1)
            value[active] = h @ w
            rate[active] = dh @ w
            curvature[active] = ddh @ w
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
