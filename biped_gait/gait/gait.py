"""Gait assembly: joint profiles of a full cycle (two steps, legs exchanged).

A step is single support (t in [0, T_S)) then double support ([T_S, T_S + T_D)),
in the step frame (origin at the stance tip). After double support the front leg
becomes the stance leg: links are relabelled 1<->5, 2<->4 and the origin moves
S_L/2 forward. Step 0 of a cycle has the left leg in stance, step 1 the right.
World frame: x forward, y up, origin at the stance tip of step 0 of cycle 0.
Positions [m], angles [rad], times [s], forces [N], torques [N m].
"""

from dataclasses import dataclass
from typing import Dict, Optional

import numpy as np

from biped_gait.arrays import readonly
from biped_gait.gait.hip import HipTrajectory
from biped_gait.gait.parameters import GaitParameters
from biped_gait.gait.swing import SwingTrajectory
from biped_gait.model import inverse_dynamics
from biped_gait.model.dynamics import Dynamics
from biped_gait.model.jit import model_vector, synthesis_kernels
from biped_gait.model.joints import (actuation_matrix, joint_positions,
                                     joint_torques_single_support, MIRROR, Phase, SELECTION,
                                     SupportLeg)
from biped_gait.model.kinematics import com_kinematics, leg_ik, leg_rates
from biped_gait.model.robot import RobotModel
from biped_gait.model.zmp import zmp_from_links


@dataclass(frozen=True)
class StepMotion:
    """Kinematics of one step in its own frame at step times ``t`` (all (N, ...)).

    theta, dtheta, ddtheta are the paper's absolute angles theta_1..theta_5 and
    their analytic time derivatives; hip and swing_tip (N, 2) positions.
    """

    t: np.ndarray
    phase: np.ndarray
    theta: np.ndarray
    dtheta: np.ndarray
    ddtheta: np.ndarray
    hip: np.ndarray
    swing_tip: np.ndarray


