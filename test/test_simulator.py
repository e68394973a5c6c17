"""The hybrid simulator and its controller: integrator accuracy, events, and walking the plan.

Bounds asserted here for both robot presets (measured values in brackets, paper gait;
RABBIT's tracking and DS margin bounds are in TRACKING and DS_MARGIN; 500 Hz control
and stream, RK4 at 2 kHz):

* passive 5-link chain hanging from the pinned tip, 1 s: |E - E0| / |E0| < 1e-7
  [3.4e-9]; passive collapse from mid-swing until the fall: < 1e-10 [2e-13];
  passive double support, 0.2 s: < 1e-9 [2e-12]; RK4 order 4 +/- 0.3 [3.99];
* walking 20 steps: no fall, no slip, touchdowns within 3 ms of the plan
  [1.3 ms], velocity jumps < 0.5 rad/s [0.19], max hip/knee error < 1e-3 rad
  [1.6e-4], DS centre of pressure > 0.1 m inside the support segment [0.158],
  |F_x/F_y| < mu [0.31 < 0.8].
"""

import numpy as np
import pytest

from biped_gait.gait.parameters import default_parameters
from biped_gait.gait.synthesis import synthesize
from biped_gait.model.dynamics import Dynamics
from biped_gait.model.joints import actuation_matrix, SupportLeg
from biped_gait.model.kinematics import swing_tip_jacobian
from biped_gait.sim.controller import ControllerGains, Setpoint, TrackingController
from biped_gait.sim.setpoint_sources import BlendedSetpoints, SetpointTrack
from biped_gait.sim.sim_types import ContactMode, EventKind, SimulatorConfig
from biped_gait.sim.simulator import HybridSimulator

RATE = 500.0           # control and stream rate [Hz], the node's default
STEPS = 20
#: Max hip/knee tracking error [rad] per preset (measured: paper 1.6e-4, RABBIT 1.6e-3,
#: at the touchdowns: RABBIT's heavier legs load the PD loop more).
TRACKING = {'paper_five_link': 1e-3, 'rabbit': 3e-3}
#: Min DS centre-of-pressure margin [m] per preset (measured: paper 0.158; RABBIT 0.106
#: up to the planned end of DS and 0.047 at the liftoff tick 2 ms after it, when the
#: setpoint is already single support while both tips are still down).
DS_MARGIN = {'paper_five_link': 0.1, 'rabbit': 0.04}


@pytest.fixture(scope='module')
def gait(robot):
    """The default gait of each robot preset."""
    return synthesize(default_parameters(), robot).gait


@pytest.fixture(scope='module')
def track(gait):
    """The planned setpoints of 20 steps (and a margin) at the stream rate."""
    return SetpointTrack.from_gait(gait, STEPS * gait.step_duration + 0.2, rate=RATE)


def _energy(dyn: Dynamics, theta: np.ndarray, dtheta: np.ndarray) -> float:
    return float(dyn.kinetic_energy(theta, dtheta) + dyn.potential_energy(theta))


def _walk(sim: HybridSimulator, track: SetpointTrack, until: float):
    """Run the sim at RATE until ``until`` [s]; return events and per-tick records."""
    events, errors, margins, ratios = [], [], [], []
    while sim.time < until - 1e-9 and not sim.fallen:
        events += sim.advance(track, 1.0 / RATE)
        err, _ = sim.controller.tracking_error(sim.theta, sim.dtheta, sim.stance,
                                               track(sim.time))
        errors.append((sim.time, float(np.max(np.abs(err[[0, 1, 3, 4]])))))
        state = sim.snapshot()
        if state.mode == ContactMode.DOUBLE and not state.fallen:
            rear, front = sorted([state.left_tip[0], state.right_tip[0]])
            margins.append(min(state.cop - rear, front - state.cop))
        for force in (state.left_force, state.right_force):
            if force[1] > 0:
                ratios.append(abs(force[0] / force[1]))
    return events, np.array(errors), np.array(margins), np.array(ratios)


def test_accelerations_match_the_dynamics_model(gait):
    """The simulator's fast (A1)/(A2) equal Dynamics.forward_single/forward_double."""
    sim = HybridSimulator(gait.robot)
    rng = np.random.default_rng(1)
    for _ in range(5):
        th, w, t = rng.uniform(-1, 1, 5), rng.uniform(-3, 3, 5), rng.uniform(-50, 50, 5)
        acc, _ = sim._accel(th, w, t, False)
        np.testing.assert_allclose(acc, sim.dynamics.forward_single(th, w, t), atol=1e-10)
        acc, lam = sim._accel(th, w, t, True)
        ref_acc, ref_lam = sim.dynamics.forward_double(th, w, t)
        np.testing.assert_allclose(acc, ref_acc, atol=1e-10)
        np.testing.assert_allclose(lam, ref_lam, atol=1e-9)


