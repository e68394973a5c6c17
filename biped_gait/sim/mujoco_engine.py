"""A second, independent engine: the same five-link biped simulated by MuJoCo.

:class:`MujocoSimulator` has the interface of
:class:`~biped_gait.sim.simulator.HybridSimulator` that ``biped_sim`` uses
(``reset_from_setpoint``, ``advance``, ``snapshot``, ``joint_state``, ``time``,
``stance``, ``mode``, ``stance_x``, ``fallen``, ``steps``) and the same controller
(:class:`~biped_gait.sim.controller.TrackingController`, fed with the MuJoCo state
mapped to the paper's absolute angles). It shares no dynamics code with the paper
engine: MuJoCo builds its own equations of motion from an MJCF model generated here
from the same :class:`~biped_gait.model.robot.RobotModel` (one source of truth).

Model (:func:`build_mjcf`; MuJoCo axes x forward, y left, z up; the paper's y is z):

* ``torso``: the floating base, its frame at the hip point, with three joints in
  this order - ``base_x`` (slide x), ``base_z`` (slide z), ``base_pitch`` (hinge
  about +y = the paper's theta_3). Slides come before the hinge, so they move along
  world x and z. CoM at ``z = +com``.
* ``<side>_thigh`` at ``y = +/-0.09`` (as the URDF), hinge ``<side>_hip`` about +y,
  CoM at ``z = -(l - com)``; ``<side>_shank`` at the knee ``z = -l_thigh``, hinge
  ``<side>_knee``, CoM at ``z = -(l - com)``, tip at ``z = -l_shank``.
  A positive rotation about +y is the paper's positive absolute angle, so the
  MuJoCo hinges are exactly the URDF joint positions of :mod:`biped_gait.model.joints`.
* Inertials are explicit (``inertiafromgeom`` off): the paper's mass, CoM and
  sagittal moment per link, the other two principal moments equal to it (as the
  URDF; they play no part in planar motion). Geoms carry no mass.
* **No ankle joint and no foot body.** The paper's feet are massless, so a foot
  body would only add a stiff, tiny-mass DOF (a 1e-3 kg foot needs a far smaller
  timestep). The ankle positions reported are the level-foot angle -theta_shank,
  as :func:`~biped_gait.model.joints.joint_positions` defines them.
* **Ankle torque**: in the paper the stance ankle torque acts between the ground
  and the shank through a massless foot resting on the ground
  (T_theta1 = -tau_ankle, :func:`~biped_gait.model.joints.actuation_matrix`). It is
  realised exactly so: a pure torque ``-tau_ankle`` about world +y on the shank
  (``xfrc_applied``) while that tip is in contact, its reaction taken by the
  ground (which a flat massless foot transmits while the centre of pressure stays
  under it - the paper's ZMP condition, reported as ``cop`` like the paper engine).
  A point-contact sphere cannot carry a moment, and a finite sole would change the
  model being compared. The swing ankle acts only in double support (as B).
* Hip and knee torques: ``motor`` actuators (gear 1, unlimited; the controller
  clips).
* **Contacts**: a sphere of radius ``tip_radius`` (1 mm) centred on each tip
  against a plane at ``z = -tip_radius``, so an undeformed contact has the tip at
  z = 0 like the paper. The small radius keeps the rolling of the sphere (the tip
  moves r dtheta_shank ~ 0.6 mm per step) negligible. Only tip-floor pairs
  collide (contype/conaffinity). ``condim`` 3, elliptic cone, friction mu.
  ``solref = (5 ms, 1)``: a time constant of 10 integrator steps (MuJoCo needs
  >= 2 for stability) and critical damping, i.e. a plastic-like impact (the
  paper's impact (A3) is plastic) without bounce; ``solimp = (0.95, 0.99, 1 mm)``.
  With these the penetration stays below 0.07 mm; the tip sphere's rolling and
  the soft friction cone's creep move each touchdown ~0.7 mm ahead of the paper
  engine's per step (measured by the test).
* Integrator ``implicitfast`` at 0.5 ms (2 kHz, the paper engine's step; MuJoCo's
  recommended integrator; semi-implicit Euler in this undamped model, first order,
  which at h omega_n = 0.025 of the 50 rad/s tracking loop is well resolved).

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

from dataclasses import dataclass
import math
from typing import Any, Dict, List, Optional, Tuple
from xml.sax.saxutils import quoteattr

import numpy as np

from biped_gait.arrays import readonly
from biped_gait.exceptions import SimulationError
from biped_gait.model.joints import absolute_angles, joint_positions, SELECTION, SupportLeg
from biped_gait.model.robot import RobotModel
from biped_gait.sim.controller import ANGLES, ControllerGains, Setpoint, TrackingController
from biped_gait.sim.simulator import (ContactMode, EventKind, SetpointSource, SimEvent, SimState,
                                      SimulatorConfig)

#: MuJoCo joint names in qpos/qvel order (all scalar joints).
MJ_JOINTS = ('base_x', 'base_z', 'base_pitch', 'left_hip', 'left_knee', 'right_hip',
             'right_knee')
_SIDES = ('left', 'right')


@dataclass(frozen=True)
class MujocoConfig:
    """MuJoCo model and contact-detection settings (module docstring).

    Attributes:
        timestep: integrator step [s].
        integrator: MuJoCo integrator name ('implicitfast', 'Euler', 'RK4', 'implicit').
        tip_radius: radius of the tip contact spheres [m].
        solref: contact (time constant [s], damping ratio [-]).
        solimp: contact impedance (d0, dwidth, width [m]).
        contact_force_on: normal force [N] above which a tip is in contact.
        contact_force_off: normal force [N] below which a tip in contact lifts off,
            once it has stayed below for ``liftoff_debounce`` [s] (the event carries
            the time it first dropped below).
        flight_timeout: no contact for this long [s] is a fall.
        slip_speed: a loaded tip sliding faster than this [m/s] slips (checked from
            ``slip_settle`` [s] after its touchdown: the impact transient of the soft
            contact lasts a few time constants).
    """

    timestep: float = 5e-4
    integrator: str = 'implicitfast'
    tip_radius: float = 1e-3
    solref: Tuple[float, float] = (5e-3, 1.0)
    solimp: Tuple[float, float, float] = (0.95, 0.99, 1e-3)
    contact_force_on: float = 1.0
    contact_force_off: float = 0.2
    liftoff_debounce: float = 2e-3
    flight_timeout: float = 0.05
    slip_speed: float = 0.02
    slip_settle: float = 0.02

    def __post_init__(self) -> None:
        for name in ('timestep', 'tip_radius', 'contact_force_on', 'flight_timeout',
                     'slip_speed', 'slip_settle'):
            if not getattr(self, name) > 0:
                raise ValueError(f'{name} must be > 0, got {getattr(self, name)}')
        if not self.liftoff_debounce >= 0:
            raise ValueError(f'liftoff_debounce must be >= 0, got {self.liftoff_debounce}')
        if not 0 <= self.contact_force_off <= self.contact_force_on:
            raise ValueError('need 0 <= contact_force_off <= contact_force_on')


def _n(value: float) -> str:
    return f'{float(value):.12g}'


def _inertial(mass: float, inertia: float, z: float) -> str:
    i = _n(inertia)
    return (f'<inertial pos="0 0 {_n(z)}" mass="{_n(mass)}" '
            f'diaginertia="{i} {i} {i}"/>')


def build_mjcf(robot: RobotModel, friction: float = 0.8,
               config: MujocoConfig = MujocoConfig()) -> str:
    """MJCF (XML text) of the planar biped on flat ground (module docstring).

    Args:
        robot: masses [kg], inertias [kg m^2], lengths [m], CoM offsets [m] (the
            stance-side thigh and shank, indices 1 and 0, are used for both legs).
        friction: sliding friction coefficient mu [-] of the tip-ground contact.
        config: timestep, integrator and contact parameters.
    """
    ln, com, m, inertia = robot.length, robot.com, robot.mass, robot.inertia
    r = config.tip_radius
    contact = (f'solref="{_n(config.solref[0])} {_n(config.solref[1])}" '
               f'solimp="{" ".join(_n(v) for v in config.solimp)}"')
    legs = []
    for side, y in (('left', robot.hip_half_width), ('right', -robot.hip_half_width)):
        legs.append(f"""
      <body name="{side}_thigh" pos="0 {_n(y)} 0">
        <joint name="{side}_hip" type="hinge" axis="0 1 0"/>
        {_inertial(m[1], inertia[1], -(ln[1] - com[1]))}
        <geom type="capsule" fromto="0 0 0 0 0 {_n(-ln[1])}" size="0.02"
              contype="0" conaffinity="0" group="1"/>
        <body name="{side}_shank" pos="0 0 {_n(-ln[1])}">
          <joint name="{side}_knee" type="hinge" axis="0 1 0"/>
          {_inertial(m[0], inertia[0], -(ln[0] - com[0]))}
          <geom type="capsule" fromto="0 0 0 0 0 {_n(-ln[0])}" size="0.015"
                contype="0" conaffinity="0" group="1"/>
          <geom name="{side}_tip" type="sphere" size="{_n(r)}" pos="0 0 {_n(-ln[0])}"
                contype="0" conaffinity="1" condim="3" friction="{_n(friction)} 0 0"
                {contact}/>
          <site name="{side}_tip" pos="0 0 {_n(-ln[0])}"/>
        </body>
      </body>""")
    motors = '\n'.join(f'    <motor name="{j}" joint="{j}" gear="1"/>'
                       for j in MJ_JOINTS[3:])
    return f"""<mujoco model={quoteattr(robot.name)}>
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="{_n(config.timestep)}" integrator="{config.integrator}"
          gravity="0 0 {_n(-robot.gravity)}" cone="elliptic"/>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1" pos="0 0 {_n(-r)}"
          contype="1" conaffinity="0" condim="3" friction="{_n(friction)} 0 0" {contact}/>
    <body name="torso" pos="0 0 0">
      <joint name="base_x" type="slide" axis="1 0 0"/>
      <joint name="base_z" type="slide" axis="0 0 1"/>
      <joint name="base_pitch" type="hinge" axis="0 1 0"/>
      {_inertial(m[2], inertia[2], com[2])}
      <geom type="box" pos="0 0 {_n(ln[2] / 2)}" size="0.04 0.08 {_n(ln[2] / 2)}"
            contype="0" conaffinity="0" group="1"/>{''.join(legs)}
    </body>
  </worldbody>
  <actuator>
{motors}
  </actuator>
