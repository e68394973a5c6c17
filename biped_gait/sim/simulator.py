"""Hybrid-dynamics simulator of the five-link biped: the Appendix's model, not a replay.

State: the five absolute angles theta and rates theta' (paper convention, see
:mod:`biped_gait.model.robot`), the stance leg, the stance tip's world x (the ground is
the line y = 0) and the contact mode. World frame: x forward, y up [m].

Continuous phases (fixed-step classical RK4, default h = 0.5 ms = 2 kHz; the
joint torques are held over each call of :meth:`HybridSimulator.advance`, a
sample-and-hold controller):

* single support: (A1) with the stance tip pinned;
* double support: (A2), both tips pinned (multipliers = front-tip ground force);
  after each step the state is projected back onto the constraints (positions by
  one D-metric Gauss-Newton step, rates onto J theta' = 0), which removes the
  O(h^5) drift of integrating an index-reduced constraint.

Events (:class:`EventKind`), checked at every integrator step:

* **touchdown**: the swing-tip height y_sw(theta) = sum k_j cos(theta_j) changes
  sign from above on an integrator step; its time is located on that step by
  Illinois regula falsi over RK4 partial steps from the step's start state (to
  |y_sw| < 1e-10 m), then the impact map (A3) is applied and the sim enters
  double support with the tip pinned where it landed. The jump theta'+ - theta'-
  is reported (zero when the tip lands at rest). **Contact tolerance rule**: the
  plan lands tangentially (tip velocity zero), so a tracked tip may hover microns
  above the ground: if the plan already has the swing tip on the ground (its
  planned height, forward kinematics of the setpoint, <= ``plan_contact_height``)
  and the tip is within ``contact_tolerance`` above it at the end of a step, it
  touches down there (and is projected onto the ground).
* **fall** instead of touchdown: the swing tip reaches the ground while the
  plan still has it higher than ``scrape_clearance`` (a scrape mid-swing).
* The plan-based rules (tolerance touchdown, scrape, plan liftoff) apply only to
  setpoints that are ``planned`` (a gait's, not a stream-loss hold or a blend):
  otherwise contacts change on crossings and normal forces alone.
* **liftoff** of the rear (stance) tip in double support when the plan's double
  support has ended - the planned rear-tip height relative to the front tip
  (forward kinematics of the setpoint) exceeds ``plan_contact_height``, so no
  phase channel is needed - or as soon as its normal force reaches zero; then the
  legs are exchanged (theta <- theta[[4, 3, 2, 1, 0]], the stance origin moves to
  the old front tip). The front tip lifts off only when its normal force reaches
  zero. Either release waits while the released tip would accelerate into the
  ground (possible with a large tangential force): the contact stays pinned.
* **slip**: |F_x / F_y| > mu at a tip in contact carrying at least
  ``slip_min_load`` of the weight (reported once per episode; the contact stays
  pinned, sliding is not modelled).
* **fall**: hip below ``fall_hip_height``, |theta_3| > ``fall_torso_tilt``, the
  stance tip's normal force <= 0 in single support (flight is not modelled), or a
  scrape (above). After a fall the simulator stops integrating: the posture is
  frozen (rates and torques zero) and time still advances.

Contact changes that repeat without time advancing (more than 8 in a row) raise
:class:`~biped_gait.exceptions.SimulationError` rather than loop. Joint limits are
not modelled (the URDF's are generous bounds).

**Two implementations, one behaviour.** The numpy code of this module is the
reference. With numba installed (:mod:`biped_gait.model.jit`), the same steps run in
compiled kernels (:mod:`biped_gait.sim.sim_kernels`): the controller, and every
integrator step on which nothing happens (no event, no change of a slip flag, no
touchdown crossing or tolerance-rule candidate, no fall) - all the steps of a
control period in one call. At the start of any other step the kernel hands the
step back to the reference code above, which handles it as it always does. Both
paths give the same walk to round-off (the tests hold them to 1e-10 per
evaluation and 1e-9 s per touchdown over a walk). ``fast=False`` forces the
reference.
"""

from dataclasses import dataclass, field
import enum
import math
from typing import Callable, Dict, List, Optional, Tuple

import numpy as np
from scipy.linalg.lapack import dposv as _dposv

from biped_gait.arrays import readonly
from biped_gait.exceptions import SimulationError
from biped_gait.model.dynamics import Dynamics
from biped_gait.model.jit import kernels, model_vector
from biped_gait.model.joints import (absolute_angles, actuation_matrix, joint_positions, SELECTION,
                                     stance_ankle_index, SupportLeg, swing_ankle_index)
