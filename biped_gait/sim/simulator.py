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

**Two implementations, one behaviour.** The numpy code is the reference: the
continuous phases in :mod:`biped_gait.sim.paper_dynamics`, the event rules above in
:mod:`biped_gait.sim.hybrid_events` (both are bases of :class:`HybridSimulator`).
With numba installed (:mod:`biped_gait.model.jit`), the same steps run in compiled
kernels (:mod:`biped_gait.sim.sim_kernels`): the controller, and every
integrator step on which nothing happens (no event, no change of a slip flag, no
touchdown crossing or tolerance-rule candidate, no fall) - all the steps of a
control period in one call. At the start of any other step the kernel hands the
step back to the reference code above, which handles it as it always does. Both
paths give the same walk to round-off (the tests hold them to 1e-10 per
evaluation and 1e-9 s per touchdown over a walk). ``fast=False`` forces the
reference.
"""

from typing import Dict, List, Optional, Tuple

import numpy as np

from biped_gait.model.joints import stance_ankle_index, SupportLeg, swing_ankle_index
from biped_gait.model.kinematics import hip_position
from biped_gait.model.robot import RobotModel
from biped_gait.sim import engine_rules
from biped_gait.sim.controller import ANGLES, ControllerGains, Setpoint, TrackingController
from biped_gait.sim.engine_rules import held_torques, step_size, tip_offset
from biped_gait.sim.hybrid_events import HybridEvents
from biped_gait.sim.sim_types import (ContactMode, SetpointSource, SimEvent, SimState,
                                      SimulatorConfig)

#: (stance side, swing side) and ANGLES by int(stance) (no enum hashing in the hot loop).
_SIDES = (('left', 'right'), ('right', 'left'))
_ANGLES = tuple(ANGLES[leg] for leg in SupportLeg)


class HybridSimulator(HybridEvents):
    """Single support, touchdown with impact, double support, liftoff and exchange.

    The integrator and equations of motion are those of
    :class:`~biped_gait.sim.paper_dynamics.PaperDynamics`, the event rules those of
    :class:`~biped_gait.sim.hybrid_events.HybridEvents`; this class holds the state and
    runs the control periods. It implements :class:`~biped_gait.sim.engine.Engine`.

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
        super().__init__(robot, config, fast)
        self.controller = controller or TrackingController(robot, ControllerGains(),
                                                           fast=self.fast)
        self.reset(np.zeros(5), np.zeros(5), SupportLeg.LEFT)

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
        self.front_x = self.stance_x + tip_offset(self._k, self.theta)[0]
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
        front tip (double support) is put at world ``x`` [m]
        (:func:`~biped_gait.sim.engine_rules.initial_contact`).
        """
        start = engine_rules.initial_contact(setpoint, self._k,
                                             self.config.plan_contact_height, x)
        self.reset(start.theta, start.dtheta, start.stance, start.mode, start.stance_x, time)
        if start.mode == ContactMode.DOUBLE:
            self._project()

    # -- simulation ----------------------------------------------------------------
    def advance(self, setpoints: SetpointSource, duration: float,
                torque: Optional[np.ndarray] = None) -> List[SimEvent]:
        """Advance by ``duration`` [s] with torques held (one control period).

        Args:
            setpoints: setpoint at any simulator time (e.g. a
                :class:`~biped_gait.sim.setpoint_sources.SetpointTrack`); used by the controller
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
        if torque is None:                  # the controller returns a new float array
            self.torque, setpoint, mid = held_torques(self.controller, self.config, setpoints,
                                                      self.time, duration, self.theta,
                                                      self.dtheta, self.stance, self.mode)
        else:
            self.torque = np.asarray(torque, dtype=float)
        end = self.time + duration
        if self._kern is not None:
            held = None if torque_given is not None else (self.time, duration, setpoint, mid)
            self._advance_fast(setpoints, end, events, held)
            if self.fallen:
                self.time = end
            return events
        stalled = 0
        while end - self.time > 1e-12 and not self.fallen:
            h = step_size(self.config.integrator_step, self.time, end)
            stalled = self._reference_step(h, setpoints, events, stalled)
        if self.fallen:
            self.time = end
        return events

    def _advance_fast(self, setpoints: SetpointSource, end: float, events: List[SimEvent],
                      held: Optional[Tuple[float, float, Setpoint, Setpoint]]) -> None:
        """The loop of :meth:`advance` with the plain steps in the compiled kernel.

        ``held``: (start [s], duration [s], setpoint, feedforward setpoint) the
        controller used, or None for given torques; the plan rule of double support
        reuses those setpoints at their times rather than evaluate them again.
        """
        kern, step = self._kern, self.config.integrator_step
        known: Optional[Dict[float, Setpoint]] = None
        stalled = 0
        while end - self.time > 1e-12 and not self.fallen:
            stance = int(self.stance)
            double = self.mode == ContactMode.DOUBLE
            tgen = self._b_fast[stance][double] @ self.torque
            qs, planned = self._no_setpoints
            if double:                      # the plan rule needs the setpoint at each step
                if known is None:
                    known = {}
                    if held is not None:
                        start, duration, setpoint, mid = held
                        known[start] = setpoint
                        if self.config.feedforward_midpoint:
                            known[start + 0.5 * duration] = mid
                starts = []
                t = self.time
                while end - t > 1e-12:
                    starts.append(t)
                    t = t + step_size(step, t, end)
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
            h = step_size(step, self.time, end)       # the reference takes this step
            stalled = self._reference_step(h, setpoints, events, stalled)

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
        return engine_rules.joint_state(self.theta, self.dtheta, self.stance, self.torque)

    def snapshot(self) -> SimState:
        """The current state, forces and centre of pressure (world frame)."""
        forces = self.contact_forces()
        th = self.theta
        stance_tip = np.array([self.stance_x, 0.0])
        swing_tip = stance_tip + tip_offset(self._k, th)
        hip = stance_tip + hip_position(th, self.robot)
        st_ankle = float(self.torque[stance_ankle_index(self.stance)])
        sw_ankle = float(self.torque[swing_ankle_index(self.stance)])
        if self.mode != ContactMode.DOUBLE:
            sw_ankle = 0.0
        if self.fallen:
            st_ankle = 0.0
        return engine_rules.snapshot(self.time, th, self.dtheta, self.stance, self.mode,
                                     self.stance_x, self.torque, hip, (stance_tip, swing_tip),
                                     forces, (st_ankle, sw_ankle), self.fallen)

    def energy(self) -> float:
        """Kinetic plus potential energy [J] (potential zero at the ground)."""
        return float(self.dynamics.kinetic_energy(self.theta, self.dtheta)
                     + self.dynamics.potential_energy(self.theta))
