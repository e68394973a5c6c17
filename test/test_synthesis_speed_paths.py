"""The synthesis' fast paths: the V_h search's optimum, and the compiled kernels vs numpy.

* The V_h1/V_h2 search finds a margin at least as large as the search of commit
  acef9eb (test/data/v_search_reference.json, recorded before it was changed) at
  every point of a 9 x 9 grid of (H_h, S_s0 = S_D0), and (slow) at least as large as
  the best of a dense 241 x 241 grid of the same objective wherever a gait exists.
* The compiled step evaluation, ZMP table, margins and Nelder-Mead refinement
  reproduce their numpy references.
"""

from dataclasses import replace
import json
from pathlib import Path

import numpy as np
import pytest

from biped_gait.gait import hip_velocity
from biped_gait.gait.gait import evaluate_step
from biped_gait.gait.hip_velocity import (DoubleSupportZmp, MarginSearch, nelder_mead,
                                          optimise_hip_velocities)
from biped_gait.gait.parameters import default_parameters
from biped_gait.gait.swing import solve_swing
from biped_gait.gait.synthesis import synthesize
from biped_gait.model.jit import synthesis_kernels
from biped_gait.model.robot import load_robot

REFERENCE = Path(__file__).parent / 'data' / 'v_search_reference.json'


@pytest.fixture(scope='module')
def problem():
    """The paper robot, its default parameters, swing and the recorded optima."""
    params, robot = default_parameters(), load_robot()
    swing = solve_swing(params.step_length, params.single_support_duration,
                        params.swing_clearance, params.swing_clearance_x)
    return params, robot, swing, json.loads(REFERENCE.read_text())


def _point_params(params, point):
    return replace(params, hip_height=point['hip_height'], hip_offset_single=point['hip_offset'],
                   hip_offset_double=point['hip_offset'])


def _primed(params, robot, swing, fast=None) -> MarginSearch:
    """A MarginSearch whose ZMP table is the search's own (built on its first, coarse grid)."""
    search = MarginSearch(params, robot, swing, fast=fast)
    upper = min(3.0, 4.0 * params.mean_speed + 0.5)
    axis = np.linspace(0.0, upper, hip_velocity.COARSE)
    g1, g2 = np.meshgrid(axis, axis, indexing='ij')
    with np.errstate(all='ignore'):
        search.margins(g1.ravel(), g2.ravel())
    return search


def _true_margin(params, robot, swing, v1, v2):
    """The margin of a pair by the numpy reference objective (the search's table)."""
    with np.errstate(all='ignore'):
        return float(_primed(params, robot, swing, fast=False).margins(
            np.array([v1]), np.array([v2]))[0])


def test_search_is_at_least_as_good_as_before_on_the_grid(problem):
    """At each of the 81 (H_h, S_s0 = S_D0) points the margin is >= the recorded one."""
    params, robot, swing, reference = problem
    assert len(reference['points']) == 81
    feasible = 0
    for point in reference['points']:
        p = _point_params(params, point)
        if point['margin'] is None:
            continue
        feasible += 1
        v1, v2, margin = optimise_hip_velocities(p, robot, swing)
        assert margin >= point['margin'] - 1e-12, point
        assert _true_margin(p, robot, swing, v1, v2) == pytest.approx(margin, abs=1e-12)
    assert feasible >= 70


@pytest.mark.parametrize('index', (0, 40, 58))
def test_numpy_search_is_at_least_as_good_as_before(problem, index):
    """Without the kernels (fast=False) the search is no worse than the recorded one either."""
    params, robot, swing, reference = problem
    point = reference['points'][index]
    assert point['margin'] is not None
    _, _, margin = optimise_hip_velocities(_point_params(params, point), robot, swing,
                                           fast=False)
    assert margin >= point['margin'] - 1e-12


@pytest.mark.slow
def test_search_beats_a_dense_grid_wherever_a_gait_exists(problem):
    """Wherever the dense grid finds a positive margin, the search finds at least as much."""
    params, robot, swing, reference = problem
    checked = 0
    for point in reference['points']:
        p = _point_params(params, point)
        upper = min(3.0, 4.0 * p.mean_speed + 0.5)   # the search's first grid range
        axis = np.linspace(0.0, upper, 241)
        g1, g2 = np.meshgrid(axis, axis, indexing='ij')
        with np.errstate(all='ignore'):
            dense = float(np.max(_primed(p, robot, swing).margins(g1.ravel(), g2.ravel())))
        if not dense > 0:
            continue
        checked += 1
        _, _, margin = optimise_hip_velocities(p, robot, swing)
        assert margin >= dense - 1e-12, (point, margin, dense)
    assert checked >= 60


