"""A second, independent engine: the same five-link biped simulated by MuJoCo.

:class:`MujocoSimulator` implements the :class:`~biped_gait.sim.engine.Engine`
protocol, as the paper engine :class:`~biped_gait.sim.simulator.HybridSimulator` does,
with the same controller (:class:`~biped_gait.sim.controller.TrackingController`, fed
with the MuJoCo state mapped to the paper's absolute angles) and the same rules where
the engines agree (:mod:`biped_gait.sim.engine_rules`). It shares no dynamics code with
the paper engine: MuJoCo builds its own equations of motion from the MJCF model that
:mod:`biped_gait.sim.mujoco_model` generates from the same
:class:`~biped_gait.model.robot.RobotModel` (one source of truth).

Contact events come from MuJoCo's contact forces with hysteresis: a tip is in
contact once its normal force exceeds ``contact_force_on`` (touchdown) and until it
has stayed below ``contact_force_off`` for ``liftoff_debounce`` (liftoff, dated
when the force first dropped): a soft contact unloading to ~0 N flickers, and
switching the controller's contact mode on each flicker kicks the tips (seen on
the RABBIT preset late in double support, where the loaded rear tip sits at
sub-micron penetration and its contact drops out for one step). The controller's
contact mode is the measured one, with the paper engine's plan rule for leaving
double support: when the plan's double support has ended (planned rear-tip
height above the front tip > ``plan_contact_height``), the controller switches to
single support on the front leg, which lifts the rear tip; the liftoff event
follows from the forces. A touch while the plan has the swing tip higher than
``scrape_clearance`` is a fall (a scrape), as in the paper engine; so are a hip
below ``fall_hip_height``, a torso tilt beyond ``fall_torso_tilt`` and no contact
at all for ``flight_timeout``. After a fall the posture is frozen and time
advances (as the paper engine). Slip: a tip in contact carrying ``slip_min_load``
of the weight whose |F_x/F_y| reaches mu (the cone limit) or that slides faster
than ``slip_speed``.
"""

import math
from typing import Dict, List, Optional, Tuple

import numpy as np

from biped_gait.exceptions import SimulationError
from biped_gait.model.joints import SupportLeg
from biped_gait.model.kinematics import hip_position, unit_derivative
from biped_gait.model.robot import RobotModel
from biped_gait.sim import engine_rules
from biped_gait.sim.controller import ControllerGains, Setpoint, TrackingController
from biped_gait.sim.engine_rules import (fall_reason, held_torques, leg_of, planned_height,
                                         scrape_reason, side, SIDES, step_size)
from biped_gait.sim.mujoco_model import build_model, load_mujoco, MujocoConfig
from biped_gait.sim.sim_types import (ContactMode, EventKind, SetpointSource, SimEvent, SimState,
                                      SimulatorConfig)


