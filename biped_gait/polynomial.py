"""Time polynomials with ascending coefficients and their analytic derivatives."""

from typing import Tuple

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


def basis_row(t: float, degree: int, derivative: int = 0) -> np.ndarray:
    """Row r with r @ c = d^derivative/dt^derivative (sum_k c_k t^k) at time t."""
    row = np.zeros(degree + 1)
    for k in range(derivative, degree + 1):
        factor = 1.0
        for j in range(derivative):
            factor *= k - j
        row[k] = factor * t ** (k - derivative)
    return row