</mujoco>
"""


#: The ``mujoco`` module once :func:`_load_mujoco` has imported it.
mujoco: Any = None


def _load_mujoco() -> Any:
    """Import ``mujoco`` on first use (an optional heavy dependency: ~0.2 s, ~20 MB).

    So that importing this module (as :mod:`biped_gait.sim.sim_runtime` does) costs
    nothing when the paper engine runs.

    Raises:
        ImportError: mujoco is not installed.
    """
    global mujoco
    if mujoco is None:
        import mujoco as module            # optional heavy dependency, see above
        mujoco = module
    return mujoco


def build_model(robot: RobotModel, friction: float = 0.8,
                config: MujocoConfig = MujocoConfig()) -> 'mujoco.MjModel':
    """Compiled MuJoCo model of :func:`build_mjcf`.

    Raises:
        ImportError: mujoco is not installed.
    """
    return _load_mujoco().MjModel.from_xml_string(build_mjcf(robot, friction, config))


class MujocoSimulator:
    """The biped in MuJoCo, driven by the paper's tracking controller.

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
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._tip_geom = {s: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f'{s}_tip')
                          for s in _SIDES}
        self._geom_side = {g: s for s, g in self._tip_geom.items()}
        self._tip_site = {s: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f'{s}_tip')
                          for s in _SIDES}
        self._shank = {s: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f'{s}_shank')
                       for s in _SIDES}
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
        h = self.config.plan_contact_height
        q = np.asarray(setpoint.positions, dtype=float)
        dq = np.asarray(setpoint.velocities, dtype=float)
        leg = SupportLeg.LEFT
        theta = absolute_angles(q, 0.0, leg)
        rel = self._tip_rel(theta)
        if abs(rel[1]) <= h:
            mode, swap = ContactMode.DOUBLE, rel[0] < 0
        else:
            mode, swap = ContactMode.SINGLE, rel[1] < 0
        if swap:
            leg = SupportLeg.RIGHT
            theta = absolute_angles(q, 0.0, leg)
            rel = self._tip_rel(theta)
        dtheta = absolute_angles(dq, 0.0, leg)
        stance_x = x - rel[0] if mode == ContactMode.DOUBLE else float(x)
        ln = self.robot.length
        hip = np.array([stance_x, 0.0]) + ln[0] * np.array([np.sin(theta[0]), np.cos(theta[0])]) \
            + ln[1] * np.array([np.sin(theta[1]), np.cos(theta[1])])
        hip_v = (ln[0] * np.array([np.cos(theta[0]), -np.sin(theta[0])]) * dtheta[0]
                 + ln[1] * np.array([np.cos(theta[1]), -np.sin(theta[1])]) * dtheta[1])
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
        self._contact = dict.fromkeys(_SIDES, False)
        self._contact[_side(leg)] = True
        if mode == ContactMode.DOUBLE:
            self._contact[_side(leg.other)] = True
        self._slipping = dict.fromkeys(_SIDES, False)
        self._since = {s: self._t0 for s in _SIDES}
        self._below: Dict[str, Optional[float]] = dict.fromkeys(_SIDES)
        self._airborne_since: Optional[float] = None
        self._read_contacts()

    @property
    def time(self) -> float:
        """Simulator time [s]."""
        return self._t0 + float(self.data.time)

    @time.setter
    def time(self, value: float) -> None:
        self._t0 = float(value) - float(self.data.time)

    def _tip_rel(self, theta: np.ndarray) -> np.ndarray:
        """Swing tip relative to the stance tip (2,) [m] (paper geometry)."""
        return np.array([self._k @ np.sin(theta), self._k @ np.cos(theta)])

    def tip_positions(self) -> Dict[str, np.ndarray]:
        """World (x, height) of the tip points (sphere centres) [m], per side."""
        return {s: self.data.site_xpos[self._tip_site[s]][[0, 2]].copy() for s in _SIDES}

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
        m, d = self.model, self.data
        forces = {s: np.zeros(2) for s in _SIDES}
        for i in range(d.ncon):
            c = d.contact[i]
            side = self._geom_side.get(int(c.geom2))
            sign = 1.0
            if side is None:
                side = self._geom_side.get(int(c.geom1))
                sign = -1.0
                if side is None:
                    continue
            mujoco.mj_contactForce(m, d, i, self._f6)
            f = sign * (c.frame.reshape(3, 3).T @ self._f6[:3])   # force on the tip, world
            forces[side] += f[[0, 2]]
            self.max_penetration = max(self.max_penetration, -float(c.dist))
        self._forces = forces

    def _tip_speed(self, side: str) -> float:
        mujoco.mj_jacSite(self.model, self.data, self._jac, None, self._tip_site[side])
        v = self._jac @ self.data.qvel
        return float(abs(v[0]))

    def _update_contacts(self, setpoints: SetpointSource, events: List[SimEvent]) -> None:
        """Contact hysteresis, touchdown/liftoff/slip/scrape events, the controller's mode."""
        c = self.mujoco_config
        self._read_contacts()
        t = self.time
        for side in _SIDES:
            fn = float(self._forces[side][1])
            tip = self.data.site_xpos[self._tip_site[side]]
            if not self._contact[side] and fn > c.contact_force_on:
                self._contact[side] = True
                self._since[side] = t
                setpoint = setpoints(t)
                leg = SupportLeg.LEFT if side == 'left' else SupportLeg.RIGHT
                planned = self._planned_height(setpoint, leg.other)
                if setpoint.planned and planned > self.config.scrape_clearance:
                    self._fall(events, f'{side} swing tip touched the ground mid-swing '
                               f'(planned height {planned:.4f} m > '
                               f'{self.config.scrape_clearance} m)',
                               {'planned_height': planned, 'x': float(tip[0])})
                    return
                events.append(SimEvent(
                    EventKind.TOUCHDOWN, t,
                    f'{side} tip touched down at x={tip[0]:.4f} m (contact force {fn:.3g} N)',
                    side, {'x': float(tip[0]), 'normal_force': fn, 'height': float(tip[2]),
                           'planned_height': planned}))
            elif self._contact[side] and fn < c.contact_force_off:
                if self._below[side] is None:
                    self._below[side] = t
                if t - self._below[side] >= c.liftoff_debounce - 1e-12:
                    self._contact[side] = False
                    events.append(SimEvent(EventKind.LIFTOFF, self._below[side],
                                           f'{side} tip lifted off (normal force {fn:.3g} N)',
                                           side, {'normal_force': fn}))
                    self._below[side] = None
            elif self._contact[side]:
                self._below[side] = None
            self._check_slip(side, events)
        left, right = self._contact['left'], self._contact['right']
        if left and right:
            tips = self.tip_positions()
            rear = SupportLeg.LEFT if tips['left'][0] <= tips['right'][0] else SupportLeg.RIGHT
            self.stance, self.mode = rear, ContactMode.DOUBLE
            setpoint = setpoints(t)
            if setpoint.planned and (-self._planned_height(setpoint, rear)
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
        self.stance_x = float(self.tip_positions()[_side(self.stance)][0])

    def _planned_height(self, setpoint: Setpoint, stance: SupportLeg) -> float:
        """Planned height [m] of the ``stance.other`` tip above the ``stance`` tip."""
        return float(self._k @ np.cos(ANGLES[stance] @ setpoint.positions))

    def _check_slip(self, side: str, events: List[SimEvent]) -> None:
        force = self._forces[side]
        if not self._contact[side] or force[1] < self.config.slip_min_load * self._mg:
            self._slipping[side] = False
            return
        ratio = abs(force[0]) / force[1]
        settled = self.time - self._since[side] >= self.mujoco_config.slip_settle
        speed = self._tip_speed(side) if settled else 0.0
        mu = self.config.friction_coefficient
        slipping = ratio >= mu * (1 - 1e-6) or speed > self.mujoco_config.slip_speed
        if slipping and not self._slipping[side]:
            events.append(SimEvent(EventKind.SLIP, self.time,
                                   f'{side} tip slips: |Fx/Fy| = {ratio:.3f} (mu = {mu}), '
                                   f'speed {speed:.3g} m/s', side,
                                   {'friction_ratio': ratio, 'normal_force': float(force[1]),
                                    'speed': speed}))
        self._slipping[side] = slipping

    def _check_fall(self, events: List[SimEvent]) -> None:
        c = self.config
        hip_z, pitch = float(self.data.qpos[1]), float(self.data.qpos[2])
        if hip_z < c.fall_hip_height:
            self._fall(events, f'hip at {hip_z:.3f} m < {c.fall_hip_height} m',
                       {'hip_height': hip_z})
        elif abs(pitch) > c.fall_torso_tilt:
            self._fall(events, f'torso tilt {pitch:.3f} rad beyond +/-{c.fall_torso_tilt} rad',
                       {'torso_pitch': pitch})

    def _fall(self, events: List[SimEvent], message: str, values: Dict[str, float]) -> None:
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
        for side, index in (('left', 2), ('right', 5)):
            leg = SupportLeg.LEFT if side == 'left' else SupportLeg.RIGHT
            acts = leg == self.stance or self.mode == ContactMode.DOUBLE
            if acts and self._contact[side]:
                d.xfrc_applied[self._shank[side], 4] = -torque[index]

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
            setpoint = setpoints(self.time)
            mid = setpoints(self.time + 0.5 * duration) \
                if self.config.feedforward_midpoint else setpoint
            theta, dtheta = self.absolute_angles(self.stance)
            torque = self.controller.torques(theta, dtheta, self.stance,
                                             self.mode == ContactMode.DOUBLE, setpoint, mid)
        self.torque = np.asarray(torque, dtype=float)
        m, d = self.model, self.data
        h = self.mujoco_config.timestep
        end = self.time + duration
        while end - self.time > 1e-12 and not self.fallen:
            step = min(h, end - self.time)
            if end - self.time - step < 1e-9:
                step = end - self.time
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
        st = _side(self.stance)
        return self._forces[st].copy(), self._forces[_side(self.stance.other)].copy()

    def joint_state(self) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Joint positions [rad], velocities [rad/s] and applied torques [N m], (6,) each."""
        theta, dtheta = self.absolute_angles(self.stance)
        sel = SELECTION[self.stance]
        return sel @ theta, sel @ dtheta, self.torque.copy()

    def snapshot(self) -> SimState:
        """The current state, MuJoCo's contact forces and the centre of pressure (world frame).

        Tips are the sphere centres (x, height) [m]; the CoP is
        ``sum(x_i F_y,i + tau_ankle,i) / sum F_y,i`` over tips in contact (the applied
        ankle torques included, as the paper engine), nan without normal force.
        """
        theta, dtheta = self.absolute_angles(self.stance)
        tips = self.tip_positions()
        forces = {s: (self._forces[s] if not self.fallen else np.zeros(2)) for s in _SIDES}
        ankle = {}
        for side, index in (('left', 2), ('right', 5)):
            leg = SupportLeg.LEFT if side == 'left' else SupportLeg.RIGHT
            acts = leg == self.stance or self.mode == ContactMode.DOUBLE
            ankle[side] = float(self.torque[index]) if (acts and self._contact[side]
                                                        and not self.fallen) else 0.0
        normal = forces['left'][1] + forces['right'][1]
        cop = (sum(tips[s][0] * forces[s][1] + ankle[s] for s in _SIDES) / normal
               if normal > 0 else float('nan'))
        arrays = {'theta': theta, 'dtheta': dtheta,
                  'positions': joint_positions(theta, self.stance),
                  'velocities': joint_positions(dtheta, self.stance),
                  'torques': self.torque, 'hip': self.data.qpos[:2],
                  'left_tip': tips['left'], 'right_tip': tips['right'],
                  'left_force': forces['left'], 'right_force': forces['right']}
        return SimState(
            time=self.time, stance=self.stance, mode=self.mode,
            stance_x=float(tips[_side(self.stance)][0]),
            left_ankle_torque=ankle['left'], right_ankle_torque=ankle['right'],
            cop=float(cop), fallen=self.fallen,
            **{name: readonly(value, float) for name, value in arrays.items()})

    def energy(self) -> float:
        """Kinetic plus potential energy [J] (MuJoCo's; potential zero at z = 0)."""
        mujoco.mj_energyPos(self.model, self.data)
        mujoco.mj_energyVel(self.model, self.data)
        return float(self.data.energy.sum())


def _side(leg: SupportLeg) -> str:
    return 'left' if leg == SupportLeg.LEFT else 'right'
