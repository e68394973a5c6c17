"""Compiled (numba) kernels of the synthesis: one step's IK + ID + ZMP, the V_h search.

The same equations as the numpy reference (:func:`biped_gait.gait.gait.evaluate_step`,
:class:`biped_gait.gait.hip_velocity.DoubleSupportZmp` and
:meth:`biped_gait.gait.hip_velocity.MarginSearch.margins`), evaluated sample by sample
in one pass instead of as a chain of array operations. Import through
:func:`biped_gait.model.jit.synthesis_kernels` (numba is optional). Step frame (x
forward, y up) [m], times [s], absolute angles [rad]. ``model`` is the packed robot
of :mod:`biped_gait.model.dynamics_kernels`; ``kcom`` the CoM coefficients K (5x5) of
:meth:`~biped_gait.model.robot.RobotModel.com_coefficients`.
"""

from numba import njit
import numpy as np

from biped_gait.model.dynamics_kernels import _inverse, _work, JIT, kkt_solve


@njit(**JIT)
def _poly(c, t, derivative):
    """Value of the derivative-th derivative of sum_k c_k t^k (ascending coefficients)."""
    n = len(c)
    out = 0.0
    for k in range(n - 1, derivative - 1, -1):
        f = 1.0
        for j in range(derivative):
            f *= k - j
        out = out * t + f * c[k]
    return out


@njit(**JIT)
def _leg(ax, ay, l1, l2, reach, min_reach):
    """Shank and thigh angles for the hip at (ax, ay) from the tip (eq 24, knee forward).

    Returns (shank, thigh, r) with r the hip-to-tip distance (the caller checks it).
    """
    r2 = ax * ax + ay * ay
    r = np.sqrt(r2)
    c = (r2 + l1 * l1 - l2 * l2) / (2 * l1)
    q = c / r
    q = min(max(q, -1.0), 1.0)
    shank = np.arctan2(ax, ay) + np.arccos(q)
    thigh = np.arctan2(ax - l1 * np.sin(shank), ay - l1 * np.cos(shank))
    return shank, thigh, r


@njit(**JIT)
def _rates(ths, tht, vx, vy, ax, ay, l1, l2):
    """Angular rates and accelerations of (shank, thigh) (as kinematics.leg_rates)."""
    cs, ss, ct, st = np.cos(ths), np.sin(ths), np.cos(tht), np.sin(tht)
    inv_det = 1.0 / (l1 * l2 * (ss * ct - cs * st))
    w0 = (-l2 * st * vx - l2 * ct * vy) * inv_det
    w1 = (l1 * ss * vx + l1 * cs * vy) * inv_det
    bx = ax + l1 * ss * w0 * w0 + l2 * st * w1 * w1
    by = ay + l1 * cs * w0 * w0 + l2 * ct * w1 * w1
    dw0 = (-l2 * st * bx - l2 * ct * by) * inv_det
    return w0, w1, dw0, (l1 * ss * bx + l1 * cs * by) * inv_det


