"""Compiled (numba) kernels of the paper engine: (A1)-(A3), RK4, projection, controller.

The same equations as the numpy reference (:mod:`biped_gait.dynamics`,
:class:`biped_gait.simulator.HybridSimulator`, :class:`biped_gait.controller.TrackingController`),
written as scalar loops over the five absolute angles and compiled once by numba
(``cache=True``: the machine code is kept in ``__pycache__``), so that one call
from Python costs about as much as one call of a compiled library. Import this
module only through :func:`biped_gait.fast.kernels` (numba is optional; without
it the numpy reference runs). The tests compare every kernel with the reference.

Conventions: absolute angles theta (5,) [rad] and rates [rad/s] in the
simulator's stance/swing labelling, generalised forces [N m], step frame (x
forward, y up). Robot constants come packed in one float vector (``model``, layout
below, built by :func:`biped_gait.fast.model_vector`):

========  =====  ==============================================
offset    size   contents
========  =====  ==============================================
0         25     M = K^T diag(m) K, row-major (symmetrised)
25        5      link inertias I_j [kg m^2]
30        5      g sum_i m_i K_ij [N m]
35        5      sum_i m_i K_ij [kg m]
40        5      swing-tip coefficients k_j [m]
45        1      M g [N]
46        2      l_1, l_2 [m] (hip height = l_1 cos th_1 + l_2 cos th_2)
========  =====  ==============================================

The cosines and sines of angle differences use cos(a - b) = cos a cos b +
sin a sin b (five cosines and sines per evaluation instead of twenty): the
result differs from the reference by round-off only.
"""

from numba import njit
import numpy as np

_JIT = {'cache': True, 'nogil': True, 'error_model': 'numpy'}

M0, I0, GW0, W0, K0, MG, L0 = 0, 25, 30, 35, 40, 45, 46
MODEL_SIZE = 48

#: Status codes of :func:`run_steps`.
DONE, HANDBACK = 0, 1

# Indices of run_steps' configuration vector.
C_MIN_LOAD, C_MU, C_PLAN_HEIGHT, C_FALL_HIP, C_TILT, C_TOLERANCE, C_GRAZE, C_STEP = range(8)
CONFIG_SIZE = 8


# -- building blocks (all in place, no allocation) ------------------------------------------
@njit(**_JIT)
def _trig(theta, c, s):
    for j in range(5):
        c[j] = np.cos(theta[j])
        s[j] = np.sin(theta[j])


@njit(**_JIT)
def _mass(model, c, s, d):
    """D of (A1) into d (5x5)."""
    for j in range(5):
        d[j, j] = model[M0 + 6 * j] + model[I0 + j]
        for k in range(j + 1, 5):
            v = model[M0 + 5 * j + k] * (c[j] * c[k] + s[j] * s[k])
            d[j, k] = v
            d[k, j] = v


@njit(**_JIT)
def _coriolis(model, c, s, dtheta, out):
    """H of (A1) into out (5,)."""
    for j in range(5):
        h = 0.0
        for k in range(5):
            if k != j:
                h += model[M0 + 5 * j + k] * (s[j] * c[k] - c[j] * s[k]) * dtheta[k] * dtheta[k]
        out[j] = h


@njit(**_JIT)
def _cholesky(d):
    """Lower Cholesky factor of d in place (upper part left as is); False if not PD."""
    for j in range(5):
        t = d[j, j]
        for k in range(j):
            t -= d[j, k] * d[j, k]
        if not t > 0.0:
            return False
        t = np.sqrt(t)
        d[j, j] = t
        for i in range(j + 1, 5):
            u = d[i, j]
            for k in range(j):
                u -= d[i, k] * d[j, k]
            d[i, j] = u / t
    return True


@njit(**_JIT)
def _chol_solve(lo, b):
    """Solve L L^T x = b in place (L from :func:`_cholesky`)."""
    for i in range(5):
        t = b[i]
        for k in range(i):
            t -= lo[i, k] * b[k]
        b[i] = t / lo[i, i]
    for i in range(4, -1, -1):
        t = b[i]
        for k in range(i + 1, 5):
            t -= lo[k, i] * b[k]
        b[i] = t / lo[i, i]


@njit(**_JIT)
def _dot5(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] + a[4] * b[4]


