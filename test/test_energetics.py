"""Energy balance of the planned gait and the energetics in the report."""

import numpy as np
import pytest

from biped_gait.gait.gait import evaluate_step
from biped_gait.model.energetics import energetics
from biped_gait.model.joints import JOINT_NAMES, joint_positions, SupportLeg


def _power(gait, t):
    ev = evaluate_step(gait, t)
    m = ev['motion']
    qdot = joint_positions(m.dtheta, SupportLeg.LEFT)
    return ev, np.sum(ev['tau'] * qdot, axis=1)


def test_motor_work_equals_energy_change_in_single_support(gait):
    """Motor work int sum_j tau_j q_j' dt = change of kinetic + potential energy (SS)."""
    t = np.linspace(0.05, 0.55, 4001)
    ev, power = _power(gait, t)
    m = ev['motion']
    dyn = gait.dynamics
    energy = dyn.kinetic_energy(m.theta, m.dtheta) + dyn.potential_energy(m.theta)
    assert abs(np.trapezoid(power, t) - (energy[-1] - energy[0])) <= 1e-5


def test_net_motor_work_over_a_step_is_zero(gait):
    """A repeatable step with no impact loss returns to the same energy: net work 0."""
    t = np.linspace(0.0, gait.step_duration, 14001)
    _, power = _power(gait, t)
    assert abs(np.trapezoid(power, t)) <= 1e-3


@pytest.fixture(scope='module')
def pinocchio_power(gait, robot):
    """|tau_j q_j'| [W] with pinocchio's torques on 4001 (SS) + 801 (DS) points of a step.

    The torques are those pinocchio's floating-base dynamics needs for the planned motion
    (``helpers/planar_pinocchio.py``). Returns (biped, [(t, power) per phase]).
    """
    pytest.importorskip('pinocchio')
    from helpers.planar_pinocchio import inverse_dynamics, PlanarBiped
    biped = PlanarBiped(robot)
    p = gait.parameters
    phases = []
    for t in (np.linspace(0.0, p.single_support_duration - 1e-9, 4001),
              np.linspace(p.single_support_duration, gait.step_duration - 1e-9, 801)):
        samples = gait.sample(t)
        phases.append((t, np.abs(inverse_dynamics(biped, samples)['tau'] * samples.velocities)))
    return biped, phases


def test_report_work_and_cost_of_transport_from_pinocchio_torques(result, gait,
                                                                  pinocchio_power):
    """Work = sum_j int |tau_j q_j'| dt (pinocchio torques, Simpson per phase), 1e-4 rel.

    The cost of transport divides it by M g S_L/2 with M and g of the URDF's model.
    """
    import pinocchio as pin
    from scipy.integrate import simpson
    biped, phases = pinocchio_power
    work = sum(float(np.sum(simpson(power, x=t, axis=0))) for t, power in phases)
    r = result.report
    assert r.mechanical_work == pytest.approx(work, rel=1e-4)
    mass, gravity = pin.computeTotalMass(biped.model), -biped.model.gravity.linear[2]
    assert r.cost_of_transport == pytest.approx(
        work / (mass * gravity * gait.parameters.step_length / 2), rel=1e-4)


def test_report_peak_powers_from_pinocchio_torques(result, pinocchio_power):
    """Peak |tau_j q_j'| per joint over a cycle (both stances) from pinocchio's torques."""
    _, phases = pinocchio_power
    peak = np.max([power.max(axis=0) for _, power in phases], axis=0)
    peak = np.maximum(peak, peak[[3, 4, 5, 0, 1, 2]])
    got = [result.report.peak_powers[n] for n in JOINT_NAMES]
    np.testing.assert_allclose(got, peak, rtol=1e-3)     # 1 kHz samples vs 5 kHz


def test_energetics_of_constant_power():
    """A joint at constant torque and speed does tau * w * T of work."""
    t = np.linspace(0.0, 2.0, 11)
    e = energetics(t, np.full((11, 1), 3.0), np.full((11, 1), -2.0), ['j'], 1.0, 10.0, 4.0)
    assert abs(e.work - 12.0) <= 1e-12 and e.peak_power == {'j': 6.0}
    assert abs(e.cost_of_transport - 0.3) <= 1e-12