def step_motion(swing: SwingTrajectory, hip: HipTrajectory, step_length: float,
                robot: RobotModel, t: np.ndarray) -> StepMotion:
    """Joint profiles by inverse kinematics (eq 24) at step times t in [0, T_S + T_D]."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    ts = swing.duration
    single = t < ts
    tau = np.where(single, t, t - ts)
    hip_p, hip_v, hip_a = (np.where(single[:, None], hip.single(tau, k), hip.double(tau, k))
                           for k in range(3))
    front = np.array([step_length / 2, 0.0])
    tip_p, tip_v, tip_a = (np.where(single[:, None], swing.position(tau, k),
                                    front if k == 0 else 0.0) for k in range(3))
    l1, l2 = robot.shank, robot.thigh
    th1, th2 = leg_ik(hip_p, l1, l2, 'stance leg')
    th5, th4 = leg_ik(hip_p - tip_p, l1, l2, 'swing leg')
    w12, dw12 = leg_rates(th1, th2, hip_v, hip_a, l1, l2)
    w54, dw54 = leg_rates(th5, th4, hip_v - tip_v, hip_a - tip_a, l1, l2)
    zero = np.zeros_like(t)
    theta = np.stack([th1, th2, zero, th4, th5], -1)
    dtheta = np.stack([w12[:, 0], w12[:, 1], zero, w54[:, 1], w54[:, 0]], -1)
    ddtheta = np.stack([dw12[:, 0], dw12[:, 1], zero, dw54[:, 1], dw54[:, 0]], -1)
    phase = np.where(single, Phase.SINGLE_SUPPORT, Phase.DOUBLE_SUPPORT).astype(np.int8)
    return StepMotion(t, phase, theta, dtheta, ddtheta, hip_p, tip_p)


@dataclass(frozen=True)
class GaitSamples:
    """A gait sampled at times ``time`` [s] (from the start of cycle 0).

    Joint arrays (N, 6) follow :data:`biped_gait.model.joints.JOINT_NAMES`; 2-D points
    (N, 2) are world (x forward, y up); ``theta`` (N, 5) are the paper's angles of
    the current step's stance/swing labelling.
    """

    time: np.ndarray
    step: np.ndarray
    stance: np.ndarray
    phase: np.ndarray
    theta: np.ndarray
    dtheta: np.ndarray
    ddtheta: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    efforts: np.ndarray
    hip: np.ndarray
    com: np.ndarray
    zmp: np.ndarray
    stance_tip: np.ndarray
    swing_tip: np.ndarray
    left_tip: np.ndarray
    right_tip: np.ndarray
    grf_left: np.ndarray
    grf_right: np.ndarray

    def __len__(self) -> int:
        """Number of samples."""
        return len(self.time)


def evaluate_step(gait: 'Gait', t: np.ndarray,
                  fast: Optional[bool] = None) -> Dict[str, np.ndarray]:
    """Kinematics and dynamics of one step (left leg in stance) at step times t.

    Returns a dict of arrays in the step frame: 'motion' (StepMotion), 'tau'
    (N, 6) joint torques for left stance, 'rear_force'/'front_force' (N, 2) on
    the stance/swing tips, 'zmp' (N,), 'com' (N, 2). ``fast``: one compiled pass
    over the samples (:mod:`biped_gait.gait.synthesis_kernels`; None: when available)
    instead of the numpy code below, its reference.

    Raises:
        InfeasibleGaitError: a posture out of the leg reach (eq 24).
    """
    kern = synthesis_kernels(fast)
    if kern is not None:
        result = _evaluate_step_fast(kern, gait, t)
        if result is not None:
            return result                       # else the reference raises the reach error
    motion = step_motion(gait.swing, gait.hip, gait.parameters.step_length, gait.robot, t)
    single = motion.phase == Phase.SINGLE_SUPPORT
    dyn = gait.dynamics
    pos, _, acc = com_kinematics(motion.theta, motion.dtheta, motion.ddtheta, gait.robot)
    tau = np.zeros((len(motion.t), 6))
    rear = np.zeros((len(motion.t), 2))
    front = np.zeros((len(motion.t), 2))
    for mask, solver in ((single, inverse_dynamics.single_support),
                         (~single, inverse_dynamics.double_support)):
        if np.any(mask):
            tau[mask], rear[mask], front[mask] = solver(
                dyn, motion.theta[mask], motion.dtheta[mask], motion.ddtheta[mask],
                SupportLeg.LEFT, acc[mask])
    com = np.einsum('i,nik->nk', gait.robot.mass, pos) / gait.robot.total_mass
    return {'motion': motion, 'tau': tau, 'rear_force': rear, 'front_force': front,
            'zmp': zmp_from_links(pos, acc, motion.ddtheta, gait.robot), 'com': com}


_ROBOT_CONSTANTS: Dict[int, tuple] = {}


def _robot_constants(robot: RobotModel) -> tuple:
    """Packed model, CoM coefficients and torque maps of a robot (cached by identity)."""
    entry = _ROBOT_CONSTANTS.get(id(robot))
    if entry is None or entry[0] is not robot:
        if len(_ROBOT_CONSTANTS) > 64:
            _ROBOT_CONSTANTS.clear()
        entry = (robot, model_vector(robot), robot.com_coefficients(),
                 joint_torques_single_support(np.eye(5), SupportLeg.LEFT).T.copy(),
                 actuation_matrix(SupportLeg.LEFT, double_support=True))
        _ROBOT_CONSTANTS[id(robot)] = entry
    return entry[1:]


def _evaluate_step_fast(kern, gait: 'Gait', t: np.ndarray) -> Optional[Dict[str, np.ndarray]]:
    """:func:`evaluate_step` by the compiled kernel; None if a posture is out of reach."""
    t = np.ascontiguousarray(np.atleast_1d(np.asarray(t, dtype=float)))
    n = len(t)
    robot, p = gait.robot, gait.parameters
    model, kcom, ss_inverse, b_double = _robot_constants(robot)
    phase = np.empty(n, dtype=np.int8)
    theta, dtheta, ddtheta = np.empty((n, 5)), np.empty((n, 5)), np.empty((n, 5))
    hip, tip, rear, front, com = (np.empty((n, 2)) for _ in range(5))
    tau = np.empty((n, 6))
    zmp = np.empty(n)
    bad, _ = kern.step(t, float(gait.swing.duration), gait.swing.a, gait.swing.b, gait.hip.c,
                       gait.hip.d, float(gait.hip.height), p.step_length / 2, robot.shank,
                       robot.thigh, kcom, robot.mass, robot.inertia, robot.gravity, model,
                       ss_inverse, b_double, phase, theta, dtheta, ddtheta, hip, tip, tau,
                       rear, front, zmp, com)
    if bad >= 0:
        return None
    motion = StepMotion(t, phase, theta, dtheta, ddtheta, hip, tip)
    return {'motion': motion, 'tau': tau, 'rear_force': rear, 'front_force': front,
            'zmp': zmp, 'com': com}


@dataclass(frozen=True)
class Gait:
    """A synthesised gait: parameters with V_h1, V_h2 resolved, and its polynomials.

    Built by :func:`biped_gait.gait.synthesis.synthesize`, which validates it.
    """

    parameters: GaitParameters
    robot: RobotModel
    swing: SwingTrajectory
    hip: HipTrajectory
    dynamics: Dynamics

    @property
    def step_duration(self) -> float:
        """T_S + T_D [s]."""
        return self.parameters.single_support_duration + self.parameters.double_support_duration

    @property
    def cycle_duration(self) -> float:
        """Two steps [s]."""
        return 2 * self.step_duration

    @property
    def step_advance(self) -> float:
        """World distance the stance tip (and the body) moves per step, S_L/2 [m]."""
        return self.parameters.step_length / 2

    def sample(self, time: np.ndarray) -> GaitSamples:
        """Sample at any times [s] >= 0 from the start of cycle 0 (steps repeat)."""
        time = np.atleast_1d(np.asarray(time, dtype=float))
        step = np.floor(time / self.step_duration + 1e-12).astype(np.int64)
        local = np.clip(time - step * self.step_duration, 0.0, self.step_duration)
        # Steps repeat: evaluate each distinct step time once (a cycle has each twice),
        # reusing the step evaluated by the synthesis when it holds those times.
        unique, index = np.unique(np.round(local, 12), return_inverse=True)
        ev = self._cached_step(unique)
        ev = {k: (v[index] if isinstance(v, np.ndarray) else v) for k, v in ev.items()}
        m = ev['motion']
        motion = StepMotion(*(getattr(m, f)[index] for f in (
            't', 'phase', 'theta', 'dtheta', 'ddtheta', 'hip', 'swing_tip')))
        right = (step % 2) == 1
        left_sel, right_sel = SELECTION[SupportLeg.LEFT], SELECTION[SupportLeg.RIGHT]

        def joints(values: np.ndarray) -> np.ndarray:
            return np.where(right[:, None], values @ right_sel.T, values @ left_sel.T)

        tau = np.where(right[:, None], ev['tau'][:, MIRROR], ev['tau'])
        offset = np.stack([step * self.step_advance, np.zeros_like(local)], -1)
        stance_tip = offset
        swing_tip = motion.swing_tip + offset
        rear, front = ev['rear_force'], ev['front_force']
        arrays = {
            'time': time, 'step': step, 'stance': right.astype(np.int8), 'phase': motion.phase,
            'theta': motion.theta, 'dtheta': motion.dtheta, 'ddtheta': motion.ddtheta,
            'positions': joints(motion.theta), 'velocities': joints(motion.dtheta),
            'accelerations': joints(motion.ddtheta), 'efforts': tau,
            'hip': motion.hip + offset, 'com': ev['com'] + offset,
            'zmp': ev['zmp'] + offset[:, 0], 'stance_tip': stance_tip, 'swing_tip': swing_tip,
            'left_tip': np.where(right[:, None], swing_tip, stance_tip),
            'right_tip': np.where(right[:, None], stance_tip, swing_tip),
            'grf_left': np.where(right[:, None], front, rear),
            'grf_right': np.where(right[:, None], rear, front)}
        return GaitSamples(**{name: readonly(value, copy=False) for name, value in arrays.items()})

    def remember_step(self, t: np.ndarray, evaluation: Dict[str, np.ndarray]) -> None:
        """Keep ``evaluate_step(self, t)`` for :meth:`sample` (set by the synthesis)."""
        object.__setattr__(self, '_step_cache', (np.round(t, 12), evaluation))

    def _cached_step(self, t: np.ndarray) -> Dict[str, np.ndarray]:
        cache = getattr(self, '_step_cache', None)
        if cache is not None:
            times, ev = cache
            idx = np.clip(np.searchsorted(times, t), 0, len(times) - 1)
            if np.array_equal(times[idx], t):
                m = ev['motion']
                motion = StepMotion(*(getattr(m, f)[idx] for f in (
                    't', 'phase', 'theta', 'dtheta', 'ddtheta', 'hip', 'swing_tip')))
                return {k: (motion if k == 'motion' else v[idx]) for k, v in ev.items()}
        return evaluate_step(self, t)

    def sample_cycle(self, rate: float) -> GaitSamples:
        """One full cycle (two steps) sampled at ``rate`` [Hz], end excluded."""
        count = int(round(self.cycle_duration * rate))
        return self.sample(np.arange(count) / rate)

    def joint_positions_at_step_start(self) -> np.ndarray:
        """Joint positions (6,) at t = 0 (left stance, start of single support)."""
        motion = step_motion(self.swing, self.hip, self.parameters.step_length, self.robot,
                             np.zeros(1))
        return joint_positions(motion.theta[0], SupportLeg.LEFT)