@njit(**_JIT)
def _work():
    """Scratch space of the kernels: d (5x5), and 12 vectors of 5."""
    return np.empty((5, 5)), np.empty((12, 5))


@njit(**_JIT)
def _accel(model, theta, dtheta, tgen, double, acc, lam, d, v):
    """Accelerations theta'' (into acc) and the front-tip force (into lam, DS) of (A1)/(A2).

    v: (>= 5, 5) scratch rows: 0 cos, 1 sin, 2 J row x (k c), 3 J row y (-k s),
    4 H. Returns False if D is not positive definite.
    """
    c, s, jx, jy, h = v[0], v[1], v[2], v[3], v[4]
    _trig(theta, c, s)
    _mass(model, c, s, d)
    if not _cholesky(d):
        return False
    _coriolis(model, c, s, dtheta, h)
    for j in range(5):
        acc[j] = tgen[j] - h[j] + model[GW0 + j] * s[j]
    _chol_solve(d, acc)
    if not double:
        lam[0] = 0.0
        lam[1] = 0.0
        return True
    for j in range(5):
        kj = model[K0 + j]
        jx[j] = kj * c[j]
        jy[j] = -kj * s[j]
    # y0 = D^-1 J_x^T, y1 = D^-1 J_y^T in rows 5, 6
    y0, y1 = v[5], v[6]
    for j in range(5):
        y0[j] = jx[j]
        y1[j] = jy[j]
    _chol_solve(d, y0)
    _chol_solve(d, y1)
    a00, a01 = _dot5(jx, y0), _dot5(jx, y1)
    a10, a11 = _dot5(jy, y0), _dot5(jy, y1)
    b0 = _dot5(jx, acc)
    b1 = _dot5(jy, acc)
    for j in range(5):                     # J_dot theta' = (-k s w^2, -k c w^2)
        w2 = dtheta[j] * dtheta[j]
        b0 += jy[j] * w2
        b1 -= jx[j] * w2
    det = a00 * a11 - a01 * a10
    lam[0] = -(a11 * b0 - a01 * b1) / det
    lam[1] = -(a00 * b1 - a10 * b0) / det
    for j in range(5):
        acc[j] += y0[j] * lam[0] + y1[j] * lam[1]
    return True


@njit(**_JIT)
def _rk4(model, theta, dtheta, tgen, h, double, a1, th_out, w_out, d, v):
    """One classical RK4 step; False if D lost positive definiteness on the way.

    v rows 7..11 are used for the stages (0..6 by :func:`_accel`).
    """
    lam = np.empty(2)
    x, w2, a2, w3, a3 = v[7], v[8], v[9], v[10], v[11]
    h2 = 0.5 * h
    for j in range(5):
        w2[j] = dtheta[j] + h2 * a1[j]
        x[j] = theta[j] + h2 * dtheta[j]
    if not _accel(model, x, w2, tgen, double, a2, lam, d, v):
        return False
    for j in range(5):
        w3[j] = dtheta[j] + h2 * a2[j]
        x[j] = theta[j] + h2 * w2[j]
    if not _accel(model, x, w3, tgen, double, a3, lam, d, v):
        return False
    for j in range(5):
        w_out[j] = dtheta[j] + h * a3[j]         # w4
        x[j] = theta[j] + h * w3[j]
    a4 = th_out                                   # th_out is free until the end
    if not _accel(model, x, w_out, tgen, double, a4, lam, d, v):
        return False
    h6 = h / 6.0
    for j in range(5):
        w4 = w_out[j]
        w_out[j] = dtheta[j] + h6 * (a1[j] + 2.0 * (a2[j] + a3[j]) + a4[j])
        th_out[j] = theta[j] + h6 * (dtheta[j] + 2.0 * (w2[j] + w3[j]) + w4)
    return True


# -- public kernels (outputs are passed in: returning fresh arrays to Python costs more) -----
@njit(**_JIT)
def forward(model, theta, dtheta, tgen, double, acc, lam):
    """Accelerations theta'' into acc (5,), front-tip force into lam (2,) of (A1)/(A2).

    Returns False (acc, lam undefined) if D is not positive definite.
    """
    d, v = _work()
    return _accel(model, theta, dtheta, tgen, double, acc, lam, d, v)


