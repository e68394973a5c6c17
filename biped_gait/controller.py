"""Joint-torque tracking controller of the simulated biped, and the setpoint stream it follows.

Control law (single and double support), with the measured absolute angles theta,
theta' (the simulator's stance/swing labelling, see :mod:`biped_gait.robot`) and a
joint-space setpoint q_d, q_d', q_d'', tau_ff in :data:`~biped_gait.joints.JOINT_NAMES`
order:

    theta_d = absolute_angles(q_d, torso=0),  e = theta_d - theta,  e' = theta_d' - theta'
    v       = D(theta) (K_p e + K_d e')                      [N m, generalised forces]
    tau     = clip(tau_ff + P(theta) v, -tau_max, tau_max)   [N m, joint torques]

``P`` maps generalised forces to joint torques (T_theta = B tau, eq (A1) and
:func:`~biped_gait.joints.actuation_matrix`):

* single support: ``P = B_a^-1`` on the five acting joints (stance ankle, knees,
  hips), zero on the swing ankle (it drives a massless foot);
* double support: the rule of :mod:`biped_gait.inverse_dynamics` (ankle torques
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

from dataclasses import dataclass, field
import math
from typing import Optional, Tuple, Union

import numpy as np

from biped_gait.dynamics import Dynamics
from biped_gait.joints import (absolute_angles, actuation_matrix, joint_positions, SupportLeg,
                               swing_ankle_index)
from biped_gait.kinematics import swing_tip_jacobian
from biped_gait.robot import RobotModel

ArrayLike = Union[float, np.ndarray]

#: Indices in JOINT_NAMES of the hips and knees (the joints acting in double support).
_HIP_KNEE = (0, 1, 3, 4)

#: theta = ANGLES[stance] @ q (5x6): absolute angles of joint positions, torso pitch 0
#: (:func:`~biped_gait.joints.absolute_angles`, linear in q; rates and accelerations alike).
ANGLES = {leg: absolute_angles(np.eye(6), 0.0, leg).T for leg in SupportLeg}
for _a in ANGLES.values():
    _a.setflags(write=False)


def _readonly(values, shape: Tuple[int, ...], name: str) -> np.ndarray:
    array = np.array(np.broadcast_to(np.asarray(values, dtype=float), shape))
    if not np.all(np.isfinite(array)):
        raise ValueError(f'{name} must be finite, got {array}')
    array.setflags(write=False)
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
        object.__setattr__(self, 'kp', _readonly(self.kp, (5,), 'kp'))
        object.__setattr__(self, 'kd', _readonly(self.kd, (5,), 'kd'))
        object.__setattr__(self, 'torque_limit',
                           _readonly(self.torque_limit, (6,), 'torque_limit'))
        if np.any(self.kp < 0) or np.any(self.kd < 0):
            raise ValueError(f'gains must be >= 0: {self.kp=} {self.kd=}')
        if np.any(self.torque_limit <= 0):
            raise ValueError(f'torque_limit must be > 0: {self.torque_limit=}')


@dataclass(frozen=True)
class Setpoint:
    """A joint-space setpoint in :data:`~biped_gait.joints.JOINT_NAMES` order.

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
            value = np.array(value, dtype=float)
            if value.shape != (6,):
                raise ValueError(f'{name}: {value.shape=} but 6 joints')
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    @classmethod
    def hold(cls, positions: np.ndarray) -> 'Setpoint':
        """Hold ``positions`` at rest; feedforward = the model's static torques."""
        zero = np.zeros(6)
        return cls(positions, zero, zero, None, planned=False)


class TrackingController:
    """Feedforward + mass-matrix-scaled PD on absolute angles (module docstring).

    Args:
        robot: the robot model (D, H, G of (A1)).
        gains: gains and torque limits.
    """

    def __init__(self, robot: RobotModel, gains: ControllerGains = ControllerGains()) -> None:
        self.robot = robot
        self.gains = gains
        self.dynamics = Dynamics(robot)
        self._single = {}
        self._b = {}
        for leg in SupportLeg:
            b = actuation_matrix(leg, double_support=False)
            active = [i for i in range(6) if i != swing_ankle_index(leg)]
            p = np.zeros((6, 5))
            p[active] = np.linalg.inv(b[:, active])
            p.setflags(write=False)
            self._single[leg] = p
            self._b[leg] = actuation_matrix(leg, double_support=True)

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


