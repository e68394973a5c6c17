"""Gait assembly over a full cycle: continuity, leg exchange, analytic derivatives."""

import numpy as np
import pytest

from biped_gait.model.joints import JOINT_NAMES, Phase


def test_continuity_across_phase_and_step_boundaries(gait):
    """Joint positions and velocities are continuous at SS->DS and DS->next SS (legs swapped)."""
    p = gait.parameters
    eps = 1e-7
    for boundary in (p.single_support_duration, gait.step_duration,
                     gait.step_duration + p.single_support_duration, gait.cycle_duration):
        before, after = gait.sample([boundary - eps]), gait.sample([boundary + eps])
        assert np.max(np.abs(before.positions - after.positions)) <= 1e-5
        assert np.max(np.abs(before.velocities - after.velocities)) <= 1e-4


def test_legs_exchange_each_step(gait):
    """Step 1 is step 0 with left and right joints swapped (and advanced S_L/2)."""
    t = np.linspace(0.0, gait.step_duration, 50, endpoint=False)
    a, b = gait.sample(t), gait.sample(t + gait.step_duration)
    swap = [3, 4, 5, 0, 1, 2]
    assert np.max(np.abs(a.positions - b.positions[:, swap])) <= 1e-12
    assert np.max(np.abs(a.hip[:, 0] + gait.step_advance - b.hip[:, 0])) <= 1e-12


def test_cycle_is_periodic(gait):
    """Joint trajectories repeat every cycle; the body advances S_L per cycle."""
    t = np.linspace(0.0, gait.cycle_duration, 70, endpoint=False)
    a, b = gait.sample(t), gait.sample(t + gait.cycle_duration)
    assert np.max(np.abs(a.positions - b.positions)) <= 1e-9
    assert np.max(np.abs(b.com[:, 0] - a.com[:, 0] - gait.parameters.step_length)) <= 1e-9


def test_joint_velocities_are_derivatives_of_positions(gait):
    """Velocities and accelerations equal central differences (away from phase switches)."""
    h = 1e-6
    t = np.r_[np.linspace(0.02, 0.58, 20), np.linspace(0.62, 0.68, 5), 0.9, 1.2]
    s, sp, sm = gait.sample(t), gait.sample(t + h), gait.sample(t - h)
    assert np.max(np.abs((sp.positions - sm.positions) / (2 * h) - s.velocities)) <= 1e-6
    assert np.max(np.abs((sp.velocities - sm.velocities) / (2 * h) - s.accelerations)) <= 1e-4


def test_impact_velocity_jump_is_zero(result):
    """(A3) at the planned touchdown changes no velocity (tip arrives at rest)."""
    assert result.report.impact_velocity_jump <= 1e-9


def test_phase_labels(gait):
    """Single support for t < T_S of each step, double support after."""
    p = gait.parameters
    s = gait.sample([0.1, p.single_support_duration + 0.05, gait.step_duration + 0.1])
    assert list(s.phase) == [Phase.SINGLE_SUPPORT, Phase.DOUBLE_SUPPORT, Phase.SINGLE_SUPPORT]
    assert list(s.stance) == [0, 0, 1]


def test_swing_ankle_torque_zero_and_ds_ankles_zero(gait):
    """Ankle torque acts only on the stance leg in single support (rule of double support)."""
    s = gait.sample_cycle(500)
    left, right = JOINT_NAMES.index('left_ankle'), JOINT_NAMES.index('right_ankle')
    single = s.phase == Phase.SINGLE_SUPPORT
    swing_ankle = np.where(s.stance == 0, s.efforts[:, right], s.efforts[:, left])
    assert np.all(swing_ankle[single] == 0.0)
    assert np.all(s.efforts[~single][:, [left, right]] == 0.0)


def test_torques_reproduce_dynamics(gait):
    """B tau + J^T lambda = D theta'' + H + G along the cycle (both phases)."""
    from biped_gait.gait.gait import evaluate_step
    from biped_gait.model.joints import actuation_matrix, SupportLeg
    from biped_gait.model.kinematics import swing_tip_jacobian
    t = np.linspace(0.0, gait.step_duration, 141)
    ev = evaluate_step(gait, t)
    m = ev['motion']
    lhs = gait.dynamics.inverse(m.theta, m.dtheta, m.ddtheta)
    b = actuation_matrix(SupportLeg.LEFT, double_support=True)
    jac = swing_tip_jacobian(m.theta, gait.robot)
    rhs = ev['tau'] @ b.T + np.einsum('nji,nj->ni', jac, ev['front_force'])
    assert np.max(np.abs(lhs - rhs)) <= 1e-9


def test_samples_read_only(gait):
    """Sampled arrays cannot be modified by callers."""
    s = gait.sample([0.1])
    with pytest.raises(ValueError):
        s.positions[0, 0] = 0.0
