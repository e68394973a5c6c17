"""The compiled fast paths of the paper engine against the numpy reference.

The kernels of :mod:`biped_gait.sim.sim_kernels` must reproduce the reference
(:class:`~biped_gait.model.dynamics.Dynamics`, ``HybridSimulator(fast=False)``,
``TrackingController.reference_torques``, ``SetpointTrack(fast=False)``) to 1e-10
on random states, and whole walks must give the same events, touchdowns within
1e-9 s. Skipped without numba (the reference is then the only path).
"""

from dataclasses import replace

import numpy as np
import pytest

from biped_gait.gait.parameters import default_parameters
from biped_gait.gait.synthesis import synthesize
from biped_gait.model.dynamics import Dynamics
from biped_gait.model.jit import kernels, model_vector
from biped_gait.model.joints import SupportLeg
from biped_gait.model.robot import load_robot
from biped_gait.sim.controller import ControllerGains, Setpoint, TrackingController
from biped_gait.sim.setpoint_sources import SetpointTrack
from biped_gait.sim.sim_types import ContactMode, EventKind, SimulatorConfig
from biped_gait.sim.simulator import HybridSimulator

pytestmark = pytest.mark.skipif(kernels() is None, reason='compiled kernels unavailable (numba '
                                'missing or BIPED_GAIT_JIT=0)')

TOL = 1e-10


@pytest.fixture(scope='module', params=('paper', 'rabbit'))
def model(request):
    """(robot, reference Dynamics, kernels, packed model vector) per preset robot."""
    robot = load_robot(request.param)
    return robot, Dynamics(robot), kernels(True), model_vector(robot)


def _states(seed: int, count: int = 20):
    """Random postures near and far from the walking ones, rates, forces and torques."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield (rng.uniform(-1.5, 1.5, 5), rng.uniform(-4, 4, 5), rng.uniform(-80, 80, 5),
               rng.uniform(-30, 30, 5))


def _close(actual, expected, scale=1.0):
    np.testing.assert_allclose(actual, expected, rtol=0, atol=TOL * max(1.0, scale))


def test_mass_coriolis_gravity_match(model):
    """D, H and G of the kernels equal the reference on random states."""
    _, dyn, kern, mv = model
    d, h, g = np.empty((5, 5)), np.empty(5), np.empty(5)
    for th, w, _, _ in _states(1):
        kern.mass_matrix(mv, th, d)
        kern.coriolis(mv, th, w, h)
        kern.gravity(mv, th, g)
        _close(d, dyn.mass_matrix(th))
        _close(h, dyn.coriolis(th, w))
        _close(g, dyn.gravity(th))


def test_inverse_dynamics_matches(model):
    """T_theta = D theta'' + H + G of the kernel equals Dynamics.inverse."""
    _, dyn, kern, mv = model
    out = np.empty(5)
    for th, w, _, dd in _states(2):
        kern.inverse(mv, th, w, dd, out)
        ref = dyn.inverse(th, w, dd)
        _close(out, ref, np.max(np.abs(ref)))


def test_forward_single_and_double_support_match(model):
    """(A1) and (A2) accelerations and tip multipliers equal the reference."""
    _, dyn, kern, mv = model
    acc, lam = np.empty(5), np.empty(2)
    for th, w, t, _ in _states(3):
        assert kern.forward(mv, th, w, t, False, acc, lam)
        ref = dyn.forward_single(th, w, t)
        _close(acc, ref, np.max(np.abs(ref)))
        assert kern.forward(mv, th, w, t, True, acc, lam)
        ref_acc, ref_lam = dyn.forward_double(th, w, t)
        _close(acc, ref_acc, np.max(np.abs(ref_acc)))
        _close(lam, ref_lam, np.max(np.abs(ref_lam)))


def test_impact_map_matches(model):
    """theta'+ of (A3) from the kernel equals Dynamics.impact."""
    _, dyn, kern, mv = model
    out = np.empty(5)
    for th, w, _, _ in _states(4):
        assert kern.impact(mv, th, w, out)
        _close(out, dyn.impact(th, w))