@dataclass
class SetpointTrack:
    """Setpoints at increasing times, interpolated at any time (the streamed trajectory).

    Positions are cubic Hermite splines of (position, velocity) between points (their
    derivative gives the velocity); accelerations and efforts are linear. Before the
    first point, the first point is held. After the last point (the stream stopped
    or is late) the setpoint comes to rest with damping, continuously: from the
    last point (p, v) at t_N, q_d = p + v T (1 - exp(-(t - t_N) / T)) with
    T = ``hold_time_constant`` [s], no effort (the model's feedforward) and
    ``planned`` False.

    Attributes:
        times: point times (N,) [s] on the simulator's clock.
        positions, velocities, accelerations: (N, 6) [rad, rad/s, rad/s^2].
        efforts: (N, 6) [N m], or None (the model computes the feedforward).
    """

    times: np.ndarray = field(default_factory=lambda: np.zeros(0))
    positions: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    velocities: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    accelerations: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    efforts: Optional[np.ndarray] = None
    hold_time_constant: float = 0.05

    def __len__(self) -> int:
        """Number of points."""
        return len(self.times)

    @property
    def end_time(self) -> float:
        """Time of the last point [s] (-inf when empty)."""
        return float(self.times[-1]) if len(self.times) else -np.inf

    def update(self, times: np.ndarray, positions: np.ndarray, velocities: np.ndarray,
               accelerations: np.ndarray, efforts: Optional[np.ndarray],
               history: float = 0.05) -> None:
        """Replace the points from ``times[0]`` on; keep ``history`` [s] of older ones.

        Raises:
            ValueError: times not strictly increasing or shapes inconsistent.
        """
        times = np.asarray(times, dtype=float)
        n = len(times)
        arrays = [np.asarray(a, dtype=float).reshape(n, 6)
                  for a in (positions, velocities, accelerations)]
        eff = None if efforts is None else np.asarray(efforts, dtype=float).reshape(n, 6)
        if n == 0:
            return
        if n > 1 and np.any(np.diff(times) <= 0):
            raise ValueError('setpoint times must increase strictly')
        keep = (self.times < times[0]) & (self.times >= times[0] - history)
        if (self.efforts is None) != (eff is None):
            keep[:] = False
        self.times = np.concatenate([self.times[keep], times])
        self.positions = np.concatenate([self.positions[keep], arrays[0]])
        self.velocities = np.concatenate([self.velocities[keep], arrays[1]])
        self.accelerations = np.concatenate([self.accelerations[keep], arrays[2]])
        self.efforts = None if eff is None else np.concatenate([self.efforts[keep], eff])

    def __call__(self, t: float) -> Setpoint:
        """The setpoint at time ``t`` [s].

        Raises:
            ValueError: the track is empty.
        """
        n = len(self.times)
        if n == 0:
            raise ValueError('no setpoints')
        i = int(np.searchsorted(self.times, t, side='right')) - 1
        if i < 0:
            return Setpoint(self.positions[0], self.velocities[0], self.accelerations[0],
                            None if self.efforts is None else self.efforts[0])
        if i >= n - 1:
            return self.hold(t)
        t0, t1 = self.times[i], self.times[i + 1]
        h = t1 - t0
        s = (t - t0) / h
        s2, s3 = s * s, s * s * s
        p0, p1 = self.positions[i], self.positions[i + 1]
        m0, m1 = self.velocities[i] * h, self.velocities[i + 1] * h
        pos = ((2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * m0
               + (-2 * s3 + 3 * s2) * p1 + (s3 - s2) * m1)
        vel = ((6 * s2 - 6 * s) * p0 + (3 * s2 - 4 * s + 1) * m0
               + (-6 * s2 + 6 * s) * p1 + (3 * s2 - 2 * s) * m1) / h
        acc = (1 - s) * self.accelerations[i] + s * self.accelerations[i + 1]
        eff = None if self.efforts is None else (1 - s) * self.efforts[i] + s * self.efforts[i + 1]
        return Setpoint(pos, vel, acc, eff)

    def hold(self, t: float) -> Setpoint:
        """The damped hold after the last point, at time ``t`` [s] (class docstring)."""
        tc = self.hold_time_constant
        decay = math.exp(-max(t - self.times[-1], 0.0) / tc)
        v = self.velocities[-1]
        return Setpoint(self.positions[-1] + v * tc * (1.0 - decay), v * decay,
                        -v * decay / tc, None, planned=False)

    @classmethod
    def from_gait(cls, gait, duration: float, rate: float = 500.0,
                  start: float = 0.0) -> 'SetpointTrack':
        """The planned setpoints of a :class:`~biped_gait.gait.Gait` at ``rate`` [Hz].

        Times run from ``start`` [s] (gait time 0) over ``duration`` [s], as the
        gait server streams them (positions, velocities, accelerations, efforts).
        """
        t = np.arange(int(np.ceil(duration * rate)) + 1) / rate
        s = gait.sample(t)
        return cls(t + start, np.array(s.positions), np.array(s.velocities),
                   np.array(s.accelerations), np.array(s.efforts))


class BlendedSetpoints:
    """A smooth switch from one setpoint source to another (e.g. hold -> resumed stream).

    ``w(t)`` rises from 0 at ``start`` to 1 at ``start + duration`` as the quintic
    smoothstep 10 s^3 - 15 s^4 + 6 s^5; the setpoint is ``(1 - w) a + w b`` in
    position (velocity and acceleration include the derivatives of w) and has no
    effort (the model's feedforward) and is not ``planned`` until the blend is over,
    then it is ``b`` as is.

    Args:
        first: source before the switch, setpoint of time [s].
        second: source after it.
        start: start of the blend [s].
        duration: blend duration [s] (> 0).
    """

    def __init__(self, first, second, start: float, duration: float) -> None:
        if not duration > 0:
            raise ValueError(f'{duration=} must be > 0 s')
        self.first, self.second = first, second
        self.start, self.duration = float(start), float(duration)

    @property
    def end(self) -> float:
        """End of the blend [s]."""
        return self.start + self.duration

    def __call__(self, t: float) -> Setpoint:
        """The blended setpoint at time ``t`` [s]."""
        if t >= self.end:
            return self.second(t)
        a = self.first(t)
        if t <= self.start:
            return a
        b = self.second(t)
        s = (t - self.start) / self.duration
        w = s ** 3 * (10 - 15 * s + 6 * s * s)
        dw = 30 * s * s * (1 - s) ** 2 / self.duration
        ddw = 60 * s * (1 - s) * (1 - 2 * s) / self.duration ** 2
        dp, dv = b.positions - a.positions, b.velocities - a.velocities
        return Setpoint(a.positions + w * dp,
                        a.velocities + w * dv + dw * dp,
                        a.accelerations + w * (b.accelerations - a.accelerations)
                        + 2 * dw * dv + ddw * dp, None, planned=False)