@njit(**_JIT)
def rk4(model, theta, dtheta, tgen, h, double, a1, have_a1, th_out, w_out):
    """One RK4 step of (A1)/(A2) with constant generalised forces into th_out, w_out.

    a1: theta'' at the start if have_a1 (else computed into it). False if D lost
    positive definiteness.
    """
    d, v = _work()
    lam = np.empty(2)
    if not have_a1 and not _accel(model, theta, dtheta, tgen, double, a1, lam, d, v):
        return False
    return _rk4(model, theta, dtheta, tgen, h, double, a1, th_out, w_out, d, v)


@njit(**_JIT)
def mass_matrix(model, theta, out):
    """D(theta) (5x5) of (A1) into out."""
    v = np.empty((2, 5))
    _trig(theta, v[0], v[1])
    _mass(model, v[0], v[1], out)


@njit(**_JIT)
def coriolis(model, theta, dtheta, out):
    """H(theta, theta') (5,) of (A1) into out."""
    v = np.empty((2, 5))
    _trig(theta, v[0], v[1])
    _coriolis(model, v[0], v[1], dtheta, out)


@njit(**_JIT)
def gravity(model, theta, out):
    """G(theta) (5,) of (A1) into out."""
    for j in range(5):
        out[j] = -model[GW0 + j] * np.sin(theta[j])


@njit(**_JIT)
def _inverse(model, theta, dtheta, ddtheta, out, d, v):
    """T_theta = D theta'' + H + G into out."""
    c, s, h = v[0], v[1], v[4]
    _trig(theta, c, s)
    _mass(model, c, s, d)
    _coriolis(model, c, s, dtheta, h)
    for j in range(5):
        t = h[j] - model[GW0 + j] * s[j]
        for k in range(5):
            t += d[j, k] * ddtheta[k]
        out[j] = t


@njit(**_JIT)
def inverse(model, theta, dtheta, ddtheta, out):
    """T_theta (5,) = D theta'' + H + G of (A1) into out."""
    d, v = _work()
    _inverse(model, theta, dtheta, ddtheta, out, d, v)


@njit(**_JIT)
def _constraint_solve(model, theta, d, v):
    """Factor D and put D^-1 J^T in rows 5, 6 of v, J in rows 2, 3; False if not PD."""
    c, s, jx, jy = v[0], v[1], v[2], v[3]
    _trig(theta, c, s)
    _mass(model, c, s, d)
    if not _cholesky(d):
        return False
    y0, y1 = v[5], v[6]
    for j in range(5):
        kj = model[K0 + j]
        jx[j] = kj * c[j]
        jy[j] = -kj * s[j]
        y0[j] = jx[j]
        y1[j] = jy[j]
    _chol_solve(d, y0)
    _chol_solve(d, y1)
    return True


@njit(**_JIT)
def impact(model, theta, dtheta, out):
    """Rates after the plastic impact of eq (A3) into out (5,); False if D is not PD.

    theta'+ = theta'- + D^-1 J^T (J D^-1 J^T)^-1 (-J theta'-).
    """
    d, v = _work()
    if not _constraint_solve(model, theta, d, v):
        return False
    jx, jy, y0, y1 = v[2], v[3], v[5], v[6]
    a00, a01, a10, a11 = _dot5(jx, y0), _dot5(jx, y1), _dot5(jy, y0), _dot5(jy, y1)
    r0, r1 = -_dot5(jx, dtheta), -_dot5(jy, dtheta)
    det = a00 * a11 - a01 * a10
    p0 = (a11 * r0 - a01 * r1) / det
    p1 = (a00 * r1 - a10 * r0) / det
    for j in range(5):
        out[j] = dtheta[j] + y0[j] * p0 + y1[j] * p1
    return True


@njit(**_JIT)
def _project(model, theta, dtheta, front_dx, d, v):
    """The simulator's double-support projection (positions, then rates), in place."""
    for _ in range(2):
        if not _constraint_solve(model, theta, d, v):
            return False
        c, s, jx, jy, y0, y1 = v[0], v[1], v[2], v[3], v[5], v[6]
        rel0, rel1 = 0.0, 0.0
        for j in range(5):
            rel0 += model[K0 + j] * s[j]
            rel1 += model[K0 + j] * c[j]
        e0, e1 = front_dx - rel0, -rel1
        a00, a01, a10, a11 = _dot5(jx, y0), _dot5(jx, y1), _dot5(jy, y0), _dot5(jy, y1)
        r0, r1 = -_dot5(jx, dtheta), -_dot5(jy, dtheta)
        det = a00 * a11 - a01 * a10
        g00 = (a11 * e0 - a01 * e1) / det
        g10 = (a00 * e1 - a10 * e0) / det
        g01 = (a11 * r0 - a01 * r1) / det
        g11 = (a00 * r1 - a10 * r0) / det
        for j in range(5):
            theta[j] += y0[j] * g00 + y1[j] * g10
            dtheta[j] += y0[j] * g01 + y1[j] * g11
        if max(abs(e0), abs(e1)) < 1e-12:
            break
    return True