def test_passive_single_support_conserves_energy(gait):
    """RK4 at 2 kHz keeps the energy of a passive chain hanging from the tip to 1e-7 over 1 s."""
    sim = HybridSimulator(gait.robot)
    theta = np.pi + np.array([0.3, -0.2, 0.25, 0.1, -0.3])
    dtheta = np.array([1.0, -1.0, 0.5, 1.5, -1.0])
    e0 = _energy(sim.dynamics, theta, dtheta)
    drift = 0.0
    for _ in range(100):
        theta, dtheta = sim.integrate(theta, dtheta, np.zeros(6), 0.01)
        drift = max(drift, abs(_energy(sim.dynamics, theta, dtheta) - e0))
    assert np.max(np.abs(dtheta)) > 1.0          # it did move
    assert drift / abs(e0) < 1e-7


def test_passive_walker_conserves_energy_until_it_falls(gait, track):
    """Unactuated from mid-swing, energy holds (1e-10) until the swing tip scrapes: a fall."""
    sim = HybridSimulator(gait.robot)
    s = gait.sample([0.1])
    sim.reset(s.theta[0], s.dtheta[0], SupportLeg.LEFT, time=0.1)
    e0, drift, events = sim.energy(), 0.0, []
    while not sim.fallen and sim.time < 1.0:
        events += sim.advance(track, 1.0 / RATE, torque=np.zeros(6))
        if not sim.fallen:
            drift = max(drift, abs(sim.energy() - e0))
    assert drift / e0 < 1e-10
    assert [e.kind for e in events][-1] == EventKind.FALL


def test_passive_double_support_conserves_energy(gait):
    """Both tips pinned (A2), unactuated: energy holds to 1e-9 over 0.2 s."""
    sim = HybridSimulator(gait.robot)
    s = gait.sample([0.65])
    e0 = _energy(sim.dynamics, s.theta[0], s.dtheta[0])
    theta, dtheta = sim.integrate(s.theta[0], s.dtheta[0], np.zeros(6), 0.2,
                                  mode=ContactMode.DOUBLE)
    assert abs(_energy(sim.dynamics, theta, dtheta) - e0) / e0 < 1e-9


def test_rk4_converges_with_order_four(gait):
    """Halving the step divides the error by about 16."""
    sim = HybridSimulator(gait.robot)
    s = gait.sample([0.1])
    th, w, tau = s.theta[0], s.dtheta[0], np.zeros(6)
    ref = np.concatenate(sim.integrate(th, w, tau, 0.3, step=2e-3 / 64))
    errors = [np.max(np.abs(np.concatenate(sim.integrate(th, w, tau, 0.3, step=2e-3 / 2 ** k))
                            - ref)) for k in range(4)]
    orders = np.log2(np.array(errors[:-1]) / errors[1:])
    assert np.all(np.abs(orders - 4.0) < 0.3), orders


def test_impact_jump_is_zero_on_the_plan_and_not_when_perturbed(gait, track):
    """Touching down in the planned state gives no jump (A3); a tip moving down gives one."""
    t0 = gait.parameters.single_support_duration
    jumps = []
    for extra in (0.0, 0.2):                   # swing-thigh rate: the tip moves down
        sim = HybridSimulator(gait.robot)
        s = gait.sample([t0])
        sim.reset(s.theta[0], s.dtheta[0] + np.array([0, 0, 0, extra, 0]), SupportLeg.LEFT,
                  time=t0)
        events = sim.advance(track, 1.0 / RATE)
        touchdown = [e for e in events if e.kind == EventKind.TOUCHDOWN]
        assert len(touchdown) == 1 and not sim.fallen
        assert touchdown[0].time == pytest.approx(t0, abs=1e-3)
        jumps.append(touchdown[0].values['velocity_jump'])
        jac = swing_tip_jacobian(sim.theta, gait.robot)
        np.testing.assert_allclose(jac @ sim.dtheta, 0.0, atol=1e-9)   # tips at rest after
    assert jumps[0] < 1e-6
    assert jumps[1] > 0.05


