"""Exception tree of biped_gait: one root, subclasses that carry their fields."""

from typing import Optional, Sequence, Tuple


class BipedGaitError(Exception):
    """Root of every error raised by biped_gait."""


class InvalidParameterError(BipedGaitError):
    """A gait or robot parameter (or a combination of them) violates a limit.

    Attributes:
        parameters: names of the parameters involved.
        condition: the violated condition, in words or as an inequality.
        value: the offending value (a number or a short description).
        limit: the limit that was violated.
    """

    def __init__(self, parameters: Sequence[str], condition: str,
                 value: object = None, limit: object = None) -> None:
        self.parameters: Tuple[str, ...] = tuple(parameters)
        self.condition = condition
        self.value = value
        self.limit = limit
        names = ', '.join(self.parameters)
        message = f'{names}: {condition}'
        if value is not None:
            message += f' (value {_fmt(value)}'
            message += f', limit {_fmt(limit)})' if limit is not None else ')'
        super().__init__(message)


class InfeasibleGaitError(InvalidParameterError):
    """A parameter set is valid one value at a time but yields no feasible gait."""


class UnknownParameterError(InvalidParameterError):
    """A parameter name that biped_gait does not know."""

    def __init__(self, name: str, known: Sequence[str]) -> None:
        super().__init__([name], 'unknown parameter name', None, None)
        self.known: Tuple[str, ...] = tuple(known)
        self.args = (f'{name}: unknown parameter name; known: {", ".join(self.known)}',)


class RobotModelError(BipedGaitError):
    """The robot description is malformed or inconsistent."""

    def __init__(self, field: str, problem: str, source: Optional[str] = None) -> None:
        self.field = field
        self.problem = problem
        self.source = source
        where = f' in {source}' if source else ''
        super().__init__(f'robot model{where}: {field}: {problem}')


class SimulationError(BipedGaitError):
    """The simulator cannot continue (state not finite, constraint singular)."""

    def __init__(self, time: float, problem: str) -> None:
        self.time = time
        self.problem = problem
        super().__init__(f'simulation at t={time:.4f} s: {problem}')


class BagError(BipedGaitError):
    """A bag directory cannot be created, written or read."""

    def __init__(self, path: str, problem: str) -> None:
        self.path = path
        self.problem = problem
        super().__init__(f'bag {path}: {problem}')


def _fmt(x: object) -> str:
    if isinstance(x, float):
        return f'{x:.6g}'
    return str(x)
