"""Oracle for the planned torques and ground forces: pinocchio's floating-base dynamics.

The gait's joint torques and tip forces (single support: unique; double support: ankles
free, hip/knee torques of least norm) come from the package's Appendix model (A1)-(A2)
in absolute angles with the stance tip pinned. Here the same motion is put on the
checked-in URDF with a planar floating base (x, z, pitch) and the six joints (ankles
locked: they drive massless feet), and checked with ``pinocchio.rnea`` and the foot
frames' Jacobians (see ``helpers/planar_pinocchio.py``), using only the joint-space
motion the gait publishes (joint positions, velocities, accelerations and torso pitch).
"""

import numpy as np
import pytest

pin = pytest.importorskip('pinocchio')

from helpers.planar_pinocchio import (inverse_dynamics, PlanarBiped,  # noqa: E402, I100
                                      samples_state, SIDES)

from biped_gait.model.joints import JOINT_NAMES, Phase  # noqa: E402, I100


@pytest.fixture(scope='module')
def biped(robot):
    """Pinocchio model of the robot's URDF, planar base."""
    return PlanarBiped(robot)


@pytest.fixture(scope='module')
def cycle(gait):
    """Samples of the default gait over one cycle: both stances, 300 Hz and the phase ends."""
    p = gait.parameters
    ends = [p.single_support_duration - 1e-9, p.single_support_duration,
            gait.step_duration - 1e-9, gait.step_duration + p.single_support_duration]
    t = np.union1d(np.linspace(0.0, gait.cycle_duration, 211, endpoint=False), ends)
    return gait.sample(t)


def test_samples_put_the_feet_on_the_planned_tips(biped, cycle):
    """With the stance foot placed, pinocchio's other foot is at the planned swing tip."""
    for k in range(0, len(cycle), 7):
        q, v, _, _ = samples_state(biped, cycle, k)
        for side, tip in zip(SIDES, (cycle.left_tip[k], cycle.right_tip[k])):
            np.testing.assert_allclose(biped.foot_position(q, side), tip, atol=1e-12)
        np.testing.assert_allclose(q[:2], cycle.hip[k], atol=1e-12)


def test_torques_and_forces_satisfy_the_floating_base_equations(biped, cycle):
    """rnea(q, v, a) = S^T tau + sum_feet J^T (F_x, F_z, -tau_ankle), both phases, 1e-8 rel."""
    worst = 0.0
    for k in range(len(cycle)):
        q, v, a, _ = samples_state(biped, cycle, k)
        tau = dict(zip(JOINT_NAMES, cycle.efforts[k]))
        needed = biped.rnea(q, v, a)
        given = biped.actuation({n: tau[n] for n in biped.joint})
        for side, force in zip(SIDES, (cycle.grf_left[k], cycle.grf_right[k])):
            given = given + biped.external(q, side, force, -tau[f'{side}_ankle'])
        worst = max(worst, np.max(np.abs(needed - given)) / np.max(np.abs(needed)))
    assert worst <= 1e-8


def test_torques_and_forces_equal_an_independent_inverse_dynamics(biped, cycle):
    """Single support: the unique solution; double support: least-norm hip/knee torques."""
    ref = inverse_dynamics(biped, cycle)
    scale = np.max(np.abs(ref['tau']))
    np.testing.assert_allclose(cycle.efforts, ref['tau'], rtol=0, atol=1e-8 * scale)
    weight = np.max(np.abs(ref['left']))
    np.testing.assert_allclose(cycle.grf_left, ref['left'], rtol=0, atol=1e-8 * weight)
    np.testing.assert_allclose(cycle.grf_right, ref['right'], rtol=0, atol=1e-8 * weight)
    # both phases and both stances were compared
    assert {(int(s), int(p)) for s, p in zip(cycle.stance, cycle.phase)} == {
        (0, Phase.SINGLE_SUPPORT), (0, Phase.DOUBLE_SUPPORT), (1, Phase.SINGLE_SUPPORT),
        (1, Phase.DOUBLE_SUPPORT)}
