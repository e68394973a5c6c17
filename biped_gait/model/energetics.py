"""Energetics of a gait: joint power, mechanical work and cost of transport.

Joint power P_j = tau_j q_j' [W] for joint torques tau [N m] and joint velocities
q' [rad/s]. The mechanical work of a step counts positive and negative work
alike (motors are not assumed to regenerate): W = sum_j int |P_j| dt [J]. The
mechanical cost of transport is W / (M g d) for the distance d travelled [-].
"""

from dataclasses import dataclass
from typing import Dict, Sequence

import numpy as np


@dataclass(frozen=True)
class Energetics:
    """Energetic summary of one step.

    Attributes:
        work: mechanical work sum_j int |tau_j q_j'| dt [J].
        cost_of_transport: work / (M g d) [-].
        peak_power: joint name -> max |tau q'| [W].
    """

    work: float
    cost_of_transport: float
    peak_power: Dict[str, float]


def energetics(t: np.ndarray, tau: np.ndarray, qdot: np.ndarray, names: Sequence[str],
               mass: float, gravity: float, distance: float) -> Energetics:
    """Work, cost of transport and peak powers from sampled torques and velocities.

    Args:
        t: sample times [s], increasing, (N,).
        tau: joint torques [N m], (N, J).
        qdot: joint velocities [rad/s], (N, J).
        names: the J joint names.
        mass: total mass M [kg].
        gravity: g [m/s^2].
        distance: d [m] travelled over t.
    """
    power = np.abs(tau * qdot)
    work = float(np.sum(np.trapezoid(power, t, axis=0)))
    peaks = power.max(axis=0)
    return Energetics(work=work, cost_of_transport=work / (mass * gravity * distance),
                      peak_power={n: float(p) for n, p in zip(names, peaks)})
