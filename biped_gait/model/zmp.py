"""Zero-moment point, centre of mass, stability margin and friction ratio.

The ZMP of the multibody is the point (x, 0) on the ground about which the
moment of gravity and of the inertial forces of all five links vanishes:

    x_zmp = sum_i [m_i x_i (y_i'' + g) - m_i y_i x_i'' - I_i theta_i''] / sum_i m_i (y_i'' + g)

(the -I theta'' term because theta is measured clockwise, against the z axis of
the x-forward, y-up frame). Step frame, metres.
"""

import numpy as np

from biped_gait.model.kinematics import com_kinematics
from biped_gait.model.robot import RobotModel


def zmp_x(theta: np.ndarray, dtheta: np.ndarray, ddtheta: np.ndarray,
          robot: RobotModel) -> np.ndarray:
    """Horizontal position of the ZMP [m] in the step frame, shape (...)."""
    pos, _, acc = com_kinematics(theta, dtheta, ddtheta, robot)
    return zmp_from_links(pos, acc, ddtheta, robot)


def zmp_from_links(pos: np.ndarray, acc: np.ndarray, ddtheta: np.ndarray,
                   robot: RobotModel) -> np.ndarray:
    """ZMP x [m] from link CoM positions/accelerations (..., 5, 2) and theta''."""
    m = robot.mass
    vertical = acc[..., 1] + robot.gravity
    num = (pos[..., 0] * vertical - pos[..., 1] * acc[..., 0]) @ m - ddtheta @ robot.inertia
    return num / (vertical @ m)


def centre_of_mass(theta: np.ndarray, robot: RobotModel) -> np.ndarray:
    """Whole-body CoM (..., 2) [m] in the step frame."""
    k = robot.com_coefficients()
    weights = robot.mass @ k / robot.total_mass
    return np.einsum('j,...jk->...k', weights,
                     np.stack([np.sin(theta), np.cos(theta)], -1))


def segment_margin(x: np.ndarray, rear: float, front: float) -> np.ndarray:
    """Signed distance [m] from x to the nearer end of [rear, front] (< 0 outside)."""
    return np.minimum(np.asarray(x) - rear, front - np.asarray(x))


def friction_ratio(force: np.ndarray) -> np.ndarray:
    """|F_x / F_y| of ground forces (..., 2); inf where F_y <= 0 (no pulling)."""
    fx, fy = force[..., 0], force[..., 1]
    with np.errstate(divide='ignore', invalid='ignore'):
        ratio = np.abs(fx) / fy
    return np.where(fy > 0, ratio, np.inf)
