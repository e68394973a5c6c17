"""The rules both engines apply alike, written once so that the two cannot drift apart.

The paper engine (:mod:`biped_gait.sim.simulator`) and the MuJoCo engine
(:mod:`biped_gait.sim.mujoco_engine`) differ in their dynamics and in how they detect
contacts, but not in these: which leg is the stance leg when a walk starts from a
setpoint, the planned tip heights of the plan-based contact rules (forward kinematics
of the setpoint), the fall criteria (hip height, torso tilt, a scrape mid-swing), the
integrator step that ends a control period on time, the torques held over a control
period, and the :class:`~biped_gait.sim.sim_types.SimState` snapshot with its centre of
pressure. Geometry in the paper's step frame (x forward, y up [m], stance tip at the
origin) unless a world position is named; ``k`` is
:meth:`~biped_gait.model.robot.RobotModel.tip_coefficients` (5,) [m].
"""

from typing import Dict, NamedTuple, Optional, Tuple

import numpy as np

from biped_gait.arrays import readonly
from biped_gait.model.joints import absolute_angles, joint_positions, SELECTION, SupportLeg
from biped_gait.sim.controller import ANGLES, Setpoint, TrackingController
from biped_gait.sim.sim_types import (ContactMode, SetpointSource, SimState,
                                      SimulatorConfig)

#: The two tips (and legs) by name, in the order of :class:`SupportLeg`.
SIDES = ('left', 'right')

#: A fall's (one line for people, numbers describing it) for a fall event.
FallReason = Tuple[str, Dict[str, float]]


def side(leg: SupportLeg) -> str:
    """'left' or 'right': the name of a leg (and of its tip) in events and snapshots."""
    return 'left' if leg == SupportLeg.LEFT else 'right'


def leg_of(name: str) -> SupportLeg:
    """The leg named 'left' or 'right' (the inverse of :func:`side`)."""
    return SupportLeg.LEFT if name == 'left' else SupportLeg.RIGHT


