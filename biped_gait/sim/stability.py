"""Orbital stability of the simulated closed loop: the Poincare return map.

The walking robot under the tracking controller is a hybrid system driven by a
reference that repeats every step (legs exchanged). Its return map P takes the
state x = (theta, theta') (paper labelling, stance tip pinned) at a fixed phase of
a step to the state at the same phase of the next step, through one touchdown
(impact map A3), double support, liftoff and the leg exchange. The section is
:data:`SECTION_PHASE` after the planned liftoff (the plan's step start): there
the robot is in single support, all ten coordinates are free, and the map
passes through exactly one touchdown. Its eigenvalues equal the non-zero ones of
the touchdown-to-touchdown map (the two maps are conjugate by the flow between
the sections; double support, a 3-DOF constrained phase, makes several of them
vanish).

The fixed point x* = P(x*) is found from the planned state by Newton's method on
P(x) - x (Jacobian by central differences of the simulator), which also finds
unstable orbits; the eigenvalues of dP/dx at x* decide: the gait is orbitally
stable under the controller when every |lambda| < 1.
"""

from dataclasses import dataclass
from typing import Optional

import numpy as np

from biped_gait.gait.gait import Gait
from biped_gait.model.joints import SupportLeg
from biped_gait.sim.controller import ControllerGains, TrackingController
from biped_gait.sim.setpoint_sources import SetpointTrack
from biped_gait.sim.sim_types import ContactMode, SimulatorConfig
from biped_gait.sim.simulator import HybridSimulator

#: Section: this long [s] after the plan's step start (single support, after liftoff).
SECTION_PHASE = 0.02
#: Control period of the simulated controller [s] (as biped_sim at 500 Hz).
CONTROL_PERIOD = 1.0 / 500.0


@dataclass(frozen=True)
class StabilityResult:
    """Return map at the fixed point.

    Attributes:
        fixed_point: x* = (theta, theta') (10,) [rad, rad/s] on the section.
        residual: |P(x*) - x*| (inf-norm) after the iterations.
        jacobian: dP/dx at x* (10, 10).
        eigenvalues: of the Jacobian, by decreasing modulus.
        spectral_radius: max |lambda|.
        stable: spectral_radius < 1.
        plan_deviation: |x* - planned state| (inf-norm): how far the simulated orbit
            is from the plan.
    """

    fixed_point: np.ndarray
    residual: float
    jacobian: np.ndarray
    eigenvalues: np.ndarray
    spectral_radius: float
    stable: bool
    plan_deviation: float


class ReturnMap:
    """P(x) of a gait under the simulator and controller (see the module docstring)."""

    def __init__(self, gait: Gait, gains: Optional[ControllerGains] = None,
                 config: Optional[SimulatorConfig] = None) -> None:
        """Prepare the planned setpoints of two steps and the simulator."""
        self.gait = gait
        self.track = SetpointTrack.from_gait(gait, 2 * gait.step_duration + 0.1,
                                             rate=1.0 / CONTROL_PERIOD)
        self.sim = HybridSimulator(gait.robot,
                                   TrackingController(gait.robot, gains or ControllerGains()),
                                   config or SimulatorConfig())
        s = gait.sample([SECTION_PHASE])
        self.planned = np.concatenate([s.theta[0], s.dtheta[0]])

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """State at the section one step later (paper labelling of the new step).

        Raises:
            RuntimeError: the simulated robot fell or did not complete the step.
        """
        sim = self.sim
        sim.reset(x[:5], x[5:], SupportLeg.LEFT, ContactMode.SINGLE, 0.0, SECTION_PHASE)
        end = SECTION_PHASE + self.gait.step_duration
        while sim.time < end - 1e-9:
            sim.advance(self.track, min(CONTROL_PERIOD, end - sim.time))
            if sim.fallen:
                raise RuntimeError(f'the robot fell at t={sim.time:.3f} s')
        if sim.stance != SupportLeg.RIGHT or sim.mode != ContactMode.SINGLE:
            raise RuntimeError('the step did not end in single support on the other leg')
        return np.concatenate([sim.theta, sim.dtheta])


def _jacobian(p: ReturnMap, x: np.ndarray, epsilon: float) -> np.ndarray:
    jac = np.zeros((10, 10))
    for i in range(10):
        dx = np.zeros(10)
        dx[i] = epsilon
        jac[:, i] = (p(x + dx) - p(x - dx)) / (2 * epsilon)
    return jac


def analyse(gait: Gait, gains: Optional[ControllerGains] = None, iterations: int = 8,
            epsilon: float = 1e-6, tolerance: float = 1e-10) -> StabilityResult:
    """Fixed point (Newton), Jacobian (central differences) and eigenvalues of P.

    Raises:
        RuntimeError: a simulated step fails (a fall) near the orbit.
    """
    p = ReturnMap(gait, gains)
    x = p.planned.copy()
    residual = float(np.max(np.abs(p(x) - x)))
    jac = _jacobian(p, x, epsilon)
    for _ in range(iterations):
        if residual < tolerance:
            break
        x = x - np.linalg.solve(jac - np.eye(10), p(x) - x)
        residual = float(np.max(np.abs(p(x) - x)))
        jac = _jacobian(p, x, epsilon)
    eig = np.linalg.eigvals(jac)
    eig = eig[np.argsort(-np.abs(eig))]
    radius = float(np.abs(eig[0]))
    return StabilityResult(fixed_point=x, residual=residual, jacobian=jac, eigenvalues=eig,
                           spectral_radius=radius, stable=radius < 1.0,
                           plan_deviation=float(np.max(np.abs(x - p.planned))))