def test_compiled_step_evaluation_matches_numpy(robot, params):
    """IK + ID + ZMP of one step at 1 kHz: the compiled pass equals evaluate_step's numpy code."""
    if synthesis_kernels() is None:
        pytest.skip('compiled kernels unavailable (numba missing or BIPED_GAIT_JIT=0)')
    gait = synthesize(params, robot).gait
    t = np.union1d(np.linspace(0.0, gait.step_duration, 701),
                   [params.single_support_duration])
    fast, ref = evaluate_step(gait, t, fast=True), evaluate_step(gait, t, fast=False)
    for key in ('tau', 'rear_force', 'front_force', 'zmp', 'com'):
        scale = max(1.0, float(np.max(np.abs(ref[key]))))
        np.testing.assert_allclose(fast[key], ref[key], rtol=0, atol=1e-10 * scale)
    for name in ('t', 'phase', 'theta', 'dtheta', 'ddtheta', 'hip', 'swing_tip'):
        a, b = getattr(fast['motion'], name), getattr(ref['motion'], name)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-10 * max(1.0, float(np.max(np.abs(b)))))


def test_compiled_step_evaluation_rejects_what_numpy_rejects(params):
    """An unreachable posture raises the reference's InfeasibleGaitError on the fast path too."""
    if synthesis_kernels() is None:
        pytest.skip('compiled kernels unavailable (numba missing or BIPED_GAIT_JIT=0)')
    from biped_gait.exceptions import InfeasibleGaitError
    gait = synthesize(params).gait
    far = replace(gait, hip=replace(gait.hip, height=2.0))
    with pytest.raises(InfeasibleGaitError) as fast:
        evaluate_step(far, np.linspace(0, 0.7, 50), fast=True)
    with pytest.raises(InfeasibleGaitError) as ref:
        evaluate_step(far, np.linspace(0, 0.7, 50), fast=False)
    assert str(fast.value) == str(ref.value)


def test_compiled_zmp_table_and_margins_match_numpy(problem):
    """The ZMP table and the margins of random candidates equal the numpy reference."""
    if synthesis_kernels() is None:
        pytest.skip('compiled kernels unavailable (numba missing or BIPED_GAIT_JIT=0)')
    params, robot, swing, _ = problem
    with np.errstate(all='ignore'):                # the range's ends are out of reach: nan
        fast_table = DoubleSupportZmp(params, robot, 0.05, 0.35, fast=True)
        ref_table = DoubleSupportZmp(params, robot, 0.05, 0.35, fast=False)
    np.testing.assert_allclose(fast_table._tables, ref_table._tables, rtol=1e-12, atol=1e-10)
    rng = np.random.default_rng(3)
    v1, v2 = rng.uniform(0, 3, 400), rng.uniform(0, 3, 400)
    with np.errstate(all='ignore'):
        fast = MarginSearch(params, robot, swing, fast=True).margins(v1, v2)
        ref = MarginSearch(params, robot, swing, fast=False).margins(v1, v2)
    finite = np.isfinite(ref)
    assert 50 < finite.sum() < len(ref)            # both kinds of candidate were met
    np.testing.assert_array_equal(np.isfinite(fast), finite)
    np.testing.assert_allclose(fast[finite], ref[finite], rtol=0, atol=1e-10)


def test_compiled_refinement_matches_numpy_nelder_mead(problem):
    """The compiled Nelder-Mead follows the numpy one to the same pair and margin."""
    if synthesis_kernels() is None:
        pytest.skip('compiled kernels unavailable (numba missing or BIPED_GAIT_JIT=0)')
    params, robot, swing, _ = problem
    fast = MarginSearch(params, robot, swing, fast=True)
    ref = MarginSearch(params, robot, swing, fast=False)
    with np.errstate(all='ignore'):
        fast.margins(np.array([0.5]), np.array([0.5]))
        ref.margins(np.array([0.5]), np.array([0.5]))
    box = np.array([[0.0, 3.0], [0.0, 3.0]])
    scale = np.array([0.05, 0.05])
    for start in ((0.5, 0.5), (0.9, 0.3)):
        got = fast._kern.refine(np.array(start), scale, box[:, 0], box[:, 1],
                                hip_velocity.ITERATIONS, *fast.kernel_arguments())
        want = nelder_mead(ref, start, scale, box, hip_velocity.ITERATIONS)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-10)
        assert want[2] > _true_margin(params, robot, swing, *start)   # it climbed
