"""Joint-torque tracking controller of the simulated biped, and the setpoint it takes.

Control law (single and double support), with the measured absolute angles theta,
theta' (the simulator's stance/swing labelling, see :mod:`biped_gait.model.robot`) and a
joint-space setpoint q_d, q_d', q_d'', tau_ff in :data:`~biped_gait.model.joints.JOINT_NAMES`
order:

    theta_d = absolute_angles(q_d, torso=0),  e = theta_d - theta,  e' = theta_d' - theta'
    v       = D(theta) (K_p e + K_d e')                      [N m, generalised forces]
    tau     = clip(tau_ff + P(theta) v, -tau_max, tau_max)   [N m, joint torques]

``P`` maps generalised forces to joint torques (T_theta = B tau, eq (A1) and
:func:`~biped_gait.model.joints.actuation_matrix`):

* single support: ``P = B_a^-1`` on the five acting joints (stance ankle, knees,
  hips), zero on the swing ankle (it drives a massless foot);
* double support: the rule of :mod:`biped_gait.model.inverse_dynamics` (ankle torques
  zero, minimum-norm hip/knee torques, the remainder carried by the front-tip
  force): ``P v`` solves ``B tau + J^T mu = v`` with ``min |tau|``.

Why this form: along the plan, the streamed effort is exactly the computed torque
``B^+ (D(theta_d) theta_d'' + H + G)`` of the gait, so tau_ff + P v is the
computed-torque law with the model terms evaluated on the setpoint; the residual
``(D, H, G)(theta) - (D, H, G)(theta_d)`` is O(|e|) and dominated by the PD, whose
D(theta) scaling makes ``K_p = omega^2``, ``K_d = 2 zeta omega`` the error
dynamics' natural frequency and damping in every absolute angle
(``e'' + K_d e' + K_p e ~ 0``). Zero gains and zero feedforward give zero torque.
When the setpoint carries no effort (``efforts`` None, e.g. the stream-loss hold),
the feedforward is computed from q_d, q_d', q_d'' by the same model
(inverse dynamics on the setpoint, in the measured contact mode).

The torso pitch has no joint: the setpoint's torso angle is 0 (upright, as
planned) and the torso error is corrected through the hips' reaction.
"""

from dataclasses import dataclass
from typing import Optional, Tuple, Union

import numpy as np

from biped_gait.arrays import readonly
from biped_gait.model.dynamics import Dynamics
from biped_gait.model.jit import kernels, model_vector
from biped_gait.model.joints import (absolute_angles, actuation_matrix, joint_positions,
                                     SINGLE_SUPPORT_INVERSE, SupportLeg)
from biped_gait.model.kinematics import swing_tip_jacobian
from biped_gait.model.robot import RobotModel

ArrayLike = Union[float, np.ndarray]

#: Indices in JOINT_NAMES of the hips and knees (the joints acting in double support).
_HIP_KNEE = (0, 1, 3, 4)
_ZERO6 = readonly(np.zeros(6))

#: theta = ANGLES[stance] @ q (5x6): absolute angles of joint positions, torso pitch 0
#: (:func:`~biped_gait.model.joints.absolute_angles`, linear in q; rates and accelerations alike).
ANGLES = {leg: readonly(absolute_angles(np.eye(6), 0.0, leg).T) for leg in SupportLeg}
_ANGLES = tuple(ANGLES[leg] for leg in SupportLeg)     # by int(stance), for the hot paths


def _finite(values, shape: Tuple[int, ...], name: str) -> np.ndarray:
    """``values`` broadcast to ``shape``, read-only; ValueError naming ``name`` if not finite."""
    array = readonly(np.broadcast_to(np.asarray(values, dtype=float), shape))
    if not np.all(np.isfinite(array)):
        raise ValueError(f'{name} must be finite, got {array}')
    return array


@dataclass(frozen=True)
class ControllerGains:
    """Gains and torque limits of :class:`TrackingController`.

    Attributes:
        kp: position gain K_p [1/s^2] per absolute angle (scalar or (5,)):
            omega_n^2 of the error dynamics. Default 2500 (omega_n = 50 rad/s).
        kd: velocity gain K_d [1/s] (scalar or (5,)): 2 zeta omega_n. Default 100
            (critically damped).
        torque_limit: per-joint torque limit [N m] (scalar or (6,), JOINT_NAMES
            order), > 0. Default 200 (the URDF's effort limit).
    """

    kp: ArrayLike = 2500.0
    kd: ArrayLike = 100.0
    torque_limit: ArrayLike = 200.0

    def __post_init__(self) -> None:
        object.__setattr__(self, 'kp', _finite(self.kp, (5,), 'kp'))
        object.__setattr__(self, 'kd', _finite(self.kd, (5,), 'kd'))
        object.__setattr__(self, 'torque_limit',
                           _finite(self.torque_limit, (6,), 'torque_limit'))
        if np.any(self.kp < 0) or np.any(self.kd < 0):
            raise ValueError(f'gains must be >= 0: {self.kp=} {self.kd=}')
        if np.any(self.torque_limit <= 0):
            raise ValueError(f'torque_limit must be > 0: {self.torque_limit=}')


