"""The one declaration style of node parameters (``biped_gait.ros.param_specs``)."""

import importlib

import pytest

rclpy = pytest.importorskip('rclpy')

from rcl_interfaces.msg import ParameterType  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from biped_gait.ros import param_specs  # noqa: E402
from biped_gait.ros.param_specs import (check_parameters, declare_parameters,  # noqa: E402
                                        NodeParameter)

GAIN = NodeParameter(2.0, 'a gain [1/s]', True, (0.0, 10.0))
COUNT = NodeParameter(4, 'a count', limits=(1, 8))
MODE = NodeParameter('a', 'a mode', choices=('a', 'b'))
FIELDS = NodeParameter(('x', 'y'), 'fields', choices=('x', 'y', 'z'), required=('x',))
PATTERNS = NodeParameter((), 'patterns')
HEIGHT = NodeParameter(1.0, 'a height [m]', True, (0.5, 2.0), alternatives=('auto',))


@pytest.fixture(scope='module')
def context():
    """An rclpy context of its own for the in-process nodes."""
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.shutdown(context=ctx)


def test_float_parameter_accepts_an_integer_inside_the_range():
    """Float parameter accepts an integer inside the range."""
    assert GAIN.check('gain', 3) is None


def test_float_parameter_rejection_names_parameter_and_range():
    """Float parameter rejection names parameter and range."""
    reason = GAIN.check('gain', 11.0)
    assert 'gain' in reason and '[0, 10]' in reason


def test_non_finite_number_is_rejected():
    """Non finite number is rejected."""
    assert 'finite' in GAIN.check('gain', float('nan'))


def test_integer_parameter_rejects_a_double():
    """Integer parameter rejects a double."""
    assert 'not an integer' in COUNT.check('count', 4.0)


def test_bool_is_not_a_number():
    """Bool is not a number."""
    assert COUNT.check('count', True) is not None and GAIN.check('gain', True) is not None


def test_string_choice_rejection_lists_the_choices():
    """String choice rejection lists the choices."""
    reason = MODE.check('mode', 'c')
    assert 'mode' in reason and 'a, b' in reason


def test_string_array_element_outside_the_choices_is_rejected():
    """String array element outside the choices is rejected."""
    assert "'w'" in FIELDS.check('fields', ['x', 'w'])


def test_string_array_must_hold_the_required_elements():
    """String array must hold the required elements."""
    assert 'must include x' in FIELDS.check('fields', ['y'])


def test_string_array_must_not_repeat_an_element():
    """String array must not repeat an element."""
    assert 'repeats' in FIELDS.check('fields', ['x', 'x'])


def test_string_array_rejects_a_plain_string():
    """String array rejects a plain string."""
    assert 'string array' in FIELDS.check('fields', 'x')


def test_alternative_string_is_accepted_for_a_number():
    """Alternative string is accepted for a number."""
    assert HEIGHT.check('height', 'auto') is None and HEIGHT.check('height', 'x') is not None


def test_descriptor_carries_the_range_of_the_type():
    """Descriptor carries the range of the type."""
    assert GAIN.descriptor().floating_point_range[0].to_value == 10.0
    assert COUNT.descriptor().integer_range[0].to_value == 8


def test_descriptor_read_only_unless_dynamic():
    """Descriptor read only unless dynamic."""
    assert COUNT.descriptor().read_only and not GAIN.descriptor().read_only


def test_descriptor_of_an_array_is_typed():
    """Descriptor of an array is typed."""
    assert FIELDS.descriptor().type == ParameterType.PARAMETER_STRING_ARRAY


def test_with_default_keeps_the_limits():
    """With default keeps the limits."""
    other = COUNT.with_default(2)
    assert other.default == 2 and other.limits == COUNT.limits


TABLE = {'gain': GAIN, 'count': COUNT, 'mode': MODE, 'fields': FIELDS, 'patterns': PATTERNS,
         'height': HEIGHT}


def test_check_parameters_names_an_unknown_parameter():
    """Check parameters names an unknown parameter."""
    result = check_parameters(TABLE, [Parameter('nope', value=1)])
    assert not result.successful and result.reason.startswith('nope')


def test_check_parameters_reports_the_first_failure():
    """Check parameters reports the first failure."""
    result = check_parameters(TABLE, [Parameter('gain', value=1.0),
                                      Parameter('count', value=99)])
    assert not result.successful and result.reason.startswith('count')


def _node(context, overrides=()):
    from rclpy.node import Node
    node = Node('param_specs_test', context=context, parameter_overrides=list(overrides))
    node.add_on_set_parameters_callback(lambda ps: check_parameters(TABLE, ps))
    return node


def test_declare_parameters_returns_defaults_with_arrays_as_tuples(context):
    """Declare parameters returns defaults with arrays as tuples."""
    node = _node(context)
    try:
        values = declare_parameters(node, TABLE)
    finally:
        node.destroy_node()
    assert values == {'gain': 2.0, 'count': 4, 'mode': 'a', 'fields': ('x', 'y'),
                      'patterns': (), 'height': 1.0}


def test_declare_parameters_rejects_a_bad_launch_value_by_name(context):
    """Declare parameters rejects a bad launch value by name."""
    node = _node(context, [Parameter('count', value=99)])
    try:
        with pytest.raises(rclpy.exceptions.InvalidParameterValueException, match='count'):
            declare_parameters(node, TABLE)
    finally:
        node.destroy_node()


def test_declare_parameters_takes_a_launch_array(context):
    """Declare parameters takes a launch array."""
    node = _node(context, [Parameter('patterns', value=['/a', '/b'])])
    try:
        values = declare_parameters(node, TABLE)
    finally:
        node.destroy_node()
    assert values['patterns'] == ('/a', '/b')


NODE_MODULES = ('biped_gait.ros.gait_server', 'biped_gait.ros.biped_sim',
                'biped_gait.ros.recorder')


def _tables():
    tables = {}
    for name in NODE_MODULES:
        module = importlib.import_module(name)
        table = getattr(module, 'PARAMETERS', None)
        if table is not None:
            tables[name] = table
    return tables


def test_every_node_declares_a_parameter_table():
    """Every node declares a parameter table."""
    assert set(_tables()) == set(NODE_MODULES)


def test_a_parameter_two_nodes_declare_has_one_type():
    """A parameter two nodes declare has one type."""
    seen = {}
    for module, table in _tables().items():
        for name, spec in table.items():
            seen.setdefault(name, set()).add((spec.type_name, module))
    mixed = {name: kinds for name, kinds in seen.items()
             if len({kind for kind, _ in kinds}) > 1}
    assert not mixed


def test_shared_declarations_are_node_parameters():
    """Shared declarations are node parameters."""
    for name in ('CONTROL_RATE', 'FRAME_ID', 'ROBOT', 'BAG_DIR', 'MAX_BAG_DURATION',
                 'MAX_BAG_SIZE'):
        assert isinstance(getattr(param_specs, name), NodeParameter)
