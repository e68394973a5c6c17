"""gait_server's parameter table and the screening of a change, without a node."""

import pytest

pytest.importorskip('rclpy')

from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParametersAtomically  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from biped_gait.gait.parameters import AUTO, PARAMETER_SPECS  # noqa: E402
from biped_gait.ros import conversions, diagnostics  # noqa: E402
from biped_gait.ros.gait_server_parameters import (normalise, PARAMETERS,  # noqa: E402
                                                   request_changes, screen)


def test_the_table_holds_every_gait_stream_and_threshold_parameter():
    """Gait parameters, stream-format parameters and thresholds are all declared."""
    names = set(PARAMETERS)
    assert set(PARAMETER_SPECS) <= names
    assert set(conversions.STREAM_PARAMETERS) <= names
    assert set(diagnostics.GAIT_SERVER_THRESHOLDS) <= names


def test_only_the_gait_parameters_are_dynamic():
    """Gait parameters can be set at run time; the node parameters are read-only."""
    dynamic = {name for name, spec in PARAMETERS.items() if spec.dynamic}
    assert dynamic == set(PARAMETER_SPECS)


def test_an_auto_gait_parameter_is_a_double_that_takes_auto():
    """A gait parameter with 'auto' (default 'auto' included) is a double, or 'auto'."""
    for name, spec in PARAMETER_SPECS.items():
        declared = PARAMETERS[name]
        assert declared.type_name == 'double', name
        assert declared.check(name, 0.5 * (spec.minimum + spec.maximum)) is None, name
        assert (declared.check(name, AUTO) is None) == spec.auto, name


def test_gait_descriptor_carries_the_spec_range():
    """describe_parameters shows each gait parameter's range from PARAMETER_SPECS."""
    for name, spec in PARAMETER_SPECS.items():
        (limits,) = PARAMETERS[name].descriptor().floating_point_range
        assert (limits.from_value, limits.to_value) == (spec.minimum, spec.maximum), name


def test_control_rate_and_aux_rate_are_integers():
    """control_rate and aux_rate are integers (the same type as in biped_sim)."""
    assert PARAMETERS['control_rate'].type_name == 'integer'
    assert PARAMETERS['aux_rate'].type_name == 'integer'


def test_normalise_makes_integer_gait_values_doubles():
    """The pre-set callback turns hip_height:=1 into 1.0 and leaves node parameters."""
    out = normalise([Parameter('hip_height', value=1), Parameter('horizon', value=3)])
    assert out[0].type_ == Parameter.Type.DOUBLE and out[0].value == 1.0
    assert out[1].type_ == Parameter.Type.INTEGER


def test_screen_splits_gait_changes_from_checked_node_parameters():
    """Gait values go to the synthesis; a bad node parameter is refused by name."""
    changes, result = screen([Parameter('step_length', value=0.6),
                              Parameter('horizon', value=500)], lambda name: True)
    assert changes == {'step_length': 0.6}
    assert not result.successful and 'horizon' in result.reason


def test_screen_names_an_unknown_parameter():
    """An undeclared name is an unknown parameter; rclpy's own declared ones pass."""
    _, unknown = screen([Parameter('stride', value=0.5)], lambda name: False)
    _, own = screen([Parameter('use_sim_time', value=True)], lambda name: True)
    assert not unknown.successful and unknown.reason.startswith('stride')
    assert own.successful


def test_screen_refuses_to_unset_a_gait_parameter():
    """A gait parameter without a value is refused by name."""
    _, result = screen([Parameter('step_length', Parameter.Type.NOT_SET)], lambda name: True)
    assert not result.successful and 'step_length' in result.reason


@pytest.mark.parametrize('message, name', [
    ([ParameterMsg(name='control_rate', value=ParameterValue(type=2, integer_value=9))],
     'control_rate'),
    ([ParameterMsg(name='step_length', value=ParameterValue(type=99))], 'step_length'),
    ([ParameterMsg(name='step_length', value=ParameterValue())], 'step_length'),
])
def test_request_changes_names_a_bad_request(message, name):
    """A node parameter, an unknown type code or a missing value: ValueError naming it."""
    with pytest.raises(ValueError, match=name):
        request_changes(SetParametersAtomically.Request(parameters=message))


def test_request_changes_reads_the_values():
    """A well-formed request gives name -> value."""
    request = SetParametersAtomically.Request(parameters=[
        Parameter('step_length', value=0.64).to_parameter_msg(),
        Parameter('hip_velocity_start', value=AUTO).to_parameter_msg()])
    assert request_changes(request) == {'step_length': 0.64, 'hip_velocity_start': AUTO}
