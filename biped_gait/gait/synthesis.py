"""Gait synthesis: the paper's method end to end, with validation and a report.

:func:`synthesize` solves the swing tip (eqs 1-12), chooses V_h1, V_h2 (Section
2.3 (5)), solves the hip (eqs 13-23), builds the joint profiles (eq 24), and
checks the whole step at ``rate`` samples per second plus both sides of touchdown
(the end of single support, its left limit, and t = T_S in double support): reach
of every posture, double-support ZMP margin > 0, positive normal forces and
|F_x/F_y| < mu at every tip in contact. Any violation raises
:class:`InfeasibleGaitError` naming the parameters, the condition, the value and the
limit.
"""

from dataclasses import dataclass, field, replace
from typing import Dict, Optional, Tuple

import numpy as np

from biped_gait.exceptions import InfeasibleGaitError
from biped_gait.gait.gait import evaluate_step, Gait
from biped_gait.gait.hip import solve_hip
from biped_gait.gait.hip_velocity import optimise_hip_velocities
from biped_gait.gait.open_parameters import choose_open_parameters, OPEN, SEARCH_RATE
from biped_gait.gait.parameters import GaitParameters
from biped_gait.gait.swing import solve_swing
from biped_gait.model.dynamics import Dynamics
from biped_gait.model.energetics import energetics
from biped_gait.model.joints import JOINT_NAMES, joint_positions, MIRROR, Phase, SupportLeg
from biped_gait.model.robot import load_robot, RobotModel
from biped_gait.model.zmp import friction_ratio, segment_margin

#: Samples per second used to validate a step and compute the report.
VALIDATION_RATE = 1000.0
#: The end of single support is evaluated this long [s] before touchdown (its left limit:
#: at t = T_S itself the step is in double support).
SS_END = 1e-9


@dataclass(frozen=True)
class GaitReport:
    """Per-step quantities of a synthesised gait (SI units).

    Attributes:
        t_m: time of maximum swing clearance T_m [s].
        v_h1, v_h2: hip velocities V_h1, V_h2 [m/s].
        stability_margin: min over double support of the ZMP distance to the
            nearer tip [m] (upper bound S_L/4).
        mean_speed: S_L/2 / (T_S + T_D) [m/s].
        impact_velocity_jump: max |theta'+ - theta'-| of (A3) at touchdown [rad/s].
        peak_joint_torque: max |tau| over joints and time [N m].
        peak_torques: joint name -> max |tau| over a cycle [N m].
        max_friction_ratio: max |F_x/F_y| over tips in contact [-].
        min_normal_force: min F_y over tips in contact [N].
        mechanical_work: sum_j int |tau_j q_j'| dt over one step [J].
        cost_of_transport: mechanical work / (M g S_L/2) [-].
        peak_powers: joint name -> max |tau q'| over a cycle [W].
        swing_a, swing_b, hip_c, hip_d: polynomial coefficients (ascending, t in s).
        parameters: the resolved parameters.
        chosen: the parameters given as 'auto' and the values chosen for them.
    """

    t_m: float
    v_h1: float
    v_h2: float
    stability_margin: float
    mean_speed: float
    impact_velocity_jump: float
    peak_joint_torque: float
    peak_torques: Dict[str, float]
    max_friction_ratio: float
    min_normal_force: float
    mechanical_work: float
    cost_of_transport: float
    peak_powers: Dict[str, float]
    swing_a: Tuple[float, ...]
    swing_b: Tuple[float, ...]
    hip_c: Tuple[float, ...]
    hip_d: Tuple[float, ...]
    parameters: Dict[str, float] = field(default_factory=dict)
    chosen: Dict[str, float] = field(default_factory=dict)

    def as_dict(self) -> Dict[str, object]:
        """JSON-ready dict (the CLI's ``--json`` layout)."""
        return {
            'T_m': self.t_m, 'V_h1': self.v_h1, 'V_h2': self.v_h2,
            'stability_margin': self.stability_margin, 'mean_speed': self.mean_speed,
            'impact_velocity_jump': self.impact_velocity_jump,
            'peak_joint_torque': self.peak_joint_torque, 'peak_torques': dict(self.peak_torques),
            'max_friction_ratio': self.max_friction_ratio,
            'min_normal_force': self.min_normal_force,
            'mechanical_work': self.mechanical_work,
            'cost_of_transport': self.cost_of_transport, 'peak_powers': dict(self.peak_powers),
            'swing': {'a': list(self.swing_a), 'b': list(self.swing_b)},
            'hip': {'c': list(self.hip_c), 'd': list(self.hip_d)},
            'parameters': dict(self.parameters),
            'chosen': dict(self.chosen),
        }