@dataclass(frozen=True)
class Setpoint:
    """A joint-space setpoint in :data:`~biped_gait.model.joints.JOINT_NAMES` order.

    Attributes:
        positions: joint positions q_d (6,) [rad].
        velocities: q_d' (6,) [rad/s].
        accelerations: q_d'' (6,) [rad/s^2].
        efforts: feedforward joint torques (6,) [N m], or None to compute them from
            the model (inverse dynamics on the setpoint).
        planned: whether this is a gait's planned setpoint (the simulator's plan-based
            contact rules use it) rather than a hold or a blend.
    """

    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    efforts: Optional[np.ndarray] = None
    planned: bool = True

    def __post_init__(self) -> None:
        for name in ('positions', 'velocities', 'accelerations', 'efforts'):
            value = getattr(self, name)
            if value is None:
                continue
            value = readonly(value, float)
            if value.shape != (6,):
                raise ValueError(f'{name}: {value.shape=} but 6 joints')
            object.__setattr__(self, name, value)

    @classmethod
    def make(cls, positions: np.ndarray, velocities: np.ndarray, accelerations: np.ndarray,
             efforts: Optional[np.ndarray] = None, planned: bool = True) -> 'Setpoint':
        """Wrap freshly computed (6,) float arrays without copying or checking them (hot path).

        The arrays are made read-only; the caller must not keep writable references.
        """
        self = object.__new__(cls)
        for name, value in (('positions', positions), ('velocities', velocities),
                            ('accelerations', accelerations), ('efforts', efforts)):
            if value is not None:
                value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, 'planned', planned)
        return self

    @classmethod
    def _trusted(cls, positions: np.ndarray, velocities: np.ndarray, accelerations: np.ndarray,
                 efforts: Optional[np.ndarray], planned: bool) -> 'Setpoint':
        """As :meth:`make` for arrays that are already read-only (views of one block)."""
        self = object.__new__(cls)
        self.__dict__.update(positions=positions, velocities=velocities,
                             accelerations=accelerations, efforts=efforts, planned=planned)
        return self

    @classmethod
    def hold(cls, positions: np.ndarray) -> 'Setpoint':
        """Hold ``positions`` at rest; feedforward = the model's static torques."""
        zero = np.zeros(6)
        return cls(positions, zero, zero, None, planned=False)


