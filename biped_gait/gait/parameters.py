"""Gait parameters: names, units, paper symbols and limits, declared once.

The same names are used by the library, the ``biped-gait`` CLI, the YAML file in
``config/gait.yaml`` and the ``gait_server`` ROS node. Limits of single values live
in :data:`PARAMETER_SPECS`; limits of combinations (reach, T_m, ground clearance,
ZMP margin, friction) are checked by :mod:`biped_gait.gait.synthesis`.
"""

from dataclasses import dataclass, fields, replace
import math
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Tuple, Union

import yaml

from biped_gait.exceptions import InvalidParameterError, UnknownParameterError
from biped_gait.resources import config_path

#: The literal accepted in place of a number for parameters chosen by the library.
AUTO = 'auto'


@dataclass(frozen=True)
class ParameterSpec:
    """Declaration of one gait parameter.

    Attributes:
        name: parameter name (library, CLI, YAML and ROS).
        symbol: the paper's symbol.
        unit: SI unit ('-' for none).
        description: one sentence, citing the paper.
        minimum: smallest accepted value (inclusive).
        maximum: largest accepted value (inclusive).
        auto: whether 'auto' (chosen by the library) is accepted.
    """

    name: str
    symbol: str
    unit: str
    description: str
    minimum: float
    maximum: float
    auto: bool = False

    def check(self, value: Any) -> Optional[float]:
        """Return ``value`` as a float (or None for 'auto'), or raise.

        Raises:
            InvalidParameterError: wrong type, not finite, or out of range.
        """
        if self.auto and (value is None or (isinstance(value, str) and value == AUTO)):
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            kinds = 'a number' + (" or 'auto'" if self.auto else '')
            raise InvalidParameterError([self.name], f'must be {kinds}', repr(value))
        value = float(value)
        if not math.isfinite(value):
            raise InvalidParameterError([self.name], 'must be finite', value)
        if value < self.minimum:
            raise InvalidParameterError(
                [self.name], f'must be >= {self.minimum:g} {self.unit}', value, self.minimum)
        if value > self.maximum:
            raise InvalidParameterError(
                [self.name], f'must be <= {self.maximum:g} {self.unit}', value, self.maximum)
        return value


_SPECS = (
    ParameterSpec('step_length', 'S_L', 'm',
                  'Step length S_L: swing tip travel from -S_L/2 to +S_L/2 (eqs 7-8).',
                  0.05, 1.2),
    ParameterSpec('single_support_duration', 'T_S', 's',
                  'Single-support duration T_S (eq 1).', 0.1, 5.0),
    ParameterSpec('double_support_duration', 'T_D', 's',
                  'Double-support duration T_D (eq 13).', 0.01, 2.0),
    ParameterSpec('swing_clearance', 'H_m', 'm',
                  'Maximum swing-tip clearance H_m (eq 5).', 0.001, 0.3),
    ParameterSpec('swing_clearance_x', 'S_m', 'm',
                  'x of the swing tip at maximum clearance S_m (eq 4).', -0.6, 0.6),
    ParameterSpec('hip_height', 'H_h', 'm',
                  'Constant hip height H_h (eqs 14-15); "auto" is chosen for the largest '
                  'double-support margin (see open_parameters).', 0.05, 1.2, auto=True),
    ParameterSpec('hip_offset_single', 'S_s0', 'm',
                  'Hip behind the stance tip at the start of single support S_s0 (eq 16); '
                  '"auto" as for hip_height.', -0.6, 0.6, auto=True),
    ParameterSpec('hip_offset_double', 'S_D0', 'm',
                  'Hip ahead of the stance tip at the start of double support S_D0 (eq 20); '
                  '"auto" as for hip_height.', -0.6, 0.6, auto=True),
    ParameterSpec('hip_velocity_start', 'V_h1', 'm/s',
                  'Hip velocity at the start (and end) of a step V_h1 (eqs 18-19); '
                  '"auto" maximises the double-support ZMP margin.', 0.0, 3.0, auto=True),
    ParameterSpec('hip_velocity_junction', 'V_h2', 'm/s',
                  'Hip velocity at touchdown V_h2 (eqs 22-23); '
                  '"auto" maximises the double-support ZMP margin.', 0.0, 3.0, auto=True),
    ParameterSpec('friction_coefficient', 'mu', '-',
                  'Tip-ground friction coefficient mu: no slip while -mu < F_x/F_y < mu '
                  '(Section 2.1, corrected).',
                  0.05, 2.0),
)

