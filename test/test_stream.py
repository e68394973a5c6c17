"""Streaming logic of the gait server, without ROS: ticks, horizon, switches, stop/start."""

import numpy as np
import pytest

from biped_gait.gait.parameters import GaitParameters
from biped_gait.gait.setpoints import PreparedGait, stick_figure
from biped_gait.gait.stream import GaitStream, HOLD_SETTLE_TIME, Segment, stamp_ns
from biped_gait.gait.synthesis import synthesize
from biped_gait.model.joints import Phase

RATE = 500
FIELDS = ('positions', 'velocities', 'accelerations', 'efforts')


@pytest.fixture(scope='module')
def other_gait(params, robot):
    """A different feasible gait: shorter steps, faster single support."""
    changed = GaitParameters.from_mapping(
        {'step_length': 0.64, 'single_support_duration': 0.55}, params)
    return synthesize(changed, robot).gait


@pytest.fixture(scope='module')
def prepared(gait):
    """The default gait prepared at RATE."""
    return PreparedGait(gait, RATE)


def assert_integrates(sp, rate, tol=1e-4):
    """Positions are the integral of the velocities (trapezoid), no jump anywhere."""
    h = 1.0 / rate
    step = np.diff(sp.positions, axis=0) - 0.5 * h * (sp.velocities[1:] + sp.velocities[:-1])
    assert np.abs(step).max() < tol
    dv = np.diff(sp.velocities, axis=0) - 0.5 * h * (sp.accelerations[1:]
                                                     + sp.accelerations[:-1])
    # Accelerations jump at phase changes of the gait itself: bound, not integrate.
    assert np.abs(dv).max() < 100.0 * h


def test_tick_maps_to_gait_time(gait, prepared):
    """Tick k of a fresh stream is the gait sampled at k / rate, over several cycles."""
    stream = GaitStream(prepared)
    ticks = 3 * prepared.cycle_ticks + 17
    sp = stream.setpoints(0, ticks)
    ref = gait.sample(np.arange(ticks) / RATE)
    assert np.array_equal(sp.tick, np.arange(ticks))
    for name in FIELDS:
        np.testing.assert_allclose(getattr(sp, name), getattr(ref, name), atol=1e-9)
    np.testing.assert_allclose(sp.com, ref.com, atol=1e-12)
    np.testing.assert_allclose(sp.zmp, ref.zmp, atol=1e-12)
    np.testing.assert_allclose(sp.stance_tip, ref.stance_tip[:, 0], atol=1e-12)
    assert np.array_equal(sp.stance, ref.stance) and np.array_equal(sp.phase, ref.phase)


def test_world_x_advances_per_cycle(gait, prepared):
    """One cycle later the joints repeat and the body is S_L further forward."""
    n = prepared.cycle_ticks
    sp = GaitStream(prepared).setpoints(0, 2 * n)
    np.testing.assert_allclose(sp.positions[n:], sp.positions[:n], atol=1e-12)
    np.testing.assert_allclose(sp.com[n:, 0] - sp.com[:n, 0], gait.parameters.step_length)


def test_continuous_across_cycle_boundaries(prepared):
    """Positions integrate the velocities across many cycle boundaries."""
    assert_integrates(GaitStream(prepared).setpoints(0, 4 * prepared.cycle_ticks + 3), RATE)


def test_horizon_rows_are_future_samples(gait, prepared):
    """The message of tick k holds the gait at (k + j) / rate, j = 0 .. horizon."""
    horizon = 10
    stream = GaitStream(prepared, horizon=horizon)
    first, count = 1390, 32          # spans the cycle boundary at 1400
    window = stream.window(first, count)
    assert len(window) == count + horizon
    for i in (0, 9, count - 1):
        ref = gait.sample((first + i + np.arange(horizon + 1)) / RATE)
        np.testing.assert_allclose(window.positions[i:i + horizon + 1], ref.positions,
                                   atol=1e-9)
        np.testing.assert_allclose(window.velocities[i:i + horizon + 1], ref.velocities,
                                   atol=1e-9)


def test_non_integer_cycle_is_sampled_exactly(gait):
    """At a rate where a cycle is not whole ticks, tick k is still the gait at k / rate."""
    rate = 333
    prepared = PreparedGait(gait, rate)
    assert not prepared.periodic
    stream = GaitStream(prepared, horizon=5)
    ticks = np.arange(300, 1500)
    sp = stream.setpoints(300, len(ticks))
    ref = gait.sample(ticks / rate)
    np.testing.assert_allclose(sp.positions, ref.positions, atol=1e-9)
    np.testing.assert_allclose(sp.com, ref.com, atol=1e-12)


