"""Dynamic model of the Appendix: (A1), (A2), (A3), derived from the Lagrangian."""

import numpy as np
import pytest

from biped_gait.model.dynamics import Dynamics
from biped_gait.model.kinematics import points, swing_tip_jacobian
from biped_gait.model.kinematics import swing_tip_jacobian_dot_times_rate

RNG = np.random.default_rng(7)
POSTURES = RNG.uniform(-1.2, 1.2, (20, 5))
RATES = RNG.normal(0, 2, (20, 5))


@pytest.fixture(scope='module')
def dyn(robot):
    """Dynamics of each robot preset."""
    return Dynamics(robot)


def test_mass_matrix_symmetric_positive_definite(dyn):
    """D(theta) is symmetric and positive definite at random postures."""
    d = dyn.mass_matrix(POSTURES)
    assert np.max(np.abs(d - np.swapaxes(d, -1, -2))) <= 1e-14
    assert np.min(np.linalg.eigvalsh(d)) > 0


def _link_coms(theta, robot):
    """Link CoMs (..., 5, 2) from the joint positions of forward kinematics (not K)."""
    pts = points(theta, robot)
    lower = [pts['stance_tip'], pts['stance_knee'], pts['hip'], pts['swing_knee'],
             pts['swing_tip']]
    upper = [pts['stance_knee'], pts['hip'], pts['head'], pts['hip'], pts['swing_knee']]
    return np.stack([lo + robot.com[i] / robot.length[i] * (up - lo)
                     for i, (lo, up) in enumerate(zip(lower, upper))], -2)


@pytest.mark.parametrize('k', range(4))
def test_kinetic_energy_from_link_velocities(dyn, robot, k):
    """1/2 theta'^T D theta' = sum_i 1/2 m_i |v_i|^2 + 1/2 I_i w_i^2, v_i by differences of FK."""
    th, w, h = POSTURES[k], RATES[k], 1e-6
    vel = (_link_coms(th + h * w, robot) - _link_coms(th - h * w, robot)) / (2 * h)
    expected = 0.5 * robot.mass @ np.sum(vel ** 2, -1) + 0.5 * robot.inertia @ w ** 2
    assert dyn.kinetic_energy(th, w) == pytest.approx(expected, rel=1e-8)


@pytest.mark.parametrize('k', range(5))
def test_h_and_g_from_lagrangian(dyn, k):
    """H + G = d/dt(dL/dw) - dL/dtheta at theta'' = 0, by finite differences of L."""
    th, w, eps = POSTURES[k], RATES[k], 1e-6
    eye = np.eye(5) * eps
    dl_dth = np.array([(dyn.lagrangian(th + eye[i], w) - dyn.lagrangian(th - eye[i], w))
                       / (2 * eps) for i in range(5)])
    # d/dt (dL/dw) with w' = 0: (dD/dt) w, dD/dt = sum_k dD/dtheta_k w_k
    dd_dt = sum((dyn.mass_matrix(th + eye[j]) - dyn.mass_matrix(th - eye[j])) / (2 * eps) * w[j]
                for j in range(5))
    expected = dd_dt @ w - dl_dth
    assert np.max(np.abs(dyn.coriolis(th, w) + dyn.gravity(th) - expected)) <= 1e-6


def test_gravity_is_gradient_of_potential(dyn):
    """G = dV/dtheta by central differences."""
    th, eps = POSTURES[3], 1e-6
    grad = [(dyn.potential_energy(th + eps * np.eye(5)[i])
             - dyn.potential_energy(th - eps * np.eye(5)[i])) / (2 * eps) for i in range(5)]
    assert np.max(np.abs(dyn.gravity(th) - grad)) <= 1e-6


def test_inverse_then_forward_returns_accelerations(dyn):
    """forward_single(inverse(theta'')) = theta''."""
    acc = RNG.normal(size=(20, 5))
    torque = dyn.inverse(POSTURES, RATES, acc)
    assert np.max(np.abs(dyn.forward_single(POSTURES, RATES, torque) - acc)) <= 1e-9


def _tip_acceleration(theta, dtheta, ddtheta, robot, h=1e-3):
    """Swing-tip acceleration along theta(t) = theta + theta' t + theta'' t^2 / 2, at t = 0.

    Second central differences of forward kinematics (no Jacobian of the package),
    Richardson-extrapolated from steps h and h/2 (error O(h^4)).
    """
    def second(step):
        tips = [points(theta + dtheta * t + 0.5 * ddtheta * t * t, robot)['swing_tip']
                for t in (step, 0.0, -step)]
        return (tips[0] - 2 * tips[1] + tips[2]) / step ** 2

    return (4 * second(h / 2) - second(h)) / 3