def test_stance_force_matches(model):
    """The stance-tip ground force by Newton's law equals Dynamics.stance_force."""
    _, dyn, kern, mv = model
    out = np.empty(2)
    for th, w, t, dd in _states(5):
        front = t[:2]
        kern.stance_force(mv, th, w, dd, front, out)
        ref = dyn.stance_force(th, w, dd, front)
        _close(out, ref, np.max(np.abs(ref)))


def test_simulator_stage_functions_match_the_reference(model):
    """RK4 step, (A1)/(A2) and the DS projection of a fast simulator equal fast=False's."""
    robot = model[0]
    fast, ref = HybridSimulator(robot, fast=True), HybridSimulator(robot, fast=False)
    assert fast.fast and not ref.fast
    for th, w, t, _ in _states(6, 10):
        for double in (False, True):
            a, lam = fast._accel(th, w, t, double)
            ra, rlam = ref._accel(th, w, t, double)
            _close(a, ra, np.max(np.abs(ra)))
            if double:
                _close(lam, rlam, np.max(np.abs(rlam)))
            for got, want in zip(fast._rk4(th, w, t, 5e-4, double),
                                 ref._rk4(th, w, t, 5e-4, double)):
                _close(got, want)
    gait_like = np.array([0.25, 0.05, 0.0, -0.3, -0.45])
    for sim in (fast, ref):
        sim.reset(gait_like, np.array([0.5, -0.2, 0.1, 0.3, 0.4]), SupportLeg.LEFT,
                  ContactMode.DOUBLE)
        sim.front_x += 1e-3                      # off the constraint: the projection acts
        sim._project()
    _close(fast.theta, ref.theta)
    _close(fast.dtheta, ref.dtheta)


@pytest.mark.parametrize('double', (False, True))
@pytest.mark.parametrize('stance', tuple(SupportLeg))
def test_controller_torques_match_the_reference(model, stance, double):
    """The controller kernel equals reference_torques, with and without streamed effort."""
    robot = model[0]
    gains = ControllerGains(kp=[2500, 1800, 900, 2500, 3000], kd=[100, 80, 60, 100, 120],
                            torque_limit=[150, 200, 90, 150, 200, 90])
    ctrl = TrackingController(robot, gains, fast=True)
    rng = np.random.default_rng(7 + int(stance) + 2 * double)
    clipped = 0
    for th, w, _, _ in _states(8, 15):
        sp = Setpoint(rng.uniform(-0.6, 0.6, 6), rng.uniform(-2, 2, 6), rng.uniform(-9, 9, 6),
                      rng.uniform(-60, 60, 6))
        ff = Setpoint(rng.uniform(-0.6, 0.6, 6), rng.uniform(-2, 2, 6), rng.uniform(-9, 9, 6))
        for feedforward in (None, ff, Setpoint.hold(sp.positions)):
            got = ctrl.torques(th, w, stance, double, sp, feedforward)
            want = ctrl.reference_torques(th, w, stance, double, sp, feedforward)
            _close(got, want, np.max(np.abs(want)))
            clipped += int(np.any(np.abs(want) >= gains.torque_limit))
    assert clipped > 0                           # the clip was exercised


def test_setpoint_track_interpolation_matches(gait_and_track):
    """The compiled Hermite interpolation of SetpointTrack equals its numpy code."""
    gait, _ = gait_and_track
    s = gait.sample(np.arange(0, 1.5, 0.002))
    args = (s.time, np.array(s.positions), np.array(s.velocities), np.array(s.accelerations))
    for efforts in (np.array(s.efforts), None):
        fast = SetpointTrack(*args, efforts, fast=True)
        ref = SetpointTrack(*args, efforts, fast=False)
        for t in np.random.default_rng(9).uniform(-0.1, 1.6, 300):
            a, b = fast(t), ref(t)
            for name in ('positions', 'velocities', 'accelerations', 'efforts'):
                x, y = getattr(a, name), getattr(b, name)
                assert (x is None) == (y is None)
                if x is not None:
                    _close(x, y, np.max(np.abs(y)))
                    assert not x.flags.writeable
            assert a.planned == b.planned