class MujocoSimulator:
    """The biped in MuJoCo, driven by the paper's tracking controller (an :class:`Engine`).

    Args:
        robot: the robot model.
        controller: the tracking controller (default gains if None).
        config: fall, friction and plan-contact settings shared with the paper engine
            (``integrator_step`` is not used: see ``mujoco_config``).
        mujoco_config: MuJoCo model and contact-detection settings.

    Attributes:
        model, data: the MuJoCo model and data.
        steps: MuJoCo steps taken so far.
        time: simulator time [s] (MuJoCo's ``data.time`` plus the reset offset).
        stance, mode: the controller's stance leg and contact mode.
        stance_x: world x of the stance tip [m].
        fallen: the walk ended with a fall.
        torque: joint torques (6,) [N m] of the last control period.
    """

    def __init__(self, robot: RobotModel, controller: Optional[TrackingController] = None,
                 config: SimulatorConfig = SimulatorConfig(),
                 mujoco_config: MujocoConfig = MujocoConfig()) -> None:
        self.robot = robot
        self.config = config
        self.mujoco_config = mujoco_config
        self.controller = controller or TrackingController(robot, ControllerGains())
        self.model = build_model(robot, config.friction_coefficient, mujoco_config)
        self._mj = mujoco = load_mujoco()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._tip_geom = {s: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f'{s}_tip')
                          for s in SIDES}
        self._geom_side = {g: s for s, g in self._tip_geom.items()}
        self._tip_site = {s: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f'{s}_tip')
                          for s in SIDES}
        self._shank = {s: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f'{s}_shank')
                       for s in SIDES}
        self._k = robot.tip_coefficients()
        self._mg = robot.total_mass * robot.gravity
        self._f6 = np.zeros(6)
        self._jac = np.zeros((3, m.nv))
        self.steps = 0
        self.max_penetration = 0.0
        self.reset_from_setpoint(Setpoint.hold(np.array([0.2, 0.0, 0.0, -0.2, 0.0, 0.0])))

    # -- state ---------------------------------------------------------------------
    def reset_from_setpoint(self, setpoint: Setpoint, time: float = 0.0,
                            x: float = 0.0) -> None:
        """Start at a setpoint's posture and rates (torso upright), tips on or above z = 0.

        As :meth:`HybridSimulator.reset_from_setpoint
        <biped_gait.sim.simulator.HybridSimulator.reset_from_setpoint>`: the lower tip is
        the stance tip, both tips within ``plan_contact_height`` of each other is double
        support with the rear leg as stance; the stance tip (single support) or the
        front tip (double support) is put at world ``x`` [m], height 0.
        """
        leg, mode, theta, dtheta, stance_x = engine_rules.initial_contact(
            setpoint, self._k, self.config.plan_contact_height, x)
        q = np.asarray(setpoint.positions, dtype=float)
        dq = np.asarray(setpoint.velocities, dtype=float)
        hip = np.array([stance_x, 0.0]) + hip_position(theta, self.robot)
        hip_v = (self.robot.length[:2] * dtheta[:2]) @ unit_derivative(theta[:2])
        mujoco = self._mj
        mujoco.mj_resetData(self.model, self.data)
        d = self.data
        d.qpos[:] = [hip[0], hip[1], 0.0, q[0], q[1], q[3], q[4]]
        d.qvel[:] = [hip_v[0], hip_v[1], dtheta[2], dq[0], dq[1], dq[3], dq[4]]
        mujoco.mj_forward(self.model, d)
        self._t0 = float(time)
        self.fallen = False
        self.torque = np.zeros(6)
        self.stance = leg
        self.mode = mode
        self.stance_x = stance_x
        self._contact = dict.fromkeys(SIDES, False)
        self._contact[side(leg)] = True
        if mode == ContactMode.DOUBLE:
            self._contact[side(leg.other)] = True
        self._slipping = dict.fromkeys(SIDES, False)
        self._since = {s: self._t0 for s in SIDES}
        self._below: Dict[str, Optional[float]] = dict.fromkeys(SIDES)
        self._airborne_since: Optional[float] = None
        self._read_contacts()

    @property
    def time(self) -> float:
        """Simulator time [s]."""
        return self._t0 + float(self.data.time)

    @time.setter
    def time(self, value: float) -> None:
        self._t0 = float(value) - float(self.data.time)

    def tip_positions(self) -> Dict[str, np.ndarray]:
        """World (x, height) of the tip points (sphere centres) [m], per side."""
        return {s: self.data.site_xpos[self._tip_site[s]][[0, 2]].copy() for s in SIDES}

    def absolute_angles(self, stance: SupportLeg) -> Tuple[np.ndarray, np.ndarray]:
        """Paper angles theta (5,) [rad] and rates [rad/s] of the MuJoCo state (stance first)."""
        qp, qv = self.data.qpos, self.data.qvel
        out = []
        for v in (qp, qv):
            pitch = v[2]
            lt, rt = pitch + v[3], pitch + v[5]
            ls, rs = lt + v[4], rt + v[6]
            if stance == SupportLeg.LEFT:
                out.append(np.array([ls, lt, pitch, rt, rs]))
            else:
                out.append(np.array([rs, rt, pitch, lt, ls]))
        return out[0], out[1]

    # -- contacts ------------------------------------------------------------------
    def _read_contacts(self) -> None:
        """Ground forces on the tips (world x, z) [N] and penetration from MuJoCo contacts."""
        m, d, mujoco = self.model, self.data, self._mj
        forces = {s: np.zeros(2) for s in SIDES}
        for i in range(d.ncon):
            c = d.contact[i]
            name = self._geom_side.get(int(c.geom2))
            sign = 1.0
            if name is None:
                name = self._geom_side.get(int(c.geom1))
                sign = -1.0
                if name is None:
                    continue
            mujoco.mj_contactForce(m, d, i, self._f6)
            f = sign * (c.frame.reshape(3, 3).T @ self._f6[:3])   # force on the tip, world
            forces[name] += f[[0, 2]]
            self.max_penetration = max(self.max_penetration, -float(c.dist))
        self._forces = forces

    def _tip_speed(self, name: str) -> float:
        self._mj.mj_jacSite(self.model, self.data, self._jac, None, self._tip_site[name])
        v = self._jac @ self.data.qvel
        return float(abs(v[0]))

    def _update_contacts(self, setpoints: SetpointSource, events: List[SimEvent]) -> None:
        """Contact hysteresis, touchdown/liftoff/slip/scrape events, the controller's mode."""
        c = self.mujoco_config
        self._read_contacts()
        t = self.time
        for name in SIDES:
            fn = float(self._forces[name][1])
            tip = self.data.site_xpos[self._tip_site[name]]
            if not self._contact[name] and fn > c.contact_force_on:
                self._contact[name] = True
                self._since[name] = t
                setpoint = setpoints(t)
                planned = planned_height(self._k, setpoint, leg_of(name).other)
                scrape = scrape_reason(setpoint, planned, name, float(tip[0]), self.config)
                if scrape is not None:
                    self._fall(events, *scrape)
                    return
                events.append(SimEvent(
                    EventKind.TOUCHDOWN, t,
                    f'{name} tip touched down at x={tip[0]:.4f} m (contact force {fn:.3g} N)',
                    name, {'x': float(tip[0]), 'normal_force': fn, 'height': float(tip[2]),
                           'planned_height': planned}))
            elif self._contact[name] and fn < c.contact_force_off:
                if self._below[name] is None:
                    self._below[name] = t
                if t - self._below[name] >= c.liftoff_debounce - 1e-12:
                    self._contact[name] = False
                    events.append(SimEvent(EventKind.LIFTOFF, self._below[name],
                                           f'{name} tip lifted off (normal force {fn:.3g} N)',
                                           name, {'normal_force': fn}))
                    self._below[name] = None
            elif self._contact[name]:
                self._below[name] = None
            self._check_slip(name, events)
        left, right = self._contact['left'], self._contact['right']
        if left and right:
            tips = self.tip_positions()
            rear = SupportLeg.LEFT if tips['left'][0] <= tips['right'][0] else SupportLeg.RIGHT
            self.stance, self.mode = rear, ContactMode.DOUBLE
            setpoint = setpoints(t)
            if setpoint.planned and (-planned_height(self._k, setpoint, rear)
                                     > self.config.plan_contact_height):
                self.stance, self.mode = rear.other, ContactMode.SINGLE   # plan: lift the rear
        elif left or right:
            self.stance = SupportLeg.LEFT if left else SupportLeg.RIGHT
            self.mode = ContactMode.SINGLE
        else:
            self.mode = ContactMode.SINGLE
        if left or right:
            self._airborne_since = None
        elif self._airborne_since is None:
            self._airborne_since = t
        elif t - self._airborne_since >= c.flight_timeout:
            self._fall(events, f'no ground contact for {c.flight_timeout} s', {})
        self.stance_x = float(self.tip_positions()[side(self.stance)][0])

    def _check_slip(self, name: str, events: List[SimEvent]) -> None:
        force = self._forces[name]
        if not self._contact[name] or force[1] < self.config.slip_min_load * self._mg:
            self._slipping[name] = False
            return
        ratio = abs(force[0]) / force[1]
        settled = self.time - self._since[name] >= self.mujoco_config.slip_settle
        speed = self._tip_speed(name) if settled else 0.0
        mu = self.config.friction_coefficient
        slipping = ratio >= mu * (1 - 1e-6) or speed > self.mujoco_config.slip_speed
        if slipping and not self._slipping[name]:
            events.append(SimEvent(EventKind.SLIP, self.time,
                                   f'{name} tip slips: |Fx/Fy| = {ratio:.3f} (mu = {mu}), '
                                   f'speed {speed:.3g} m/s', name,
                                   {'friction_ratio': ratio, 'normal_force': float(force[1]),
                                    'speed': speed}))
        self._slipping[name] = slipping

    def _check_fall(self, events: List[SimEvent]) -> None:
        """A fall (hip height, torso tilt) at the current posture."""
        reason = fall_reason(float(self.data.qpos[1]), float(self.data.qpos[2]), self.config)
        if reason is not None:
            self._fall(events, *reason)

    def _fall(self, events: List[SimEvent], message: str, values: Dict[str, float]) -> None:
        """Fall: freeze the posture (rates and torques zero) and report it."""
        self.fallen = True
        self.data.qvel[:] = 0.0
        self.torque = np.zeros(6)
        events.append(SimEvent(EventKind.FALL, self.time, message, None, values))

    # -- simulation ----------------------------------------------------------------
    def _apply(self, torque: np.ndarray) -> None:
        """Hip/knee motors and the ankle torques of tips in contact (module docstring)."""
        d = self.data
        d.ctrl[:] = torque[[0, 1, 3, 4]]
        d.xfrc_applied[:] = 0.0
        for name, index in (('left', 2), ('right', 5)):
            acts = leg_of(name) == self.stance or self.mode == ContactMode.DOUBLE
            if acts and self._contact[name]:
                d.xfrc_applied[self._shank[name], 4] = -torque[index]

    def advance(self, setpoints: SetpointSource, duration: float,
                torque: Optional[np.ndarray] = None) -> List[SimEvent]:
        """Advance by ``duration`` [s] with torques held (one control period).

        Args:
            setpoints: setpoint at any simulator time (controller and plan rules).
            duration: hold interval [s], integrated in MuJoCo steps of ``timestep``
                (the last one shortened to end on time).
            torque: joint torques (6,) [N m] to hold instead of the controller's.

        Returns:
            The events of the interval, in time order.

        Raises:
            SimulationError: MuJoCo's state stopped being finite.
        """
        events: List[SimEvent] = []
        if self.fallen:
            self._t0 += duration
            return events
        if torque is None:
            theta, dtheta = self.absolute_angles(self.stance)
            torque = held_torques(self.controller, self.config, setpoints, self.time, duration,
                                  theta, dtheta, self.stance, self.mode)[0]
        self.torque = np.asarray(torque, dtype=float)
        m, d, mujoco = self.model, self.data, self._mj
        h = self.mujoco_config.timestep
        end = self.time + duration
        while end - self.time > 1e-12 and not self.fallen:
            step = step_size(h, self.time, end)
            self._apply(self.torque)
            m.opt.timestep = step
            mujoco.mj_step(m, d)
            self.steps += 1
            if not math.isfinite(float(d.qpos.sum() + d.qvel.sum())):
                raise SimulationError(self.time, 'MuJoCo state not finite')
            self._update_contacts(setpoints, events)
            if not self.fallen:
                self._check_fall(events)
        m.opt.timestep = h
        if self.fallen:
            self._t0 = end - float(d.time)
            mujoco.mj_forward(m, d)
        return events

    # -- outputs -------------------------------------------------------------------
    def contact_forces(self) -> Tuple[np.ndarray, np.ndarray]:
        """Ground forces on the (stance, swing) tips (2,) [N] (world x, up) from MuJoCo."""
        if self.fallen:
            return np.zeros(2), np.zeros(2)
        return (self._forces[side(self.stance)].copy(),
                self._forces[side(self.stance.other)].copy())

    def joint_state(self) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Joint positions [rad], velocities [rad/s] and applied torques [N m], (6,) each."""
        theta, dtheta = self.absolute_angles(self.stance)
        return engine_rules.joint_state(theta, dtheta, self.stance, self.torque)

    def snapshot(self) -> SimState:
        """The current state, MuJoCo's contact forces and the centre of pressure (world frame).

        Tips are the sphere centres (x, height) [m]; the CoP is
        ``sum(x_i F_y,i + tau_ankle,i) / sum F_y,i`` over tips in contact (the applied
        ankle torques included, as the paper engine), nan without normal force.
        """
        theta, dtheta = self.absolute_angles(self.stance)
        tips = self.tip_positions()
        forces = {s: (self._forces[s] if not self.fallen else np.zeros(2)) for s in SIDES}
        ankle = {}
        for name, index in (('left', 2), ('right', 5)):
            acts = leg_of(name) == self.stance or self.mode == ContactMode.DOUBLE
            ankle[name] = float(self.torque[index]) if (acts and self._contact[name]
                                                        and not self.fallen) else 0.0
        st, sw = side(self.stance), side(self.stance.other)
        return engine_rules.snapshot(self.time, theta, dtheta, self.stance, self.mode,
                                     float(tips[st][0]), self.torque, self.data.qpos[:2],
                                     (tips[st], tips[sw]), (forces[st], forces[sw]),
                                     (ankle[st], ankle[sw]), self.fallen)

    def energy(self) -> float:
        """Kinetic plus potential energy [J] (MuJoCo's; potential zero at z = 0)."""
        self._mj.mj_energyPos(self.model, self.data)
        self._mj.mj_energyVel(self.model, self.data)
        return float(self.data.energy.sum())
