"""Compiled (numba) kernels of the paper engine: RK4, projection, controller, plain steps.

The same steps as the numpy reference (:class:`biped_gait.sim.simulator.HybridSimulator`,
:class:`biped_gait.sim.controller.TrackingController`), built on the equations of
motion of :mod:`biped_gait.model.dynamics_kernels` (whose public kernels this module
re-exports, so that :func:`biped_gait.model.jit.kernels` hands out one module with
every kernel of the engine). Import this module only through
:func:`biped_gait.model.jit.kernels` (numba is optional; without it the numpy
reference runs). The tests compare every kernel with the reference.

Conventions, and the packed robot vector ``model``: see
:mod:`biped_gait.model.dynamics_kernels`.
"""

from numba import njit
import numpy as np

from biped_gait.model.dynamics_kernels import (  # noqa: F401 -- re-exported kernels, see above
    _accel, _constraint_solve, _dot5, _inverse, _mass, _stance_force, _trig, _work,
    coriolis, forward, gravity, impact, inverse, JIT, K0, kkt_solve, L0, mass_matrix,
    MODEL_SIZE, stance_force)

#: Status codes of :func:`run_steps`.
DONE, HANDBACK = 0, 1

# Indices of run_steps' configuration vector.
C_MIN_LOAD, C_MU, C_PLAN_HEIGHT, C_FALL_HIP, C_TILT, C_TOLERANCE, C_GRAZE, C_STEP = range(8)
CONFIG_SIZE = 8


@njit(**JIT)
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
@njit(**JIT)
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


@njit(**JIT)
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


@njit(**JIT)
def project(model, theta, dtheta, front_dx):
    """Project (theta, theta') in place onto the front tip pinned at x = front_dx [m].

    Returns False if D is not positive definite.
    """
    d, v = _work()
    return _project(model, theta, dtheta, front_dx, d, v)


@njit(**JIT)
def _kkt_apply(model, theta, b_double, vec, tau, d, v):
    """Add the DS rule's hip/knee torques for generalised forces vec to tau."""
    x = np.empty(11)
    kkt_solve(model, theta, b_double, vec, x)
    tau[0] += x[0]
    tau[1] += x[1]
    tau[3] += x[2]
    tau[4] += x[3]


@njit(**JIT)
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


@njit(**JIT)
def controller(model, theta, dtheta, angles, q, dq, ff_q, ff_dq, ff_ddq, ff_effort,
               has_effort, kp, kd, limit, double, p_single, b_double, tau):
    """Joint torques into tau (6,) of :class:`~biped_gait.sim.controller.TrackingController`.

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
@njit(**JIT)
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
@njit(**JIT)
def hermite(times, q, v, a, e, lo, hi, has_effort, t, out):
    """Interpolated setpoint of :class:`~biped_gait.sim.setpoint_sources.SetpointTrack` at t [s].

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
