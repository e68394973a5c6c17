"""Choice of V_h1 and V_h2 that maximises the double-support stability margin.

Section 2.3 (5) of the paper grids V_h1, V_h2 and keeps the pair whose double
support ZMP stays farthest from the ends of the support segment [0, S_L/2]. The
margin depends on V_h1, V_h2 only through x_hd(t) (in double support the tips
are fixed, the torso upright and y_h = H_h, so the posture is a function of x_hd).
Here the search is deterministic: a zoomed grid (a coarse grid over the allowed
range, then repeated finer grids around the best pair, every candidate evaluated
in one vectorised batch), then, with both velocities free, Nelder-Mead
refinements of the margin (a max-min of smooth functions: its optimum sits on
narrow ridges a grid misses) from the zoom's best pair and from the best local
maxima of the coarse grid; the best pair met wins, so the result is never worse
than the zoom's. Pairs whose hip leaves the leg reach in single or double
support are discarded.
"""

from typing import Optional, Tuple

import numpy as np

from biped_gait.exceptions import InfeasibleGaitError
from biped_gait.gait.hip import hermite_cubic
from biped_gait.gait.parameters import GaitParameters, PARAMETER_SPECS
from biped_gait.gait.swing import SwingTrajectory
from biped_gait.model.jit import synthesis_kernels
from biped_gait.model.kinematics import com_kinematics, leg_ik, leg_rates
from biped_gait.model.polynomial import evaluate
from biped_gait.model.robot import RobotModel
from biped_gait.model.zmp import segment_margin

#: Samples of double support per candidate in the search (ends included).
SEARCH_SAMPLES = 13
#: Coarse grid size per velocity, zoom grid size, and number of zoom levels.
COARSE, FINE, LEVELS = 13, 7, 4
#: Nelder-Mead refinements: coarse local maxima used as starts (besides the zoom's
#: best), iterations per start, initial simplex edge in coarse grid steps.
STARTS, ITERATIONS, SIMPLEX = 8, 80, 0.5
#: Points of the ZMP table over the hip positions met in double support.
TABLE_POINTS = 257
_SS_SAMPLES = 25


def _powers(t: np.ndarray, derivative: int) -> np.ndarray:
    """(4, n) matrix P with coeffs (C, 4) @ P = the cubics' derivative at times t."""
    return np.stack([evaluate(np.eye(4)[k], t, derivative) for k in range(4)], 0)


