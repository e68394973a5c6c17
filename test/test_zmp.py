"""ZMP, stability margin and friction, against the inverse dynamics and pinocchio.

The independent reference is the centre of pressure of the ground forces (and the
stance ankle's moment) that pinocchio's floating-base dynamics needs for the planned
joint motion (``helpers/planar_pinocchio.py``).
"""

import numpy as np
import pytest

from biped_gait.gait.gait import evaluate_step
from biped_gait.model.joints import JOINT_NAMES, Phase
from biped_gait.model.zmp import friction_ratio, segment_margin


def _step(gait, n=701):
    return evaluate_step(gait, np.linspace(0.0, gait.step_duration, n))


def test_zmp_inside_support_segment_in_double_support(gait):
    """In double support the ZMP of the default gait lies strictly between the tips."""
    ev = _step(gait)
    double = ev['motion'].phase == Phase.DOUBLE_SUPPORT
    z = ev['zmp'][double]
    assert np.all(z > 0.0) and np.all(z < gait.parameters.step_length / 2)


@pytest.fixture(scope='module')
def pinocchio_step(gait, robot):
    """Samples of one step (left stance) at 5 kHz per phase, with pinocchio's forces."""
    pytest.importorskip('pinocchio')
    from helpers.planar_pinocchio import inverse_dynamics, PlanarBiped
    p = gait.parameters
    t = np.r_[np.linspace(0.0, p.single_support_duration - 1e-9, 3001),
              np.linspace(p.single_support_duration, gait.step_duration - 1e-9, 501)]
    samples = gait.sample(t)
    return samples, inverse_dynamics(PlanarBiped(robot), samples)


def _pinocchio_cop(samples, ref):
    """Centre of pressure [m] of pinocchio's tip forces (an ankle torque adds tau_a / F_z)."""
    fz = ref['left'][:, 1] + ref['right'][:, 1]
    moment = sum(samples_tip[:, 0] * ref[side][:, 1] + ref['tau'][:, JOINT_NAMES.index(
        f'{side}_ankle')] for side, samples_tip in (('left', samples.left_tip),
                                                    ('right', samples.right_tip)))
    return moment / fz


def test_zmp_is_the_centre_of_pressure_of_pinocchio_forces(pinocchio_step):
    """The gait's ZMP = the CoP of the contact forces pinocchio needs, both phases (1e-9 m)."""
    samples, ref = pinocchio_step
    assert np.max(np.abs(_pinocchio_cop(samples, ref) - samples.zmp)) <= 1e-9


def test_report_margin_is_the_pinocchio_cop_margin(pinocchio_step, result, params):
    """The stability margin = min over DS of the pinocchio CoP's distance to the nearer tip."""
    samples, ref = pinocchio_step
    double = samples.phase == Phase.DOUBLE_SUPPORT
    cop = _pinocchio_cop(samples, ref)[double]
    margin = np.min(np.minimum(cop - samples.left_tip[double, 0],
                               samples.right_tip[double, 0] - cop))
    assert result.report.stability_margin == pytest.approx(margin, abs=1e-6)


def test_report_friction_and_normal_force_are_pinocchio_forces(pinocchio_step, result):
    """The report's max |F_x/F_y| and min F_y over tips in contact are pinocchio's (1e-4)."""
    samples, ref = pinocchio_step
    double = samples.phase == Phase.DOUBLE_SUPPORT
    forces = np.concatenate([ref['left'], ref['right'][double]])
    assert result.report.max_friction_ratio == pytest.approx(
        np.max(np.abs(forces[:, 0] / forces[:, 1])), rel=1e-4)
    assert result.report.min_normal_force == pytest.approx(np.min(forces[:, 1]), rel=1e-4)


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


def test_friction_ratio_and_pulling():
    """|F_x/F_y| for pushing forces, inf for pulling ones."""
    f = np.array([[3.0, 10.0], [1.0, -2.0]])
    assert friction_ratio(f)[0] == 0.3 and np.isinf(friction_ratio(f)[1])


def test_segment_margin_signs():
    """Inside the segment the margin is positive, outside negative."""
    assert segment_margin(0.1, 0.0, 0.36) == 0.1
    assert segment_margin(0.4, 0.0, 0.36) < 0
