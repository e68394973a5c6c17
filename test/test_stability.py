"""Orbital stability: the Poincare return map of the simulated closed loop."""

import numpy as np
import pytest

from biped_gait.gait.parameters import default_parameters
from biped_gait.gait.synthesis import synthesize
from biped_gait.sim.controller import ControllerGains
from biped_gait.sim.stability import analyse, ReturnMap

LOW = ControllerGains(kp=100.0, kd=20.0)     # too soft: the orbit is unstable


@pytest.fixture(scope='module')
def gait(robot):
    """Return the default walk of each robot preset (closed-loop stability is per robot)."""
    return synthesize(default_parameters(), robot).gait


@pytest.fixture(scope='module')
def default_result(gait):
    """Return-map analysis with the simulator's default gains."""
    return analyse(gait)


@pytest.fixture(scope='module')
def soft(gait):
    """Return map and analysis with soft gains."""
    return ReturnMap(gait, LOW), analyse(gait, LOW)


#: |x* - plan| bound per preset (measured: paper 2.1e-4, RABBIT 8.4e-3; rad or rad/s).
PLAN_DEVIATION = {'paper_five_link': 1e-3, 'rabbit': 2e-2}


def test_default_gains_give_a_stable_orbit_near_the_plan(default_result, gait):
    """With the default gains |lambda| < 1e-3 and the fixed point is near the plan."""
    r = default_result
    assert r.stable and r.spectral_radius < 1e-3
    assert r.residual < 1e-9 and r.plan_deviation < PLAN_DEVIATION[gait.robot.name]


def test_fixed_point_is_a_fixed_point(soft):
    """P(x*) = x* also for an unstable orbit (Newton, not iteration)."""
    p, r = soft
    assert np.max(np.abs(p(r.fixed_point) - r.fixed_point)) < 1e-8


def test_jacobian_predicts_the_linear_response(soft):
    """P(x* + d) - x* = J d for a small random d (finite-difference Jacobian is right)."""
    p, r = soft
    d = np.random.default_rng(3).normal(size=10) * 1e-5
    response = p(r.fixed_point + d) - r.fixed_point
    assert np.linalg.norm(response - r.jacobian @ d) <= 1e-2 * np.linalg.norm(r.jacobian @ d)


def test_soft_gains_are_unstable_and_deviations_grow_by_the_spectral_radius(soft, gait):
    """With soft gains rho > 1 and repeated steps amplify a deviation by about rho."""
    if gait.robot.name == 'rabbit':
        pytest.skip('the RABBIT orbit stays stable with soft gains (rho 0.08 at kp=100, '
                    'kd=20; 0.45 at kp=30, kd=3): no unstable orbit to test')
    p, r = soft
    assert not r.stable
    x = r.fixed_point + 1e-6 * np.real(np.linalg.eig(r.jacobian)[1][:, 0])
    deviations = []
    for _ in range(4):
        x = p(x)
        deviations.append(np.linalg.norm(x - r.fixed_point))
    ratio = deviations[-1] / deviations[-2]
    assert ratio == pytest.approx(r.spectral_radius, rel=0.1)