class DoubleSupportZmp:
    """ZMP in double support as a function of the hip motion x, x', x''.

    With both tips fixed, y_h = H_h and the torso upright, theta' = u(x) x' and
    theta'' = u(x) x'' + beta(x) x'^2, so the ZMP is a ratio of functions that
    are linear in x'' and x'^2:
    x_zmp = (N0 + N1 x'' + N2 x'^2) / (D0 + D1 x'' + D2 x'^2).
    The six functions of x are computed exactly on a grid and interpolated.
    """

    def __init__(self, params: GaitParameters, robot: RobotModel, x_lo: float,
                 x_hi: float, points: int = TABLE_POINTS, fast: Optional[bool] = None) -> None:
        """Tabulate N0..N2, D0..D2 on ``points`` hip positions in [x_lo, x_hi] [m].

        ``fast``: compute the table in the compiled kernel (None: when available).
        """
        self.x = np.linspace(x_lo, x_hi, points)
        kern = synthesis_kernels(fast)
        if kern is not None:
            tables = np.empty((6, points))
            kern.zmp_table(self.x, float(params.hip_height), params.step_length / 2,
                           robot.shank, robot.thigh, robot.com_coefficients(), robot.mass,
                           robot.inertia, robot.gravity, tables)
            self._tables = tables
            self.n0, self.n1, self.n2, self.d0, self.d1, self.d2 = tables
            return
        n = len(self.x)
        hip = np.stack([self.x, np.full(n, params.hip_height)], -1)
        front = np.array([params.step_length / 2, 0.0])
        l1, l2 = robot.shank, robot.thigh
        th1, th2 = leg_ik(hip, l1, l2, check=False)
        th5, th4 = leg_ik(hip - front, l1, l2, check=False)
        one = np.tile([1.0, 0.0], (n, 1))
        zero = np.zeros((n, 2))
        u12, b12 = leg_rates(th1, th2, one, zero, l1, l2)     # x' = 1, x'' = 0
        u54, b54 = leg_rates(th5, th4, one, zero, l1, l2)
        z = np.zeros(n)
        theta = np.stack([th1, th2, z, th4, th5], -1)
        u = np.stack([u12[:, 0], u12[:, 1], z, u54[:, 1], u54[:, 0]], -1)
        beta = np.stack([b12[:, 0], b12[:, 1], z, b54[:, 1], b54[:, 0]], -1)
        pos, _, acc_x2 = com_kinematics(theta, u, beta, robot)     # acceleration per x'^2
        _, _, acc_xdd = com_kinematics(theta, z[:, None] * u, u, robot)   # per x''
        m, g = robot.mass, robot.gravity
        self.n0 = g * (pos[..., 0] @ m)
        self.d0 = np.full(n, g * robot.total_mass)
        self.n1 = (pos[..., 0] * acc_xdd[..., 1] - pos[..., 1] * acc_xdd[..., 0]) @ m \
            - u @ robot.inertia
        self.d1 = acc_xdd[..., 1] @ m
        self.n2 = (pos[..., 0] * acc_x2[..., 1] - pos[..., 1] * acc_x2[..., 0]) @ m \
            - beta @ robot.inertia
        self.d2 = acc_x2[..., 1] @ m

        self._tables = np.stack([self.n0, self.n1, self.n2, self.d0, self.d1, self.d2])

    def __call__(self, x: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """ZMP x [m] (step frame) for hip position x, velocity v, acceleration a."""
        step = self.x[1] - self.x[0]
        pos = np.clip((x - self.x[0]) / step, 0.0, len(self.x) - 1.000001)
        i = pos.astype(np.intp)
        w = pos - i
        f = self._tables[:, i] * (1.0 - w) + self._tables[:, i + 1] * w
        v2 = v * v
        return (f[0] + f[1] * a + f[2] * v2) / (f[3] + f[4] * a + f[5] * v2)


class MarginSearch:
    """Vectorised evaluation of the double-support margin of (V_h1, V_h2) pairs."""

    def __init__(self, params: GaitParameters, robot: RobotModel,
                 swing: SwingTrajectory, fast: Optional[bool] = None) -> None:
        """Precompute what does not depend on V_h1, V_h2 (``fast``: the compiled kernel)."""
        self.p, self.robot = params, robot
        self._kern = synthesis_kernels(fast)
        self._fast = fast
        self.t_ds = np.linspace(0.0, params.double_support_duration, SEARCH_SAMPLES)
        self.t_ss = np.linspace(0.0, params.single_support_duration, _SS_SAMPLES)
        if self._kern is None:              # the numpy path's polynomial bases
            self.powers_ds = [_powers(self.t_ds, k) for k in range(3)]
            self.powers_ss = _powers(self.t_ss, 0)
        self.tip_ss = swing.position(self.t_ss)
        self.table = None

    def margins(self, v1: np.ndarray, v2: np.ndarray) -> np.ndarray:
        """Margin [m] of each pair (C,), -inf where a posture leaves the leg reach."""
        if self._kern is not None:
            return self._margins_fast(np.ascontiguousarray(v1, dtype=float),
                                      np.ascontiguousarray(v2, dtype=float))
        p, robot = self.p, self.robot
        d = hermite_cubic(p.hip_offset_double, v2, p.step_length / 2 - p.hip_offset_single,
                          v1, p.double_support_duration)
        x, v, a = (d @ powers for powers in self.powers_ds)
        c = hermite_cubic(-p.hip_offset_single, v1, p.hip_offset_double, v2,
                          p.single_support_duration)
        x_ss = c @ self.powers_ss
        h = p.hip_height
        front = p.step_length / 2
        reach2, min2 = robot.leg_reach ** 2, robot.leg_min_reach ** 2

        def reachable(dx: np.ndarray, dy) -> np.ndarray:
            r2 = dx * dx + dy * dy
            return np.all((r2 < reach2) & (r2 >= min2), -1)

        ok = (reachable(x, h) & reachable(x - front, h) & reachable(x_ss, h)
              & reachable(x_ss - self.tip_ss[:, 0], h - self.tip_ss[:, 1]))
        if not np.any(ok):
            return np.full(v1.shape, -np.inf)
        if self.table is None:
            lo, hi = float(np.min(x[ok])), float(np.max(x[ok]))
            pad = 0.02 + 0.5 * (hi - lo)
            self.table = DoubleSupportZmp(p, robot, lo - pad, hi + pad)
        inside = ok & (np.min(x, -1) >= self.table.x[0]) & (np.max(x, -1) <= self.table.x[-1])
        zmp = self.table(x, v, a)
        margin = np.min(segment_margin(zmp, 0.0, front), -1)
        return np.where(inside & np.isfinite(margin), margin, -np.inf)

    def kernel_arguments(self) -> tuple:
        """The problem arguments of the compiled margin kernels (after a first call)."""
        p, robot = self.p, self.robot
        xs = self.table.x
        return (p.hip_offset_single, p.hip_offset_double, p.step_length / 2,
                p.single_support_duration, p.double_support_duration, p.hip_height,
                robot.leg_reach ** 2, robot.leg_min_reach ** 2, self.t_ds, self.t_ss,
                self.tip_ss, float(xs[0]), float(xs[1] - xs[0]), float(xs[-1]),
                self.table._tables)

    def _margins_fast(self, v1: np.ndarray, v2: np.ndarray) -> np.ndarray:
        """:meth:`margins` by the compiled kernel (same table, same rules)."""
        p, robot = self.p, self.robot
        out = np.empty(len(v1))
        x_range = np.empty(3)
        args = (p.hip_offset_single, p.hip_offset_double, p.step_length / 2,
                p.single_support_duration, p.double_support_duration, p.hip_height,
                robot.leg_reach ** 2, robot.leg_min_reach ** 2, self.t_ds, self.t_ss,
                self.tip_ss)
        if self.table is None:
            self._kern.margins(v1, v2, *args, 0.0, 1.0, 0.0, np.empty((6, 0)), out, x_range)
            if not x_range[0]:
                return out
            lo, hi = float(x_range[1]), float(x_range[2])
            pad = 0.02 + 0.5 * (hi - lo)
            self.table = DoubleSupportZmp(p, robot, lo - pad, hi + pad, fast=self._fast)
        xs = self.table.x
        self._kern.margins(v1, v2, *args, float(xs[0]), float(xs[1] - xs[0]), float(xs[-1]),
                           self.table._tables, out, x_range)
        return out


def optimise_hip_velocities(params: GaitParameters, robot: RobotModel,
                            swing: SwingTrajectory,
                            fast: Optional[bool] = None) -> Tuple[float, float, float]:
    """V_h1, V_h2 [m/s] (given ones kept) and the search's DS margin [m].

    ``fast``: evaluate margins and refine in the compiled kernels (None: when
    numba is available; False: the numpy reference).

    Raises:
        InfeasibleGaitError: no pair in the allowed range keeps every posture reachable.
    """
    specs = (PARAMETER_SPECS['hip_velocity_start'], PARAMETER_SPECS['hip_velocity_junction'])
    fixed = (params.hip_velocity_start, params.hip_velocity_junction)
    upper = [min(s.maximum, 4.0 * params.mean_speed + 0.5) for s in specs]
    lo = np.array([s.minimum if f is None else f for s, f in zip(specs, fixed)])
    hi = np.array([u if f is None else f for u, f in zip(upper, fixed)])
    best, best_margin = None, -np.inf
    search = MarginSearch(params, robot, swing, fast=fast)
    size = COARSE
    coarse = None
    for _ in range(LEVELS):
        axes = [np.linspace(lo[i], hi[i], size if hi[i] > lo[i] else 1) for i in range(2)]
        g1, g2 = np.meshgrid(*axes, indexing='ij')
        with np.errstate(all='ignore'):         # unreachable candidates give nan, masked
            margins = search.margins(g1.ravel(), g2.ravel())
        k = int(np.argmax(margins))
        if margins[k] > best_margin:
            best, best_margin = (float(g1.ravel()[k]), float(g2.ravel()[k])), float(margins[k])
        if best is None:
            break
        steps = [(hi[i] - lo[i]) / max(len(axes[i]) - 1, 1) for i in range(2)]
        bounds = np.array([[s.minimum, s.maximum] for s in specs])
        lo = np.array([max(bounds[i, 0], best[i] - steps[i]) if fixed[i] is None else lo[i]
                       for i in range(2)])
        hi = np.array([min(bounds[i, 1], best[i] + steps[i]) if fixed[i] is None else hi[i]
                       for i in range(2)])
        size = FINE
        if coarse is None:
            coarse = (axes, margins.reshape(g1.shape))
    if best is not None and np.isfinite(best_margin) and all(f is None for f in fixed):
        box = np.array([[s.minimum, s.maximum] for s in specs])
        best, best_margin = _refine(search, best, best_margin, coarse, box)
    elif best is not None and np.isfinite(best_margin) and any(f is None for f in fixed):
        free = 0 if fixed[0] is None else 1
        best, best_margin = _refine_one(search, best, best_margin, free,
                                        (lo[free], hi[free]))
    if best is None or not np.isfinite(best_margin):
        raise InfeasibleGaitError(
            ['hip_velocity_start', 'hip_velocity_junction', 'hip_height', 'hip_offset_single',
             'hip_offset_double'],
            'no hip velocities keep every posture within the leg reach')
    return best[0], best[1], best_margin


def _refine_one(search: 'MarginSearch', best: Tuple[float, float], margin: float, free: int,
                bracket: Tuple[float, float]) -> Tuple[Tuple[float, float], float]:
    """One velocity given: golden-section search of the other in the zoom's last bracket.

    Keeps ``best`` unless a strictly larger margin is found (never worse than the zoom).
    """
    lo, hi = float(bracket[0]), float(bracket[1])

    def value(v: float) -> float:
        pair = list(best)
        pair[free] = v
        with np.errstate(all='ignore'):
            m = float(search.margins(np.array([pair[0]]), np.array([pair[1]]))[0])
        return m if np.isfinite(m) else -np.inf
    ratio = (np.sqrt(5.0) - 1.0) / 2.0
    a, b = lo, hi
    c, d = b - ratio * (b - a), a + ratio * (b - a)
    fc, fd = value(c), value(d)
    while b - a > 1e-7:
        if fc >= fd:
            b, d, fd = d, c, fc
            c = b - ratio * (b - a)
            fc = value(c)
        else:
            a, c, fc = c, d, fd
            d = a + ratio * (b - a)
            fd = value(d)
    v, m = (c, fc) if fc >= fd else (d, fd)
    if m > margin:
        pair = list(best)
        pair[free] = v
        return (float(pair[0]), float(pair[1])), m
    return best, margin


def _local_maxima(axes, grid: np.ndarray, count: int):
    """The ``count`` best finite local maxima (8-neighbourhood) of a coarse grid."""
    n1, n2 = grid.shape
    pad = np.pad(grid, 1, constant_values=-np.inf)
    neighbours = np.max([pad[1 + i:n1 + 1 + i, 1 + j:n2 + 1 + j]
                         for i in (-1, 0, 1) for j in (-1, 0, 1) if i or j], 0)
    found = np.argwhere((grid >= neighbours) & np.isfinite(grid))
    order = np.argsort(-grid[found[:, 0], found[:, 1]], kind='stable')[:count]
    return [(float(axes[0][i]), float(axes[1][j])) for i, j in found[order]]


def _refine(search: MarginSearch, best, best_margin: float, coarse, box: np.ndarray):
    """Best of the zoom's pair and Nelder-Mead runs from it and the coarse local maxima."""
    axes, grid = coarse
    steps = np.array([(a[-1] - a[0]) / max(len(a) - 1, 1) for a in axes])
    starts = [best] + _local_maxima(axes, grid, STARTS)
    kern = search._kern
    for start in starts:
        if kern is not None:
            args = search.kernel_arguments()
            v1, v2, m = kern.refine(np.array(start, dtype=float), SIMPLEX * steps, box[:, 0],
                                    box[:, 1], ITERATIONS, *args)
        else:
            v1, v2, m = nelder_mead(search, start, SIMPLEX * steps, box, ITERATIONS)
        if m > best_margin:
            best, best_margin = (float(v1), float(v2)), float(m)
    return best, best_margin


def nelder_mead(search: MarginSearch, start, scale: np.ndarray, box: np.ndarray,
                iterations: int) -> Tuple[float, float, float]:
    """Nelder-Mead maximisation of the margin (numpy reference of the compiled ``refine``).

    Reflection 1, expansion 2, contraction 1/2, shrink 1/2; points clamped into
    ``box`` (2, 2) [[lo, hi] per velocity, m/s]; the simplex starts at ``start``
    with edges ``scale`` (2,) [m/s]. Returns V_h1, V_h2 [m/s] and the margin [m].
    """
    lo, hi = box[:, 0], box[:, 1]

    def f(point: np.ndarray) -> float:
        with np.errstate(all='ignore'):
            return float(search.margins(point[:1], point[1:])[0])

    pts = np.clip(np.array([start, [start[0] + scale[0], start[1]],
                            [start[0], start[1] + scale[1]]], dtype=float), lo, hi)
    val = np.array([f(q) for q in pts])
    for _ in range(iterations):
        order = np.argsort(-val)
        pts, val = pts[order], val[order]
        centre = 0.5 * (pts[0] + pts[1])
        trial = np.clip(2 * centre - pts[2], lo, hi)
        fr = f(trial)
        if fr > val[0]:
            expanded = np.clip(3 * centre - 2 * pts[2], lo, hi)
            fe = f(expanded)
            pts[2], val[2] = (expanded, fe) if fe > fr else (trial, fr)
        elif fr > val[1]:
            pts[2], val[2] = trial, fr
        else:
            inner = 0.5 * (centre + pts[2])
            fk = f(inner)
            if fk > val[2]:
                pts[2], val[2] = inner, fk
            else:
                for i in (1, 2):
                    pts[i] = 0.5 * (pts[0] + pts[i])
                    val[i] = f(pts[i])
    k = int(np.argmax(val))
    return float(pts[k, 0]), float(pts[k, 1]), float(val[k])