@pytest.fixture(scope='module')
def gait_and_track():
    """The paper gait and 8 steps of its setpoints at 1 kHz."""
    gait = synthesize(default_parameters()).gait
    return gait, SetpointTrack.from_gait(gait, 8 * gait.step_duration + 0.1, rate=1000.0)


def _walk(fast: bool, track, robot, duration: float, rate: float,
          config: SimulatorConfig = SimulatorConfig(), perturb=None):
    sim = HybridSimulator(robot, config=config, fast=fast)
    sim.reset_from_setpoint(track(0.0))
    if perturb is not None:
        sim.dtheta = sim.dtheta + perturb
    events = []
    for _ in range(int(round(duration * rate))):
        events += sim.advance(track, 1.0 / rate)
    return sim, events


def _same_walk(a, b):
    (sim_a, ev_a), (sim_b, ev_b) = a, b
    assert [(e.kind, e.tip) for e in ev_a] == [(e.kind, e.tip) for e in ev_b]
    times_a = np.array([e.time for e in ev_a])
    times_b = np.array([e.time for e in ev_b])
    np.testing.assert_allclose(times_a, times_b, rtol=0, atol=1e-9)
    assert sim_a.steps == sim_b.steps
    assert sim_a.fallen == sim_b.fallen
    np.testing.assert_allclose(sim_a.theta, sim_b.theta, rtol=0, atol=1e-8)
    np.testing.assert_allclose(sim_a.dtheta, sim_b.dtheta, rtol=0, atol=1e-7)


@pytest.mark.parametrize('rate', (1000.0, 500.0))
def test_walk_events_match_the_reference(gait_and_track, rate):
    """Eight steps: same events in the same order, touchdowns and liftoffs within 1e-9 s."""
    gait, track = gait_and_track
    duration = 8 * gait.step_duration
    fast = _walk(True, track, gait.robot, duration, rate)
    ref = _walk(False, track, gait.robot, duration, rate)
    touchdowns = [e for e in fast[1] if e.kind == EventKind.TOUCHDOWN]
    assert len(touchdowns) >= 7 and not fast[0].fallen
    _same_walk(fast, ref)


def test_slip_and_fall_match_the_reference(gait_and_track):
    """Low friction (slip events) and a kicked start that falls: same events and times."""
    gait, track = gait_and_track
    slippery = SimulatorConfig(friction_coefficient=0.2)
    fast = _walk(True, track, gait.robot, 1.5, 1000.0, slippery)
    assert any(e.kind == EventKind.SLIP for e in fast[1])
    _same_walk(fast, _walk(False, track, gait.robot, 1.5, 1000.0, slippery))
    kick = np.array([0.0, 0.0, 4.0, 0.0, 0.0])
    weak = replace(SimulatorConfig(), fall_torso_tilt=0.3)
    fast = _walk(True, track, gait.robot, 1.0, 1000.0, weak, kick)
    assert fast[0].fallen
    _same_walk(fast, _walk(False, track, gait.robot, 1.0, 1000.0, weak, kick))


def test_stream_stop_hold_matches_the_reference(gait_and_track):
    """After the stream's end (the damped hold, model feedforward) both paths agree."""
    gait, _ = gait_and_track
    short = SetpointTrack.from_gait(gait, 0.9, rate=500.0)
    _same_walk(_walk(True, short, gait.robot, 1.4, 500.0),
               _walk(False, short, gait.robot, 1.4, 500.0))


def test_held_torques_walk_matches_the_reference(gait_and_track):
    """Given (zero) torques from mid-swing: the passive fall is the same on both paths."""
    gait, track = gait_and_track
    s = gait.sample([0.1])
    runs = []
    for fast in (True, False):
        sim = HybridSimulator(gait.robot, fast=fast)
        sim.reset(s.theta[0], s.dtheta[0], SupportLeg.LEFT, time=0.1)
        events = []
        while not sim.fallen and sim.time < 1.0:
            events += sim.advance(track, 2e-3, torque=np.zeros(6))
        runs.append((sim, events))
    assert runs[0][0].fallen
    _same_walk(*runs)