#: Every gait parameter, by name, in a stable order.
PARAMETER_SPECS: Dict[str, ParameterSpec] = {spec.name: spec for spec in _SPECS}


@dataclass(frozen=True)
class GaitParameters:
    """A complete, individually range-checked set of gait parameters.

    Lengths in metres, times in seconds, velocities in m/s, in the step frame of
    the paper (origin at the stance tip, x forward, y up). Parameters whose spec
    allows 'auto' (V_h1, V_h2, H_h, S_s0, S_D0) are None when the library is to
    choose them.
    """

    step_length: float
    single_support_duration: float
    double_support_duration: float
    swing_clearance: float
    swing_clearance_x: float
    hip_height: Optional[float]
    hip_offset_single: Optional[float]
    hip_offset_double: Optional[float]
    hip_velocity_start: Optional[float]
    hip_velocity_junction: Optional[float]
    friction_coefficient: float

    def __post_init__(self) -> None:
        for spec in _SPECS:
            object.__setattr__(self, spec.name, spec.check(getattr(self, spec.name)))

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any],
                     base: Optional['GaitParameters'] = None) -> 'GaitParameters':
        """Build from a name -> value mapping; missing names come from ``base``.

        Raises:
            UnknownParameterError: a name that is not a gait parameter.
            InvalidParameterError: a value of the wrong type or out of range, or a
                missing name with no ``base``.
        """
        for name in values:
            if name not in PARAMETER_SPECS:
                raise UnknownParameterError(name, list(PARAMETER_SPECS))
        if base is None:
            missing = [n for n in PARAMETER_SPECS if n not in values]
            if missing:
                raise InvalidParameterError(missing, 'missing')
            return cls(**{n: values[n] for n in PARAMETER_SPECS})
        return replace(base, **dict(values))

    def as_dict(self) -> Dict[str, Union[float, str]]:
        """Name -> value, with 'auto' for parameters left to the library."""
        return {f.name: (AUTO if getattr(self, f.name) is None else getattr(self, f.name))
                for f in fields(self)}

    @property
    def mean_speed(self) -> float:
        """Mean forward speed [m/s]: S_L/2 per step of T_S + T_D."""
        return 0.5 * self.step_length / (self.single_support_duration
                                         + self.double_support_duration)


def parse_value(name: str, text: str) -> Any:
    """Parse a CLI value (``--set NAME=VALUE``) for parameter ``name``.

    Raises:
        UnknownParameterError: unknown name.
        InvalidParameterError: not a number (or 'auto' where allowed).
    """
    if name not in PARAMETER_SPECS:
        raise UnknownParameterError(name, list(PARAMETER_SPECS))
    spec = PARAMETER_SPECS[name]
    if spec.auto and text.strip() == AUTO:
        return AUTO
    try:
        return float(text)
    except ValueError:
        raise InvalidParameterError([name], 'must be a number' + (
            " or 'auto'" if spec.auto else ''), repr(text)) from None


def read_parameter_file(path: Union[str, Path], node_name: str = 'gait_server') -> Dict[str, Any]:
    """Read the gait parameters of a ROS 2 params file (safe YAML loader).

    Accepts the ``<node>: ros__parameters: {...}`` layout (also ``/**``) or a flat
    mapping. Names that are not gait parameters (node parameters) are ignored.
    """
    with open(path, encoding='utf-8') as stream:
        data = yaml.safe_load(stream) or {}
    if not isinstance(data, dict):
        raise InvalidParameterError([str(path)], 'parameter file must hold a mapping')
    for key in (node_name, '/' + node_name, '/**'):
        section = data.get(key)
        if isinstance(section, dict) and isinstance(section.get('ros__parameters'), dict):
            data = section['ros__parameters']
            break
    return {k: v for k, v in data.items() if k in PARAMETER_SPECS}


def default_parameters() -> GaitParameters:
    """The paper's gait with the documented defaults, from ``config/gait.yaml``."""
    return GaitParameters.from_mapping(read_parameter_file(config_path('gait.yaml')))


def limits_table() -> Tuple[Tuple[str, str, str, float, float, bool], ...]:
    """(name, symbol, unit, minimum, maximum, auto) of every parameter."""
    return tuple((s.name, s.symbol, s.unit, s.minimum, s.maximum, s.auto) for s in _SPECS)
