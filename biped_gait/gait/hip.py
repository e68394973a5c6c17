"""Hip trajectory, eqs (13)-(23) of the paper.

x_hs(t), t in [0, T_S] and x_hd(t), t in [0, T_D] are cubics; y_hs = y_hd = H_h
(eqs 14-15). Step frame: origin at the stance tip of the step, x forward, y up.
Eq (19) is printed as x_hs'(T_D) = V_h1; it must read x_hd'(T_D) = V_h1: the hip
velocity at the end of a step equals the one at its start (repeatability).
The choice of V_h1, V_h2 that maximises the double-support ZMP margin is in
:mod:`biped_gait.gait.hip_velocity`.
"""

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from biped_gait.arrays import readonly
from biped_gait.model.polynomial import evaluate


def hermite_cubic(x0: ArrayLike, v0: ArrayLike, x1: ArrayLike, v1: ArrayLike,
                  duration: float) -> np.ndarray:
    """Ascending coefficients of the cubic with x(0)=x0, x'(0)=v0, x(T)=x1, x'(T)=v1.

    Arguments broadcast: arrays of end values give coefficient rows (..., 4).
    """
    t = duration
    dx = np.subtract(x1, x0)
    c2 = (3 * dx - (2 * np.asarray(v0) + v1) * t) / t ** 2
    c3 = (-2 * dx + (np.asarray(v0) + v1) * t) / t ** 3
    return np.stack(np.broadcast_arrays(np.asarray(x0, dtype=float), v0, c2, c3), -1)


@dataclass(frozen=True)
class HipTrajectory:
    """Coefficients of the hip polynomials (ascending powers of t [s]).

    Attributes:
        c: c_0..c_3 of x_hs(t), single support [m, m/s, m/s^2, m/s^3].
        d: d_0..d_3 of x_hd(t), double support, t from the start of double support.
        height: H_h [m].
        v_start: V_h1 [m/s]. v_junction: V_h2 [m/s].
        single_duration: T_S [s]. double_duration: T_D [s].
    """

    c: np.ndarray
    d: np.ndarray
    height: float
    v_start: float
    v_junction: float
    single_duration: float
    double_duration: float

    def __post_init__(self) -> None:
        for name in ('c', 'd'):
            object.__setattr__(self, name, readonly(getattr(self, name), float))

    def single(self, t: np.ndarray, derivative: int = 0) -> np.ndarray:
        """(..., 2) hip x, y (or derivative) in single support at t [s]."""
        y = np.full(np.shape(t), self.height if derivative == 0 else 0.0)
        return np.stack([evaluate(self.c, t, derivative), y], -1)

    def double(self, t: np.ndarray, derivative: int = 0) -> np.ndarray:
        """(..., 2) hip x, y (or derivative) in double support at t [s]."""
        y = np.full(np.shape(t), self.height if derivative == 0 else 0.0)
        return np.stack([evaluate(self.d, t, derivative), y], -1)


def solve_hip(step_length: float, single_duration: float, double_duration: float,
              height: float, offset_single: float, offset_double: float,
              v_start: float, v_junction: float) -> HipTrajectory:
    """Solve eqs (16)-(23) for c_i and d_i given V_h1 and V_h2.

    Args:
        step_length: S_L [m].
        single_duration: T_S [s].
        double_duration: T_D [s].
        height: H_h [m].
        offset_single: S_s0 [m].
        offset_double: S_D0 [m].
        v_start: V_h1 [m/s].
        v_junction: V_h2 [m/s].
    """
    # (16) x_hs(0) = -S_s0, (18) x_hs'(0) = V_h1, (20) x_hs(T_S) = S_D0, (22) x_hs'(T_S) = V_h2
    c = hermite_cubic(-offset_single, v_start, offset_double, v_junction, single_duration)
    # (21) x_hd(0) = S_D0, (23) x_hd'(0) = V_h2, (17) x_hd(T_D) = S_L/2 - S_s0,
    # (19, corrected) x_hd'(T_D) = V_h1
    d = hermite_cubic(offset_double, v_junction, step_length / 2 - offset_single, v_start,
                      double_duration)
    return HipTrajectory(c=c, d=d, height=height, v_start=v_start, v_junction=v_junction,
                         single_duration=single_duration, double_duration=double_duration)
