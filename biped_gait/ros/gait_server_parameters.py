"""gait_server's parameters: the table of declarations and the screening of a change.

:data:`PARAMETERS` is every parameter the node declares
(:func:`biped_gait.ros.param_specs.declare_parameters`): the gait parameters of
:data:`biped_gait.gait.parameters.PARAMETER_SPECS` (dynamic, defaults from
``config/gait.yaml``, ``'auto'`` where the paper leaves the value to the library), the
read-only node parameters, the stream format of
:data:`biped_gait.ros.conversions.STREAM_PARAMETERS` and the ``diagnostics.*``
thresholds. :func:`screen` sorts a change into gait parameters (validated together by
a synthesis, the node's one path) and the rest (checked against the table);
:func:`request_changes` reads the gait parameters of a ``~/synthesize`` request;
:func:`normalise` is the pre-set callback that makes integers of gait parameters
doubles.
"""

from typing import Any, Callable, Dict, List, Tuple

from rcl_interfaces.msg import SetParametersResult
from rcl_interfaces.srv import SetParametersAtomically
from rclpy.parameter import Parameter

from biped_gait.gait.parameters import AUTO, default_parameters, PARAMETER_SPECS
from biped_gait.ros import conversions, diagnostics, param_specs
from biped_gait.ros.param_specs import check_parameters, NodeParameter

#: Default look-ahead points per streamed message. 10 points are 20 ms at 500 Hz and
#: 10 ms at 1 kHz: longer than the 3-15 ms stalls seen on these VMs, so a
#: JointTrajectoryController keeps interpolating a valid trajectory through a late
#: message. Pre-serialized, the horizon costs the server little (measured at 1 kHz:
#: 21 % of a core with 0 look-ahead points, 26 % with 10, 28 % with 50), but every
#: Python subscriber that deserializes pays ~10 us per point (50 points at 1 kHz
#: saturate a core, rclpy-timing-facts.md): 11 points keep one near 10 % of a core.
DEFAULT_HORIZON = 10
#: Default SCHED_FIFO priority of the stream thread (as ros2_control's controller
#: manager: tried, and a warning if not permitted). On this 2-core VM with other load,
#: at 1 kHz: ~190 ticks in 12 000 later than one period and p99 lateness ~2 ms with
#: normal scheduling; ~30 late and p99 ~0.3 ms with SCHED_FIFO.
DEFAULT_REALTIME_PRIORITY = 50

_GAIT_CONSTRAINT = ('validated together with all gait parameters by a full synthesis; a '
                    'rejected change leaves everything unchanged')


def _gait_parameter(name: str, default: Any) -> NodeParameter:
    """Gait parameter ``name`` as a (dynamic) node parameter; 'auto' where the spec allows it."""
    spec = PARAMETER_SPECS[name]
    return NodeParameter(default, f'{spec.description} [{spec.unit}] (paper symbol '
                                  f'{spec.symbol})', dynamic=True,
                         limits=(spec.minimum, spec.maximum),
                         alternatives=(AUTO,) if spec.auto else (), constraints=_GAIT_CONSTRAINT)


def _stream_parameter(spec: conversions.StreamParameter) -> NodeParameter:
    """A stream-format parameter (:data:`conversions.STREAM_PARAMETERS`) as a node parameter."""
    if spec.array:
        return NodeParameter(tuple(spec.default), spec.description, choices=spec.choices,
                             required=spec.choices[:1])
    return NodeParameter(spec.default, spec.description, choices=spec.choices)


