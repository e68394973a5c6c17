"""ZMP, CoM, stability margin and friction, cross-checked against the inverse dynamics."""

import numpy as np

from biped_gait.gait import evaluate_step
from biped_gait.joints import Phase
from biped_gait.zmp import centre_of_mass, friction_ratio, segment_margin


def _step(gait, n=701):
    return evaluate_step(gait, np.linspace(0.0, gait.step_duration, n))


def test_zmp_inside_support_segment_in_double_support(gait):
    """In double support the ZMP of the default gait lies strictly between the tips."""
    ev = _step(gait)
    double = ev['motion'].phase == Phase.DOUBLE_SUPPORT
    z = ev['zmp'][double]
    assert np.all(z > 0.0) and np.all(z < gait.parameters.step_length / 2)


def test_margin_bounded_by_quarter_step(result, params):
    """The stability margin is positive and at most S_L/4."""
    assert 0.0 < result.report.stability_margin <= params.step_length / 4


def test_zmp_equals_centre_of_pressure_in_double_support(gait):
    """With zero ankle torques the CoP of the two tip forces is the multibody ZMP."""
    ev = _step(gait)
    double = ev['motion'].phase == Phase.DOUBLE_SUPPORT
    rear, front = ev['rear_force'][double], ev['front_force'][double]
    cop = (front[:, 1] * gait.parameters.step_length / 2) / (rear[:, 1] + front[:, 1])
    assert np.max(np.abs(cop - ev['zmp'][double])) <= 1e-9


def test_zmp_equals_centre_of_pressure_in_single_support(gait):
    """In single support the ZMP is the tip shifted by ankle torque / normal force."""
    ev = _step(gait)
    single = ev['motion'].phase == Phase.SINGLE_SUPPORT
    ankle = ev['tau'][single, 2]          # left ankle = stance ankle of step 0
    cop = ankle / ev['rear_force'][single, 1]
    assert np.max(np.abs(cop - ev['zmp'][single])) <= 1e-9


def test_total_vertical_force_is_weight_plus_inertia(gait, robot):
    """Sum of tip normal forces = M g + M y_com'' (CoM acceleration by finite differences)."""
    h = 1e-4
    t = np.linspace(0.05, 0.55, 11)
    ev = evaluate_step(gait, t)
    com = [centre_of_mass(evaluate_step(gait, t + s)['motion'].theta, robot)[:, 1]
           for s in (-h, 0.0, h)]
    acc = (com[0] - 2 * com[1] + com[2]) / h ** 2
    total = ev['rear_force'][:, 1] + ev['front_force'][:, 1]
    assert np.max(np.abs(total - robot.total_mass * (robot.gravity + acc))) <= 1e-3


def test_friction_ratio_and_pulling():
    """|F_x/F_y| for pushing forces, inf for pulling ones."""
    f = np.array([[3.0, 10.0], [1.0, -2.0]])
    assert friction_ratio(f)[0] == 0.3 and np.isinf(friction_ratio(f)[1])


def test_segment_margin_signs():
    """Inside the segment the margin is positive, outside negative."""
    assert segment_margin(0.1, 0.0, 0.36) == 0.1
    assert segment_margin(0.4, 0.0, 0.36) < 0
