"""Parameter validation: single values, combinations, and a property-based sweep."""

import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from biped_gait.exceptions import InvalidParameterError, UnknownParameterError
from biped_gait.gait.parameters import GaitParameters, PARAMETER_SPECS, parse_value
from biped_gait.gait.synthesis import synthesize


@pytest.mark.parametrize('name, value, fragment', [
    ('swing_clearance', 0.0, '>= 0.001'),
    ('single_support_duration', 0.0, '>= 0.1'),
    ('step_length', float('nan'), 'finite'),
    ('step_length', float('inf'), 'finite'),
    ('friction_coefficient', 0.1, 'slip'),
    ('swing_clearance_x', 0.2, 'below the ground'),
    ('double_support_duration', 0.01, 'ZMP'),
])
def test_infeasible_inputs_rejected_with_name(params, robot, name, value, fragment):
    """Each bad value is rejected with an error naming the parameter and the condition."""
    with pytest.raises(InvalidParameterError) as info:
        synthesize(GaitParameters.from_mapping({name: value}, params), robot)
    assert name in info.value.parameters
    assert fragment in str(info.value)


def test_hip_above_leg_reach_rejected(params, robot):
    """A hip_height beyond l1 + l2 is rejected, naming hip_height and the reach."""
    with pytest.raises(InvalidParameterError) as info:
        synthesize(GaitParameters.from_mapping({'hip_height': robot.leg_reach + 0.01}, params),
                   robot)
    assert 'hip_height' in info.value.parameters and 'leg reach' in str(info.value)
    assert info.value.limit == pytest.approx(robot.leg_reach)


def test_wrong_type_rejected(params):
    """A string where a number is required names the parameter."""
    with pytest.raises(InvalidParameterError, match='step_length: must be a number'):
        GaitParameters.from_mapping({'step_length': 'long'}, params)


def test_bool_is_not_a_number(params):
    """True is not accepted as a length."""
    with pytest.raises(InvalidParameterError, match='hip_height'):
        GaitParameters.from_mapping({'hip_height': True}, params)


def test_unknown_name_rejected(params):
    """An unknown parameter name is an error that lists the known ones."""
    with pytest.raises(UnknownParameterError, match='stride: unknown'):
        GaitParameters.from_mapping({'stride': 1.0}, params)


def test_auto_only_where_allowed(params):
    """'auto' is accepted for V_h1 but not for S_L; parse_value agrees."""
    assert GaitParameters.from_mapping({'hip_velocity_start': 'auto'},
                                       params).hip_velocity_start is None
    with pytest.raises(InvalidParameterError):
        GaitParameters.from_mapping({'step_length': 'auto'}, params)
    assert parse_value('hip_velocity_junction', 'auto') == 'auto'
    with pytest.raises(InvalidParameterError):
        parse_value('step_length', 'auto')


def test_error_message_has_value_and_limit(params):
    """The message carries the violated limit and the offending value."""
    with pytest.raises(InvalidParameterError) as info:
        GaitParameters.from_mapping({'step_length': 5.0}, params)
    assert info.value.value == 5.0 and info.value.limit == 1.2
    assert '<= 1.2' in str(info.value)


def test_given_hip_velocities_are_kept(params, robot):
    """V_h1, V_h2 given by the user are used as they are (no optimisation)."""
    r = synthesize(GaitParameters.from_mapping(
        {'hip_velocity_start': 0.5, 'hip_velocity_junction': 0.52}, params), robot)
    assert (r.report.v_h1, r.report.v_h2) == (0.5, 0.52)


def test_optimised_margin_beats_constant_speed(params, robot, result):
    """The optimised V_h1, V_h2 give a margin at least that of V_h1 = V_h2 = mean speed."""
    v = params.mean_speed
    r = synthesize(GaitParameters.from_mapping(
        {'hip_velocity_start': v, 'hip_velocity_junction': v}, params), robot)
    assert result.report.stability_margin >= r.report.stability_margin


def test_optimised_margin_is_a_local_maximum(params, robot, result):
    """Perturbing the optimised velocities by 0.01 m/s never increases the margin."""
    best = result.report.stability_margin
    for d1, d2 in ((0.01, 0), (-0.01, 0), (0, 0.01), (0, -0.01)):
        r = synthesize(GaitParameters.from_mapping(
            {'hip_velocity_start': result.report.v_h1 + d1,
             'hip_velocity_junction': result.report.v_h2 + d2}, params), robot)
        assert r.report.stability_margin <= best + 1e-6


def _in_range(spec):
    return st.floats(spec.minimum, spec.maximum)


def _bad_value(spec):
    span = spec.maximum - spec.minimum
    return st.one_of(
        st.floats(spec.minimum - 0.2 * span, spec.minimum, exclude_max=True),
        st.floats(spec.maximum, spec.maximum + 0.2 * span, exclude_min=True),
        st.sampled_from([math.nan, math.inf, -math.inf, 'x']))


IN_RANGE = st.fixed_dictionaries({}, optional={name: _in_range(spec)
                                               for name, spec in PARAMETER_SPECS.items()})
BAD = st.one_of(st.none(), st.sampled_from(sorted(PARAMETER_SPECS)).flatmap(
    lambda name: st.tuples(st.just(name), _bad_value(PARAMETER_SPECS[name]))))
