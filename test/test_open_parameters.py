"""Automatic choice of H_h, S_s0, S_D0 (the parameters the paper leaves open)."""

from dataclasses import replace

import pytest

from biped_gait.exceptions import InvalidParameterError
from biped_gait.gait.open_parameters import candidates, MARGIN_TOLERANCE, SEARCH_RATE
from biped_gait.gait.synthesis import synthesize


@pytest.fixture(scope='module')
def auto_params(params):
    """The paper's gait with H_h, S_s0 and S_D0 left to the library."""
    return replace(params, hip_height=None, hip_offset_single=None, hip_offset_double=None)


@pytest.fixture(scope='module')
def auto_result(auto_params, robot):
    """Synthesis with the open parameters chosen automatically."""
    return synthesize(auto_params, robot)


def _scores(p, robot):
    out = []
    for values in candidates(p, robot):
        try:
            r = synthesize(replace(p, **values), robot, rate=SEARCH_RATE).report
        except InvalidParameterError:
            continue
        out.append((r.stability_margin, r.cost_of_transport, values))
    return out


def test_choice_is_reported(auto_result):
    """The report lists the three chosen values, and the parameters carry them."""
    chosen = auto_result.report.chosen
    assert {'hip_height', 'hip_offset_single', 'hip_offset_double'} <= set(chosen)
    for name in ('hip_height', 'hip_offset_single', 'hip_offset_double'):
        assert auto_result.report.parameters[name] == chosen[name]


def test_choice_is_near_the_best_margin_and_cheapest(auto_params, auto_result, robot):
    """The choice is within the tolerance of the grid's best margin, with the lowest CoT."""
    scores = _scores(auto_params, robot)
    best = max(s[0] for s in scores)
    near = [s for s in scores if s[0] >= best - MARGIN_TOLERANCE]
    picked = [s for s in near if s[2] == {k: auto_result.report.chosen[k] for k in s[2]}]
    assert picked, 'the choice is not among the near-best candidates'
    assert picked[0][1] == min(s[1] for s in near)


def test_given_values_are_kept(params, robot):
    """With H_h given and only S_D0 auto, H_h and S_s0 stay as given."""
    r = synthesize(replace(params, hip_offset_double=None), robot)
    assert r.report.parameters['hip_height'] == params.hip_height
    assert r.report.parameters['hip_offset_single'] == params.hip_offset_single
    assert set(r.report.chosen) == {'hip_offset_double', 'hip_velocity_start',
                                    'hip_velocity_junction'}


def test_auto_makes_other_step_lengths_feasible(params, robot):
    """A step length the fixed defaults cannot walk becomes feasible with 'auto' offsets."""
    short = replace(params, step_length=0.5)
    with pytest.raises(InvalidParameterError):
        synthesize(short, robot)
    r = synthesize(replace(short, hip_offset_single=None, hip_offset_double=None), robot)
    assert r.report.stability_margin > 0


def test_impossible_search_names_the_constraint(params, robot):
    """When no candidate works, the error names the auto parameters and why they fail."""
    with pytest.raises(InvalidParameterError) as info:
        synthesize(replace(params, hip_offset_single=None, friction_coefficient=0.05), robot)
    assert {'hip_offset_single', 'friction_coefficient'} <= set(info.value.parameters)
    assert 'slip' in str(info.value)


def test_hip_above_reach_is_named_before_any_search(params, robot):
    """A given hip_height beyond the leg reach is reported as such, not as a failed search."""
    with pytest.raises(InvalidParameterError) as info:
        synthesize(replace(params, hip_height=robot.leg_reach + 0.05, hip_offset_single=None),
                   robot)
    assert info.value.parameters == ('hip_height',)
