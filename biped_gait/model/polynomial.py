"""Time polynomials with ascending coefficients and their analytic derivatives."""

from typing import Tuple, Union

import numpy as np


def evaluate(coefficients: np.ndarray, t: np.ndarray, derivative: int = 0) -> np.ndarray:
    """Value of the ``derivative``-th derivative of sum_k c_k t^k at times t.

    Args:
        coefficients: c_0..c_n, ascending powers (units of the value per s^k).
        t: times [s], any shape.
        derivative: 0, 1, 2, ...

    Returns:
        Array of t's shape.
    """
    c = np.asarray(coefficients, dtype=float)
    for _ in range(derivative):
        c = c[1:] * np.arange(1, len(c))
    t = np.asarray(t, dtype=float)
    result = np.zeros_like(t) + (c[-1] if len(c) else 0.0)
    for ck in c[-2::-1]:
        result = result * t + ck
    return result


def evaluate_all(coefficients: np.ndarray, t: np.ndarray) -> Tuple[np.ndarray, ...]:
    """Value, first and second derivatives at times t."""
    return tuple(evaluate(coefficients, t, k) for k in range(3))


def smoothstep(s: Union[float, np.ndarray],
               derivative: int = 0) -> Union[float, np.ndarray]:
    """The quintic smoothstep h(s) = 10 s^3 - 15 s^4 + 6 s^5 (or its derivative in s).

    h rises from h(0) = 0 to h(1) = 1 with h' = h'' = 0 at both ends: the weight of
    every blend between two setpoint sources or offsets (controller and stream).

    Args:
        s: the blend's progress in [0, 1] (unitless; a float or an array).
        derivative: 0, 1 or 2 (d/ds; divide by the blend's duration [s] per order
            for a time derivative).

    Raises:
        ValueError: ``derivative`` not 0, 1 or 2.
    """
    if derivative == 0:
        return s ** 3 * (10 - 15 * s + 6 * s * s)
    if derivative == 1:
        return 30 * s * s * (1 - s) ** 2
    if derivative == 2:
        return 60 * s * (1 - s) * (1 - 2 * s)
    raise ValueError(f'derivative must be 0, 1 or 2, got {derivative}')


def basis_row(t: float, degree: int, derivative: int = 0) -> np.ndarray:
    """Row r with r @ c = d^derivative/dt^derivative (sum_k c_k t^k) at time t."""
    row = np.zeros(degree + 1)
    for k in range(derivative, degree + 1):
        factor = 1.0
        for j in range(derivative):
            factor *= k - j
        row[k] = factor * t ** (k - derivative)
    return row
