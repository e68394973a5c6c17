"""Joint torques and ground reaction forces along a planned motion.

Single support (stance ankle, two knees, two hips act on five absolute angles):
the torques are unique, tau = B^-1 T_theta with T_theta from (A1).

Double support is a closed chain with redundant actuation. Rule used here:
**both ankle torques are zero** (point feet: the centre of pressure of each tip
is the tip, so the ZMP alone splits the normal forces) and the four hip/knee
torques are the **minimum-norm** solution of
D theta'' + H + G = B tau + J^T lambda, with lambda the ground force on the
front tip, solved as an equality-constrained least-squares (KKT) system.
Forces are in the step frame (x forward, y up) [N], torques [N m].
"""

from typing import Optional, Tuple

import numpy as np

from biped_gait.model.dynamics import Dynamics
from biped_gait.model.joints import actuation_matrix, joint_torques_single_support, SupportLeg
from biped_gait.model.kinematics import swing_tip_jacobian

_HIP_KNEE = (0, 1, 3, 4)


def single_support(dyn: Dynamics, theta: np.ndarray, dtheta: np.ndarray,
                   ddtheta: np.ndarray, stance: SupportLeg,
                   com_acc: Optional[np.ndarray] = None
                   ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint torques (..., 6), stance-tip force and swing-tip force (..., 2).

    ``com_acc``: link CoM accelerations (..., 5, 2) if already computed.
    """
    t_theta = dyn.inverse(theta, dtheta, ddtheta)
    tau = joint_torques_single_support(t_theta, stance)
    stance_force = dyn.stance_force(theta, dtheta, ddtheta, com_acc=com_acc)
    return tau, stance_force, np.zeros_like(stance_force)


def double_support(dyn: Dynamics, theta: np.ndarray, dtheta: np.ndarray,
                   ddtheta: np.ndarray, stance: SupportLeg,
                   com_acc: Optional[np.ndarray] = None
                   ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint torques (..., 6) by the rule above, rear- and front-tip forces (..., 2)."""
    theta = np.asarray(theta, dtype=float)
    lead = theta.shape[:-1]
    b = actuation_matrix(stance, double_support=True)[:, _HIP_KNEE]
    a = np.concatenate([np.broadcast_to(b, lead + (5, 4)),
                        np.swapaxes(swing_tip_jacobian(theta, dyn.robot), -1, -2)], -1)
    kkt = np.zeros(lead + (11, 11))
    kkt[..., range(4), range(4)] = 1.0
    kkt[..., :6, 6:] = np.swapaxes(a, -1, -2)
    kkt[..., 6:, :6] = a
    rhs = np.zeros(lead + (11,))
    rhs[..., 6:] = dyn.inverse(theta, dtheta, ddtheta)
    sol = np.linalg.solve(kkt, rhs[..., None])[..., 0]
    tau = np.zeros(lead + (6,))
    tau[..., _HIP_KNEE] = sol[..., :4]
    front = sol[..., 4:6]
    rear = dyn.stance_force(theta, dtheta, ddtheta, front, com_acc)
    return tau, rear, front
