"""The one interface of a simulation engine, and the registry that picks one by name.

:class:`Engine` is what the simulation loop (:mod:`biped_gait.sim.sim_runtime`), the
benchmarks and the tests call on an engine: start from a setpoint, advance one control
period with the torques held, and report the state, the joints and the events. Both
engines implement it - the paper's hybrid model
(:class:`~biped_gait.sim.simulator.HybridSimulator`, ``'paper'``) and MuJoCo
(:class:`~biped_gait.sim.mujoco_engine.MujocoSimulator`, ``'mujoco'``) - and
:func:`make_engine` builds one from its name (the ``engine`` setting of the runtime and
parameter of ``biped_sim``). Times in simulator seconds, world frame x forward, y up.
"""

from types import MappingProxyType
from typing import Callable, List, Mapping, Optional, Protocol, runtime_checkable, Tuple

import numpy as np

from biped_gait.model.joints import SupportLeg
from biped_gait.model.robot import RobotModel
from biped_gait.sim.controller import Setpoint, TrackingController
from biped_gait.sim.mujoco_engine import MujocoSimulator
from biped_gait.sim.sim_types import (ContactMode, SetpointSource, SimEvent, SimState,
                                      SimulatorConfig)
from biped_gait.sim.simulator import HybridSimulator


@runtime_checkable
class Engine(Protocol):
    """A simulated biped under the tracking controller, advanced one control period at a time.

    Attributes:
        time: simulator time [s] (settable: a reset may move it).
        stance: the stance leg (the rear leg in double support).
        mode: the contact mode.
        stance_x: world x of the stance tip [m].
        fallen: the walk ended with a fall (then the posture is frozen and time still
            advances; the loop may set it after a :class:`SimulationError`).
        steps: integrator steps taken so far.
    """

    time: float
    stance: SupportLeg
    mode: ContactMode
    stance_x: float
    fallen: bool
    steps: int

    def reset_from_setpoint(self, setpoint: Setpoint, time: float = 0.0,
                            x: float = 0.0) -> None:
        """Start at a setpoint's posture and rates at ``time`` [s], the tip at world ``x`` [m].

        The stance leg and contact mode follow from the setpoint
        (:func:`~biped_gait.sim.engine_rules.initial_contact`).
        """

    def advance(self, setpoints: SetpointSource, duration: float,
                torque: Optional[np.ndarray] = None) -> List[SimEvent]:
        """Advance by ``duration`` [s] with torques held; the events, in time order.

        Args:
            setpoints: setpoint at any simulator time (controller and plan rules).
            duration: hold interval [s] (one control period).
            torque: joint torques (6,) [N m] to hold instead of the controller's.

        Raises:
            SimulationError: the state stopped being finite.
        """

    def snapshot(self) -> SimState:
        """The current state, contact forces and centre of pressure (world frame)."""

    def joint_state(self) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Joint positions [rad], velocities [rad/s] and applied torques [N m], (6,) each."""


#: Builds an engine from (robot, controller or None for default gains, config).
EngineFactory = Callable[[RobotModel, Optional[TrackingController], SimulatorConfig], Engine]

#: Engine name -> constructor: the accepted values of the ``engine`` setting.
ENGINES: Mapping[str, EngineFactory] = MappingProxyType({
    'paper': HybridSimulator,
    'mujoco': MujocoSimulator,
})


def make_engine(engine: str, robot: RobotModel,
                controller: Optional[TrackingController] = None,
                config: SimulatorConfig = SimulatorConfig()) -> Engine:
    """The engine named ``engine`` for ``robot``.

    Args:
        engine: a key of :data:`ENGINES` ('paper': the Appendix model (A1)-(A3);
            'mujoco': the MuJoCo model of the same robot).
        robot: the robot model.
        controller: the tracking controller (default gains if None).
        config: integrator, contact and fall settings.

    Returns:
        The engine, at rest in its initial posture.

    Raises:
        ValueError: ``engine`` is not a key of :data:`ENGINES`.
        ImportError: the engine needs a package that is not installed (mujoco).
    """
    factory = ENGINES.get(engine) if isinstance(engine, str) else None
    if factory is None:
        raise ValueError(f'engine must be one of {", ".join(repr(n) for n in ENGINES)}, '
                         f'got {engine!r}')
    return factory(robot, controller, config)
