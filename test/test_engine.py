"""The Engine protocol and its registry: both engines satisfy it and walk through it alone."""

import numpy as np
import pytest

from biped_gait.gait.parameters import default_parameters
from biped_gait.gait.synthesis import synthesize
from biped_gait.model.robot import load_robot
from biped_gait.sim.engine import Engine, ENGINES, make_engine
from biped_gait.sim.mujoco_engine import MujocoSimulator
from biped_gait.sim.mujoco_model import MujocoConfig
from biped_gait.sim.setpoint_sources import SetpointTrack
from biped_gait.sim.sim_types import EventKind, SimulatorConfig
from biped_gait.sim.simulator import HybridSimulator

RATE = 500.0           # control rate [Hz]
STEPS = 2
#: How much earlier than its control period an event may be dated [s]: MuJoCo dates a
#: debounced liftoff when the force first dropped.
DATING = MujocoConfig().liftoff_debounce


def _available(name: str) -> None:
    """Skip a MuJoCo case where mujoco is not installed."""
    if name == 'mujoco':
        pytest.importorskip('mujoco')


@pytest.fixture(scope='module')
def plan():
    """The paper's default gait and its planned setpoints at the control rate."""
    gait = synthesize(default_parameters(), load_robot('paper')).gait
    return gait, SetpointTrack.from_gait(gait, STEPS * gait.step_duration + 0.2, rate=RATE)


def _walk(engine: Engine, track: SetpointTrack, duration: float):
    """Walk ``duration`` [s] using only the members the Engine protocol declares."""
    engine.reset_from_setpoint(track(0.0), time=0.0, x=0.0)
    periods = []
    for _ in range(int(round(duration * RATE))):
        start = engine.time
        events = engine.advance(track, 1.0 / RATE)
        periods.append((start, engine.time, events, engine.snapshot(), engine.joint_state()))
    return periods


@pytest.mark.parametrize('name', sorted(ENGINES))
def test_every_registered_engine_satisfies_the_protocol(name):
    """make_engine builds each registered engine, and it is an Engine."""
    _available(name)
    engine = make_engine(name, load_robot('paper'))
    assert isinstance(engine, Engine)
    assert isinstance(engine, {'paper': HybridSimulator, 'mujoco': MujocoSimulator}[name])


def test_an_object_without_the_engine_methods_is_not_an_engine():
    """The runtime check looks at the members: a state-only object does not pass."""
    class StateOnly:
        time, stance, mode, stance_x, fallen, steps = 0.0, None, None, 0.0, False, 0

    assert not isinstance(StateOnly(), Engine)


@pytest.mark.parametrize('name', sorted(ENGINES))
def test_both_engines_walk_through_the_protocol_alone(plan, name):
    """Through Engine alone: time advances by each period, reports agree, the steps happen."""
    _available(name)
    gait, track = plan
    engine = make_engine(name, gait.robot, None, SimulatorConfig())
    periods = _walk(engine, track, STEPS * gait.step_duration)
    touchdowns = 0
    for start, end, events, state, (positions, velocities, torques) in periods:
        assert end == pytest.approx(start + 1.0 / RATE, abs=1e-9)
        assert state.time == end
        for event in events:
            assert start - DATING - 1e-9 <= event.time <= end + 1e-9
        np.testing.assert_allclose(state.positions, positions, rtol=0, atol=1e-12)
        np.testing.assert_allclose(state.velocities, velocities, rtol=0, atol=1e-12)
        np.testing.assert_allclose(state.torques, torques, rtol=0, atol=0)
        touchdowns += sum(e.kind == EventKind.TOUCHDOWN for e in events)
    assert not engine.fallen and engine.steps > 0
    assert touchdowns == STEPS
    assert periods[-1][3].stance == engine.stance and periods[-1][3].mode == engine.mode


@pytest.mark.parametrize('bad', ('Paper', 'pinocchio', '', None))
def test_make_engine_names_the_parameter_and_the_accepted_values(bad):
    """An unknown engine name is a ValueError naming ``engine`` and every accepted value."""
    with pytest.raises(ValueError) as info:
        make_engine(bad, load_robot('paper'))
    message = str(info.value)
    assert message.startswith('engine must be one of')
    assert all(repr(name) in message for name in ENGINES)
    assert repr(bad) in message
