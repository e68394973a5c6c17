"""Node parameters declared once: default, description and range for descriptor and check.

Every node of the package declares its parameters the same way: a table name ->
:class:`NodeParameter`, declared by :func:`declare_parameters` and checked by
:func:`check_parameters` in the node's on-set callback (registered before the
declaration, so launch overrides are checked too). A :class:`NodeParameter` gives
both the ``ParameterDescriptor`` (so ``ros2 param describe`` shows the limits:
``floating_point_range`` for numbers with a floating-point default, ``integer_range``
for integers) and the check, from the same limits. rclpy itself enforces a range only
for a value of the range's type (a double against ``floating_point_range``); the
check covers integer overrides of a floating-point parameter too (``kp:=2500``) and
names the parameter and the limit. Parameters that two nodes share are declared here
once (:data:`CONTROL_RATE`, ...), so they have one type everywhere.
"""

import dataclasses
from dataclasses import dataclass
import math
from typing import Any, Dict, Iterable, Mapping, Optional, Tuple

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.parameter import Parameter

from biped_gait.bag.split import DEFAULT_MAX_BAG_DURATION, DEFAULT_MAX_BAG_SIZE

#: Largest value of an int64 parameter (``integer_range`` upper bound "no limit").
INT64_MAX = 2 ** 63 - 1
#: Largest ``max_bag_duration`` [s] (a year).
MAX_BAG_DURATION_LIMIT = 365 * 24 * 3600.0
#: Largest ``max_bag_size`` [bytes].
MAX_BAG_SIZE_LIMIT = INT64_MAX


@dataclass(frozen=True)
class NodeParameter:
    """One node parameter.

    Attributes:
        default: the value when not set; its type is the parameter's type: a float
            default accepts integer and floating-point values, a tuple of strings makes
            a string array; a default among ``alternatives`` (``'auto'``) takes the
            type of ``limits``.
        description: what it is, with its unit.
        dynamic: settable at run time (else read-only: set at launch).
        limits: closed range ``(minimum, maximum)`` of a number, or None.
        choices: the accepted values of a string (of each element of a string array),
            or empty (any string).
        required: elements a string array must contain.
        alternatives: strings accepted in place of a number (``'auto'``).
        constraints: more words for the descriptor's ``additional_constraints``.
    """

    default: Any
    description: str
    dynamic: bool = False
    limits: Optional[Tuple[float, float]] = None
    choices: Tuple[str, ...] = ()
    required: Tuple[str, ...] = ()
    alternatives: Tuple[str, ...] = ()
    constraints: str = ''

    @property
    def _typed_default(self) -> Any:
        """The default, or (when the default is one of ``alternatives``) the lower limit."""
        if isinstance(self.default, str) and self.default in self.alternatives \
                and self.limits is not None:
            return self.limits[0]
        return self.default

    @property
    def floating(self) -> bool:
        """A floating-point parameter (accepts integers too)."""
        return isinstance(self._typed_default, float)

    @property
    def integer(self) -> bool:
        """An integer parameter."""
        value = self._typed_default
        return isinstance(value, int) and not isinstance(value, bool)

    @property
    def array(self) -> bool:
        """A string-array parameter."""
        return isinstance(self.default, tuple)

    @property
    def type_name(self) -> str:
        """The parameter's type in words (``double``, ``integer``, ``string array``...)."""
        if self.array:
            return 'string array'
        return {bool: 'bool', int: 'integer', float: 'double', str: 'string'}[
            type(self._typed_default)]

    def with_default(self, default: Any, description: Optional[str] = None
                     ) -> 'NodeParameter':
        """The same declaration with another default (and description)."""
        return dataclasses.replace(self, default=default,
                                   description=description or self.description)

    def range_text(self) -> str:
        """The limits as text (``[0, 1e+06]``), or ''."""
        if self.limits is None:
            return ''
        low, high = self.limits
        return f'[{low:g}, {high:g}]' if self.floating else f'[{low}, {high}]'

    def constraint_text(self) -> str:
        """The accepted values in words ('' when any value of the type is)."""
        words = []
        if self.limits is not None:
            words.append(f'range {self.range_text()}')
        if self.alternatives:
            words.append('or ' + ' or '.join(repr(a) for a in self.alternatives))
        if self.choices:
            words.append(('each one of ' if self.array else 'one of ')
                         + ', '.join(self.choices))
        if self.required:
            words.append('must include ' + ', '.join(self.required))
        if self.constraints:
            words.append(self.constraints)
        return '; '.join(words)

    def descriptor(self) -> ParameterDescriptor:
        """The descriptor to declare the parameter with (range, read-only, typing)."""
        text = self.description
        constraint = self.constraint_text()
        if constraint:
            text += f'; {constraint}'
        text += '' if self.dynamic else ' (read-only: set at launch)'
        descriptor = ParameterDescriptor(
            description=text, read_only=not self.dynamic,
            dynamic_typing=self.floating or bool(self.alternatives))
        if self.array:
            descriptor.type = ParameterType.PARAMETER_STRING_ARRAY
        if self.limits is not None and self.floating:
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=float(self.limits[0]), to_value=float(self.limits[1]), step=0.0)]
        elif self.limits is not None and self.integer:
            descriptor.integer_range = [IntegerRange(
                from_value=int(self.limits[0]), to_value=int(self.limits[1]), step=1)]
        descriptor.additional_constraints = constraint
        return descriptor

    def check(self, name: str, value: Any) -> Optional[str]:
        """Why ``value`` is not acceptable for parameter ``name``, or None if it is.

        Args:
            name: the parameter's name (put into the reason).
            value: the value to check.

        Returns:
            None, or the reason naming the parameter, the value and the limit.
        """
        if isinstance(value, str) and value in self.alternatives:
            return None
        if self.array:
            return self._check_array(name, value)
        if self.floating:
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                return f'{name}: {value!r} is not a finite number'
        elif self.integer:
            if isinstance(value, bool) or not isinstance(value, int):
                return f'{name}: {value!r} is not an integer'
        elif type(value) is not type(self.default):
            return f'{name}: {value!r} is not a {self.type_name}'
        if self.limits is not None and not self.limits[0] <= value <= self.limits[1]:
            return f'{name}: {value!r} is outside the range {self.range_text()}'
        if self.choices and value not in self.choices:
            return f'{name}: {value!r} is not one of {", ".join(self.choices)}'
        return None

    def _check_array(self, name: str, value: Any) -> Optional[str]:
        if value is None and not self.default:
            return None                 # declared by type, without a value: empty
        if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)) \
                or not all(isinstance(v, str) for v in value):
            return f'{name}: {value!r} is not a string array'
        for item in value:
            if self.choices and item not in self.choices:
                return f'{name}: unknown element {item!r}: each must be one of ' \
                       f'{", ".join(self.choices)}'
        if self.choices and len(set(value)) != len(value):
            return f'{name}: {list(value)!r} repeats an element'
        missing = [r for r in self.required if r not in value]
        if missing:
            return f'{name}: {list(value)!r} must include {", ".join(missing)}'
        return None