def test_zero_gains_and_no_feedforward_fall(gait, track):
    """Without torques the sim does not follow the plan: it reports a fall within 1 s."""
    silent = SetpointTrack(track.times, track.positions, track.velocities,
                           track.accelerations, np.zeros_like(track.efforts))
    controller = TrackingController(gait.robot, ControllerGains(kp=0.0, kd=0.0))
    sim = HybridSimulator(gait.robot, controller)
    sim.reset_from_setpoint(silent(0.0))
    events, _, _, _ = _walk(sim, silent, 1.0)
    falls = [e for e in events if e.kind == EventKind.FALL]
    assert sim.fallen and len(falls) == 1 and falls[0].time < 1.0
    frozen = sim.snapshot()
    sim.advance(silent, 0.1)
    np.testing.assert_array_equal(sim.theta, frozen.theta)        # no integration after a fall
    assert sim.time == pytest.approx(frozen.time + 0.1)


def test_walks_the_default_gait_twenty_steps(gait, track):
    """Default gains on the planned stream: 20 steps, timing, ZMP, friction, tracking."""
    sim = HybridSimulator(gait.robot)
    sim.reset_from_setpoint(track(0.0))
    assert sim.mode == ContactMode.DOUBLE      # t = 0: both tips down, the rear one lifts
    duration = STEPS * gait.step_duration
    events, errors, margins, ratios = _walk(sim, track, duration)
    kinds = [e.kind for e in events]
    assert not sim.fallen
    assert EventKind.SLIP not in kinds
    touchdowns = [e for e in events if e.kind == EventKind.TOUCHDOWN]
    assert len(touchdowns) == STEPS
    planned = np.arange(STEPS) * gait.step_duration + gait.parameters.single_support_duration
    timing = np.array([e.time for e in touchdowns]) - planned
    assert np.max(np.abs(timing)) < 3e-3, timing
    assert max(e.values['velocity_jump'] for e in touchdowns) < 0.5
    np.testing.assert_allclose([e.values['x'] for e in touchdowns],
                               (np.arange(STEPS) + 1) * gait.step_advance, atol=2e-3)
    assert kinds.count(EventKind.LIFTOFF) == STEPS + 1 - (kinds[-1] == EventKind.TOUCHDOWN)
    assert np.max(errors[:, 1]) < TRACKING[gait.robot.name]
    assert np.min(margins) > DS_MARGIN[gait.robot.name]
    assert np.max(ratios) < gait.parameters.friction_coefficient
    front = max(sim.snapshot().left_tip[0], sim.snapshot().right_tip[0])
    assert front == pytest.approx(STEPS * gait.step_advance, abs=1e-3)


def test_perturbed_start_is_pulled_back(gait, track):
    """A perturbed mid-swing state (0.05 rad, 0.5 rad/s) recovers and keeps walking."""
    sim = HybridSimulator(gait.robot)
    rng = np.random.default_rng(0)
    s = gait.sample([0.1])
    sim.reset(s.theta[0] + 0.05 * rng.uniform(-1, 1, 5),
              s.dtheta[0] + 0.5 * rng.uniform(-1, 1, 5), SupportLeg.LEFT, time=0.1)
    events, errors, _, _ = _walk(sim, track, 3.0)
    assert not sim.fallen
    assert sum(e.kind == EventKind.TOUCHDOWN for e in events) == 4
    assert np.max(errors[:10, 1]) > 1e-2                  # it was perturbed
    assert np.max(errors[errors[:, 0] > 2.0, 1]) < TRACKING[gait.robot.name]   # pulled back


def test_low_friction_reports_slip(gait, track):
    """A friction coefficient below the gait's |F_x/F_y| (0.31) gives slip events."""
    sim = HybridSimulator(gait.robot, config=SimulatorConfig(friction_coefficient=0.2))
    sim.reset_from_setpoint(track(0.0))
    events, _, _, _ = _walk(sim, track, 1.0)
    slips = [e for e in events if e.kind == EventKind.SLIP]
    assert slips and all(e.values['friction_ratio'] > 0.2 for e in slips)


def test_reset_from_setpoint_infers_the_contact(gait, track):
    """Single support: the lower tip is the stance tip; both down: double support, rear stance."""
    sim = HybridSimulator(gait.robot)
    for t, stance, mode in ((0.3, SupportLeg.LEFT, ContactMode.SINGLE),
                            (1.0, SupportLeg.RIGHT, ContactMode.SINGLE),
                            (0.65, SupportLeg.LEFT, ContactMode.DOUBLE)):
        sim.reset_from_setpoint(track(t), time=t)
        assert (sim.stance, sim.mode) == (stance, mode)
        np.testing.assert_allclose(sim.theta, gait.sample([t]).theta[0], atol=1e-9)