@njit(**_JIT)
def project(model, theta, dtheta, front_dx):
    """Project (theta, theta') in place onto the front tip pinned at x = front_dx [m].

    Returns False if D is not positive definite.
    """
    d, v = _work()
    return _project(model, theta, dtheta, front_dx, d, v)


@njit(**_JIT)
def stance_force(model, theta, dtheta, ddtheta, front, out):
    """Ground force on the stance tip (2,) [N] minus the front-tip force ``front``, into out."""
    _stance_force(model, theta, dtheta, ddtheta, front, out)


@njit(**_JIT)
def _stance_force(model, theta, dtheta, ddtheta, front, out):
    fx, fy = 0.0, model[MG]
    for j in range(5):
        c, s = np.cos(theta[j]), np.sin(theta[j])
        w2 = dtheta[j] * dtheta[j]
        fx += model[W0 + j] * (c * ddtheta[j] - s * w2)
        fy -= model[W0 + j] * (s * ddtheta[j] + c * w2)
    out[0] = fx - front[0]
    out[1] = fy - front[1]


# -- controller -----------------------------------------------------------------------------
@njit(**_JIT)
def kkt_solve(model, theta, b_double, vec, x):
    """Minimum-norm hip/knee torques and front-tip force of the DS rule, into x (11,).

    Solves the KKT system of ``B tau + J^T mu = vec`` (ankle torques zero, min
    |tau| over hips and knees) of :mod:`biped_gait.inverse_dynamics`: x[:4] are the
    torques of joints (0, 1, 3, 4), x[4:6] the front-tip force mu [N].
    """
    n = 11
    kkt = np.zeros((n, n + 1))
    cols = (0, 1, 3, 4)
    for i in range(4):
        kkt[i, i] = 1.0
    for r in range(5):
        for ci in range(4):
            a = b_double[r, cols[ci]]
            kkt[6 + r, ci] = a
            kkt[ci, 6 + r] = a
        kr = model[K0 + r]
        jx, jy = kr * np.cos(theta[r]), -kr * np.sin(theta[r])
        kkt[6 + r, 4] = jx
        kkt[6 + r, 5] = jy
        kkt[4, 6 + r] = jx
        kkt[5, 6 + r] = jy
        kkt[6 + r, n] = vec[r]
    for col in range(n):                      # Gaussian elimination, partial pivoting
        p = col
        big = abs(kkt[col, col])
        for r in range(col + 1, n):
            if abs(kkt[r, col]) > big:
                big = abs(kkt[r, col])
                p = r
        if p != col:
            for k in range(col, n + 1):
                kkt[col, k], kkt[p, k] = kkt[p, k], kkt[col, k]
        piv = kkt[col, col]
        for r in range(col + 1, n):
            f = kkt[r, col] / piv
            if f != 0.0:
                for k in range(col, n + 1):
                    kkt[r, k] -= f * kkt[col, k]
    for r in range(n - 1, -1, -1):
        t = kkt[r, n]
        for k in range(r + 1, n):
            t -= kkt[r, k] * x[k]
        x[r] = t / kkt[r, r]


@njit(**_JIT)
def _kkt_apply(model, theta, b_double, vec, tau, d, v):
    """Add the DS rule's hip/knee torques for generalised forces vec to tau."""
    x = np.empty(11)
    kkt_solve(model, theta, b_double, vec, x)
    tau[0] += x[0]
    tau[1] += x[1]
    tau[3] += x[2]
    tau[4] += x[3]


@njit(**_JIT)
def _force_map_apply(model, theta, double, p_single, b_double, vec, tau, d, v):
    """Add P(theta) vec to tau (the controller's generalised-force -> joint-torque map)."""
    if double:
        _kkt_apply(model, theta, b_double, vec, tau, d, v)
    else:
        for i in range(6):
            t = 0.0
            for j in range(5):
                t += p_single[i, j] * vec[j]
            tau[i] += t


