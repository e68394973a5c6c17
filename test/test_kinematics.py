"""Inverse and forward kinematics (eq 24) and their analytic derivatives."""

import numpy as np
import pytest

from biped_gait.exceptions import InfeasibleGaitError
from biped_gait.gait.gait import step_motion
from biped_gait.model.kinematics import leg_ik, leg_rates, points, unit


def test_fk_of_ik_over_the_step(gait, robot):
    """FK(IK(hip, tip)) reproduces the planned hip and swing tip to 1e-9 over a step."""
    t = np.linspace(0.0, gait.step_duration, 701)
    m = step_motion(gait.swing, gait.hip, gait.parameters.step_length, robot, t)
    pts = points(m.theta, robot)
    assert np.max(np.abs(pts['hip'] - m.hip)) <= 1e-9
    assert np.max(np.abs(pts['swing_tip'] - m.swing_tip)) <= 1e-9


def test_knees_forward(gait, robot):
    """Both knees lie ahead of their tip-hip line (the '+' root of eq 24)."""
    t = np.linspace(0.0, gait.step_duration, 301)
    m = step_motion(gait.swing, gait.hip, gait.parameters.step_length, robot, t)
    pts = points(m.theta, robot)
    for tip, knee in (('stance_tip', 'stance_knee'), ('swing_tip', 'swing_knee')):
        line = pts['hip'] - pts[tip]
        rel = pts[knee] - pts[tip]
        cross = line[:, 0] * rel[:, 1] - line[:, 1] * rel[:, 0]
        assert np.all(cross < 0)      # knee to the +x side of the tip->hip direction


def test_stance_leg_satisfies_eq_24(gait, robot):
    """A_1 sin(theta_1) + B_1 cos(theta_1) = C_1 of eq (24) for the stance leg."""
    t = np.linspace(0.0, gait.step_duration, 101)
    m = step_motion(gait.swing, gait.hip, gait.parameters.step_length, robot, t)
    a, b = m.hip[:, 0], m.hip[:, 1]
    c = (a ** 2 + b ** 2 + robot.shank ** 2 - robot.thigh ** 2) / (2 * robot.shank)
    th1 = m.theta[:, 0]
    assert np.max(np.abs(a * np.sin(th1) + b * np.cos(th1) - c)) <= 1e-9


def test_rates_match_finite_differences(gait, robot):
    """Analytic theta' and theta'' equal central differences of theta and theta'."""
    h = 1e-6
    t = np.concatenate([np.linspace(0.01, 0.59, 30), np.linspace(0.61, 0.69, 10)])
    m = step_motion(gait.swing, gait.hip, gait.parameters.step_length, robot, t)
    mp = step_motion(gait.swing, gait.hip, gait.parameters.step_length, robot, t + h)
    mm = step_motion(gait.swing, gait.hip, gait.parameters.step_length, robot, t - h)
    assert np.max(np.abs((mp.theta - mm.theta) / (2 * h) - m.dtheta)) <= 1e-6
    assert np.max(np.abs((mp.dtheta - mm.dtheta) / (2 * h) - m.ddtheta)) <= 1e-4


def test_leg_ik_round_trip_random():
    """l_s e(th_s) + l_t e(th_t) = rel for random reachable hip positions."""
    rng = np.random.default_rng(1)
    rel = rng.uniform([-0.4, 0.2], [0.4, 0.6], (200, 2))
    rel = rel[np.hypot(rel[:, 0], rel[:, 1]) < 0.63]
    s, th = leg_ik(rel, 0.332, 0.302)
    assert np.max(np.abs(0.332 * unit(s) + 0.302 * unit(th) - rel)) <= 1e-12


def test_leg_rates_invert_the_jacobian():
    """leg_rates returns w with J w = v for random postures."""
    rng = np.random.default_rng(2)
    th = rng.uniform(-1, 1, (50, 2))
    th[:, 0] += 1.2        # keep away from straight legs
    v, a = rng.normal(size=(50, 2)), rng.normal(size=(50, 2))
    w, dw = leg_rates(th[:, 0], th[:, 1], v, a, 0.332, 0.302)
    cs, ct = np.cos(th[:, 0]), np.cos(th[:, 1])
    ss, st = np.sin(th[:, 0]), np.sin(th[:, 1])
    recon = np.stack([0.332 * cs * w[:, 0] + 0.302 * ct * w[:, 1],
                      -0.332 * ss * w[:, 0] - 0.302 * st * w[:, 1]], -1)
    assert np.max(np.abs(recon - v)) <= 1e-9


def test_out_of_reach_rejected():
    """A hip farther than l1 + l2 from a tip is rejected, naming hip_height."""
    with pytest.raises(InfeasibleGaitError, match='hip_height'):
        leg_ik(np.array([[0.0, 0.7]]), 0.332, 0.302)
