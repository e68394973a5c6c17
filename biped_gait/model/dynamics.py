"""Dynamic model of the Appendix: eqs (A1)-(A3), derived here in absolute angles.

Every link CoM is p_i = sum_j K_ij e(theta_j) with constant K
(:meth:`RobotModel.com_coefficients`), so with M = K^T diag(m) K the Lagrangian
L = 1/2 sum_jk M_jk cos(theta_j - theta_k) w_j w_k + 1/2 sum_j I_j w_j^2
    - g sum_i m_i p_i,y
gives (A1) D(theta) theta'' + H(theta, theta') + G(theta) = T_theta with

* D_jk = M_jk cos(theta_j - theta_k) + I_j delta_jk (symmetric, positive definite),
* H_j = sum_k M_jk sin(theta_j - theta_k) w_k^2,
* G_j = -g sin(theta_j) sum_i m_i K_ij.

The stance tip is pinned at the origin of the step frame (x forward, y up, SI
units). T_theta are generalised forces conjugate to the absolute angles; joint
torques map to them through :func:`biped_gait.model.joints.actuation_matrix`.
All functions broadcast over leading axes.
"""

from typing import Optional, Tuple

import numpy as np

from biped_gait.arrays import readonly
from biped_gait.model.kinematics import (com_kinematics, swing_tip_jacobian,
                                         swing_tip_jacobian_dot_times_rate, unit)
from biped_gait.model.robot import RobotModel


class Dynamics:
    """Precomputed constant matrices of one robot's dynamic model."""

    def __init__(self, robot: RobotModel) -> None:
        """Precompute M = K^T diag(m) K and the gravity weights for ``robot``."""
        self.robot = robot
        k = robot.com_coefficients()
        self._m = readonly(k.T @ np.diag(robot.mass) @ k, copy=False)
        self._weights = robot.mass @ k           # sum_i m_i K_ij
        self._inertia = np.diag(robot.inertia)

    def mass_matrix(self, theta: np.ndarray) -> np.ndarray:
        """D(theta) of (A1), shape (..., 5, 5) [kg m^2]."""
        theta = np.asarray(theta, dtype=float)
        diff = theta[..., :, None] - theta[..., None, :]
        return self._m * np.cos(diff) + self._inertia

    def coriolis(self, theta: np.ndarray, dtheta: np.ndarray) -> np.ndarray:
        """H(theta, theta') of (A1), shape (..., 5) [N m]."""
        theta = np.asarray(theta, dtype=float)
        diff = theta[..., :, None] - theta[..., None, :]
        return ((self._m * np.sin(diff)) @ (np.asarray(dtheta) ** 2)[..., None])[..., 0]

    def gravity(self, theta: np.ndarray) -> np.ndarray:
        """G(theta) of (A1), shape (..., 5) [N m]."""
        return -self.robot.gravity * np.sin(theta) * self._weights

    def inverse(self, theta: np.ndarray, dtheta: np.ndarray,
                ddtheta: np.ndarray) -> np.ndarray:
        """T_theta = D theta'' + H + G (A1) [N m]."""
        theta = np.asarray(theta, dtype=float)
        diff = theta[..., :, None] - theta[..., None, :]
        d = self._m * np.cos(diff) + self._inertia
        h = self._m * np.sin(diff)
        rhs = np.stack(np.broadcast_arrays(ddtheta, np.asarray(dtheta) ** 2), -1)
        return ((d @ rhs[..., :1]) + (h @ rhs[..., 1:]))[..., 0] + self.gravity(theta)

    def forward_single(self, theta: np.ndarray, dtheta: np.ndarray,
                       torque: np.ndarray) -> np.ndarray:
        """Accelerations theta'' of (A1) in single support for generalised forces ``torque``."""
        rhs = torque - self.coriolis(theta, dtheta) - self.gravity(theta)
        return np.linalg.solve(self.mass_matrix(theta), rhs[..., None])[..., 0]

    def forward_double(self, theta: np.ndarray, dtheta: np.ndarray,
                       torque: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Accelerations theta'' and multipliers lambda of (A2): both tips pinned.

        lambda = -(J D^-1 J^T)^-1 (J D^-1 (T - H - G) + J_dot theta') is the
        ground force on the swing (front) tip [N], in the step frame.
        """
        d = self.mass_matrix(theta)
        jac = swing_tip_jacobian(theta, self.robot)
        jt = np.swapaxes(jac, -1, -2)
        free = torque - self.coriolis(theta, dtheta) - self.gravity(theta)
        d_inv_free = np.linalg.solve(d, free[..., None])[..., 0]
        d_inv_jt = np.linalg.solve(d, jt)
        lam = -np.linalg.solve(
            jac @ d_inv_jt,
            (np.einsum('...ij,...j->...i', jac, d_inv_free)
             + swing_tip_jacobian_dot_times_rate(theta, dtheta, self.robot))[..., None])[..., 0]
        return d_inv_free + np.einsum('...ij,...j->...i', d_inv_jt, lam), lam

    def impact(self, theta: np.ndarray, dtheta_minus: np.ndarray) -> np.ndarray:
        """Velocities theta'+ after a plastic double impact, eq (A3): both tips then at rest.

        theta'+ = theta'- + D^-1 J^T (J D^-1 J^T)^-1 (-J theta'-).
        """
        d = self.mass_matrix(theta)
        jac = swing_tip_jacobian(theta, self.robot)
        d_inv_jt = np.linalg.solve(d, np.swapaxes(jac, -1, -2))
        tip_velocity = np.einsum('...ij,...j->...i', jac, dtheta_minus)
        impulse = np.linalg.solve(jac @ d_inv_jt, -tip_velocity[..., None])[..., 0]
        return dtheta_minus + np.einsum('...ij,...j->...i', d_inv_jt, impulse)

    def kinetic_energy(self, theta: np.ndarray, dtheta: np.ndarray) -> np.ndarray:
        """1/2 theta'^T D theta' [J]."""
        return 0.5 * np.einsum('...j,...jk,...k->...', dtheta, self.mass_matrix(theta), dtheta)

    def potential_energy(self, theta: np.ndarray) -> np.ndarray:
        """Potential energy g sum_i m_i y_i [J], stance tip at height 0."""
        return self.robot.gravity * unit(theta)[..., 1] @ self._weights

    def lagrangian(self, theta: np.ndarray, dtheta: np.ndarray) -> np.ndarray:
        """Kinetic minus potential energy [J]."""
        return self.kinetic_energy(theta, dtheta) - self.potential_energy(theta)

    def stance_force(self, theta: np.ndarray, dtheta: np.ndarray, ddtheta: np.ndarray,
                     swing_force: Optional[np.ndarray] = None,
                     com_acc: Optional[np.ndarray] = None) -> np.ndarray:
        """Ground force on the stance tip (..., 2) [N] from Newton's law of the body.

        F_stance = sum_i m_i a_i + M g y_hat - F_swing; ``com_acc`` (..., 5, 2), the
        link CoM accelerations, if already known.
        """
        if com_acc is None:
            _, _, com_acc = com_kinematics(theta, dtheta, ddtheta, self.robot)
        total = self.robot.mass @ com_acc
        total[..., 1] += self.robot.total_mass * self.robot.gravity
        if swing_force is not None:
            total = total - swing_force
        return total