@njit(**_JIT)
def controller(model, theta, dtheta, angles, q, dq, ff_q, ff_dq, ff_ddq, ff_effort,
               has_effort, kp, kd, limit, double, p_single, b_double, tau):
    """Joint torques into tau (6,) of :class:`~biped_gait.controller.TrackingController`.

    angles: theta = angles @ q (5x6) for the stance leg; q, dq: setpoint of the PD;
    ff_*: the feedforward setpoint, with its effort if has_effort; p_single (6x5),
    b_double (5x6): the single-support force map and the DS actuation matrix.
    """
    d, v = _work()
    t5 = np.empty(5)
    for i in range(6):
        tau[i] = 0.0
    if has_effort:
        for i in range(6):
            tau[i] = ff_effort[i]
    else:
        th, dth, ddth = v[7], v[8], v[9]
        for j in range(5):
            a, b, c = 0.0, 0.0, 0.0
            for i in range(6):
                a += angles[j, i] * ff_q[i]
                b += angles[j, i] * ff_dq[i]
                c += angles[j, i] * ff_ddq[i]
            th[j], dth[j], ddth[j] = a, b, c
        _inverse(model, th, dth, ddth, t5, d, v)
        _force_map_apply(model, th.copy(), double, p_single, b_double, t5, tau, d, v)
    active = False
    for j in range(5):
        if kp[j] != 0.0 or kd[j] != 0.0:
            active = True
    if active:
        e = v[10]
        for j in range(5):
            a, b = 0.0, 0.0
            for i in range(6):
                a += angles[j, i] * q[i]
                b += angles[j, i] * dq[i]
            e[j] = kp[j] * (a - theta[j]) + kd[j] * (b - dtheta[j])
        _trig(theta, v[0], v[1])
        _mass(model, v[0], v[1], d)
        for j in range(5):
            t = 0.0
            for k in range(5):
                t += d[j, k] * e[k]
            t5[j] = t
        _force_map_apply(model, theta, double, p_single, b_double, t5, tau, d, v)
    for i in range(6):
        if tau[i] > limit[i]:
            tau[i] = limit[i]
        elif tau[i] < -limit[i]:
            tau[i] = -limit[i]


