"""Inverse and forward kinematics of the five-link biped, eq (24) of the paper.

Angles are absolute (from the vertical, positive leaning forward, see
:mod:`biped_gait.model.robot`); positions in the step frame (origin at the stance
tip, x forward, y up) [m].

Eq (24) writes the stance leg as A sin(theta_1) + B cos(theta_1) = C with
A, B the hip relative to the tip and C = (A^2 + B^2 + l_1^2 - l_2^2) / (2 l_1):
the knee lies l_1 from the tip and l_2 from the hip. Its "+" root puts the knee
ahead of the tip-hip line (a human knee). The printed swing-leg formula pairs the
thigh length with the link at the tip and flips the sign of A_4 between phases;
here both legs use the same derivation, tip -> knee (shank) -> hip (thigh), with
(A, B) = hip - tip, which :func:`leg_ik` implements and forward kinematics checks.
"""

from typing import Tuple

import numpy as np

from biped_gait.exceptions import InfeasibleGaitError
from biped_gait.model.robot import RobotModel


def unit(theta: np.ndarray) -> np.ndarray:
    """e(theta) = (sin theta, cos theta), shape (..., 2)."""
    return np.stack([np.sin(theta), np.cos(theta)], -1)


def unit_derivative(theta: np.ndarray) -> np.ndarray:
    """Derivative de/dtheta = (cos theta, -sin theta), shape (..., 2)."""
    return np.stack([np.cos(theta), -np.sin(theta)], -1)


def leg_ik(rel: np.ndarray, shank: float, thigh: float, what: str = 'leg',
           check: bool = True) -> Tuple[np.ndarray, np.ndarray]:
    """Absolute shank and thigh angles [rad] for a hip at ``rel`` = hip - tip [m].

    Knee forward: the '+' root of eq (24). With ``check`` False, unreachable
    points are not rejected (the knee angle is clipped): for vectorised searches
    that mask them out themselves.

    Raises:
        InfeasibleGaitError: |l_shank - l_thigh| <= |rel| <= l_shank + l_thigh violated.
    """
    rel = np.asarray(rel, dtype=float)
    a, b = rel[..., 0], rel[..., 1]
    r2 = a * a + b * b
    r = np.sqrt(r2)
    reach, min_reach = shank + thigh, abs(shank - thigh)
    if check and (np.any(r > reach) or np.any(r < min_reach)):
        worst = float(np.max(r)) if np.any(r > reach) else float(np.min(r))
        limit = reach if np.any(r > reach) else min_reach
        raise InfeasibleGaitError(
            ['hip_height', 'step_length', 'hip_offset_single', 'hip_offset_double'],
            f'{what}: hip-to-tip distance outside the leg reach [{min_reach:.4g}, {reach:.4g}] m',
            worst, limit)
    c = (r2 + shank ** 2 - thigh ** 2) / (2 * shank)          # C of eq (24)
    alpha = np.arccos(np.clip(c / r, -1.0, 1.0))
    th_shank = np.arctan2(a, b) + alpha                        # '+' root: knee forward
    th_thigh = np.arctan2(a - shank * np.sin(th_shank), b - shank * np.cos(th_shank))
    return th_shank, th_thigh


def leg_jacobian(th_shank: np.ndarray, th_thigh: np.ndarray, shank: float,
                 thigh: float) -> np.ndarray:
    """d(hip - tip)/d(theta_shank, theta_thigh), shape (..., 2, 2)."""
    return np.stack([shank * unit_derivative(th_shank), thigh * unit_derivative(th_thigh)], -1)