class TrackingController:
    """Feedforward + mass-matrix-scaled PD on absolute angles (module docstring).

    The control law runs in a compiled kernel (:mod:`biped_gait.sim.sim_kernels`) when
    numba is available; :meth:`reference_torques` is the numpy implementation it is
    tested against.

    Args:
        robot: the robot model (D, H, G of (A1)).
        gains: gains and torque limits.
        fast: None = the compiled kernel when available, True = required, False =
            the numpy reference (:func:`biped_gait.model.jit.kernels`).
    """

    def __init__(self, robot: RobotModel, gains: ControllerGains = ControllerGains(),
                 fast: Optional[bool] = None) -> None:
        self.robot = robot
        self.gains = gains
        self.dynamics = Dynamics(robot)
        self._kern = kernels(fast)
        self._model = model_vector(robot) if self._kern is not None else None
        self._single = {}
        self._b = {}
        for leg in SupportLeg:
            self._single[leg] = SINGLE_SUPPORT_INVERSE[leg]
            self._b[leg] = actuation_matrix(leg, double_support=True)
        self._single_by_index = tuple(self._single[leg] for leg in SupportLeg)
        self._b_by_index = tuple(self._b[leg] for leg in SupportLeg)
        if self._kern is not None:          # compile (or load) now, not at the first call
            hold = Setpoint.hold(np.zeros(6))
            theta = np.array([0.3, 0.2, 0.0, -0.2, -0.3])
            for double in (False, True):
                self.torques(theta, np.zeros(5), SupportLeg.LEFT, double, hold,
                             Setpoint.make(np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6)))
                self.torques(theta, np.zeros(5), SupportLeg.LEFT, double, hold)

    def force_map(self, theta: np.ndarray, stance: SupportLeg,
                  double_support: bool) -> np.ndarray:
        """P (6x5): joint torques tau = P v producing the generalised forces v [N m].

        In double support, ``B tau + J^T mu = v`` holds with ankle torques zero and
        minimum-norm hip/knee torques (mu: front-tip ground force taking the rest).
        """
        if not double_support:
            return self._single[stance]
        cols = _HIP_KNEE
        n = len(cols)
        a = np.concatenate([self._b[stance][:, cols],
                            swing_tip_jacobian(theta, self.robot).T], 1)    # 5 x (n + 2)
        kkt = np.zeros((n + 7, n + 7))
        kkt[range(n), range(n)] = 1.0
        kkt[:n + 2, n + 2:] = a.T
        kkt[n + 2:, :n + 2] = a
        rhs = np.zeros((n + 7, 5))
        rhs[n + 2:] = np.eye(5)
        sol = np.linalg.solve(kkt, rhs)
        p = np.zeros((6, 5))
        p[list(cols)] = sol[:n]
        return p

    def setpoint_angles(self, setpoint: Setpoint,
                        stance: SupportLeg) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """theta_d, theta_d', theta_d'' (5,) of a setpoint in ``stance`` labelling (torso 0)."""
        a = ANGLES[stance]
        return a @ setpoint.positions, a @ setpoint.velocities, a @ setpoint.accelerations

    def feedforward(self, setpoint: Setpoint, stance: SupportLeg,
                    double_support: bool) -> np.ndarray:
        """Feedforward joint torques (6,) [N m]: the streamed effort, or the model's."""
        if setpoint.efforts is not None:
            return setpoint.efforts
        th, dth, ddth = self.setpoint_angles(setpoint, stance)
        t_theta = self.dynamics.inverse(th, dth, ddth)
        return self.force_map(th, stance, double_support) @ t_theta

    def torques(self, theta: np.ndarray, dtheta: np.ndarray, stance: SupportLeg,
                double_support: bool, setpoint: Setpoint,
                feedforward: Optional[Setpoint] = None) -> np.ndarray:
        """Joint torques tau (6,) [N m] of the control law, clipped to the limits.

        Arguments as :meth:`reference_torques`; computed by the compiled kernel when
        it is available.
        """
        if self._kern is None:
            return self.reference_torques(theta, dtheta, stance, double_support, setpoint,
                                          feedforward)
        ff = setpoint if feedforward is None else feedforward
        effort = ff.efforts
        g = self.gains
        tau = np.empty(6)
        leg = int(stance)
        self._kern.controller(
            self._model, np.asarray(theta, dtype=float), np.asarray(dtheta, dtype=float),
            _ANGLES[leg], setpoint.positions, setpoint.velocities, ff.positions,
            ff.velocities, ff.accelerations, _ZERO6 if effort is None else effort,
            effort is not None, g.kp, g.kd, g.torque_limit, bool(double_support),
            self._single_by_index[leg], self._b_by_index[leg], tau)
        return tau

    def reference_torques(self, theta: np.ndarray, dtheta: np.ndarray, stance: SupportLeg,
                          double_support: bool, setpoint: Setpoint,
                          feedforward: Optional[Setpoint] = None) -> np.ndarray:
        """Joint torques tau (6,) [N m] of the control law (numpy reference), clipped.

        Args:
            theta: measured absolute angles (5,) [rad], ``stance`` labelling.
            dtheta: measured rates (5,) [rad/s].
            stance: the measured stance leg.
            double_support: the measured contact mode.
            setpoint: the setpoint the PD acts on.
            feedforward: the setpoint whose effort is fed forward (default:
                ``setpoint``), e.g. the setpoint at the middle of a hold interval.
        """
        a = ANGLES[stance]
        th_d, dth_d = a @ setpoint.positions, a @ setpoint.velocities
        tau = self.feedforward(setpoint if feedforward is None else feedforward, stance,
                               double_support)
        g = self.gains
        if np.any(g.kp) or np.any(g.kd):
            v = self.dynamics.mass_matrix(theta) @ (g.kp * (th_d - theta)
                                                    + g.kd * (dth_d - dtheta))
            tau = tau + self.force_map(theta, stance, double_support) @ v
        return np.clip(tau, -g.torque_limit, g.torque_limit)

    def tracking_error(self, theta: np.ndarray, dtheta: np.ndarray, stance: SupportLeg,
                       setpoint: Setpoint) -> Tuple[np.ndarray, np.ndarray]:
        """Joint-space errors q_d - q and q_d' - q' (6,) [rad, rad/s] (JOINT_NAMES order).

        Ankles are reported as the error of the level-foot ankle angle (-theta_shank).
        """
        q = joint_positions(theta, stance)
        dq = joint_positions(dtheta, stance)
        return setpoint.positions - q, setpoint.velocities - dq
