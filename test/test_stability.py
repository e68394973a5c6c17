"""Orbital stability: the Poincare return map of the simulated closed loop."""

import numpy as np
import pytest

from biped_gait.controller import ControllerGains
from biped_gait.parameters import default_parameters
from biped_gait.stability import analyse, ReturnMap
from biped_gait.synthesis import synthesize

LOW = ControllerGains(kp=100.0, kd=20.0)     # too soft: the orbit is unstable


@pytest.fixture(scope='module')
def gait():
    """Return the walk of the paper's robot (closed-loop stability is per robot)."""
    return synthesize(default_parameters()).gait


@pytest.fixture(scope='module')
def default_result(gait):
    """Return-map analysis with the simulator's default gains."""
    return analyse(gait)


@pytest.fixture(scope='module')
def soft(gait):
    """Return map and analysis with soft gains."""
    return ReturnMap(gait, LOW), analyse(gait, LOW)


def test_default_gains_give_a_stable_orbit_near_the_plan(default_result):
    """With the default gains |lambda| < 1 and the fixed point is the plan to 1e-3."""
    r = default_result
    assert r.stable and r.spectral_radius < 1e-3
    assert r.residual < 1e-9 and r.plan_deviation < 1e-3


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


def test_soft_gains_are_unstable_and_deviations_grow_by_the_spectral_radius(soft):
    """With soft gains rho > 1 and repeated steps amplify a deviation by about rho."""
    p, r = soft
    assert not r.stable
    x = r.fixed_point + 1e-6 * np.real(np.linalg.eig(r.jacobian)[1][:, 0])
    deviations = []
    for _ in range(4):
        x = p(x)
        deviations.append(np.linalg.norm(x - r.fixed_point))
    ratio = deviations[-1] / deviations[-2]
    assert ratio == pytest.approx(r.spectral_radius, rel=0.1)
