"""The events of the paper engine: touchdown location and impact, liftoff and exchange, slip, fall.

:class:`HybridEvents` is the part of :class:`~biped_gait.sim.simulator.HybridSimulator`
that takes one integrator step of the numpy reference and applies the contact rules
at it (their statement is the :mod:`biped_gait.sim.simulator` docstring): the swing
tip's ground crossing located on the step by Illinois regula falsi and the impact
map (A3) applied there, or the tolerance touchdown of a tip hovering on a planned
landing; the unilateral rules of double support (front-tip liftoff, rear-tip release
by force or by plan, then the leg exchange); the slip check of each loaded tip; and
the falls, after which the posture is frozen. The compiled kernels take the steps
on which none of this happens.
"""

import math
from typing import Dict, List, Optional

import numpy as np

from biped_gait.arrays import readonly
from biped_gait.exceptions import SimulationError
from biped_gait.model.joints import SupportLeg
from biped_gait.sim.controller import Setpoint
from biped_gait.sim.engine_rules import (fall_reason, planned_height, scrape_reason, side,
                                         tip_offset)
from biped_gait.sim.paper_dynamics import GRAZE, PaperDynamics
from biped_gait.sim.sim_types import ContactMode, EventKind, SetpointSource, SimEvent

#: Relabelling of theta at a leg exchange (1<->5, 2<->4).
EXCHANGE = readonly([4, 3, 2, 1, 0])


class HybridEvents(PaperDynamics):
    """One reference integrator step with the contact, slip and fall rules at it.

    The base of :class:`~biped_gait.sim.simulator.HybridSimulator`, which owns the
    state (``time``, ``theta``, ``dtheta``, ``stance``, ``mode``, ``stance_x``,
    ``front_x``, ``torque``, ``fallen``, the slip flags and the last contact forces)
    that these methods advance.
    """

    def planned_swing_height(self, setpoint: Setpoint) -> float:
        """Height [m] of the swing tip above the stance tip in a setpoint (current labelling)."""
        return planned_height(self._k, setpoint, self.stance)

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
        if y1 < -GRAZE or (y1 < 0.0 and y0 > GRAZE):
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
            lo, hi, ylo, yhi, moved = 0.0, h, y0, y1, 0    # the end moved last: +1 lo, -1 hi
            for _ in range(60):
                tau = (lo * yhi - hi * ylo) / (yhi - ylo)
                state = self._rk4(th0, dth0, tgen, tau, False, acc)
                y = float(self._k @ np.cos(state[0]))
                if abs(y) < 1e-10:
                    break
                if y > 0.0:
                    lo, ylo = tau, y
                    yhi = 0.5 * yhi if moved == 1 else yhi
                    moved = 1
                else:
                    hi, yhi = tau, y
                    ylo = 0.5 * ylo if moved == -1 else ylo
                    moved = -1
        self.theta, self.dtheta = state
        self.time += tau
        self._touchdown(setpoints, events, rule='crossing')

    def _touchdown(self, setpoints: SetpointSource, events: List[SimEvent], rule: str) -> None:
        """Touchdown (impact A3, double support) or a scrape fall at the current state."""
        setpoint = setpoints(self.time)
        planned = self.planned_swing_height(setpoint)
        tip = side(self.stance.other)
        rel = tip_offset(self._k, self.theta)
        scrape = scrape_reason(setpoint, planned, tip, float(self.stance_x + rel[0]),
                               self.config)
        if scrape is not None:
            self._fall(events, *scrape)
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
            f'{tip} tip touched down at x={self.front_x:.4f} m ({rule}), velocity jump '
            f'{np.max(np.abs(jump)):.3g} rad/s', tip,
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
        stance_side, swing_side = side(self.stance), side(self.stance.other)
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
        self._slipping[side(self.stance.other)] = False

    def _check_slip(self, tip: str, force: np.ndarray, events: List[SimEvent]) -> None:
        """A slip event when the ``tip`` starts to need more than mu (once per episode)."""
        if force[1] < self.config.slip_min_load * self._mg:
            self._slipping[tip] = False
            return
        ratio = abs(force[0]) / force[1]
        slipping = ratio > self.config.friction_coefficient
        if slipping and not self._slipping[tip]:
            events.append(SimEvent(EventKind.SLIP, self.time,
                                   f'{tip} tip would slip: |Fx/Fy| = {ratio:.3f} > mu = '
                                   f'{self.config.friction_coefficient} (Fy = {force[1]:.1f} N)',
                                   tip,
                                   {'friction_ratio': float(ratio),
                                    'normal_force': float(force[1])}))
        self._slipping[tip] = slipping

    def _check_fall(self, events: List[SimEvent]) -> bool:
        """A fall (hip height, torso tilt) at the current posture; True if fallen."""
        reason = fall_reason(float(self._l01 @ np.cos(self.theta[:2])), float(self.theta[2]),
                             self.config)
        if reason is not None:
            self._fall(events, *reason)
        return self.fallen

    def _fall(self, events: List[SimEvent], message: str, values: Dict[str, float]) -> None:
        """Fall: freeze the posture (rates, torques and forces zero) and report it."""
        self.fallen = True
        self.dtheta = np.zeros(5)
        self.torque = np.zeros(6)
        self._forces = (np.zeros(2), np.zeros(2))
        events.append(SimEvent(EventKind.FALL, self.time, message, None, values))
