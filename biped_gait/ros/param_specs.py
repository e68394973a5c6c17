"""Node parameters declared once: default, description and range for descriptor and check.

A :class:`NodeParameter` gives both the ``ParameterDescriptor`` a node declares (so
``ros2 param describe`` shows the limits: ``floating_point_range`` for numbers with a
floating-point default, ``integer_range`` for integers) and the check its on-set
callback applies (:meth:`NodeParameter.check`), from the same limits. rclpy itself
enforces a range only for a value of the range's type (a double against
``floating_point_range``); the check covers integer overrides of a floating-point
parameter too (``kp:=2500``) and names the parameter and the limit.
"""

from dataclasses import dataclass
import math
from typing import Any, Optional, Tuple

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

#: Largest value of an int64 parameter (``integer_range`` upper bound "no limit").
INT64_MAX = 2 ** 63 - 1


@dataclass(frozen=True)
class NodeParameter:
    """One node parameter.

    Attributes:
        default: the value when not set; its type is the parameter's type (a float
            default accepts integer and floating-point values).
        description: what it is, with its unit.
        dynamic: settable at run time (else read-only: set at launch).
        limits: closed range ``(minimum, maximum)`` of a number, or None.
        choices: the accepted values of a string, or empty (any string).
    """

    default: Any
    description: str
    dynamic: bool = False
    limits: Optional[Tuple[float, float]] = None
    choices: Tuple[str, ...] = ()

    @property
    def floating(self) -> bool:
        """A floating-point parameter (accepts integers too)."""
        return isinstance(self.default, float)

    @property
    def integer(self) -> bool:
        """An integer parameter."""
        return isinstance(self.default, int) and not isinstance(self.default, bool)

    def range_text(self) -> str:
        """The limits as text (``[0, 1e+06]``), or ''."""
        if self.limits is None:
            return ''
        low, high = self.limits
        return f'[{low:g}, {high:g}]' if self.floating else f'[{low}, {high}]'

    def descriptor(self) -> ParameterDescriptor:
        """The descriptor to declare the parameter with (range, read-only, typing)."""
        text = self.description
        if self.limits is not None:
            text += f'; range {self.range_text()}'
        if self.choices:
            text += f'; one of {", ".join(self.choices)}'
        text += '' if self.dynamic else ' (read-only: set at launch)'
        descriptor = ParameterDescriptor(description=text, read_only=not self.dynamic,
                                         dynamic_typing=self.floating)
        if self.limits is not None and self.floating:
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=float(self.limits[0]), to_value=float(self.limits[1]), step=0.0)]
        elif self.limits is not None and self.integer:
            descriptor.integer_range = [IntegerRange(
                from_value=int(self.limits[0]), to_value=int(self.limits[1]), step=1)]
        if self.choices:
            descriptor.additional_constraints = f'one of {", ".join(self.choices)}'
        return descriptor

    def check(self, name: str, value: Any) -> Optional[str]:
        """Why ``value`` is not acceptable for parameter ``name``, or None if it is.

        Args:
            name: the parameter's name (put into the reason).
            value: the value to check.

        Returns:
            None, or the reason naming the parameter, the value and the limit.
        """
        if self.floating:
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                return f'{name}: {value!r} is not a finite number'
        elif self.integer:
            if isinstance(value, bool) or not isinstance(value, int):
                return f'{name}: {value!r} is not an integer'
        elif type(value) is not type(self.default):
            return f'{name}: {value!r} is not a {type(self.default).__name__}'
        if self.limits is not None and not self.limits[0] <= value <= self.limits[1]:
            return f'{name}: {value!r} is outside the range {self.range_text()}'
        if self.choices and value not in self.choices:
            return f'{name}: {value!r} is not one of {", ".join(self.choices)}'
        return None