#: Example sequence without a database, derandomised. The sequence still moves with the
#: code of the strategies and of Hypothesis itself, so the shares below are lower bounds
#: with room (measured: 4-8 % accepted over the whole space, 28-37 % near the paper).
EXAMPLES = settings(max_examples=400, deadline=None, derandomize=True, database=None)


def _check_gait(r):
    g = r.gait
    s = g.sample(np.linspace(0.0, g.cycle_duration, 200, endpoint=False))
    assert np.all(np.isfinite(s.positions)) and np.all(np.isfinite(s.efforts))
    assert 0.0 < r.report.stability_margin <= g.parameters.step_length / 4 + 1e-12
    assert r.report.max_friction_ratio < g.parameters.friction_coefficient
    assert r.report.min_normal_force > 0.0
    assert 0.0 < r.report.t_m < g.parameters.single_support_duration
    assert np.all(s.swing_tip[:, 1] >= -1e-12)


def test_every_input_is_a_valid_gait_or_a_named_rejection(params, robot):
    """Over the parameter space: a gait meeting every constraint or an error naming parameters.

    A bad value (outside its range, NaN, inf, not a number) is rejected naming that
    parameter. Of the in-range combinations at least 2 % (and 5) are accepted gaits, so
    the property is not met by rejecting everything.
    """
    counts = {'accepted': 0, 'rejected': 0, 'bad': 0}

    @EXAMPLES
    @given(changes=IN_RANGE, bad=BAD)
    def check(changes, bad):
        if bad is not None:
            changes = {**changes, bad[0]: bad[1]}
        try:
            r = synthesize(GaitParameters.from_mapping(changes, params), robot)
        except InvalidParameterError as err:
            assert err.parameters and all(n in PARAMETER_SPECS for n in err.parameters)
            if bad is not None:
                assert bad[0] in err.parameters, (bad, err.parameters)
                counts['bad'] += 1
            else:
                counts['rejected'] += 1
            return
        assert bad is None, f'{bad} accepted'
        _check_gait(r)
        counts['accepted'] += 1

    check()
    assert counts['bad'] >= 20
    in_range = counts['accepted'] + counts['rejected']
    assert counts['accepted'] >= max(5, 0.02 * in_range), counts


@pytest.mark.xfail(strict=True, reason=(
    'synthesis names fixed parameter lists per condition: changing only step_length '
    '(0.05) gives a DS-margin error naming the hip velocities/offsets and T_D; only '
    'hip_offset_single (0.0, RABBIT) a slip error naming mu, S_L, T_S; given hip '
    'velocities with a long T_S a leg-reach error (kinematics.leg_ik) naming H_h, S_L and '
    'the offsets - never the parameter that was changed'))
def test_every_rejection_names_a_changed_parameter(params, robot):
    """A rejected in-range combination names at least one of the parameters it changed."""
    @EXAMPLES
    @given(changes=IN_RANGE)
    def check(changes):
        try:
            synthesize(GaitParameters.from_mapping(changes, params), robot)
        except InvalidParameterError as err:
            assert set(err.parameters) & set(changes), (changes, err.parameters)

    check()


NEAR_PAPER = st.fixed_dictionaries({
    'step_length': st.floats(0.4, 0.8), 'single_support_duration': st.floats(0.4, 1.0),
    'double_support_duration': st.floats(0.05, 0.3), 'swing_clearance': st.floats(0.01, 0.1),
    'hip_height': st.floats(0.5, 0.6), 'hip_offset_single': st.floats(0.05, 0.2),
    'hip_offset_double': st.floats(0.05, 0.2)})


def test_near_the_paper_gaits_satisfy_their_constraints(params, robot):
    """Near the paper's gait, accepted gaits meet eqs (2)-(12), (16)-(23) and FK(IK).

    At least a sixth of the 120 examples must be accepted, and every rejection names
    one of the parameters that were changed.
    """
    from biped_gait.model.kinematics import points
    counts = {'accepted': 0, 'rejected': 0}

    @settings(max_examples=120, deadline=None, derandomize=True, database=None)
    @given(NEAR_PAPER)
    def check(changes):
        try:
            r = synthesize(GaitParameters.from_mapping(changes, params), robot)
        except InvalidParameterError as err:
            assert set(err.parameters) & set(changes), (changes, err.parameters)
            counts['rejected'] += 1
            return
        counts['accepted'] += 1
        g = r.gait
        p = g.parameters
        sw, hip = g.swing, g.hip
        assert abs(sw.position(sw.t_m)[1] - p.swing_clearance) <= 1e-9
        assert abs(sw.position(p.single_support_duration)[0] - p.step_length / 2) <= 1e-9
        assert abs(hip.double(p.double_support_duration, 1)[0] - p.hip_velocity_start) <= 1e-9
        assert abs(hip.single(p.single_support_duration)[0] - p.hip_offset_double) <= 1e-9
        s = g.sample(np.linspace(0.0, g.step_duration, 100, endpoint=False))
        pts = points(s.theta, robot, s.stance_tip)
        assert np.max(np.abs(pts['swing_tip'] - s.swing_tip)) <= 1e-9

    check()
    assert counts['accepted'] >= (counts['accepted'] + counts['rejected']) / 6, counts