@njit(**JIT)
def step(t, ts, a, b, c, dco, height, half, l1, l2, kcom, mass, inertia, gravity, model,
         ss_inverse, b_double, phase, theta, dtheta, ddtheta, hip, tip, tau, rear, front, zmp,
         com):
    """Kinematics and dynamics of one step at times t (evaluate_step, left stance).

    Args:
        t: step times (N,) [s]; ts: T_S [s].
        a, b: swing polynomials; c, dco: hip polynomials (single, double support).
        height: H_h [m]; half: S_L/2 [m]; l1, l2: shank, thigh [m].
        kcom, mass, inertia, gravity: the robot; model: the packed robot.
        ss_inverse: (6x5) joint torques of T_theta in single support; b_double (5x6).
        phase ... com: outputs, shapes as evaluate_step's.

    Returns:
        (index, distance) of the first sample whose hip-to-tip distance leaves the
        leg reach ((-1, 0) if none), so that the caller can raise the reference error.
    """
    reach, min_reach = l1 + l2, abs(l1 - l2)
    d, v = _work()
    dd = np.empty(5)
    t5 = np.empty(5)
    x = np.empty(11)
    sn = np.empty(5)
    cs = np.empty(5)
    pos = np.empty((5, 2))
    acc = np.empty((5, 2))
    total_mass = 0.0
    for i in range(5):
        total_mass += mass[i]
    for n in range(len(t)):
        single = t[n] < ts
        tau_t = t[n] if single else t[n] - ts
        hc = c if single else dco
        hx, hv, ha = _poly(hc, tau_t, 0), _poly(hc, tau_t, 1), _poly(hc, tau_t, 2)
        if single:
            px, vx, axx = _poly(a, tau_t, 0), _poly(a, tau_t, 1), _poly(a, tau_t, 2)
            py, vy, ayy = _poly(b, tau_t, 0), _poly(b, tau_t, 1), _poly(b, tau_t, 2)
        else:
            px, vx, axx, py, vy, ayy = half, 0.0, 0.0, 0.0, 0.0, 0.0
        phase[n] = 0 if single else 1
        hip[n, 0], hip[n, 1] = hx, height
        tip[n, 0], tip[n, 1] = px, py
        th1, th2, r = _leg(hx, height, l1, l2, reach, min_reach)
        if r > reach or r < min_reach:
            return n, r
        th5, th4, r = _leg(hx - px, height - py, l1, l2, reach, min_reach)
        if r > reach or r < min_reach:
            return n, r
        w1, w2, a1, a2 = _rates(th1, th2, hv, 0.0, ha, 0.0, l1, l2)
        w5, w4, a5, a4 = _rates(th5, th4, hv - vx, -vy, ha - axx, -ayy, l1, l2)
        th = theta[n]
        w = dtheta[n]
        th[0], th[1], th[2], th[3], th[4] = th1, th2, 0.0, th4, th5
        w[0], w[1], w[2], w[3], w[4] = w1, w2, 0.0, w4, w5
        dd[0], dd[1], dd[2], dd[3], dd[4] = a1, a2, 0.0, a4, a5
        for j in range(5):
            ddtheta[n, j] = dd[j]
        for j in range(5):
            sn[j] = np.sin(th[j])
            cs[j] = np.cos(th[j])
        for i in range(5):                    # link CoM positions and accelerations
            p0, p1, c0, c1 = 0.0, 0.0, 0.0, 0.0
            for j in range(5):
                k = kcom[i, j]
                if k != 0.0:
                    sj, cj = sn[j], cs[j]
                    p0 += k * sj
                    p1 += k * cj
                    c0 += k * (cj * dd[j] - sj * w[j] * w[j])
                    c1 += k * (-sj * dd[j] - cj * w[j] * w[j])
            pos[i, 0], pos[i, 1], acc[i, 0], acc[i, 1] = p0, p1, c0, c1
        fx, fy, num, den, cx, cy = 0.0, total_mass * gravity, 0.0, 0.0, 0.0, 0.0
        for i in range(5):
            fx += mass[i] * acc[i, 0]
            fy += mass[i] * acc[i, 1]
            vert = acc[i, 1] + gravity
            num += mass[i] * (pos[i, 0] * vert - pos[i, 1] * acc[i, 0]) - inertia[i] * dd[i]
            den += mass[i] * vert
            cx += mass[i] * pos[i, 0]
            cy += mass[i] * pos[i, 1]
        zmp[n] = num / den
        com[n, 0], com[n, 1] = cx / total_mass, cy / total_mass
        _inverse(model, th, w, dd, t5, d, v)
        if single:
            for i in range(6):
                s = 0.0
                for j in range(5):
                    s += ss_inverse[i, j] * t5[j]
                tau[n, i] = s
            front[n, 0], front[n, 1] = 0.0, 0.0
        else:
            kkt_solve(model, th, b_double, t5, x)
            tau[n, 0], tau[n, 1], tau[n, 2] = x[0], x[1], 0.0
            tau[n, 3], tau[n, 4], tau[n, 5] = x[2], x[3], 0.0
            front[n, 0], front[n, 1] = x[4], x[5]
        rear[n, 0], rear[n, 1] = fx - front[n, 0], fy - front[n, 1]
    return -1, 0.0


@njit(**JIT)
def zmp_table(xs, height, half, l1, l2, kcom, mass, inertia, gravity, out):
    """The six functions N0..N2, D0..D2 of DoubleSupportZmp at hip positions xs, into out (6, P).

    Both tips fixed (0 and S_L/2), hip at height H_h, torso upright: theta' = u x',
    theta'' = u x'' + beta x'^2 (u, beta from the legs' rates for x' = 1, x'' = 0).
    """
    total_mass = 0.0
    for i in range(5):
        total_mass += mass[i]
    th = np.empty(5)
    u = np.empty(5)
    beta = np.empty(5)
    for n in range(len(xs)):
        x = xs[n]
        th1, th2, _ = _leg(x, height, l1, l2, 0.0, 0.0)
        th5, th4, _ = _leg(x - half, height, l1, l2, 0.0, 0.0)
        u1, u2, b1, b2 = _rates(th1, th2, 1.0, 0.0, 0.0, 0.0, l1, l2)
        u5, u4, b5, b4 = _rates(th5, th4, 1.0, 0.0, 0.0, 0.0, l1, l2)
        th[0], th[1], th[2], th[3], th[4] = th1, th2, 0.0, th4, th5
        u[0], u[1], u[2], u[3], u[4] = u1, u2, 0.0, u4, u5
        beta[0], beta[1], beta[2], beta[3], beta[4] = b1, b2, 0.0, b4, b5
        n0, n1, n2, d1, d2 = 0.0, 0.0, 0.0, 0.0, 0.0
        for i in range(5):
            p0, p1, q0, q1, r0, r1 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
            for j in range(5):
                k = kcom[i, j]
                if k != 0.0:
                    sj, cj = np.sin(th[j]), np.cos(th[j])
                    p0 += k * sj
                    p1 += k * cj
                    q0 += k * (cj * beta[j] - sj * u[j] * u[j])     # acceleration per x'^2
                    q1 += k * (-sj * beta[j] - cj * u[j] * u[j])
                    r0 += k * cj * u[j]                             # per x''
                    r1 += -k * sj * u[j]
            m = mass[i]
            n0 += gravity * m * p0
            n1 += m * (p0 * r1 - p1 * r0)
            n2 += m * (p0 * q1 - p1 * q0)
            d1 += m * r1
            d2 += m * q1
        for i in range(5):
            n1 -= u[i] * inertia[i]
            n2 -= beta[i] * inertia[i]
        out[0, n], out[1, n], out[2, n] = n0, n1, n2
        out[3, n], out[4, n], out[5, n] = gravity * total_mass, d1, d2


