"""The vocabulary both engines share: contact mode, events, settings and the state snapshot.

:class:`SimulatorConfig` holds the integrator, contact and fall settings of the paper
engine (:mod:`biped_gait.sim.simulator`), whose fall, friction and plan-contact
settings the MuJoCo engine (:mod:`biped_gait.sim.mujoco_engine`) applies too; every
engine reports :class:`SimEvent` records and :class:`SimState` snapshots (world frame:
x forward, y up [m]) and reads its setpoints from a :data:`SetpointSource`.
"""

from dataclasses import dataclass, field
import enum
from typing import Callable, Dict, Optional

import numpy as np

from biped_gait.model.joints import SupportLeg
from biped_gait.sim.controller import Setpoint

#: Setpoint at any simulator time [s] (e.g. a
#: :class:`~biped_gait.sim.setpoint_sources.SetpointTrack`).
SetpointSource = Callable[[float], Setpoint]


class ContactMode(enum.IntEnum):
    """Which tips are pinned to the ground."""

    SINGLE = 0
    DOUBLE = 1


class EventKind(enum.Enum):
    """Kinds of simulator (and stream) events."""

    TOUCHDOWN = 'touchdown'
    LIFTOFF = 'liftoff'
    SLIP = 'slip'
    FALL = 'fall'
    STREAM_LOST = 'stream_lost'
    STREAM_RESUMED = 'stream_resumed'
    OVERRUN = 'overrun'             # wall-clock mode: too far behind the stream (stopped)


@dataclass(frozen=True)
class SimEvent:
    """One event.

    Attributes:
        kind: what happened.
        time: simulator time [s].
        message: one line for people.
        tip: 'left' or 'right' for contact events, else None.
        values: numbers describing the event (SI units; e.g. for a touchdown
            'velocity_jump' = max |theta'+ - theta'-| [rad/s], 'tip_vx', 'tip_vy'
            [m/s] before impact, 'x' [m]; for liftoff/slip 'normal_force' [N],
            'friction_ratio').
        velocity_jump: theta'+ - theta'- (5,) [rad/s] of an impact, else None.
    """

    kind: EventKind
    time: float
    message: str
    tip: Optional[str] = None
    values: Dict[str, float] = field(default_factory=dict)
    velocity_jump: Optional[np.ndarray] = None


@dataclass(frozen=True)
class SimulatorConfig:
    """Integrator, contact and fall settings.

    Attributes:
        integrator_step: RK4 step h [s] (default 0.5 ms).
        friction_coefficient: mu [-] of the slip check |F_x/F_y| <= mu.
        fall_hip_height: a hip below this height [m] is a fall.
        fall_torso_tilt: |theta_3| above this [rad] is a fall.
        scrape_clearance: a swing tip touching the ground while the plan has it
            higher than this [m] is a fall.
        contact_tolerance: hover tolerance [m] of the touchdown rule (module doc).
        plan_contact_height: planned tip heights at or below this [m] count as on
            the ground (DS start/end detection from the setpoint).
        feedforward_midpoint: take the held feedforward effort at the middle of
            each hold interval (second-order accurate sample-and-hold) instead of
            at its start.
        slip_min_load: the slip check applies to tips carrying at least this
            fraction of the robot's weight [-]: a tip unloading at liftoff (or
            loading at touchdown) has a meaningless |F_x/F_y| as F_y -> 0.
    """

    integrator_step: float = 5e-4
    friction_coefficient: float = 0.8
    fall_hip_height: float = 0.35
    fall_torso_tilt: float = 0.7
    scrape_clearance: float = 0.01
    contact_tolerance: float = 1e-4
    plan_contact_height: float = 1e-7
    feedforward_midpoint: bool = True
    slip_min_load: float = 0.05

    def __post_init__(self) -> None:
        for name in ('integrator_step', 'friction_coefficient', 'fall_torso_tilt',
                     'scrape_clearance'):
            if not getattr(self, name) > 0:
                raise ValueError(f'{name} must be > 0, got {getattr(self, name)}')
        for name in ('contact_tolerance', 'plan_contact_height', 'fall_hip_height',
                     'slip_min_load'):
            if not getattr(self, name) >= 0:
                raise ValueError(f'{name} must be >= 0, got {getattr(self, name)}')


@dataclass(frozen=True)
class SimState:
    """Snapshot of the simulator (arrays read-only; world frame x forward, y up).

    Attributes:
        time: [s].
        theta, dtheta: absolute angles (5,) [rad] and rates [rad/s], ``stance`` labelling.
        stance: stance leg (the rear leg in double support).
        mode: contact mode.
        stance_x: world x of the stance tip [m].
        positions, velocities: joint positions (6,) [rad], [rad/s] (JOINT_NAMES).
        torques: applied joint torques (6,) [N m].
        hip: world hip position (2,) [m].
        left_tip, right_tip: world tip positions (2,) [m].
        left_force, right_force: ground force on each tip (2,) [N] (zero in the air).
        left_ankle_torque, right_ankle_torque: ankle torque of a tip in contact [N m].
        cop: centre of pressure x [m] from the contact forces and ankle torques
            (nan with no normal force).
        fallen: the walk ended with a fall.
    """

    time: float
    theta: np.ndarray
    dtheta: np.ndarray
    stance: SupportLeg
    mode: ContactMode
    stance_x: float
    positions: np.ndarray
    velocities: np.ndarray
    torques: np.ndarray
    hip: np.ndarray
    left_tip: np.ndarray
    right_tip: np.ndarray
    left_force: np.ndarray
    right_force: np.ndarray
    left_ankle_torque: float
    right_ankle_torque: float
    cop: float
    fallen: bool
