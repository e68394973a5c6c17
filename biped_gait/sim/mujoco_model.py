"""The MuJoCo model of the biped: MJCF generated from the robot model, and its compilation.

:func:`build_mjcf` writes the planar five-link biped of a
:class:`~biped_gait.model.robot.RobotModel` (one source of truth: the same masses,
inertias and lengths as the paper engine) as MJCF text, with point-contact tips on
flat ground and the integrator settings of :class:`MujocoConfig`; :func:`build_model`
compiles it. The stepping and contact events that use the model are
:mod:`biped_gait.sim.mujoco_engine`. ``mujoco`` itself is imported on first use
(:func:`load_mujoco`), so importing this module costs nothing without it.
"""

from dataclasses import dataclass
from typing import Any, Tuple
from xml.sax.saxutils import quoteattr

from biped_gait.model.robot import RobotModel

#: MuJoCo joint names in qpos/qvel order (all scalar joints).
MJ_JOINTS = ('base_x', 'base_z', 'base_pitch', 'left_hip', 'left_knee', 'right_hip',
             'right_knee')


@dataclass(frozen=True)
class MujocoConfig:
    """MuJoCo model (:func:`build_mjcf`) and contact-detection settings (the engine's).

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
    """MJCF (XML text) of the planar biped on flat ground.

    MuJoCo axes x forward, y left, z up; the paper's y is z.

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

    Args:
        robot: masses [kg], inertias [kg m^2], lengths [m], CoM offsets [m] (the
            stance-side thigh and shank, indices 1 and 0, are used for both legs).
        friction: sliding friction coefficient mu [-] of the tip-ground contact.
        config: timestep, integrator and contact parameters.

    Returns:
        The MJCF document.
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


#: The ``mujoco`` module once :func:`load_mujoco` has imported it.
_mujoco: Any = None


def load_mujoco() -> Any:
    """The ``mujoco`` module, imported on first use (optional and heavy: ~0.2 s, ~20 MB).

    So that importing the engine modules (as :mod:`biped_gait.sim.engine` does) costs
    nothing when the paper engine runs.

    Raises:
        ImportError: mujoco is not installed.
    """
    global _mujoco
    if _mujoco is None:
        import mujoco                      # optional heavy dependency, see above
        _mujoco = mujoco
    return _mujoco


def build_model(robot: RobotModel, friction: float = 0.8,
                config: MujocoConfig = MujocoConfig()) -> Any:
    """Compiled MuJoCo model (``mujoco.MjModel``) of :func:`build_mjcf`.

    Raises:
        ImportError: mujoco is not installed.
    """
    return load_mujoco().MjModel.from_xml_string(build_mjcf(robot, friction, config))
