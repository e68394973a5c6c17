"""Energy balance of the planned gait and the energetics in the report."""

import numpy as np

from biped_gait.energetics import energetics
from biped_gait.gait import evaluate_step
from biped_gait.joints import joint_positions, SupportLeg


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


def test_report_cost_of_transport(result, gait, robot):
    """Cost of transport = absolute work / (M g S_L/2), and positive."""
    r = result.report
    assert r.mechanical_work > 0
    expected = r.mechanical_work / (robot.total_mass * robot.gravity
                                    * gait.parameters.step_length / 2)
    assert abs(r.cost_of_transport - expected) <= 1e-12


def test_energetics_of_constant_power():
    """A joint at constant torque and speed does tau * w * T of work."""
    t = np.linspace(0.0, 2.0, 11)
    e = energetics(t, np.full((11, 1), 3.0), np.full((11, 1), -2.0), ['j'], 1.0, 10.0, 4.0)
    assert abs(e.work - 12.0) <= 1e-12 and e.peak_power == {'j': 6.0}
    assert abs(e.cost_of_transport - 0.3) <= 1e-12