def leg_rates(th_shank: np.ndarray, th_thigh: np.ndarray, rel_vel: np.ndarray,
              rel_acc: np.ndarray, shank: float,
              thigh: float) -> Tuple[np.ndarray, np.ndarray]:
    """Analytic angular velocities and accelerations (..., 2) of (shank, thigh).

    From hip - tip = l_s e(th_s) + l_t e(th_t): v = J w and
    a = J w' - (l_s e(th_s) w_s^2 + l_t e(th_t) w_t^2).
    """
    # Explicit 2x2 inverse of J = [l_s e'(th_s), l_t e'(th_t)]: det = l_s l_t sin(th_t - th_s).
    cs, ss, ct, st = np.cos(th_shank), np.sin(th_shank), np.cos(th_thigh), np.sin(th_thigh)
    with np.errstate(divide='ignore', invalid='ignore'):
        inv_det = 1.0 / (shank * thigh * (ss * ct - cs * st))

        def solve(v: np.ndarray) -> np.ndarray:
            vx, vy = v[..., 0], v[..., 1]
            return np.stack([(-thigh * st * vx - thigh * ct * vy) * inv_det,
                             (shank * ss * vx + shank * cs * vy) * inv_det], -1)

        w = solve(np.asarray(rel_vel, dtype=float))
        centripetal = np.stack([shank * ss * w[..., 0] ** 2 + thigh * st * w[..., 1] ** 2,
                                shank * cs * w[..., 0] ** 2 + thigh * ct * w[..., 1] ** 2], -1)
        dw = solve(np.asarray(rel_acc, dtype=float) + centripetal)
    return w, dw


def points(theta: np.ndarray, robot: RobotModel, origin: np.ndarray = np.zeros(2),
           anchor: str = 'stance_tip') -> dict:
    """Forward kinematics of the joints (..., 2) [m] for absolute angles theta (..., 5).

    The one forward kinematics of the links (figures, stream markers, the recorded
    walk's tips): every point is a chain of ``length[j] e(theta_j)`` from the anchor.

    Args:
        theta: absolute angles (..., 5) [rad].
        robot: the link lengths.
        origin: where the anchor is, (2,) or (..., 2) [m] (x forward, y up).
        anchor: 'stance_tip' (the step frame's origin) or 'hip' (e.g. the base pose
            of a recorded walk).

    Returns:
        dict with 'stance_tip', 'stance_knee', 'hip', 'head', 'swing_knee', 'swing_tip'.

    Raises:
        ValueError: an unknown ``anchor``.
    """
    e = unit(theta)
    length = robot.length
    start = np.broadcast_to(np.asarray(origin, dtype=float), e.shape[:-2] + (2,))
    if anchor == 'stance_tip':
        tip = start
        knee = tip + length[0] * e[..., 0, :]
        hip = knee + length[1] * e[..., 1, :]
    elif anchor == 'hip':
        hip = start
        knee = hip - length[1] * e[..., 1, :]
        tip = knee - length[0] * e[..., 0, :]
    else:
        raise ValueError(f"anchor must be 'stance_tip' or 'hip', got {anchor!r}")
    head = hip + length[2] * e[..., 2, :]
    swing_knee = hip - length[3] * e[..., 3, :]
    swing_tip = swing_knee - length[4] * e[..., 4, :]
    return {'stance_tip': tip, 'stance_knee': knee, 'hip': hip, 'head': head,
            'swing_knee': swing_knee, 'swing_tip': swing_tip}


def hip_position(theta: np.ndarray, robot: RobotModel) -> np.ndarray:
    """Hip relative to the stance tip (..., 2) [m]: l_1 e(theta_1) + l_2 e(theta_2).

    As :func:`points` but the hip alone, for the simulators' per-tick state.
    """
    return robot.length[:2] @ unit(np.asarray(theta)[..., :2])


def com_kinematics(theta: np.ndarray, dtheta: np.ndarray, ddtheta: np.ndarray,
                   robot: RobotModel) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Link CoM positions, velocities and accelerations (..., 5, 2), stance tip at 0."""
    k = robot.com_coefficients()
    e, de = unit(theta), unit_derivative(theta)
    w = np.asarray(dtheta)[..., None]
    dw = np.asarray(ddtheta)[..., None]
    pos = k @ e
    vel = k @ (de * w)
    acc = k @ (de * dw - e * w ** 2)
    return pos, vel, acc


def swing_tip_jacobian(theta: np.ndarray, robot: RobotModel) -> np.ndarray:
    """J (..., 2, 5): swing-tip velocity = J theta_dot, stance tip pinned."""
    k = robot.tip_coefficients()
    return np.swapaxes(unit_derivative(theta) * k[:, None], -1, -2)


def swing_tip_jacobian_dot_times_rate(theta: np.ndarray, dtheta: np.ndarray,
                                      robot: RobotModel) -> np.ndarray:
    """J_dot theta_dot (..., 2) of the swing tip."""
    k = robot.tip_coefficients()
    w = np.asarray(dtheta)
    return -np.einsum('j,...jk->...k', k, unit(theta) * (w ** 2)[..., None])