def tip_offset(k: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Swing tip relative to the stance tip (2,) [m] at absolute angles ``theta`` (5,) [rad]."""
    return np.array([k @ np.sin(theta), k @ np.cos(theta)])


def planned_height(k: np.ndarray, setpoint: Setpoint, stance: SupportLeg) -> float:
    """Planned height [m] of the ``stance.other`` tip above the ``stance`` tip in a setpoint."""
    return float(k @ np.cos(ANGLES[stance] @ setpoint.positions))


class InitialContact(NamedTuple):
    """Contact and state inferred from a setpoint (:func:`initial_contact`).

    Attributes:
        stance: the stance leg (the rear leg in double support).
        mode: single support, or double with both tips on the ground.
        theta, dtheta: absolute angles (5,) [rad] and rates [rad/s], torso upright,
            ``stance`` labelling.
        stance_x: world x of the stance tip [m].
    """

    stance: SupportLeg
    mode: ContactMode
    theta: np.ndarray
    dtheta: np.ndarray
    stance_x: float


def initial_contact(setpoint: Setpoint, k: np.ndarray, plan_contact_height: float,
                    x: float) -> InitialContact:
    """Which leg stands, and in which contact mode, when a walk starts from a setpoint.

    The leg whose tip is lower is the stance leg (single support); with both tips
    within ``plan_contact_height`` [m] of each other the walk starts in double
    support with the rear leg as stance. The stance tip (single support) or the front
    tip (double support) is put at world ``x`` [m].
    """
    leg = SupportLeg.LEFT
    theta = absolute_angles(setpoint.positions, 0.0, leg)
    rel = tip_offset(k, theta)                   # right tip - left tip
    if abs(rel[1]) <= plan_contact_height:
        mode = ContactMode.DOUBLE
        swap = rel[0] < 0                        # the rear leg is the stance leg
    else:
        mode = ContactMode.SINGLE
        swap = rel[1] < 0                        # the lower leg is the stance leg
    if swap:
        leg = SupportLeg.RIGHT
        theta = absolute_angles(setpoint.positions, 0.0, leg)
        rel = tip_offset(k, theta)
    dtheta = absolute_angles(setpoint.velocities, 0.0, leg)
    stance_x = x - rel[0] if mode == ContactMode.DOUBLE else x
    return InitialContact(leg, mode, theta, dtheta, float(stance_x))


def fall_reason(hip_height: float, torso_pitch: float,
                config: SimulatorConfig) -> Optional[FallReason]:
    """Why the posture is a fall (hip too low, torso tilted too far), or None.

    Args:
        hip_height: world height of the hip [m].
        torso_pitch: absolute torso angle theta_3 [rad].
        config: ``fall_hip_height`` [m] and ``fall_torso_tilt`` [rad].
    """
    if hip_height < config.fall_hip_height:
        return (f'hip at {hip_height:.3f} m < {config.fall_hip_height} m',
                {'hip_height': hip_height})
    if abs(torso_pitch) > config.fall_torso_tilt:
        return (f'torso tilt {torso_pitch:.3f} rad beyond +/-{config.fall_torso_tilt} rad',
                {'torso_pitch': torso_pitch})
    return None


def scrape_reason(setpoint: Setpoint, planned: float, name: str, x: float,
                  config: SimulatorConfig) -> Optional[FallReason]:
    """Why a tip touching the ground is a fall (a scrape mid-swing), or None.

    Args:
        setpoint: the setpoint at the touch (only a ``planned`` one can scrape).
        planned: the tip's planned height above the stance tip [m]
            (:func:`planned_height`).
        name: the tip, 'left' or 'right'.
        x: world x of the touch [m].
        config: ``scrape_clearance`` [m].
    """
    if not (setpoint.planned and planned > config.scrape_clearance):
        return None
    return (f'{name} swing tip touched the ground mid-swing (planned height {planned:.4f} m'
            f' > {config.scrape_clearance} m)', {'planned_height': planned, 'x': x})


def step_size(step: float, t: float, end: float) -> float:
    """The integrator step [s] from time ``t`` towards ``end`` [s].

    ``step``, or all that remains when less than 1 ns would be left after it (the last
    step of a control period is stretched or shortened to end on time).
    """
    h = min(step, end - t)
    return end - t if end - t - h < 1e-9 else h


def held_torques(controller: TrackingController, config: SimulatorConfig,
                 setpoints: SetpointSource, time: float, duration: float, theta: np.ndarray,
                 dtheta: np.ndarray, stance: SupportLeg,
                 mode: ContactMode) -> Tuple[np.ndarray, Setpoint, Setpoint]:
    """The controller's joint torques (6,) [N m] held from ``time`` for ``duration`` [s].

    The feedback acts on the setpoint at ``time`` [s]; the feedforward effort is taken
    at the middle of the hold interval when ``config.feedforward_midpoint`` (a
    second-order accurate sample-and-hold), else at its start.

    Returns:
        The torques, the setpoint at ``time`` and the feedforward setpoint.
    """
    setpoint = setpoints(time)
    mid = setpoints(time + 0.5 * duration) if config.feedforward_midpoint else setpoint
    torque = controller.torques(theta, dtheta, stance, mode == ContactMode.DOUBLE,
                                setpoint, mid)
    return torque, setpoint, mid


def joint_state(theta: np.ndarray, dtheta: np.ndarray, stance: SupportLeg,
                torque: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint positions [rad], velocities [rad/s] and applied torques [N m], (6,) each."""
    sel = SELECTION[stance]
    return sel @ theta, sel @ dtheta, torque.copy()


def snapshot(time: float, theta: np.ndarray, dtheta: np.ndarray, stance: SupportLeg,
             mode: ContactMode, stance_x: float, torque: np.ndarray, hip: np.ndarray,
             tips: Tuple[np.ndarray, np.ndarray], forces: Tuple[np.ndarray, np.ndarray],
             ankle_torques: Tuple[float, float], fallen: bool) -> SimState:
    """A :class:`SimState` (arrays copied read-only) and its centre of pressure.

    Args:
        time: simulator time [s].
        theta: absolute angles (5,) [rad], ``stance`` labelling.
        dtheta: their rates (5,) [rad/s].
        stance: stance leg.
        mode: contact mode.
        stance_x: world x of the stance tip [m].
        torque: applied joint torques (6,) [N m].
        hip: world hip position (2,) [m].
        tips: world (x, height) [m] of the (stance, swing) tips.
        forces: ground forces (x, normal) [N] on the (stance, swing) tips.
        ankle_torques: ankle torques [N m] the ground takes at the (stance, swing)
            tips (zero for a tip in the air).
        fallen: the walk ended with a fall.

    The centre of pressure is ``sum(x_i F_y,i + tau_ankle,i) / sum F_y,i`` over both
    tips [m] (nan without normal force).
    """
    (st_tip, sw_tip), (st_force, sw_force) = tips, forces
    st_ankle, sw_ankle = ankle_torques
    normal = st_force[1] + sw_force[1]
    cop = ((st_tip[0] * st_force[1] + st_ankle + sw_tip[0] * sw_force[1] + sw_ankle)
           / normal) if normal > 0 else float('nan')
    if stance == SupportLeg.LEFT:
        left, right = (st_tip, st_force, st_ankle), (sw_tip, sw_force, sw_ankle)
    else:
        left, right = (sw_tip, sw_force, sw_ankle), (st_tip, st_force, st_ankle)
    return SimState(
        time=time, theta=readonly(theta, float), dtheta=readonly(dtheta, float),
        stance=stance, mode=mode, stance_x=stance_x,
        positions=readonly(joint_positions(theta, stance), float),
        velocities=readonly(joint_positions(dtheta, stance), float),
        torques=readonly(torque, float), hip=readonly(hip, float),
        left_tip=readonly(left[0], float), right_tip=readonly(right[0], float),
        left_force=readonly(left[1], float), right_force=readonly(right[1], float),
        left_ankle_torque=left[2], right_ankle_torque=right[2], cop=float(cop), fallen=fallen)