#: Every parameter of the node: name -> declaration (gait parameters dynamic, the rest
#: read-only). The gait parameters' defaults are ``config/gait.yaml``'s.
PARAMETERS: Dict[str, NodeParameter] = {
    'control_rate': param_specs.CONTROL_RATE,
    'horizon': NodeParameter(DEFAULT_HORIZON, 'look-ahead points per joint_trajectory '
                                              'message, spaced 1/control_rate',
                             limits=(0, 200)),
    'frame_id': param_specs.FRAME_ID.with_default(
        'odom', 'frame of ~/zmp, ~/com and ~/markers (x forward, z up)'),
    'autostart': NodeParameter(True, 'walk from start-up (true) or hold the initial posture '
                                     'until ~/start'),
    'realtime_priority': NodeParameter(
        DEFAULT_REALTIME_PRIORITY, 'SCHED_FIFO priority of the stream thread (0: normal '
        'scheduling); needs CAP_SYS_NICE or an rtprio limit, else normal scheduling with a '
        'warning', limits=(0, 99)),
    'aux_rate': NodeParameter(0, 'rate of ~/zmp and ~/com [Hz] (on ticks k with k % '
                                 '(control_rate / aux_rate) == 0); 0 = every tick',
                              limits=(0, 1000)),
    'robot': param_specs.ROBOT,
    **{name: _stream_parameter(spec) for name, spec in conversions.STREAM_PARAMETERS.items()},
    **diagnostics.GAIT_SERVER_THRESHOLDS,
    **{name: _gait_parameter(name, value)
       for name, value in default_parameters().as_dict().items()},
}
#: The read-only parameters (all but the gait parameters).
NODE_PARAMETERS = frozenset(PARAMETERS) - frozenset(PARAMETER_SPECS)


def normalise(parameters: List[Parameter]) -> List[Parameter]:
    """Pre-set callback: integer values of gait parameters become doubles."""
    out = []
    for param in parameters:
        if param.name in PARAMETER_SPECS and param.type_ == Parameter.Type.INTEGER:
            try:
                param = Parameter(param.name, Parameter.Type.DOUBLE, float(param.value))
            except (OverflowError, ValueError):
                pass
        out.append(param)
    return out


def screen(parameters: List[Parameter], declared: Callable[[str], bool]
           ) -> Tuple[Dict[str, Any], SetParametersResult]:
    """Split a change into its gait parameters and check the rest against :data:`PARAMETERS`.

    Args:
        parameters: the parameters being set (an on-set callback's argument).
        declared: whether the node has a parameter of that name (rclpy's own, e.g.
            ``use_sim_time``, pass unchecked).

    Returns:
        The gait parameters' name -> value (for the synthesis) and the result of the
        other parameters: a failure names the parameter (an undeclared one is
        "unknown parameter", a gait parameter without a value is refused).
    """
    changes, others = {}, []
    for param in parameters:
        if param.name in PARAMETER_SPECS:
            if param.type_ == Parameter.Type.NOT_SET:
                return changes, SetParametersResult(
                    successful=False, reason=f'{param.name}: a value is required (cannot be '
                                             'unset)')
            changes[param.name] = param.value
        elif param.name in PARAMETERS or not declared(param.name):
            others.append(param)
    return changes, check_parameters(PARAMETERS, others)


def request_changes(request: SetParametersAtomically.Request) -> Dict[str, Any]:
    """Name -> value of the gait parameters of a ``~/synthesize`` or ``~/validate`` request.

    Raises:
        ValueError: a node parameter, a name given twice, a malformed or missing value,
            or no parameter at all; the message names the parameter.
    """
    changes: Dict[str, Any] = {}
    for msg in request.parameters:
        name = msg.name
        if name in NODE_PARAMETERS:
            raise ValueError(f'{name}: a read-only node parameter, not a gait parameter')
        if name in changes:
            raise ValueError(f'{name}: given twice')
        try:
            param = Parameter.from_parameter_msg(msg)
        except ValueError as err:       # an unknown type code, a value of another type
            raise ValueError(f'{name}: malformed value ({err})') from err
        if param.type_ == Parameter.Type.NOT_SET:
            raise ValueError(f'{name}: no value given')
        changes[name] = param.value
    if not changes:
        raise ValueError('no parameters given: name at least one gait parameter')
    return changes