def test_jacobian_dot_times_rate_by_finite_differences(robot):
    """J_dot theta' = d^2/dt^2 tip(theta(t)) - J theta'' along a trajectory (1e-6 m/s^2)."""
    acc = RNG.normal(0, 3, (20, 5))
    for th, w, dw in zip(POSTURES, RATES, acc):
        expected = _tip_acceleration(th, w, dw, robot) - swing_tip_jacobian(th, robot) @ dw
        got = swing_tip_jacobian_dot_times_rate(th, w, robot)
        assert np.max(np.abs(got - expected)) <= 1e-6 * max(1.0, np.max(np.abs(expected)))


def test_jacobian_dot_times_rate_along_the_gait(gait, robot):
    """J_dot theta' = d/dt (J(theta(t)) theta'(t)) - J theta'' along the planned swing."""
    h = 1e-6
    t = np.linspace(0.02, gait.parameters.single_support_duration - 0.02, 15)
    s, sp, sm = gait.sample(t), gait.sample(t + h), gait.sample(t - h)
    rate = [np.einsum('nij,nj->ni', swing_tip_jacobian(x.theta, robot), x.dtheta)
            for x in (sp, sm)]
    expected = (rate[0] - rate[1]) / (2 * h) - np.einsum(
        'nij,nj->ni', swing_tip_jacobian(s.theta, robot), s.ddtheta)
    got = swing_tip_jacobian_dot_times_rate(s.theta, s.dtheta, robot)
    assert np.max(np.abs(got - expected)) <= 1e-5


def test_double_support_multipliers_satisfy_constraint(dyn, robot):
    """(A2): the swing tip does not accelerate (FK differences) and (A1) holds with J^T lambda."""
    torque = RNG.normal(0, 20, (20, 5))
    acc, lam = dyn.forward_double(POSTURES, RATES, torque)
    for th, w, dw in zip(POSTURES, RATES, acc):
        scale = np.max(np.abs(swing_tip_jacobian(th, robot) @ dw))     # up to ~50 m/s^2
        assert np.max(np.abs(_tip_acceleration(th, w, dw, robot))) <= 1e-6 * scale
    jac = swing_tip_jacobian(POSTURES, robot)
    lhs = dyn.inverse(POSTURES, RATES, acc)
    rhs = torque + np.einsum('nji,nj->ni', jac, lam)
    assert np.max(np.abs(lhs - rhs)) <= 1e-9


def test_tip_jacobian_matches_fk(robot):
    """J theta' equals the finite-difference velocity of the swing tip."""
    th, w, h = POSTURES[5], RATES[5], 1e-6
    tip = [points(th + s * h * w, robot)['swing_tip'] for s in (1, -1)]
    fd = (tip[0] - tip[1]) / (2 * h)
    assert np.max(np.abs(swing_tip_jacobian(th, robot) @ w - fd)) <= 1e-8


def test_impact_stops_the_tip(dyn, robot):
    """(A3): after the impact the swing-tip velocity is zero."""
    after = dyn.impact(POSTURES, RATES)
    assert np.max(np.abs(np.einsum('nij,nj->ni', swing_tip_jacobian(POSTURES, robot),
                                   after))) <= 1e-9


def test_impact_no_jump_for_resting_tip(dyn, robot):
    """(A3) gives zero velocity jump when the tip already has zero velocity."""
    th = POSTURES[2]
    jac = swing_tip_jacobian(th, robot)
    null = np.linalg.svd(jac)[2][2:].T              # theta' with J theta' = 0
    w = null @ RNG.normal(size=3)
    assert np.max(np.abs(dyn.impact(th, w) - w)) <= 1e-9


def test_impact_dissipates_energy(dyn):
    """A plastic impact never increases kinetic energy."""
    after = dyn.impact(POSTURES, RATES)
    assert np.all(dyn.kinetic_energy(POSTURES, after)
                  <= dyn.kinetic_energy(POSTURES, RATES) + 1e-12)


def _rk4(f, x, dt, n):
    for _ in range(n):
        k1 = f(x)
        k2 = f(x + dt / 2 * k1)
        k3 = f(x + dt / 2 * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def test_passive_single_support_conserves_energy(dyn):
    """With T = 0, kinetic + potential energy stays constant under fine RK4 (1e-8 rel)."""
    def f(x):
        return np.concatenate([x[5:], dyn.forward_single(x[:5], x[5:], np.zeros(5))])

    x0 = np.concatenate([[0.2, -0.1, 0.05, -0.3, 0.1], [0.5, -0.4, 0.2, 1.0, -0.5]])

    def energy(x):
        return dyn.kinetic_energy(x[:5], x[5:]) + dyn.potential_energy(x[:5])

    x1 = _rk4(f, x0, 1e-4, 3000)
    assert abs(energy(x1) - energy(x0)) <= 1e-8 * abs(energy(x0))