def test_switch_at_step_boundary(gait, other_gait, prepared):
    """A switch lands on the first step boundary after ``earliest``, nothing before changes."""
    stream = GaitStream(prepared)
    before = stream.setpoints(0, 2000)
    step_ticks = round(gait.step_duration * RATE)
    tick = stream.switch_gait(PreparedGait(other_gait, RATE), 400)
    assert tick == 2 * step_ticks
    after = stream.setpoints(0, 2000)
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(after, name)[:tick], getattr(before, name)[:tick])
    # At the switch tick the stream still equals the old gait (pos, vel, acc).
    for name in ('positions', 'velocities', 'accelerations'):
        np.testing.assert_allclose(getattr(after, name)[tick], getattr(before, name)[tick],
                                   atol=1e-9)
    assert np.array_equal(after.tick, np.arange(2000))


def test_switch_is_continuous_and_blend_ends_at_new_gait(gait, other_gait, prepared):
    """Across a switch positions and velocities are continuous; after the blend it is the new gait.

    The new gait enters at the step of the same stance leg, with its stance tip where the
    old gait put it.
    """
    stream = GaitStream(prepared)
    tick = stream.switch_gait(PreparedGait(other_gait, RATE), 900)
    step = round(tick / (gait.step_duration * RATE))      # old gait's step index
    sp = stream.setpoints(0, tick + 3 * round(other_gait.cycle_duration * RATE))
    assert_integrates(sp, RATE)
    assert sp.stance[tick] == step % 2
    assert sp.stance_tip[tick] == pytest.approx(step * gait.step_advance)
    blend_end = tick + int(np.ceil(other_gait.parameters.single_support_duration * RATE))
    later = np.arange(blend_end, len(sp))
    times = (step % 2) * other_gait.step_duration + (later - tick) / RATE
    ref = other_gait.sample(times)
    for name in FIELDS:
        np.testing.assert_allclose(getattr(sp, name)[later], getattr(ref, name), atol=1e-9)
    offset = step * gait.step_advance - (step % 2) * other_gait.step_advance
    np.testing.assert_allclose(sp.com[later], ref.com + [offset, 0.0], atol=1e-12)
    # During the blend the setpoints differ from the new gait (the blend is not a no-op).
    blend_ticks = np.arange(tick, blend_end)
    ref_blend = other_gait.sample((step % 2) * other_gait.step_duration
                                  + (blend_ticks - tick) / RATE)
    assert np.abs(sp.positions[blend_ticks] - ref_blend.positions).max() > 1e-3


def test_second_switch_replaces_a_pending_one(gait, other_gait, prepared):
    """A request before a pending switch was reached replaces it; ticks stay one each."""
    stream = GaitStream(prepared)
    first = stream.switch_gait(PreparedGait(other_gait, RATE), 100)
    second = stream.switch_gait(prepared, 200)
    assert second == first
    sp = stream.setpoints(0, 3000)
    assert np.array_equal(sp.tick, np.arange(3000))
    ref = gait.sample(np.arange(3000) / RATE)
    np.testing.assert_allclose(sp.positions, ref.positions, atol=1e-9)


def test_stop_holds_final_posture(gait, prepared):
    """Stop finishes the step, then holds its final posture with zero velocity."""
    stream = GaitStream(prepared)
    step_ticks = round(gait.step_duration * RATE)
    tick = stream.stop(10)
    assert tick == step_ticks
    settle = int(np.ceil(HOLD_SETTLE_TIME * RATE))
    sp = stream.setpoints(0, tick + settle + 500)
    assert_integrates(sp, RATE)
    end = gait.sample(np.array([gait.step_duration]))
    held = sp.positions[tick + settle:]
    np.testing.assert_allclose(held, np.broadcast_to(sp.positions[tick], held.shape), atol=1e-12)
    np.testing.assert_allclose(sp.positions[tick], end.positions[0], atol=1e-9)
    assert np.all(sp.velocities[tick + settle:] == 0.0)
    assert np.all(sp.accelerations[tick + settle:] == 0.0)
    assert np.all(sp.phase[tick:] == Phase.DOUBLE_SUPPORT)
    np.testing.assert_allclose(sp.zmp[tick:], sp.com[tick:, 0])
    assert np.all(np.isfinite(sp.efforts[tick:])) and np.abs(sp.efforts[tick]).max() > 1.0
    assert stream.stop(tick + 50) is None