def test_controller_zero_gains_zero_feedforward_is_zero_torque(gait):
    """No gains and a zero effort give exactly zero torque whatever the error."""
    ctl = TrackingController(gait.robot, ControllerGains(kp=0.0, kd=0.0))
    sp = Setpoint(np.full(6, 0.3), np.ones(6), np.ones(6), np.zeros(6))
    for double in (False, True):
        tau = ctl.torques(np.full(5, 0.1), np.zeros(5), SupportLeg.LEFT, double, sp)
        np.testing.assert_array_equal(tau, np.zeros(6))


def test_controller_maps_generalised_forces_and_clips(gait):
    """P v reproduces v through B (single support) or B tau + J^T mu (double); limits clip."""
    ctl = TrackingController(gait.robot, ControllerGains(torque_limit=5.0))
    theta = gait.sample([0.65]).theta[0]
    v = np.array([3.0, -2.0, 1.0, 4.0, -1.0])
    for stance in SupportLeg:
        p = ctl.force_map(theta, stance, False)
        np.testing.assert_allclose(actuation_matrix(stance, False) @ (p @ v), v, atol=1e-12)
        p = ctl.force_map(theta, stance, True)
        residual = v - actuation_matrix(stance, True) @ (p @ v)
        jt = swing_tip_jacobian(theta, gait.robot).T
        mu = np.linalg.lstsq(jt, residual, rcond=None)[0]
        np.testing.assert_allclose(jt @ mu, residual, atol=1e-9)
    sp = Setpoint(np.zeros(6), np.zeros(6), np.zeros(6), np.full(6, 100.0))
    tau = ctl.torques(theta, np.zeros(5), SupportLeg.LEFT, False, sp)
    assert np.max(np.abs(tau)) == pytest.approx(5.0)


def test_setpoint_track_interpolates_the_plan(gait, track):
    """Cubic Hermite on the 500 Hz stream is within 1e-6 rad of the plan between points."""
    t = np.linspace(0.05, 0.55, 37) + 0.0007
    plan = gait.sample(t)
    pos = np.array([track(ti).positions for ti in t])
    vel = np.array([track(ti).velocities for ti in t])
    np.testing.assert_allclose(pos, plan.positions, atol=1e-6)
    np.testing.assert_allclose(vel, plan.velocities, atol=1e-3)


def test_snapshot_is_read_only(gait, track):
    """Snapshots cannot be changed behind the simulator's back."""
    sim = HybridSimulator(gait.robot)
    sim.reset_from_setpoint(track(0.3), time=0.3)
    state = sim.snapshot()
    with pytest.raises(ValueError):
        state.theta[0] = 1.0
    assert state.left_force[1] > 0 and state.right_force[1] == 0


def test_a_stream_that_stops_is_held_with_damping(gait, track):
    """Past the last point the setpoint comes to rest: mid-swing, the biped stands still."""
    stop = int(round(2.3 * RATE))                          # right stance, mid single support
    cut = SetpointTrack(track.times[:stop], track.positions[:stop], track.velocities[:stop],
                        track.accelerations[:stop], track.efforts[:stop])
    assert not cut(3.0).planned and cut(3.0).efforts is None
    sim = HybridSimulator(gait.robot)
    sim.reset_from_setpoint(track(0.0))
    events, _, _, _ = _walk(sim, cut, 3.5)
    assert not sim.fallen, [e.message for e in events if e.kind == EventKind.FALL]
    assert np.max(np.abs(sim.dtheta)) < 0.05
    np.testing.assert_allclose(sim.snapshot().positions, cut(3.5).positions, atol=0.02)


def test_blend_is_continuous(track):
    """A blend starts on the first source, ends on the second, and is not a planned setpoint."""
    hold = Setpoint.hold(np.array(track.positions[100]))
    blend = BlendedSetpoints(lambda t: hold, track, 1.0, 0.5)
    np.testing.assert_allclose(blend(1.0).positions, hold.positions)
    np.testing.assert_allclose(blend(1.0 + 1e-9).velocities, 0.0, atol=1e-6)
    np.testing.assert_allclose(blend(1.5).positions, track(1.5).positions)
    assert not blend(1.2).planned and blend(1.6).planned
    before, after = blend(1.25 - 1e-6), blend(1.25 + 1e-6)
    np.testing.assert_allclose(before.positions, after.positions, atol=1e-4)
