"""Map the paper's absolute link angles to the robot's joint positions and torques.

Joints (URDF, all revolute about +y of ROS, x forward, z up):

======================  =============================================
joint                   position, for the leg on that side
======================  =============================================
``<side>_hip``          theta_thigh - theta_torso
``<side>_knee``         theta_shank - theta_thigh   (> 0: knee forward)
``<side>_ankle``        -theta_shank                (foot sole level)
======================  =============================================

With the left leg in stance, left shank/thigh are the paper's links 1/2 and
right thigh/shank its links 4/5; with the right leg in stance the sides swap.
The torso pitch theta_3 is the base orientation (not a joint).

Joint torques (what the motors see) and the generalised forces T_theta of eq
(A1) are related by virtual work: joint positions are q = S theta + const, so
T_theta = S^T tau. Which rows of S do work depends on contact: the stance ankle
acts between ground and shank; a swing ankle drives a massless foot and does no
work; in double support both ankles act on the ground.
"""

import enum
from typing import Tuple

import numpy as np

from biped_gait.arrays import readonly

JOINT_NAMES: Tuple[str, ...] = ('left_hip', 'left_knee', 'left_ankle',
                                'right_hip', 'right_knee', 'right_ankle')

#: Left <-> right permutation of JOINT_NAMES order: ``values[..., MIRROR]`` is what the
#: other leg's joints had (a right-stance step's torques from a left-stance one's).
MIRROR = readonly([3, 4, 5, 0, 1, 2])


class SupportLeg(enum.IntEnum):
    """Which leg is the paper's stance leg (links 1, 2) during a step."""

    LEFT = 0
    RIGHT = 1

    @property
    def other(self) -> 'SupportLeg':
        """The other leg."""
        return SupportLeg(1 - int(self))


class Phase(enum.IntEnum):
    """Phase of a step."""

    SINGLE_SUPPORT = 0
    DOUBLE_SUPPORT = 1


def _selection(stance: SupportLeg) -> np.ndarray:
    """S (6x5): joint positions (JOINT_NAMES order) = S theta + const."""
    s = np.zeros((6, 5))
    st, sw = (0, 3) if stance == SupportLeg.LEFT else (3, 0)
    s[st + 0, [1, 2]] = 1.0, -1.0      # stance hip = theta2 - theta3
    s[st + 1, [0, 1]] = 1.0, -1.0      # stance knee = theta1 - theta2
    s[st + 2, 0] = -1.0                # stance ankle = -theta1
    s[sw + 0, [3, 2]] = 1.0, -1.0      # swing hip = theta4 - theta3
    s[sw + 1, [4, 3]] = 1.0, -1.0      # swing knee = theta5 - theta4
    s[sw + 2, 4] = -1.0                # swing ankle = -theta5
    return s


SELECTION = {leg: readonly(_selection(leg), copy=False) for leg in SupportLeg}


def swing_ankle_index(stance: SupportLeg) -> int:
    """Index in JOINT_NAMES of the swing leg's ankle."""
    return 5 if stance == SupportLeg.LEFT else 2


def stance_ankle_index(stance: SupportLeg) -> int:
    """Index in JOINT_NAMES of the stance leg's ankle."""
    return 2 if stance == SupportLeg.LEFT else 5


def joint_positions(theta: np.ndarray, stance: SupportLeg) -> np.ndarray:
    """Joint positions [rad] (..., 6) from absolute angles theta (..., 5) [rad]."""
    return np.asarray(theta) @ SELECTION[stance].T


def absolute_angles(q: np.ndarray, torso: np.ndarray, stance: SupportLeg) -> np.ndarray:
    """Absolute angles theta (..., 5) from hip/knee positions q (..., 6) and torso pitch.

    Ankles are not used: the legs' geometry is fixed by hips and knees.
    """
    q = np.asarray(q)
    torso = np.asarray(torso, dtype=float)
    st, sw = (0, 3) if stance == SupportLeg.LEFT else (3, 0)
    th3 = torso
    th2 = q[..., st] + th3
    th1 = q[..., st + 1] + th2
    th4 = q[..., sw] + th3
    th5 = q[..., sw + 1] + th4
    return np.stack(np.broadcast_arrays(th1, th2, th3, th4, th5), axis=-1)


def actuation_matrix(stance: SupportLeg, double_support: bool) -> np.ndarray:
    """B (5x6) with T_theta = B tau for joint torques tau [N m] (JOINT_NAMES order).

    In single support the swing ankle column is zero (massless free foot).
    """
    b = SELECTION[stance].T.copy()
    if not double_support:
        b[:, swing_ankle_index(stance)] = 0.0
    return b


def _single_support_inverse(stance: SupportLeg) -> np.ndarray:
    b = actuation_matrix(stance, double_support=False)
    active = [i for i in range(6) if i != swing_ankle_index(stance)]
    inv = np.zeros((6, 5))
    inv[active] = np.linalg.inv(b[:, active])
    return readonly(inv, copy=False)


#: P (6x5) by stance leg: joint torques = P T_theta in single support (the five acting
#: joints solved exactly, the swing ankle's row zero).
SINGLE_SUPPORT_INVERSE = {leg: _single_support_inverse(leg) for leg in SupportLeg}


def joint_torques_single_support(t_theta: np.ndarray, stance: SupportLeg) -> np.ndarray:
    """Joint torques (..., 6) from T_theta (..., 5) in single support (unique).

    The five acting joints (stance ankle, both knees, both hips) are solved
    exactly; the swing ankle torque is zero.
    """
    return np.asarray(t_theta) @ SINGLE_SUPPORT_INVERSE[stance].T