@dataclass(frozen=True)
class SynthesisResult:
    """A validated gait and its report."""

    gait: Gait
    report: GaitReport


def _score(params: GaitParameters, robot: RobotModel) -> Tuple[float, float]:
    """(DS stability margin [m], cost of transport) of a candidate of the automatic choice."""
    report = synthesize(params, robot, rate=SEARCH_RATE).report
    return report.stability_margin, report.cost_of_transport


def synthesize(params: GaitParameters, robot: Optional[RobotModel] = None,
               rate: float = VALIDATION_RATE) -> SynthesisResult:
    """Synthesise and validate the gait for ``params`` (see module docstring).

    Raises:
        InfeasibleGaitError: the parameter combination admits no valid gait.
    """
    robot = robot or load_robot()
    p = params
    chosen: Dict[str, float] = {}
    if p.hip_height is not None and not p.hip_height < robot.leg_reach:
        check_postures(p, robot)          # names hip_height before any automatic search
    if any(getattr(p, name) is None for name in OPEN):
        chosen = choose_open_parameters(p, robot, lambda trial: _score(trial, robot))
        p = replace(p, **chosen)
    check_postures(p, robot)
    swing = solve_swing(p.step_length, p.single_support_duration, p.swing_clearance,
                        p.swing_clearance_x)
    v1, v2 = p.hip_velocity_start, p.hip_velocity_junction
    if v1 is None or v2 is None:
        v1, v2, _ = optimise_hip_velocities(p, robot, swing)
        chosen.update({name: v for name, v, given in (
            ('hip_velocity_start', v1, p.hip_velocity_start),
            ('hip_velocity_junction', v2, p.hip_velocity_junction)) if given is None})
    resolved = replace(p, hip_velocity_start=v1, hip_velocity_junction=v2)
    hip = solve_hip(p.step_length, p.single_support_duration, p.double_support_duration,
                    p.hip_height, p.hip_offset_single, p.hip_offset_double, v1, v2)
    gait = Gait(parameters=resolved, robot=robot, swing=swing, hip=hip,
                dynamics=Dynamics(robot))
    count = max(int(round(gait.step_duration * rate)), 20)
    t = np.linspace(0.0, gait.step_duration, count + 1)
    # The end of single support is a sample of its own (its left limit, T_S - SS_END):
    # the stance ankle torque peaks there and jumps at touchdown (t = T_S: double support).
    t = np.union1d(t, [p.single_support_duration - SS_END, p.single_support_duration])
    ev = evaluate_step(gait, t)
    gait.remember_step(t, ev)
    report = replace(_validate(gait, ev), chosen=dict(chosen))
    return SynthesisResult(gait=gait, report=report)