#: name -> declaration: the parameter table of a node.
ParameterTable = Mapping[str, NodeParameter]


def declare_parameters(node: Any, table: ParameterTable) -> Dict[str, Any]:
    """Declare every parameter of ``table`` on ``node``; return the values.

    The node's on-set callback (:func:`check_parameters`) must be registered first: it
    checks the launch values as they are declared. A string array comes back as a
    tuple.

    Args:
        node: the ``rclpy.node.Node``.
        table: the node's declarations.

    Returns:
        name -> value (launch override or default).
    """
    values = {}
    for name, spec in table.items():
        default: Any = spec.default
        if spec.array:
            # rclpy cannot infer the type of an empty list: give the type instead
            default = list(default) if default else Parameter.Type.STRING_ARRAY
        value = node.declare_parameter(name, default, spec.descriptor()).value
        values[name] = tuple(value or ()) if spec.array else value
    return values


def check_parameters(table: ParameterTable, parameters: Iterable[Any]
                     ) -> SetParametersResult:
    """Check changed parameters against ``table`` (for an on-set callback).

    Args:
        table: the node's declarations.
        parameters: the ``rclpy.parameter.Parameter`` objects being set.

    Returns:
        A successful result, or the first failure, whose reason names the parameter and
        the violated limit (an undeclared name is "unknown parameter").
    """
    for param in parameters:
        spec = table.get(param.name)
        if spec is None:
            return SetParametersResult(successful=False,
                                       reason=f'{param.name}: unknown parameter')
        reason = spec.check(param.name, param.value)
        if reason is not None:
            return SetParametersResult(successful=False, reason=reason)
    return SetParametersResult(successful=True)


# -- parameters two or more nodes declare: one declaration, one type ------------------
#: Stream and simulation rate [Hz] (``gait_server`` and ``biped_sim``).
CONTROL_RATE = NodeParameter(500, 'control rate [Hz]: one setpoint (and one simulated '
                                  'control period) per tick', limits=(1, 1000))
#: World frame of the Cartesian topics.
FRAME_ID = NodeParameter('odom', 'world frame of the Cartesian topics (x forward, z up)')
#: Robot model.
ROBOT = NodeParameter('paper', "robot model: 'paper' (Table I), a name in config/robots/ or "
                               'a YAML path')
#: Bag directory (each node gives its own default with :meth:`NodeParameter.with_default`).
BAG_DIR = NodeParameter('bags/recording', 'bag directory (a new sibling if it exists)')
#: Bag split by duration.
MAX_BAG_DURATION = NodeParameter(
    float(DEFAULT_MAX_BAG_DURATION), 'split the bag into a new file after this long [s] of '
    'log time (0 = never)', limits=(0.0, MAX_BAG_DURATION_LIMIT))
#: Bag split by size.
MAX_BAG_SIZE = NodeParameter(
    DEFAULT_MAX_BAG_SIZE, 'split the bag into a new file at this size [bytes] (0 = never)',
    limits=(0, MAX_BAG_SIZE_LIMIT))