from biped_gait.model.kinematics import hip_position
from biped_gait.model.robot import RobotModel
from biped_gait.sim.controller import ANGLES, ControllerGains, Setpoint, TrackingController

#: Relabelling of theta at a leg exchange (1<->5, 2<->4).
EXCHANGE = readonly([4, 3, 2, 1, 0])

SetpointSource = Callable[[float], Setpoint]

#: Tip heights within this of the ground [m] are not a crossing (round-off at liftoff).
_GRAZE = 1e-9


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


def _step_size(step: float, t: float, end: float) -> float:
    """The integrator step [s] from ``t`` towards ``end``.

    ``step``, or all that remains when less than 1 ns would be left after it.
    """
    h = min(step, end - t)
    return end - t if end - t - h < 1e-9 else h


def _side(leg: SupportLeg) -> str:
    return 'left' if leg == SupportLeg.LEFT else 'right'


#: (stance side, swing side) and ANGLES by int(stance) (no enum hashing in the hot loop).
_SIDES = (('left', 'right'), ('right', 'left'))
_ANGLES = tuple(ANGLES[leg] for leg in SupportLeg)


class HybridSimulator:
    """Single support, touchdown with impact, double support, liftoff and exchange.

    Args:
        robot: the robot model.
        controller: the tracking controller (default gains if None).
        config: integrator, contact and fall settings.
        fast: use the compiled kernels (module docstring): None = when numba is
            available, True = required (RuntimeError without numba), False = the
            numpy reference only.

    Attributes:
        steps: RK4 steps taken so far.
        fast: whether the compiled kernels run.
    """

    def __init__(self, robot: RobotModel, controller: Optional[TrackingController] = None,
                 config: SimulatorConfig = SimulatorConfig(),
                 fast: Optional[bool] = None) -> None:
        self.robot = robot
        self.config = config
        self._kern = kernels(fast)
        self.fast = self._kern is not None
        self.controller = controller or TrackingController(robot, ControllerGains(),
                                                           fast=self.fast)
        self.dynamics = Dynamics(robot)
        k = robot.com_coefficients()
        self._m = np.array(k.T @ np.diag(robot.mass) @ k)
        self._inertia_diag = np.array(robot.inertia, dtype=float)
        self._w = robot.mass @ k                         # sum_i m_i K_ij
        self._gw = robot.gravity * self._w
        self._k = robot.tip_coefficients()
        self._mg = robot.total_mass * robot.gravity
        self._l01 = np.array(robot.length[:2])
        self._b = {(leg, mode): actuation_matrix(leg, mode == ContactMode.DOUBLE)
                   for leg in SupportLeg for mode in ContactMode}
        self.steps = 0
        if self._kern is not None:
            self._setup_fast()
        self.reset(np.zeros(5), np.zeros(5), SupportLeg.LEFT)

    def _setup_fast(self) -> None:
        """Bind the compiled kernels (and compile or load them now, not mid-walk)."""
        kern, c = self._kern, self.config
        self._model = model_vector(self.robot)
        self._config_vector = np.array([
            c.slip_min_load * self._mg, c.friction_coefficient, c.plan_contact_height,
            c.fall_hip_height, c.fall_torso_tilt, c.contact_tolerance, _GRAZE,
            c.integrator_step])
        self._no_setpoints = (np.zeros((0, 6)), np.zeros(0, dtype=np.int8))
        self._accel = self._accel_fast
        self._rk4 = self._rk4_fast
        self._project = self._project_fast
        self._forces_buffer = np.zeros(4)
        self._forces_views = (self._forces_buffer[:2], self._forces_buffer[2:])
        self._b_fast = tuple(tuple(self._b[leg, mode] for mode in ContactMode)
                             for leg in SupportLeg)
        self._slip_flags = np.zeros(2, dtype=np.int8)
        # One call of each kernel with the argument types of the walk.
        th = np.array([0.3, 0.2, 0.0, -0.2, -0.3])
        zero = np.zeros(5)
        for double in (False, True):
            self._accel_fast(th, zero, zero, double)
            self._rk4_fast(th, zero, zero, 1e-4, double)
        self._impact(th, zero)
        self._project_fast_state(th.copy(), zero.copy(), 0.1)
        qs = np.zeros((1, 6))
        kern.run_steps(self._model, self._config_vector, th.copy(), zero.copy(), zero, True,
                       0.0, 0.0, qs, np.zeros(1, dtype=np.int8), ANGLES[SupportLeg.LEFT],
                       self._slip_flags, 0.0, self._forces_buffer)
        self.steps = 0

    # -- state ---------------------------------------------------------------------
    def reset(self, theta: np.ndarray, dtheta: np.ndarray, stance: SupportLeg,
              mode: ContactMode = ContactMode.SINGLE, stance_x: float = 0.0,
              time: float = 0.0) -> None:
        """Set the state; in double support the front tip is pinned where it is."""
        self.time = float(time)
        self.theta = np.array(theta, dtype=float).reshape(5)
        self.dtheta = np.array(dtheta, dtype=float).reshape(5)
        self.stance = SupportLeg(stance)
        self.mode = ContactMode(mode)
        self.stance_x = float(stance_x)
        self.front_x = self.stance_x + self._tip_rel(self.theta)[0]
        self.fallen = False
        self.torque = np.zeros(6)
        self._slipping = {'left': False, 'right': False}
        self._forces = (np.zeros(2), np.zeros(2))

    def reset_from_setpoint(self, setpoint: Setpoint, time: float = 0.0,
                            x: float = 0.0) -> None:
        """Start at a setpoint's posture and rates (torso upright), inferring the contact.

        The leg whose tip is lower is the stance leg (single support); with both tips
        on the ground (within ``plan_contact_height``) the sim starts in double
        support with the rear leg as stance. The stance tip (single support) or the
        front tip (double support) is put at world ``x`` [m].
        """
        h = self.config.plan_contact_height
        leg = SupportLeg.LEFT
        theta = absolute_angles(setpoint.positions, 0.0, leg)
        rel = self._tip_rel(theta)                  # right tip - left tip
        if abs(rel[1]) <= h:
            mode = ContactMode.DOUBLE
            swap = rel[0] < 0                       # the rear leg is the stance leg
        else:
            mode = ContactMode.SINGLE
            swap = rel[1] < 0                       # the lower leg is the stance leg
        if swap:
            leg = SupportLeg.RIGHT
            theta = absolute_angles(setpoint.positions, 0.0, leg)
            rel = self._tip_rel(theta)
        dtheta = absolute_angles(setpoint.velocities, 0.0, leg)
        stance_x = x - rel[0] if mode == ContactMode.DOUBLE else x
        self.reset(theta, dtheta, leg, mode, stance_x, time)
        if mode == ContactMode.DOUBLE:
            self._project()

    def _tip_rel(self, theta: np.ndarray) -> np.ndarray:
        """Swing tip relative to the stance tip (2,) [m]."""
        return np.array([self._k @ np.sin(theta), self._k @ np.cos(theta)])

    def planned_swing_height(self, setpoint: Setpoint) -> float:
        """Height [m] of the swing tip above the stance tip in a setpoint (current labelling)."""
        return float(self._k @ np.cos(ANGLES[self.stance] @ setpoint.positions))

    # -- dynamics ------------------------------------------------------------------
    def _accel_fast(self, theta: np.ndarray, dtheta: np.ndarray, tgen: np.ndarray,
                    double: bool) -> Tuple[np.ndarray, Optional[np.ndarray]]:
        """:meth:`_accel` by the compiled kernel."""
        acc, lam = np.empty(5), np.empty(2)
        if not self._kern.forward(self._model, theta, dtheta, tgen, double, acc, lam):
            raise SimulationError(self.time, 'mass matrix not positive definite')
        return acc, (lam if double else None)

    def _rk4_fast(self, theta: np.ndarray, dtheta: np.ndarray, tgen: np.ndarray, h: float,
                  double: bool, a1: Optional[np.ndarray] = None
                  ) -> Tuple[np.ndarray, np.ndarray]:
        """:meth:`_rk4` by the compiled kernel."""
        th, w = np.empty(5), np.empty(5)
        have = a1 is not None
        if not self._kern.rk4(self._model, theta, dtheta, tgen, h, double,
                              a1 if have else np.empty(5), have, th, w):
            raise SimulationError(self.time, 'mass matrix not positive definite')
        self.steps += 1
        return th, w

    def _project_fast_state(self, theta: np.ndarray, dtheta: np.ndarray,
                            front_dx: float) -> None:
        if not self._kern.project(self._model, theta, dtheta, front_dx):
            raise SimulationError(self.time, 'mass matrix not positive definite')

    def _project_fast(self) -> None:
        """:meth:`_project` by the compiled kernel."""
        theta, dtheta = self.theta.copy(), self.dtheta.copy()
        self._project_fast_state(theta, dtheta, self.front_x - self.stance_x)
        self.theta, self.dtheta = theta, dtheta

    def _impact(self, theta: np.ndarray, dtheta: np.ndarray) -> np.ndarray:
        """theta'+ of the impact (A3) (the kernel's, or :meth:`Dynamics.impact`)."""
        if self._kern is None:
            return self.dynamics.impact(theta, dtheta)
        out = np.empty(5)
        if not self._kern.impact(self._model, theta, dtheta, out):
            raise SimulationError(self.time, 'mass matrix not positive definite')
        return out

    def _accel(self, theta: np.ndarray, dtheta: np.ndarray, tgen: np.ndarray,
               double: bool) -> Tuple[np.ndarray, Optional[np.ndarray]]:
        """Accelerations theta'' of (A1)/(A2) and the front-tip ground force (DS) [N]."""
        diff = theta[:, None] - theta
        d = self._m * np.cos(diff)                                 # D of (A1)
        d.flat[::6] += self._inertia_diag
        s = np.sin(theta)
        w2 = dtheta * dtheta
        rhs = tgen - (self._m * np.sin(diff)) @ w2 + self._gw * s  # T - H - G
        if not double:
            _, x, info = _dposv(d, rhs)
            if info:
                raise SimulationError(self.time, f'mass matrix not positive definite ({info=})')
            return x, None
        c = np.cos(theta)
        kc, ks = self._k * c, self._k * s
        _, sol, info = _dposv(d, np.column_stack([rhs, kc, -ks]))
        if info:
            raise SimulationError(self.time, f'mass matrix not positive definite ({info=})')
        x, y = sol[:, 0], sol[:, 1:]
        # A = J D^-1 J^T (2x2), b = J D^-1 (T - H - G) + J_dot theta'; lambda = -A^-1 b
        a00, a01, a10, a11 = kc @ y[:, 0], kc @ y[:, 1], -ks @ y[:, 0], -ks @ y[:, 1]
        b0, b1 = kc @ x - ks @ w2, -ks @ x - kc @ w2
        det = a00 * a11 - a01 * a10
        lam = np.array([-(a11 * b0 - a01 * b1) / det, -(a00 * b1 - a10 * b0) / det])
        return x + y @ lam, lam

    def _rk4(self, theta: np.ndarray, dtheta: np.ndarray, tgen: np.ndarray, h: float,
             double: bool, a1: Optional[np.ndarray] = None) -> Tuple[np.ndarray, np.ndarray]:
        """One classical RK4 step of (theta, theta') with constant generalised forces."""
        acc = self._accel
        if a1 is None:
            a1 = acc(theta, dtheta, tgen, double)[0]
        h2 = 0.5 * h
        w2 = dtheta + h2 * a1
        a2 = acc(theta + h2 * dtheta, w2, tgen, double)[0]
        w3 = dtheta + h2 * a2
        a3 = acc(theta + h2 * w2, w3, tgen, double)[0]
        w4 = dtheta + h * a3
        a4 = acc(theta + h * w3, w4, tgen, double)[0]
        h6 = h / 6.0
        self.steps += 1
        return (theta + h6 * (dtheta + 2.0 * (w2 + w3) + w4),
                dtheta + h6 * (a1 + 2.0 * (a2 + a3) + a4))

    def integrate(self, theta: np.ndarray, dtheta: np.ndarray, torque: np.ndarray,
                  duration: float, stance: SupportLeg = SupportLeg.LEFT,
                  mode: ContactMode = ContactMode.SINGLE,
                  step: Optional[float] = None) -> Tuple[np.ndarray, np.ndarray]:
        """Integrate one contact mode without events (the continuous part alone).

        Args:
            theta, dtheta: initial state (5,) [rad, rad/s].
            torque: joint torques (6,) [N m], held constant.
            duration: time span [s] (a whole number of steps is taken).
            stance: stance leg (for the torque map).
            mode: contact mode (double support: no constraint projection here).
            step: RK4 step [s] (default ``config.integrator_step``).

        Returns:
            theta, theta' at the end.
        """
        h = step or self.config.integrator_step
        n = max(int(round(duration / h)), 1)
        h = duration / n
        tgen = self._b[stance, mode] @ np.asarray(torque, dtype=float)
        theta = np.array(theta, dtype=float)
        dtheta = np.array(dtheta, dtype=float)
        for _ in range(n):
            theta, dtheta = self._rk4(theta, dtheta, tgen, h, mode == ContactMode.DOUBLE)
        return theta, dtheta

    def _stance_force(self, theta: np.ndarray, dtheta: np.ndarray, ddtheta: np.ndarray,
                      front: Optional[np.ndarray]) -> np.ndarray:
        """Ground force on the stance tip (2,) [N] by Newton's law of the whole body."""
        c, s = np.cos(theta), np.sin(theta)
        w2 = dtheta * dtheta
        force = np.array([self._w @ (c * ddtheta - s * w2),
                          self._mg - self._w @ (s * ddtheta + c * w2)])
        return force if front is None else force - front

    def _project(self) -> None:
        """Put the front tip back on its pinned point and its velocity to zero (D metric)."""
        for _ in range(2):
            rel = self._tip_rel(self.theta)
            err = np.array([self.front_x - self.stance_x, 0.0]) - rel
            c, s = np.cos(self.theta), np.sin(self.theta)
            jac = np.array([self._k * c, -self._k * s])
            d = self.dynamics.mass_matrix(self.theta)
            y = np.linalg.solve(d, jac.T)
            g = np.linalg.solve(jac @ y, np.column_stack([err, -jac @ self.dtheta]))
            self.theta = self.theta + y @ g[:, 0]
            self.dtheta = self.dtheta + y @ g[:, 1]
            if np.max(np.abs(err)) < 1e-12:
                break

    # -- simulation ----------------------------------------------------------------
    def advance(self, setpoints: SetpointSource, duration: float,
                torque: Optional[np.ndarray] = None) -> List[SimEvent]:
        """Advance by ``duration`` [s] with torques held (one control period).

        Args:
            setpoints: setpoint at any simulator time (e.g. a
                :class:`~biped_gait.sim.controller.SetpointTrack`); used by the controller
                and by the contact rules.
            duration: hold interval [s] (integrated in steps of ``integrator_step``).
            torque: joint torques (6,) [N m] to hold instead of the controller's.

        Returns:
            The events of the interval, in time order.

        Raises:
            SimulationError: the state stopped being finite.
        """
        events: List[SimEvent] = []
        if self.fallen:
            self.time += duration
            return events
        torque_given = torque
        if torque is None:
            setpoint = setpoints(self.time)
            mid = setpoints(self.time + 0.5 * duration) \
                if self.config.feedforward_midpoint else setpoint
            torque = self.controller.torques(self.theta, self.dtheta, self.stance,
                                             self.mode == ContactMode.DOUBLE, setpoint, mid)
        self.torque = np.asarray(torque, dtype=float)
        end = self.time + duration
        if self._kern is not None:
            known = {} if torque_given is not None else {self.time: setpoint}
            if torque_given is None and self.config.feedforward_midpoint:
                known[self.time + 0.5 * duration] = mid
            self._advance_fast(setpoints, end, events, known)
            if self.fallen:
                self.time = end
            return events
        stalled = 0
        while end - self.time > 1e-12 and not self.fallen:
            h = _step_size(self.config.integrator_step, self.time, end)
            stalled = self._reference_step(h, setpoints, events, stalled)
        if self.fallen:
            self.time = end
        return events

    def _advance_fast(self, setpoints: SetpointSource, end: float, events: List[SimEvent],
                      known: Dict[float, Setpoint]) -> None:
        """The loop of :meth:`advance` with the plain steps in the compiled kernel."""
        kern, step = self._kern, self.config.integrator_step
        stalled = 0
        while end - self.time > 1e-12 and not self.fallen:
            stance = int(self.stance)
            double = self.mode == ContactMode.DOUBLE
            tgen = self._b_fast[stance][double] @ self.torque
            qs, planned = self._no_setpoints
            if double:                      # the plan rule needs the setpoint at each step
                starts = []
                t = self.time
                while end - t > 1e-12:
                    starts.append(t)
                    t = t + _step_size(step, t, end)
                qs = np.empty((len(starts), 6))
                planned = np.empty(len(starts), dtype=np.int8)
                for i, t in enumerate(starts):
                    sp = known.get(t)
                    if sp is None:
                        sp = setpoints(t)
                    qs[i] = sp.positions
                    planned[i] = sp.planned
            flags = self._slip_flags
            stance_side, swing_side = _SIDES[stance]
            flags[0] = self._slipping[stance_side]
            flags[1] = self._slipping[swing_side]
            theta, dtheta = self.theta.copy(), self.dtheta.copy()
            status, time, taken = kern.run_steps(
                self._model, self._config_vector, theta, dtheta, tgen, double, self.time, end,
                qs, planned, _ANGLES[stance], flags, self.front_x - self.stance_x,
                self._forces_buffer)
            self.theta, self.dtheta, self.time = theta, dtheta, time
            self.steps += taken
            if taken:
                stalled = 0
                self._forces = self._forces_views     # the last checked forces
            if status == 0:                           # kern.DONE
                return
            h = _step_size(step, self.time, end)      # the reference takes this step
            stalled = self._reference_step(h, setpoints, events, stalled)

    def _reference_step(self, h: float, setpoints: SetpointSource, events: List[SimEvent],
                        stalled: int) -> int:
        """One :meth:`_substep` of ``h`` [s]; the count of steps in a row without progress.

        Raises:
            SimulationError: more than 8 steps in a row did not advance time.
        """
        before = self.time
        self._substep(h, setpoints, events)
        stalled = stalled + 1 if self.time <= before else 0
        if stalled > 8:
            raise SimulationError(self.time, 'contact events repeat without progress')
        return stalled

    def _substep(self, h: float, setpoints: SetpointSource, events: List[SimEvent]) -> None:
        """One integrator step (or up to a touchdown inside it)."""
        t = self.time
        double = self.mode == ContactMode.DOUBLE
        tgen = self._b[self.stance, self.mode] @ self.torque
        acc, lam = self._accel(self.theta, self.dtheta, tgen, double)
        if not math.isfinite(float(acc.sum() + self.dtheta.sum())):
            raise SimulationError(t, 'state or acceleration not finite')
        if self._check_contacts(acc, lam, setpoints, events):
            if self.fallen:
                return
            double = self.mode == ContactMode.DOUBLE
            tgen = self._b[self.stance, self.mode] @ self.torque
            acc, lam = self._accel(self.theta, self.dtheta, tgen, double)
        if self._check_fall(events):
            return
        theta, dtheta = self._rk4(self.theta, self.dtheta, tgen, h, double, acc)
        if double:
            self.theta, self.dtheta, self.time = theta, dtheta, t + h
            self._project()
            return
        y0 = float(self._k @ np.cos(self.theta))
        y1 = float(self._k @ np.cos(theta))
        if y1 < -_GRAZE or (y1 < 0.0 and y0 > _GRAZE):
            self._touchdown_in_step(h, y0, y1, tgen, acc, setpoints, events)
            return
        self.theta, self.dtheta, self.time = theta, dtheta, t + h
        if y1 <= self.config.contact_tolerance and self._k @ (np.sin(theta) * dtheta) >= 0.0:
            setpoint = setpoints(self.time)
            if (setpoint.planned
                    and self.planned_swing_height(setpoint) <= self.config.plan_contact_height):
                self._touchdown(setpoints, events, rule='tolerance')

    def _touchdown_in_step(self, h: float, y0: float, y1: float, tgen: np.ndarray,
                           acc: np.ndarray, setpoints: SetpointSource,
                           events: List[SimEvent]) -> None:
        """Locate the swing tip's ground crossing on the step, then touch down there."""
        th0, dth0 = self.theta, self.dtheta
        tau, state = 0.0, (th0, dth0)              # already below: contact at the start
        if y0 > 0.0:                               # Illinois regula falsi on [0, h]
            lo, hi, ylo, yhi, side = 0.0, h, y0, y1, 0
            for _ in range(60):
                tau = (lo * yhi - hi * ylo) / (yhi - ylo)
                state = self._rk4(th0, dth0, tgen, tau, False, acc)
                y = float(self._k @ np.cos(state[0]))
                if abs(y) < 1e-10:
                    break
                if y > 0.0:
                    lo, ylo = tau, y
                    yhi = 0.5 * yhi if side == 1 else yhi
                    side = 1
                else:
                    hi, yhi = tau, y
                    ylo = 0.5 * ylo if side == -1 else ylo
                    side = -1
        self.theta, self.dtheta = state
        self.time += tau
        self._touchdown(setpoints, events, rule='crossing')

    def _touchdown(self, setpoints: SetpointSource, events: List[SimEvent], rule: str) -> None:
        """Touchdown (impact A3, double support) or a scrape fall at the current state."""
        setpoint = setpoints(self.time)
        planned = self.planned_swing_height(setpoint)
        side = _side(self.stance.other)
        rel = self._tip_rel(self.theta)
        if setpoint.planned and planned > self.config.scrape_clearance:
            self._fall(events, f'{side} swing tip touched the ground mid-swing (planned '
                       f'height {planned:.4f} m > {self.config.scrape_clearance} m)',
                       {'planned_height': planned, 'x': self.stance_x + rel[0]})
            return
        c, s = np.cos(self.theta), np.sin(self.theta)
        tip_v = np.array([self._k * c, -self._k * s]) @ self.dtheta
        after = self._impact(self.theta, self.dtheta)
        jump = after - self.dtheta
        self.dtheta = after
        self.mode = ContactMode.DOUBLE
        self.front_x = self.stance_x + rel[0]
        self._project()
        events.append(SimEvent(
            EventKind.TOUCHDOWN, self.time,
            f'{side} tip touched down at x={self.front_x:.4f} m ({rule}), velocity jump '
            f'{np.max(np.abs(jump)):.3g} rad/s', side,
            {'velocity_jump': float(np.max(np.abs(jump))), 'tip_vx': float(tip_v[0]),
             'tip_vy': float(tip_v[1]), 'x': self.front_x, 'height': float(rel[1]),
             'planned_height': planned, 'tolerance_rule': float(rule == 'tolerance')},
            readonly(jump, float)))

    def _check_contacts(self, acc: np.ndarray, lam: Optional[np.ndarray],
                        setpoints: SetpointSource, events: List[SimEvent]) -> bool:
        """Unilateral contact rules at the step start; True if the mode changed."""
        rear = self._stance_force(self.theta, self.dtheta, acc, lam)
        front = np.zeros(2) if lam is None else lam
        self._forces = (rear, front)
        stance_side, swing_side = _side(self.stance), _side(self.stance.other)
        self._check_slip(stance_side, rear, events)
        if self.mode == ContactMode.SINGLE:
            self._slipping[swing_side] = False
            if rear[1] <= 0.0:
                events.append(SimEvent(EventKind.LIFTOFF, self.time,
                                       f'{stance_side} stance tip left the ground',
                                       stance_side, {'normal_force': float(rear[1])}))
                self._fall(events, 'lost ground contact in single support (flight is not '
                           'modelled)', {'normal_force': float(rear[1])})
                return True
            return False
        self._check_slip(swing_side, front, events)
        if front[1] <= 0.0 and self._would_rise(self.theta, self.dtheta, self.stance):
            self.mode = ContactMode.SINGLE
            events.append(SimEvent(EventKind.LIFTOFF, self.time,
                                   f'{swing_side} front tip lifted off (normal force '
                                   f'{front[1]:.3g} N)', swing_side,
                                   {'normal_force': float(front[1]), 'plan': 0.0}))
            return True
        reason = None
        setpoint = setpoints(self.time)
        if rear[1] <= 0.0:
            reason = 'normal force'
        elif (setpoint.planned and -self.planned_swing_height(setpoint)
              > self.config.plan_contact_height):
            reason = 'plan'
        if reason is not None and not self._would_rise(
                self.theta[EXCHANGE], self.dtheta[EXCHANGE], self.stance.other):
            reason = None
        if reason is None:
            return False
        self._exchange()
        events.append(SimEvent(EventKind.LIFTOFF, self.time,
                               f'{stance_side} rear tip lifted off ({reason}); '
                               f'{swing_side} leg in stance', stance_side,
                               {'normal_force': float(rear[1]),
                                'plan': float(reason == 'plan')}))
        return True

    def _would_rise(self, theta: np.ndarray, dtheta: np.ndarray, stance: SupportLeg) -> bool:
        """Whether a released swing tip does not accelerate into the ground.

        The state is (theta, theta', stance), the torques the held ones. With
        friction, a tip whose normal force is negative can still be pushed down when
        released (the tangential force matters): releasing it would be undone at once
        by a touchdown at the same instant, so such a contact stays pinned until the
        tip would really rise.
        """
        tgen = self._b[stance, ContactMode.SINGLE] @ self.torque
        acc, _ = self._accel(theta, dtheta, tgen, False)
        c, s = np.cos(theta), np.sin(theta)
        return float(-self._k @ (s * acc + c * dtheta * dtheta)) >= 0.0

    def _exchange(self) -> None:
        """Release the rear tip: the front leg becomes the stance leg."""
        self.theta = self.theta[EXCHANGE]
        self.dtheta = self.dtheta[EXCHANGE]
        self.stance = self.stance.other
        self.stance_x = self.front_x
        self.mode = ContactMode.SINGLE
        self._slipping[_side(self.stance.other)] = False

    def _check_slip(self, side: str, force: np.ndarray, events: List[SimEvent]) -> None:
        if force[1] < self.config.slip_min_load * self._mg:
            self._slipping[side] = False
            return
        ratio = abs(force[0]) / force[1]
        slipping = ratio > self.config.friction_coefficient
        if slipping and not self._slipping[side]:
            events.append(SimEvent(EventKind.SLIP, self.time,
                                   f'{side} tip would slip: |Fx/Fy| = {ratio:.3f} > mu = '
                                   f'{self.config.friction_coefficient} (Fy = {force[1]:.1f} N)',
                                   side,
                                   {'friction_ratio': float(ratio),
                                    'normal_force': float(force[1])}))
        self._slipping[side] = slipping

    def _check_fall(self, events: List[SimEvent]) -> bool:
        c = self.config
        hip_y = float(self._l01 @ np.cos(self.theta[:2]))
        if hip_y < c.fall_hip_height:
            self._fall(events, f'hip at {hip_y:.3f} m < {c.fall_hip_height} m',
                       {'hip_height': hip_y})
        elif abs(self.theta[2]) > c.fall_torso_tilt:
            self._fall(events, f'torso tilt {self.theta[2]:.3f} rad beyond '
                       f'+/-{c.fall_torso_tilt} rad', {'torso_pitch': float(self.theta[2])})
        return self.fallen

    def _fall(self, events: List[SimEvent], message: str, values: Dict[str, float]) -> None:
        self.fallen = True
        self.dtheta = np.zeros(5)
        self.torque = np.zeros(6)
        self._forces = (np.zeros(2), np.zeros(2))
        events.append(SimEvent(EventKind.FALL, self.time, message, None, values))

    # -- outputs -------------------------------------------------------------------
    def contact_forces(self) -> Tuple[np.ndarray, np.ndarray]:
        """Ground forces on the (stance, swing) tips (2,) [N] at the current state and torque."""
        if self.fallen:
            return np.zeros(2), np.zeros(2)
        double = self.mode == ContactMode.DOUBLE
        tgen = self._b[self.stance, self.mode] @ self.torque
        acc, lam = self._accel(self.theta, self.dtheta, tgen, double)
        rear = self._stance_force(self.theta, self.dtheta, acc, lam)
        return rear, (np.zeros(2) if lam is None else lam)

    def joint_state(self) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Joint positions [rad], velocities [rad/s] and applied torques [N m], (6,) each."""
        sel = SELECTION[self.stance]
        return sel @ self.theta, sel @ self.dtheta, self.torque.copy()

    def snapshot(self) -> SimState:
        """The current state, forces and centre of pressure (world frame)."""
        rear, front = self.contact_forces()
        th = self.theta
        stance_tip = np.array([self.stance_x, 0.0])
        swing_tip = stance_tip + self._tip_rel(th)
        hip = stance_tip + hip_position(th, self.robot)
        st_ankle = float(self.torque[stance_ankle_index(self.stance)])
        sw_ankle = float(self.torque[swing_ankle_index(self.stance)])
        if self.mode != ContactMode.DOUBLE:
            sw_ankle = 0.0
        if self.fallen:
            st_ankle = 0.0
        normal = rear[1] + front[1]
        cop = ((stance_tip[0] * rear[1] + st_ankle + swing_tip[0] * front[1] + sw_ankle)
               / normal) if normal > 0 else float('nan')
        left = self.stance == SupportLeg.LEFT
        arrays = {'theta': th, 'dtheta': self.dtheta,
                  'positions': joint_positions(th, self.stance),
                  'velocities': joint_positions(self.dtheta, self.stance),
                  'torques': self.torque, 'hip': hip,
                  'left_tip': stance_tip if left else swing_tip,
                  'right_tip': swing_tip if left else stance_tip,
                  'left_force': rear if left else front, 'right_force': front if left else rear}
        return SimState(
            time=self.time, stance=self.stance, mode=self.mode, stance_x=self.stance_x,
            left_ankle_torque=st_ankle if left else sw_ankle,
            right_ankle_torque=sw_ankle if left else st_ankle,
            cop=float(cop), fallen=self.fallen,
            **{name: readonly(value, float) for name, value in arrays.items()})

    def energy(self) -> float:
        """Kinetic plus potential energy [J] (potential zero at the ground)."""
        return float(self.dynamics.kinetic_energy(self.theta, self.dtheta)
                     + self.dynamics.potential_energy(self.theta))