# -- the simulator's plain steps ------------------------------------------------------------
@njit(**_JIT)
def run_steps(model, config, theta, dtheta, tgen, double, time, end, qs, planned, angles,
              slipping, front_dx, forces):
    """Integrator steps of :meth:`HybridSimulator.advance` up to ``end`` while nothing happens.

    Follows ``HybridSimulator._substep`` and returns at the start of the first step
    where the reference would do anything but integrate: an event or a change of
    the slip flags, a fall, a touchdown crossing or a tolerance-rule candidate (the
    state is then that step's start state, not advanced) or a non-finite state.

    Args:
        model, config: the packed robot and settings (module docstring, ``C_*``).
        theta, dtheta: state (5,), advanced in place.
        tgen: generalised forces (5,) held.
        double: double support.
        time, end: current and end time [s].
        qs, planned: double support only: the setpoint positions (n, 6) and
            ``planned`` flags (n,) at the start of each of the n steps to ``end``.
        angles: theta = angles @ q for the stance leg (5x6).
        slipping: (stance, swing) slip flags (0/1).
        front_dx: double support: front-tip x relative to the stance tip [m].
        forces: (4,) out: the last checked (rear, front) ground forces [N].

    Returns:
        (status DONE or HANDBACK, time [s], RK4 steps taken).
    """
    d, v = _work()
    acc = np.empty(5)
    lam = np.zeros(2)
    th1 = np.empty(5)
    w1 = np.empty(5)
    rear = np.empty(2)
    step = config[C_STEP]
    min_load, mu = config[C_MIN_LOAD], config[C_MU]
    taken = 0
    k = 0
    while end - time > 1e-12:
        h = min(step, end - time)
        if end - time - h < 1e-9:
            h = end - time
        if not _accel(model, theta, dtheta, tgen, double, acc, lam, d, v):
            return HANDBACK, time, taken
        total = 0.0
        for j in range(5):
            total += acc[j] + dtheta[j]
        if not np.isfinite(total):
            return HANDBACK, time, taken
        _stance_force(model, theta, dtheta, acc, lam, rear)
        forces[0], forces[1] = rear[0], rear[1]
        forces[2], forces[3] = lam[0], lam[1]
        if rear[1] < min_load:
            if slipping[0]:
                return HANDBACK, time, taken
        elif (abs(rear[0]) / rear[1] > mu) != (slipping[0] != 0):
            return HANDBACK, time, taken
        if not double:
            if slipping[1] or rear[1] <= 0.0:
                return HANDBACK, time, taken
        else:
            if lam[1] < min_load:
                if slipping[1]:
                    return HANDBACK, time, taken
            elif (abs(lam[0]) / lam[1] > mu) != (slipping[1] != 0):
                return HANDBACK, time, taken
            if lam[1] <= 0.0 or rear[1] <= 0.0 or k >= len(planned):
                return HANDBACK, time, taken
            if planned[k]:
                height = 0.0
                for j in range(5):
                    a = 0.0
                    for i in range(6):
                        a += angles[j, i] * qs[k, i]
                    height += model[K0 + j] * np.cos(a)
                if -height > config[C_PLAN_HEIGHT]:
                    return HANDBACK, time, taken
        hip_y = model[L0] * np.cos(theta[0]) + model[L0 + 1] * np.cos(theta[1])
        if hip_y < config[C_FALL_HIP] or abs(theta[2]) > config[C_TILT]:
            return HANDBACK, time, taken
        if not _rk4(model, theta, dtheta, tgen, h, double, acc, th1, w1, d, v):
            return HANDBACK, time, taken
        if double:
            for j in range(5):
                theta[j] = th1[j]
                dtheta[j] = w1[j]
            time = time + h
            taken += 1
            if not _project(model, theta, dtheta, front_dx, d, v):
                return HANDBACK, time, taken
        else:
            y0, y1, vy = 0.0, 0.0, 0.0
            for j in range(5):
                y0 += model[K0 + j] * np.cos(theta[j])
                y1 += model[K0 + j] * np.cos(th1[j])
                vy += model[K0 + j] * np.sin(th1[j]) * w1[j]
            graze = config[C_GRAZE]
            if y1 < -graze or (y1 < 0.0 and y0 > graze):
                return HANDBACK, time, taken
            if y1 <= config[C_TOLERANCE] and vy >= 0.0:
                return HANDBACK, time, taken
            for j in range(5):
                theta[j] = th1[j]
                dtheta[j] = w1[j]
            time = time + h
            taken += 1
        k += 1
    return DONE, time, taken


# -- setpoint interpolation -----------------------------------------------------------------
@njit(**_JIT)
def hermite(times, q, v, a, e, lo, hi, has_effort, t, out):
    """Interpolated setpoint of :class:`~biped_gait.controller.SetpointTrack` at t [s].

    Fills out (4, 6) with position, velocity, acceleration and effort rows when t
    lies between two points of times[lo:hi] and returns 0; returns -1 before the
    first point and 1 from the last one on (out untouched: the caller handles those).
    """
    first, last = lo, hi                    # first index in [lo, hi) with times > t
    while first < last:
        mid = (first + last) // 2
        if times[mid] > t:
            last = mid
        else:
            first = mid + 1
    i = first - 1
    if i < lo:
        return -1
    if i >= hi - 1:
        return 1
    t0 = times[i]
    h = times[i + 1] - t0
    s = (t - t0) / h
    s2 = s * s
    s3 = s2 * s
    c0, c1 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s
    c2, c3 = 3 * s2 - 2 * s3, s3 - s2
    d0, d1, d2 = 6 * s2 - 6 * s, 3 * s2 - 4 * s + 1, 3 * s2 - 2 * s
    for j in range(6):
        q0, q1 = q[i, j], q[i + 1, j]
        v0, v1 = v[i, j] * h, v[i + 1, j] * h
        out[0, j] = c0 * q0 + c1 * v0 + c2 * q1 + c3 * v1
        out[1, j] = (d0 * (q0 - q1) + d1 * v0 + d2 * v1) / h
        out[2, j] = a[i, j] + s * (a[i + 1, j] - a[i, j])
        if has_effort:
            out[3, j] = e[i, j] + s * (e[i + 1, j] - e[i, j])
    return 0
