"""Joint-torque tracking controller of the simulated biped, and the setpoint stream it follows.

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
import math
from typing import Optional, Tuple, Union

import numpy as np

from biped_gait.arrays import readonly
from biped_gait.model.dynamics import Dynamics
from biped_gait.model.jit import kernels, model_vector
from biped_gait.model.joints import (absolute_angles, actuation_matrix, joint_positions,
                                     SINGLE_SUPPORT_INVERSE, SupportLeg)
from biped_gait.model.kinematics import swing_tip_jacobian
from biped_gait.model.polynomial import smoothstep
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


class SetpointTrack:
    """Setpoints at increasing times, interpolated at any time (the streamed trajectory).

    Positions are cubic Hermite splines of (position, velocity) between points (their
    derivative gives the velocity); accelerations and efforts are linear. Before the
    first point, the first point is held. After the last point (the stream stopped
    or is late) the setpoint comes to rest with damping, continuously: from the
    last point (p, v) at t_N, q_d = p + v T (1 - exp(-(t - t_N) / T)) with
    T = ``hold_time_constant`` [s], no effort (the model's feedforward) and
    ``planned`` False.

    Points live in preallocated buffers, so that :meth:`update` with a streamed
    message (the current setpoint plus a few look-ahead points, mostly the same
    times as before) costs a few slice assignments.

    Args:
        times: point times (N,) [s] on the simulator's clock, increasing.
        positions, velocities, accelerations: (N, 6) [rad, rad/s, rad/s^2].
        efforts: (N, 6) [N m], or None (the model computes the feedforward).
        hold_time_constant: T [s] of the hold after the last point.
        fast: interpolate in the compiled kernel (None: when numba is available,
            False: the numpy code, see :func:`biped_gait.model.jit.kernels`).
    """

    def __init__(self, times: Optional[np.ndarray] = None,
                 positions: Optional[np.ndarray] = None,
                 velocities: Optional[np.ndarray] = None,
                 accelerations: Optional[np.ndarray] = None,
                 efforts: Optional[np.ndarray] = None,
                 hold_time_constant: float = 0.05, fast: Optional[bool] = None) -> None:
        if not hold_time_constant > 0:
            raise ValueError(f'{hold_time_constant=} must be > 0 s')
        self.hold_time_constant = float(hold_time_constant)
        self._kern = kernels(fast)
        self._lo = self._hi = 0
        self._allocate(1024)
        self._has_effort = efforts is not None
        if self._kern is not None:          # compile (or load) now, not at the first call
            self._kern.hermite(self._t, self._q, self._v, self._a, self._e, 0, 0, False, 0.0,
                               np.empty((4, 6)))
        if times is not None and len(times):
            n = len(times)
            zeros = np.zeros((n, 6))
            self.update(times, positions, zeros if velocities is None else velocities,
                        zeros if accelerations is None else accelerations, efforts,
                        history=0.0)

    def _allocate(self, capacity: int) -> None:
        old = [getattr(self, name, None) for name in ('_t', '_q', '_v', '_a', '_e')]
        self._t = np.zeros(capacity)
        self._q, self._v, self._a, self._e = (np.zeros((capacity, 6)) for _ in range(4))
        n = self._hi - self._lo
        if n and old[0] is not None:
            for new, buf in zip((self._t, self._q, self._v, self._a, self._e), old):
                new[:n] = buf[self._lo:self._hi]
        self._lo, self._hi = 0, n

    def __len__(self) -> int:
        """Number of points."""
        return self._hi - self._lo

    @property
    def times(self) -> np.ndarray:
        """Point times [s], shape (N,), a read-only view."""
        return self._view(self._t)

    @property
    def positions(self) -> np.ndarray:
        """Joint positions [rad], shape (N, 6)."""
        return self._view(self._q)

    @property
    def velocities(self) -> np.ndarray:
        """Joint velocities [rad/s], shape (N, 6)."""
        return self._view(self._v)

    @property
    def accelerations(self) -> np.ndarray:
        """Joint accelerations [rad/s^2], shape (N, 6)."""
        return self._view(self._a)

    @property
    def efforts(self) -> Optional[np.ndarray]:
        """Feedforward torques [N m], shape (N, 6), or None."""
        return self._view(self._e) if self._has_effort else None

    def _view(self, buffer: np.ndarray) -> np.ndarray:
        view = buffer[self._lo:self._hi]
        view.setflags(write=False)
        return view

    @property
    def end_time(self) -> float:
        """Time of the last point [s] (-inf when empty)."""
        return float(self._t[self._hi - 1]) if self._hi > self._lo else -np.inf

    def shift(self, dt: float) -> None:
        """Move every point by ``dt`` [s] (a change of the time base)."""
        self._t[self._lo:self._hi] += dt

    def update(self, times: np.ndarray, positions: np.ndarray, velocities: np.ndarray,
               accelerations: np.ndarray, efforts: Optional[np.ndarray],
               history: float = 0.05) -> None:
        """Replace the points from ``times[0]`` on; keep ``history`` [s] of older ones.

        Raises:
            ValueError: times not strictly increasing or shapes inconsistent.
        """
        times = np.asarray(times, dtype=float)
        m = len(times)
        if m == 0:
            return
        if m > 1 and np.any(np.diff(times) <= 0):
            raise ValueError('setpoint times must increase strictly')
        if (efforts is not None) != self._has_effort:
            self._lo = self._hi                      # effort channel changed: start afresh
            self._has_effort = efforts is not None
        lo, hi = self._lo, self._hi
        k = lo + int(np.searchsorted(self._t[lo:hi], times[0], side='left'))
        lo += int(np.searchsorted(self._t[lo:k], times[0] - history, side='left'))
        self._lo = lo
        if k + m > len(self._t):
            self._hi = k
            self._allocate(max(len(self._t), 2 * (k - lo + m)))
            k = self._hi
        end = k + m
        self._t[k:end] = times
        self._q[k:end] = positions
        self._v[k:end] = velocities
        self._a[k:end] = accelerations
        if efforts is not None:
            self._e[k:end] = efforts
        self._hi = end

    def __call__(self, t: float) -> Setpoint:
        """The setpoint at time ``t`` [s].

        Raises:
            ValueError: the track is empty.
        """
        lo, hi = self._lo, self._hi
        if hi == lo:
            raise ValueError('no setpoints')
        kern = self._kern
        if kern is not None:                 # the interpolation below, compiled
            out = np.empty((4, 6))
            if kern.hermite(self._t, self._q, self._v, self._a, self._e, lo, hi,
                            self._has_effort, float(t), out) == 0:
                out.setflags(write=False)
                return Setpoint._trusted(out[0], out[1], out[2],
                                         out[3] if self._has_effort else None, True)
        i = lo + int(self._t[lo:hi].searchsorted(t, side='right')) - 1
        if i < lo:
            return Setpoint.make(self._q[lo].copy(), self._v[lo].copy(), self._a[lo].copy(),
                                 self._e[lo].copy() if self._has_effort else None)
        if i >= hi - 1:
            return self.hold(t)
        t0 = self._t[i]
        h = self._t[i + 1] - t0
        s = (t - t0) / h
        s2 = s * s
        s3 = s2 * s
        q, v = self._q[i:i + 2], self._v[i:i + 2] * h
        pos = ((2 * s3 - 3 * s2 + 1) * q[0] + (s3 - 2 * s2 + s) * v[0]
               + (3 * s2 - 2 * s3) * q[1] + (s3 - s2) * v[1])
        vel = ((6 * s2 - 6 * s) * (q[0] - q[1]) + (3 * s2 - 4 * s + 1) * v[0]
               + (3 * s2 - 2 * s) * v[1]) / h
        a = self._a[i:i + 2]
        acc = a[0] + s * (a[1] - a[0])
        eff = None
        if self._has_effort:
            e = self._e[i:i + 2]
            eff = e[0] + s * (e[1] - e[0])
        return Setpoint.make(pos, vel, acc, eff)

    def hold(self, t: float) -> Setpoint:
        """The damped hold after the last point, at time ``t`` [s] (class docstring)."""
        tc = self.hold_time_constant
        last = self._hi - 1
        decay = math.exp(-max(t - self._t[last], 0.0) / tc)
        v = self._v[last]
        return Setpoint.make(self._q[last] + v * tc * (1.0 - decay), v * decay,
                             -v * decay / tc, None, planned=False)

    @classmethod
    def from_gait(cls, gait, duration: float, rate: float = 500.0,
                  start: float = 0.0) -> 'SetpointTrack':
        """The planned setpoints of a :class:`~biped_gait.gait.gait.Gait` at ``rate`` [Hz].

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
    smoothstep 10 s^3 - 15 s^4 + 6 s^5 (:func:`~biped_gait.model.polynomial.smoothstep`); the
    setpoint is ``(1 - w) a + w b`` in position (velocity and acceleration include the
    derivatives of w) and has no effort (the model's feedforward) and is not
    ``planned`` until the blend is over, then it is ``b`` as is.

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
        w = smoothstep(s)
        dw = smoothstep(s, 1) / self.duration
        ddw = smoothstep(s, 2) / self.duration ** 2
        dp, dv = b.positions - a.positions, b.velocities - a.velocities
        return Setpoint.make(a.positions + w * dp, a.velocities + w * dv + dw * dp,
                             a.accelerations + w * (b.accelerations - a.accelerations)
                             + 2 * dw * dv + ddw * dp, None, planned=False)
