"""Compiled (numba) kernels of the equations of motion: (A1)-(A3) and the DS torque rule.

The same equations as the numpy reference (:mod:`biped_gait.model.dynamics`,
:mod:`biped_gait.model.inverse_dynamics`), written as scalar loops over the five
absolute angles and compiled once by numba (``cache=True``: the machine code is
kept in ``__pycache__``), so that one call from Python costs about as much as one
call of a compiled library. The engine's kernels (:mod:`biped_gait.sim.sim_kernels`)
and the synthesis' (:mod:`biped_gait.gait.synthesis_kernels`) are built on these; Python
code reaches them only through :func:`biped_gait.model.jit.kernels` (numba is optional;
without it the numpy reference runs). The names with a leading underscore are the
building blocks of those kernel modules (they take their scratch space as
arguments), not an interface for Python callers. The tests compare every kernel
with the reference.

Conventions: absolute angles theta (5,) [rad] and rates [rad/s] in the
simulator's stance/swing labelling, generalised forces [N m], step frame (x
forward, y up). Robot constants come packed in one float vector (``model``, layout
below, built by :func:`biped_gait.model.jit.model_vector`):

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

#: numba options of every kernel of biped_gait (machine code cached on disk).
JIT = {'cache': True, 'nogil': True, 'error_model': 'numpy'}

M0, I0, GW0, W0, K0, MG, L0 = 0, 25, 30, 35, 40, 45, 46
MODEL_SIZE = 48


# -- building blocks (all in place, no allocation) ------------------------------------------
@njit(**JIT)
def _trig(theta, c, s):
    for j in range(5):
        c[j] = np.cos(theta[j])
        s[j] = np.sin(theta[j])


@njit(**JIT)
def _mass(model, c, s, d):
    """D of (A1) into d (5x5)."""
    for j in range(5):
        d[j, j] = model[M0 + 6 * j] + model[I0 + j]
        for k in range(j + 1, 5):
            v = model[M0 + 5 * j + k] * (c[j] * c[k] + s[j] * s[k])
            d[j, k] = v
            d[k, j] = v


@njit(**JIT)
def _coriolis(model, c, s, dtheta, out):
    """H of (A1) into out (5,)."""
    for j in range(5):
        h = 0.0
        for k in range(5):
            if k != j:
                h += model[M0 + 5 * j + k] * (s[j] * c[k] - c[j] * s[k]) * dtheta[k] * dtheta[k]
        out[j] = h


@njit(**JIT)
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


@njit(**JIT)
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


@njit(**JIT)
def _dot5(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] + a[4] * b[4]


@njit(**JIT)
def _work():
    """Scratch space of the kernels: d (5x5), and 12 vectors of 5."""
    return np.empty((5, 5)), np.empty((12, 5))


@njit(**JIT)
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


@njit(**JIT)
def forward(model, theta, dtheta, tgen, double, acc, lam):
    """Accelerations theta'' into acc (5,), front-tip force into lam (2,) of (A1)/(A2).

    Returns False (acc, lam undefined) if D is not positive definite.
    """
    d, v = _work()
    return _accel(model, theta, dtheta, tgen, double, acc, lam, d, v)


@njit(**JIT)
def mass_matrix(model, theta, out):
    """D(theta) (5x5) of (A1) into out."""
    v = np.empty((2, 5))
    _trig(theta, v[0], v[1])
    _mass(model, v[0], v[1], out)


@njit(**JIT)
def coriolis(model, theta, dtheta, out):
    """H(theta, theta') (5,) of (A1) into out."""
    v = np.empty((2, 5))
    _trig(theta, v[0], v[1])
    _coriolis(model, v[0], v[1], dtheta, out)


@njit(**JIT)
def gravity(model, theta, out):
    """G(theta) (5,) of (A1) into out."""
    for j in range(5):
        out[j] = -model[GW0 + j] * np.sin(theta[j])


@njit(**JIT)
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


@njit(**JIT)
def inverse(model, theta, dtheta, ddtheta, out):
    """T_theta (5,) = D theta'' + H + G of (A1) into out."""
    d, v = _work()
    _inverse(model, theta, dtheta, ddtheta, out, d, v)


@njit(**JIT)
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


@njit(**JIT)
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


@njit(**JIT)
def stance_force(model, theta, dtheta, ddtheta, front, out):
    """Ground force on the stance tip (2,) [N] minus the front-tip force ``front``, into out."""
    _stance_force(model, theta, dtheta, ddtheta, front, out)


@njit(**JIT)
def _stance_force(model, theta, dtheta, ddtheta, front, out):
    fx, fy = 0.0, model[MG]
    for j in range(5):
        c, s = np.cos(theta[j]), np.sin(theta[j])
        w2 = dtheta[j] * dtheta[j]
        fx += model[W0 + j] * (c * ddtheta[j] - s * w2)
        fy -= model[W0 + j] * (s * ddtheta[j] + c * w2)
    out[0] = fx - front[0]
    out[1] = fy - front[1]


@njit(**JIT)
def kkt_solve(model, theta, b_double, vec, x):
    """Minimum-norm hip/knee torques and front-tip force of the DS rule, into x (11,).

    Solves the KKT system of ``B tau + J^T mu = vec`` (ankle torques zero, min
    |tau| over hips and knees) of :mod:`biped_gait.model.inverse_dynamics`: x[:4] are the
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