@njit(**JIT)
def _hermite(x0, v0, x1, v1, duration, out):
    t = duration
    dx = x1 - x0
    out[0] = x0
    out[1] = v0
    out[2] = (3 * dx - (2 * v0 + v1) * t) / t ** 2
    out[3] = (-2 * dx + (v0 + v1) * t) / t ** 3


@njit(**JIT)
def _margin(v1, v2, s_single, s_double, half, t_single, t_double, height, reach2, min2,
            t_ds, t_ss, tip_ss, x0, step, x_last, tables, coef, xs, vs, acs):
    """Margin of one candidate (see :func:`margins`): (margin, reachable, DS x min, max)."""
    n_ds = len(t_ds)
    h2 = height * height
    ok = True
    _hermite(s_double, v2, half - s_single, v1, t_double, coef)
    lo, hi = np.inf, -np.inf
    c0, c1, c2, c3 = coef[0], coef[1], coef[2], coef[3]
    for k in range(n_ds):
        t = t_ds[k]
        x = c0 + t * (c1 + t * (c2 + t * c3))
        xs[k] = x
        vs[k] = c1 + t * (2.0 * c2 + 3.0 * c3 * t)
        acs[k] = 2.0 * c2 + 6.0 * c3 * t
        lo = min(lo, x)
        hi = max(hi, x)
        r2 = x * x + h2
        f2 = (x - half) * (x - half) + h2
        if not (r2 < reach2 and r2 >= min2 and f2 < reach2 and f2 >= min2):
            ok = False
    if ok:
        _hermite(-s_single, v1, s_double, v2, t_single, coef)
        c0, c1, c2, c3 = coef[0], coef[1], coef[2], coef[3]
        for k in range(len(t_ss)):
            t = t_ss[k]
            x = c0 + t * (c1 + t * (c2 + t * c3))
            r2 = x * x + h2
            dx, dy = x - tip_ss[k, 0], height - tip_ss[k, 1]
            f2 = dx * dx + dy * dy
            if not (r2 < reach2 and r2 >= min2 and f2 < reach2 and f2 >= min2):
                ok = False
                break
    points = tables.shape[1]
    if not ok:
        return -np.inf, False, lo, hi
    if points == 0:
        return 0.0, True, lo, hi
    if lo < x0 or hi > x_last:
        return -np.inf, True, lo, hi
    best = np.inf
    for k in range(n_ds):
        p = (xs[k] - x0) / step
        p = min(max(p, 0.0), points - 1.000001)
        i = int(p)
        w = p - i
        v2k = vs[k] * vs[k]
        a = acs[k]
        f0 = tables[0, i] * (1.0 - w) + tables[0, i + 1] * w
        f1 = tables[1, i] * (1.0 - w) + tables[1, i + 1] * w
        f2 = tables[2, i] * (1.0 - w) + tables[2, i + 1] * w
        g0 = tables[3, i] * (1.0 - w) + tables[3, i + 1] * w
        g1 = tables[4, i] * (1.0 - w) + tables[4, i + 1] * w
        g2 = tables[5, i] * (1.0 - w) + tables[5, i + 1] * w
        z = (f0 + f1 * a + f2 * v2k) / (g0 + g1 * a + g2 * v2k)
        if not np.isfinite(z):
            return -np.inf, True, lo, hi
        best = min(best, min(z, half - z))
    return best, True, lo, hi