def test_start_after_stop_walks_on(gait, prepared):
    """Start from the hold walks the next step, continuously, from where the body stands."""
    stream = GaitStream(prepared)
    stop = stream.stop(10)
    start = stream.start(stop + 400)
    assert start == stop + 400
    sp = stream.setpoints(0, start + 2000)
    assert_integrates(sp, RATE)
    later = np.arange(start + round(gait.parameters.single_support_duration * RATE) + 1,
                      len(sp))
    ref = gait.sample(gait.step_duration + (later - start) / RATE)   # step 1: right stance
    np.testing.assert_allclose(sp.positions[later], ref.positions, atol=1e-9)
    np.testing.assert_allclose(sp.stance_tip[later], ref.stance_tip[:, 0], atol=1e-12)
    assert stream.start(start + 10) is None


def test_start_cancels_pending_stop(gait, prepared):
    """A start before a pending stop was reached cancels it: the gait goes on unchanged."""
    stream = GaitStream(prepared)
    stream.stop(10)
    assert stream.start(20) == 20
    sp = stream.setpoints(0, 2000)
    np.testing.assert_allclose(sp.positions, gait.sample(np.arange(2000) / RATE).positions,
                               atol=1e-9)


def test_switch_while_stopped_is_used_on_start(gait, other_gait, prepared):
    """A gait accepted while holding changes nothing until start, then is walked."""
    stream = GaitStream(prepared, running=False)
    held = stream.setpoints(0, 100)
    assert np.all(held.velocities == 0.0)
    np.testing.assert_allclose(held.positions[0], gait.sample(np.zeros(1)).positions[0])
    assert stream.switch_gait(PreparedGait(other_gait, RATE), 50) is None
    np.testing.assert_array_equal(stream.setpoints(0, 300).positions[:300],
                                  np.broadcast_to(held.positions[0], (300, 6)))
    start = stream.start(300)
    sp = stream.setpoints(0, start + 1500)
    assert_integrates(sp, RATE)
    later = np.arange(start + round(other_gait.parameters.single_support_duration * RATE) + 1,
                      len(sp))
    ref = other_gait.sample((later - start) / RATE)
    np.testing.assert_allclose(sp.positions[later], ref.positions, atol=1e-9)


def test_prune_keeps_future_values(other_gait, prepared):
    """Pruning old segments does not change the setpoints of later ticks."""
    stream = GaitStream(prepared)
    tick = stream.switch_gait(PreparedGait(other_gait, RATE), 100)
    before = stream.setpoints(tick + 5, 500)
    stream.prune(tick + 5)
    assert len(stream.segments) == 1
    after = stream.setpoints(tick + 5, 500)
    np.testing.assert_array_equal(after.positions, before.positions)


def test_blend_boundary_conditions():
    """The blend starts at (d0, d1, d2) and ends at exactly zero."""
    rng = np.random.default_rng(1)
    d0, d1, d2 = rng.normal(size=(3, 6))
    blend = Segment.blended(100, None, 1000.0, 0.4, d0, d1, d2, np.array([0.1, -0.2]))
    pos, vel, acc, com = blend.offsets(np.array([100, 500, 600]), 1000.0)
    np.testing.assert_allclose([pos[0], vel[0], acc[0]], [d0, d1, d2], atol=1e-12)
    np.testing.assert_allclose(com[0], [0.1, -0.2])
    for array in (pos, vel, acc, com):
        assert np.all(array[1:] == 0.0)
    pos, _, _, _ = blend.offsets(np.array([499]), 1000.0)
    assert np.abs(pos).max() < 1e-6


def test_stamps_are_exact():
    """Setpoint times are t0 + k / rate to the nanosecond, with no drift."""
    t0 = 1_700_000_000_123_456_789
    assert stamp_ns(t0, 0, 500) == t0
    assert stamp_ns(t0, 1, 500) == t0 + 2_000_000
    assert stamp_ns(t0, 10 ** 9, 1000) == t0 + 10 ** 15
    assert stamp_ns(t0, 3, 300) == t0 + 10_000_000


def test_stick_figure_matches_gait(gait, robot):
    """Forward kinematics of the streamed joints puts the hip and tips where the gait says."""
    samples = gait.sample(np.array([0.1, 0.65, 0.9]))
    for i in range(3):
        figure = stick_figure(samples.positions[i], samples.stance[i],
                              samples.stance_tip[i, 0], robot)
        np.testing.assert_allclose(figure['hip'], samples.hip[i], atol=1e-9)
        np.testing.assert_allclose(figure['swing_tip'], samples.swing_tip[i], atol=1e-9)
