"""Independent numbers: D(theta) and G(theta) against pinocchio on the URDF.

The URDF (floating base at the hip) and our pinned-stance model describe the same
bodies. With v_pin = T theta' (T from the velocity map of the stance-pinned
chain), D = T^T M_pin T and G = T^T g_pin must hold.
"""

import numpy as np
import pytest

from biped_gait.model.dynamics import Dynamics
from biped_gait.model.joints import joint_positions, SELECTION, SupportLeg
from biped_gait.model.kinematics import points, unit_derivative
from biped_gait.model.robot import urdf_file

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


@pytest.fixture(scope='module')
def planar(robot):
    """The URDF with a planar floating base (x, z, pitch) and locked ankles."""
    from helpers.planar_pinocchio import PlanarBiped
    return PlanarBiped(robot)


@pytest.mark.parametrize('seed', range(4))
@pytest.mark.parametrize('stance', ['left', 'right'])
def test_energies_match_pinocchio(planar, robot, seed, stance):
    """kinetic_energy and potential_energy equal pinocchio's (stance tip pinned at 0)."""
    rng = np.random.default_rng(20 + seed)
    theta, dtheta = rng.uniform(-0.8, 0.8, 5), rng.normal(0, 2, 5)
    q, v, _ = planar.state_from_theta(theta, dtheta, stance)
    dyn = Dynamics(robot)
    assert dyn.kinetic_energy(theta, dtheta) == pytest.approx(planar.kinetic_energy(q, v),
                                                              rel=1e-12)
    assert dyn.potential_energy(theta) == pytest.approx(planar.potential_energy(q), rel=1e-12)


def _touchdown_states(robot, count=6, seed=30):
    """Postures with both tips on the ground (hip between them) and random pre-impact rates."""
    from biped_gait.model.kinematics import leg_ik
    rng = np.random.default_rng(seed)
    for _ in range(count):
        step, hip_x = rng.uniform(0.2, 0.45), rng.uniform(0.3, 0.7)
        height = rng.uniform(0.8, 0.95) * robot.leg_reach
        hip = np.array([hip_x * step, np.sqrt(max(height ** 2 - (hip_x * step) ** 2, 0.01))])
        th1, th2 = leg_ik(hip, robot.shank, robot.thigh)
        th5, th4 = leg_ik(hip - [step, 0.0], robot.shank, robot.thigh)
        theta = np.array([th1, th2, rng.uniform(-0.2, 0.2), th4, th5])
        yield theta, rng.normal(0, 1.5, 5)


@pytest.mark.parametrize('stance', ['left', 'right'])
def test_impact_matches_pinocchio_impulse_dynamics(planar, robot, stance):
    """(A3) theta'+ equals pinocchio.impulseDynamics (both tips stopped, restitution 0)."""
    dyn = Dynamics(robot)
    for theta, before in _touchdown_states(robot):
        q, v, _ = planar.state_from_theta(theta, before, stance)
        for side, tip in zip(('left', 'right') if stance == 'left' else ('right', 'left'),
                             (points(theta, robot)['stance_tip'],
                              points(theta, robot)['swing_tip'])):
            np.testing.assert_allclose(planar.foot_position(q, side), tip, atol=1e-12)
        after = planar.paper_rates(planar.impact(q, v), stance)
        assert np.max(np.abs(after - before)) > 0.05          # a real jump
        np.testing.assert_allclose(dyn.impact(theta, before), after, rtol=0, atol=1e-9)


def test_impact_impulse_lies_in_the_constraint_directions(robot):
    """N^T D (theta'+ - theta'-) = 0 for N spanning the null space of the swing-tip Jacobian."""
    from biped_gait.model.kinematics import swing_tip_jacobian
    dyn = Dynamics(robot)
    for theta, before in _touchdown_states(robot, seed=31):
        jump = dyn.impact(theta, before) - before
        null = np.linalg.svd(swing_tip_jacobian(theta, robot))[2][2:].T      # (5, 3)
        momentum = dyn.mass_matrix(theta) @ jump
        assert np.max(np.abs(null.T @ momentum)) <= 1e-10 * np.max(np.abs(momentum))
        assert np.max(np.abs(momentum)) > 1e-2