@njit(**JIT)
def margins(v1s, v2s, s_single, s_double, half, t_single, t_double, height, reach2, min2,
            t_ds, t_ss, tip_ss, x0, step, x_last, tables, out, x_range):
    """Double-support margin [m] of each (V_h1, V_h2) candidate into out (MarginSearch.margins).

    -inf where a posture leaves the leg reach or the hip leaves the ZMP table
    [x0, x_last] (with step between its points); with ``tables`` empty (no table
    yet), out is only -inf / 0 for unreachable / reachable candidates. x_range (3,)
    out: (any reachable, min, max) of the reachable candidates' DS hip positions.
    The problem: S_s0, S_D0, S_L/2 [m], T_S, T_D [s], H_h [m], the squared leg
    reach limits [m^2], the sample times of double and single support [s], the
    swing tip (n, 2) at the latter [m].
    """
    coef = np.empty(4)
    n_ds = len(t_ds)
    xs, vs, acs = np.empty(n_ds), np.empty(n_ds), np.empty(n_ds)
    lo_all, hi_all, any_ok = np.inf, -np.inf, 0.0
    for n in range(len(v1s)):
        m, ok, lo, hi = _margin(v1s[n], v2s[n], s_single, s_double, half, t_single, t_double,
                                height, reach2, min2, t_ds, t_ss, tip_ss, x0, step, x_last,
                                tables, coef, xs, vs, acs)
        out[n] = m
        if ok:
            any_ok = 1.0
            lo_all = min(lo_all, lo)
            hi_all = max(hi_all, hi)
    x_range[0], x_range[1], x_range[2] = any_ok, lo_all, hi_all


@njit(**JIT)
def refine(start, scale, lower, upper, iterations, s_single, s_double, half, t_single,
           t_double, height, reach2, min2, t_ds, t_ss, tip_ss, x0, step, x_last, tables):
    """Nelder-Mead maximisation of the margin from ``start`` (2,) in the box [lower, upper].

    The simplex starts with edges ``scale`` (2,) [m/s]; points are clamped into the
    box (so that the simplex can slide along its edges). Returns (V_h1, V_h2,
    margin) of the best point met. The algorithm of
    :func:`biped_gait.gait.hip_velocity.nelder_mead`.
    """
    coef = np.empty(4)
    n_ds = len(t_ds)
    xs, vs, acs = np.empty(n_ds), np.empty(n_ds), np.empty(n_ds)
    pts = np.empty((3, 2))
    val = np.empty(3)
    pts[0] = start
    pts[1, 0], pts[1, 1] = start[0] + scale[0], start[1]
    pts[2, 0], pts[2, 1] = start[0], start[1] + scale[1]
    trial = np.empty(2)

    def cx_(v, i):
        return min(max(v, lower[i]), upper[i])

    def f(v1, v2):
        return _margin(v1, v2, s_single, s_double, half, t_single, t_double, height, reach2,
                       min2, t_ds, t_ss, tip_ss, x0, step, x_last, tables, coef, xs, vs,
                       acs)[0]

    for i in range(3):
        pts[i, 0], pts[i, 1] = cx_(pts[i, 0], 0), cx_(pts[i, 1], 1)
        val[i] = f(pts[i, 0], pts[i, 1])
    for _ in range(iterations):
        for i in (1, 2):                     # best first (insertion sort of 3)
            j = i
            while j > 0 and val[j] > val[j - 1]:
                val[j], val[j - 1] = val[j - 1], val[j]
                for c in range(2):
                    pts[j, c], pts[j - 1, c] = pts[j - 1, c], pts[j, c]
                j -= 1
        cx, cy = 0.5 * (pts[0, 0] + pts[1, 0]), 0.5 * (pts[0, 1] + pts[1, 1])
        trial[0], trial[1] = cx_(2 * cx - pts[2, 0], 0), cx_(2 * cy - pts[2, 1], 1)
        fr = f(trial[0], trial[1])
        if fr > val[0]:
            ex, ey = cx_(3 * cx - 2 * pts[2, 0], 0), cx_(3 * cy - 2 * pts[2, 1], 1)
            fe = f(ex, ey)
            if fe > fr:
                pts[2, 0], pts[2, 1], val[2] = ex, ey, fe
            else:
                pts[2, 0], pts[2, 1], val[2] = trial[0], trial[1], fr
        elif fr > val[1]:
            pts[2, 0], pts[2, 1], val[2] = trial[0], trial[1], fr
        else:
            kx, ky = 0.5 * (cx + pts[2, 0]), 0.5 * (cy + pts[2, 1])
            fk = f(kx, ky)
            if fk > val[2]:
                pts[2, 0], pts[2, 1], val[2] = kx, ky, fk
            else:                            # shrink towards the best
                for i in (1, 2):
                    pts[i, 0] = 0.5 * (pts[0, 0] + pts[i, 0])
                    pts[i, 1] = 0.5 * (pts[0, 1] + pts[i, 1])
                    val[i] = f(pts[i, 0], pts[i, 1])
    k = int(np.argmax(val))
    return pts[k, 0], pts[k, 1], val[k]