def check_postures(p: GaitParameters, robot: RobotModel) -> None:
    """Reach of the postures fixed by the parameters alone (before any search).

    The hip at H_h must be within the leg reach of each tip at the phase
    boundaries: start of single support (hip at -S_s0, tips at 0 and -S_L/2),
    start of double support (hip at S_D0, tips at 0 and S_L/2) and end of
    double support (hip at S_L/2 - S_s0).

    Raises:
        InfeasibleGaitError: a boundary posture is out of reach.
    """
    reach, min_reach = robot.leg_reach, robot.leg_min_reach
    if not p.hip_height < reach:
        raise InfeasibleGaitError(['hip_height'], 'hip_height < leg reach l1 + l2 needed',
                                  p.hip_height, reach)
    half = p.step_length / 2
    cases = (
        ('hip_offset_single', 'start of single support, stance tip', -p.hip_offset_single, 0.0),
        ('hip_offset_single', 'start of single support, rear tip', -p.hip_offset_single, -half),
        ('hip_offset_double', 'start of double support, rear tip', p.hip_offset_double, 0.0),
        ('hip_offset_double', 'start of double support, front tip', p.hip_offset_double, half),
        ('hip_offset_single', 'end of double support, rear tip', half - p.hip_offset_single, 0.0),
        ('hip_offset_single', 'end of double support, front tip', half - p.hip_offset_single,
         half),
    )
    for name, where, hip_x, tip_x in cases:
        distance = float(np.hypot(hip_x - tip_x, p.hip_height))
        if not min_reach <= distance < reach:
            limit = reach if distance >= reach else min_reach
            raise InfeasibleGaitError(
                [name, 'step_length', 'hip_height'],
                f'{where}: hip-to-tip distance must lie in [{min_reach:.4g}, {reach:.4g}) m',
                distance, limit)


def _validate(gait: Gait, ev: Dict[str, np.ndarray]) -> GaitReport:
    p = gait.parameters
    motion = ev['motion']
    double = motion.phase == Phase.DOUBLE_SUPPORT
    margin = float(np.min(segment_margin(ev['zmp'][double], 0.0, p.step_length / 2)))
    if not margin > 0.0:
        raise InfeasibleGaitError(
            ['hip_velocity_start', 'hip_velocity_junction', 'hip_offset_single',
             'hip_offset_double', 'double_support_duration'],
            'double-support ZMP leaves the support segment [0, S_L/2] (margin > 0 needed)',
            margin, 0.0)
    rear, front = ev['rear_force'], ev['front_force']
    normals = np.concatenate([rear[:, 1], front[double, 1]])
    min_normal = float(np.min(normals))
    if not min_normal > 0.0:
        raise InfeasibleGaitError(
            ['single_support_duration', 'double_support_duration', 'hip_height', 'step_length'],
            'a tip in contact would pull on the ground (normal force F_y > 0 needed)',
            min_normal, 0.0)
    ratios = np.concatenate([friction_ratio(rear), friction_ratio(front[double])])
    max_ratio = float(np.max(ratios))
    if not max_ratio < p.friction_coefficient:
        raise InfeasibleGaitError(
            ['friction_coefficient', 'step_length', 'single_support_duration'],
            'tip would slip: |F_x/F_y| < mu needed', max_ratio, p.friction_coefficient)
    touchdown = int(np.searchsorted(motion.t, p.single_support_duration))
    before = motion.dtheta[touchdown]
    after = gait.dynamics.impact(motion.theta[touchdown], before)
    peaks = np.abs(ev['tau']).max(axis=0)
    peaks = np.maximum(peaks, peaks[MIRROR])     # a cycle has both stances
    energy = energetics(motion.t, ev['tau'], joint_positions(motion.dtheta, SupportLeg.LEFT),
                        JOINT_NAMES, gait.robot.total_mass, gait.robot.gravity,
                        p.step_length / 2)
    powers = np.array([energy.peak_power[n] for n in JOINT_NAMES])
    powers = np.maximum(powers, powers[MIRROR])
    return GaitReport(
        t_m=gait.swing.t_m, v_h1=float(p.hip_velocity_start),
        v_h2=float(p.hip_velocity_junction), stability_margin=margin,
        mean_speed=p.mean_speed, impact_velocity_jump=float(np.max(np.abs(after - before))),
        peak_joint_torque=float(peaks.max()),
        peak_torques={name: float(v) for name, v in zip(JOINT_NAMES, peaks)},
        max_friction_ratio=max_ratio, min_normal_force=min_normal,
        mechanical_work=energy.work, cost_of_transport=energy.cost_of_transport,
        peak_powers={name: float(v) for name, v in zip(JOINT_NAMES, powers)},
        swing_a=tuple(map(float, gait.swing.a)), swing_b=tuple(map(float, gait.swing.b)),
        hip_c=tuple(map(float, gait.hip.c)), hip_d=tuple(map(float, gait.hip.d)),
        parameters=p.as_dict())
