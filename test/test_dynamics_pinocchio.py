"""Independent numbers: D(theta) and G(theta) against pinocchio on the URDF.

The URDF (floating base at the hip) and our pinned-stance model describe the same
bodies. With v_pin = T theta' (T from the velocity map of the stance-pinned
chain), D = T^T M_pin T and G = T^T g_pin must hold.
"""

import numpy as np
import pytest

from biped_gait.dynamics import Dynamics
from biped_gait.joints import joint_positions, SELECTION, SupportLeg
from biped_gait.kinematics import points, unit_derivative
from biped_gait.robot import urdf_file

pin = pytest.importorskip('pinocchio')


@pytest.fixture(scope='module')
def model(robot):
    """Pinocchio model of the robot's checked-in URDF with a free-flyer root."""
    return pin.buildModelFromUrdf(str(urdf_file(robot)), pin.JointModelFreeFlyer())


def _pin_state(model, theta, robot, stance):
    q = pin.neutral(model)
    hip = points(theta, robot)['hip']
    q[0], q[1], q[2] = hip[0], 0.0, hip[1]
    q[3:7] = [0.0, np.sin(theta[2] / 2), 0.0, np.cos(theta[2] / 2)]
    joints = joint_positions(theta, stance)
    names = ('left_hip', 'left_knee', 'left_ankle', 'right_hip', 'right_knee', 'right_ankle')
    for name, value in zip(names, joints):
        q[model.joints[model.getJointId(name)].idx_q] = value
    # T: theta' -> v (free-flyer linear velocity in the body frame, angular, joints)
    t = np.zeros((model.nv, 5))
    l1, l2 = robot.shank, robot.thigh
    hip_jac = np.stack([l1 * unit_derivative(theta[0]), l2 * unit_derivative(theta[1])], -1)
    c, s = np.cos(theta[2]), np.sin(theta[2])
    rot_t = np.array([[c, -s], [s, c]])          # world (x, z) -> body (x, z) for R_y(theta3)
    t[[0, 2], :2] = rot_t @ hip_jac
    t[4, 2] = 1.0
    sel = SELECTION[stance]
    for row, name in enumerate(names):
        t[model.joints[model.getJointId(name)].idx_v] = sel[row]
    return q, t


@pytest.mark.parametrize('seed', range(5))
@pytest.mark.parametrize('stance', list(SupportLeg))
def test_mass_matrix_matches_pinocchio(model, robot, seed, stance):
    """D(theta) = T^T M_pin(q) T at random postures."""
    rng = np.random.default_rng(seed)
    theta = rng.uniform(-0.8, 0.8, 5)
    q, t = _pin_state(model, theta, robot, stance)
    data = model.createData()
    m = pin.crba(model, data, q)
    m = np.triu(m) + np.triu(m, 1).T
    assert np.max(np.abs(t.T @ m @ t - Dynamics(robot).mass_matrix(theta))) <= 1e-9


@pytest.mark.parametrize('seed', range(5))
def test_gravity_matches_pinocchio(model, robot, seed):
    """G(theta) = T^T g_pin(q) at random postures."""
    rng = np.random.default_rng(10 + seed)
    theta = rng.uniform(-0.8, 0.8, 5)
    q, t = _pin_state(model, theta, robot, SupportLeg.LEFT)
    g = pin.computeGeneralizedGravity(model, model.createData(), q)
    assert np.max(np.abs(t.T @ g - Dynamics(robot).gravity(theta))) <= 1e-9
