"""Swing-tip trajectory, eqs (1)-(12) of the paper.

x_a(t) is a cubic and y_a(t) a quintic in t in [0, T_S], in the step frame
(origin at the stance tip, x forward, y up, metres, seconds). T_m, the time of
the maximum clearance, is an unknown of the system: eqs (7)-(9), (11) fix x_a,
eq (4) then gives T_m, and eqs (2), (3), (5), (6), (10), (12) give the b_j.
"""

from dataclasses import dataclass

import numpy as np

from biped_gait.arrays import readonly
from biped_gait.exceptions import InfeasibleGaitError
from biped_gait.model.polynomial import basis_row, evaluate


@dataclass(frozen=True)
class SwingTrajectory:
    """Coefficients of the swing-tip polynomials (ascending powers of t [s]).

    Attributes:
        a: a_0..a_3 of x_a(t) [m, m/s, m/s^2, m/s^3].
        b: b_0..b_5 of y_a(t).
        t_m: time of maximum clearance T_m [s].
        duration: T_S [s].
    """

    a: np.ndarray
    b: np.ndarray
    t_m: float
    duration: float

    def __post_init__(self) -> None:
        for name in ('a', 'b'):
            object.__setattr__(self, name, readonly(getattr(self, name), float))

    def position(self, t: np.ndarray, derivative: int = 0) -> np.ndarray:
        """(..., 2) x, y of the tip (or its derivative) at times t [s]."""
        return np.stack([evaluate(self.a, t, derivative), evaluate(self.b, t, derivative)], -1)

    def min_height(self) -> float:
        """Lowest y_a over [0, T_S] [m]: 0 at the ends, else at a critical point."""
        interior = _real_roots_in(np.polynomial.polynomial.polyder(self.b), 0.0, self.duration)
        if not len(interior):
            return 0.0
        return min(0.0, float(np.min(evaluate(self.b, interior))))


def _real_roots_in(coefficients: np.ndarray, lo: float, hi: float) -> np.ndarray:
    roots = np.polynomial.polynomial.polyroots(coefficients)
    real = roots[np.abs(roots.imag) < 1e-9].real
    span = hi - lo
    return real[(real > lo + 1e-9 * span) & (real < hi - 1e-9 * span)]


def solve_swing(step_length: float, duration: float, clearance: float,
                clearance_x: float) -> SwingTrajectory:
    """Solve eqs (2)-(12) for a_i, b_j and T_m.

    Args:
        step_length: S_L [m]; the tip goes from -S_L/2 to +S_L/2.
        duration: T_S [s].
        clearance: H_m [m], maximum height.
        clearance_x: S_m [m], x where the height is maximal.

    Raises:
        InfeasibleGaitError: T_m outside (0, T_S) or the tip dips below ground.
    """
    s, ts = step_length, duration
    # Eqs (7), (8), (9), (11): cubic Hermite from -S/2 to S/2 at rest at both ends.
    a = np.array([-s / 2, 0.0, 3 * s / ts ** 2, -2 * s / ts ** 3])
    # Eq (4): x_a(T_m) = S_m, unique since x_a is monotonic on (0, T_S).
    fraction = (clearance_x + s / 2) / s
    if not 0.0 < fraction < 1.0:
        raise InfeasibleGaitError(
            ['swing_clearance_x', 'step_length'], '|S_m| < S_L/2 needed for 0 < T_m < T_S',
            clearance_x, s / 2)
    # 3 tau^2 - 2 tau^3 = fraction, tau = T_m / T_S in (0, 1).
    roots = _real_roots_in(np.array([-fraction, 0.0, 3.0, -2.0]), 0.0, 1.0)
    t_m = float(roots[0]) * ts
    rows = [basis_row(0.0, 5), basis_row(ts, 5),                   # (2), (3)
            basis_row(t_m, 5), basis_row(t_m, 5, 1),               # (5), (6)
            basis_row(0.0, 5, 1), basis_row(ts, 5, 1)]             # (10), (12)
    b = np.linalg.solve(np.array(rows), np.array([0.0, 0.0, clearance, 0.0, 0.0, 0.0]))
    swing = SwingTrajectory(a=a, b=b, t_m=t_m, duration=ts)
    lowest = swing.min_height()
    if lowest < -1e-12:
        raise InfeasibleGaitError(
            ['swing_clearance_x', 'swing_clearance'], 'swing tip dips below the ground',
            lowest, 0.0)
    return swing
