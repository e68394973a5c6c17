"""The continuous phases of the paper engine: (A1)/(A2), RK4, the double-support projection.

:class:`PaperDynamics` is the part of :class:`~biped_gait.sim.simulator.HybridSimulator`
that integrates between events: the accelerations of single support (A1) and of
double support (A2) with the front-tip ground force as multiplier, one classical RK4
step with the generalised forces held, the projection back onto the double-support
constraints, the impact map (A3) and the stance-tip ground force, each once in numpy
(the reference, the tests' oracle) and once bound to the compiled kernels of
:mod:`biped_gait.sim.sim_kernels` (when :func:`biped_gait.model.jit.kernels` provides
them). Angles are the paper's absolute angles theta (5,) [rad] in the stance/swing
labelling, generalised forces [N m], forces [N] in the step frame (x forward, y up).
"""

from typing import Optional, Tuple

import numpy as np
from scipy.linalg.lapack import dposv as _dposv

from biped_gait.exceptions import SimulationError
from biped_gait.model.dynamics import Dynamics
from biped_gait.model.jit import kernels, model_vector
from biped_gait.model.joints import actuation_matrix, SupportLeg
from biped_gait.model.robot import RobotModel
from biped_gait.sim.controller import ANGLES
from biped_gait.sim.engine_rules import tip_offset
from biped_gait.sim.sim_types import ContactMode, SimulatorConfig

#: Tip heights within this of the ground [m] are not a crossing (round-off at liftoff).
GRAZE = 1e-9


class PaperDynamics:
    """Equations of motion and integrator of the paper engine, numpy and compiled.

    The base of :class:`~biped_gait.sim.simulator.HybridSimulator`, which owns the
    state these methods read and write: ``time`` [s], ``theta``, ``dtheta`` (5,) [rad,
    rad/s], ``stance_x`` and ``front_x`` (world x of the pinned tips [m]).

    Args:
        robot: the robot model.
        config: integrator, contact and fall settings.
        fast: use the compiled kernels: None = when numba is available, True =
            required (RuntimeError without numba), False = the numpy reference only.

    Attributes:
        steps: RK4 steps taken so far.
        fast: whether the compiled kernels run.
    """

    def __init__(self, robot: RobotModel, config: SimulatorConfig,
                 fast: Optional[bool]) -> None:
        self.robot = robot
        self.config = config
        self._kern = kernels(fast)
        self.fast = self._kern is not None
        self.time = 0.0
        self.dynamics = Dynamics(robot)
        k = robot.com_coefficients()
        self._m = np.array(k.T @ np.diag(robot.mass) @ k)
        self._inertia_diag = np.array(robot.inertia, dtype=float)
        self._w = robot.mass @ k                         # sum_i m_i K_ij
        self._gw = robot.gravity * self._w
        self._k = robot.tip_coefficients()
        self._mg = robot.total_mass * robot.gravity
        self._l01 = np.array(robot.length[:2])
        self._b = {(leg, mode): actuation_matrix(leg, mode == ContactMode.DOUBLE)
                   for leg in SupportLeg for mode in ContactMode}
        self.steps = 0
        if self._kern is not None:
            self._setup_fast()

    def _setup_fast(self) -> None:
        """Bind the compiled kernels (and compile or load them now, not mid-walk)."""
        kern, c = self._kern, self.config
        self._model = model_vector(self.robot)
        self._config_vector = np.array([
            c.slip_min_load * self._mg, c.friction_coefficient, c.plan_contact_height,
            c.fall_hip_height, c.fall_torso_tilt, c.contact_tolerance, GRAZE,
            c.integrator_step])
        self._no_setpoints = (np.zeros((0, 6)), np.zeros(0, dtype=np.int8))
        self._accel = self._accel_fast
        self._rk4 = self._rk4_fast
        self._project = self._project_fast
        self._forces_buffer = np.zeros(4)
        self._forces_views = (self._forces_buffer[:2], self._forces_buffer[2:])
        self._b_fast = tuple(tuple(self._b[leg, mode] for mode in ContactMode)
                             for leg in SupportLeg)
        self._slip_flags = np.zeros(2, dtype=np.int8)
        # One call of each kernel with the argument types of the walk.
        th = np.array([0.3, 0.2, 0.0, -0.2, -0.3])
        zero = np.zeros(5)
        for double in (False, True):
            self._accel_fast(th, zero, zero, double)
            self._rk4_fast(th, zero, zero, 1e-4, double)
        self._impact(th, zero)
        self._project_fast_state(th.copy(), zero.copy(), 0.1)
        qs = np.zeros((1, 6))
        kern.run_steps(self._model, self._config_vector, th.copy(), zero.copy(), zero, True,
                       0.0, 0.0, qs, np.zeros(1, dtype=np.int8), ANGLES[SupportLeg.LEFT],
                       self._slip_flags, 0.0, self._forces_buffer)
        self.steps = 0

    def _accel_fast(self, theta: np.ndarray, dtheta: np.ndarray, tgen: np.ndarray,
                    double: bool) -> Tuple[np.ndarray, Optional[np.ndarray]]:
        """:meth:`_accel` by the compiled kernel."""
        acc, lam = np.empty(5), np.empty(2)
        if not self._kern.forward(self._model, theta, dtheta, tgen, double, acc, lam):
            raise SimulationError(self.time, 'mass matrix not positive definite')
        return acc, (lam if double else None)

    def _rk4_fast(self, theta: np.ndarray, dtheta: np.ndarray, tgen: np.ndarray, h: float,
                  double: bool, a1: Optional[np.ndarray] = None
                  ) -> Tuple[np.ndarray, np.ndarray]:
        """:meth:`_rk4` by the compiled kernel."""
        th, w = np.empty(5), np.empty(5)
        have = a1 is not None
        if not self._kern.rk4(self._model, theta, dtheta, tgen, h, double,
                              a1 if have else np.empty(5), have, th, w):
            raise SimulationError(self.time, 'mass matrix not positive definite')
        self.steps += 1
        return th, w

    def _project_fast_state(self, theta: np.ndarray, dtheta: np.ndarray,
                            front_dx: float) -> None:
        if not self._kern.project(self._model, theta, dtheta, front_dx):
            raise SimulationError(self.time, 'mass matrix not positive definite')

    def _project_fast(self) -> None:
        """:meth:`_project` by the compiled kernel."""
        theta, dtheta = self.theta.copy(), self.dtheta.copy()
        self._project_fast_state(theta, dtheta, self.front_x - self.stance_x)
        self.theta, self.dtheta = theta, dtheta

    def _impact(self, theta: np.ndarray, dtheta: np.ndarray) -> np.ndarray:
        """theta'+ of the impact (A3) (the kernel's, or :meth:`Dynamics.impact`)."""
        if self._kern is None:
            return self.dynamics.impact(theta, dtheta)
        out = np.empty(5)
        if not self._kern.impact(self._model, theta, dtheta, out):
            raise SimulationError(self.time, 'mass matrix not positive definite')
        return out

    def _accel(self, theta: np.ndarray, dtheta: np.ndarray, tgen: np.ndarray,
               double: bool) -> Tuple[np.ndarray, Optional[np.ndarray]]:
        """Accelerations theta'' of (A1)/(A2) and the front-tip ground force (DS) [N]."""
        diff = theta[:, None] - theta
        d = self._m * np.cos(diff)                                 # D of (A1)
        d.flat[::6] += self._inertia_diag
        s = np.sin(theta)
        w2 = dtheta * dtheta
        rhs = tgen - (self._m * np.sin(diff)) @ w2 + self._gw * s  # T - H - G
        if not double:
            _, x, info = _dposv(d, rhs)
            if info:
                raise SimulationError(self.time, f'mass matrix not positive definite ({info=})')
            return x, None
        c = np.cos(theta)
        kc, ks = self._k * c, self._k * s
        _, sol, info = _dposv(d, np.column_stack([rhs, kc, -ks]))
        if info:
            raise SimulationError(self.time, f'mass matrix not positive definite ({info=})')
        x, y = sol[:, 0], sol[:, 1:]
        # A = J D^-1 J^T (2x2), b = J D^-1 (T - H - G) + J_dot theta'; lambda = -A^-1 b
        a00, a01, a10, a11 = kc @ y[:, 0], kc @ y[:, 1], -ks @ y[:, 0], -ks @ y[:, 1]
        b0, b1 = kc @ x - ks @ w2, -ks @ x - kc @ w2
        det = a00 * a11 - a01 * a10
        lam = np.array([-(a11 * b0 - a01 * b1) / det, -(a00 * b1 - a10 * b0) / det])
        return x + y @ lam, lam

    def _rk4(self, theta: np.ndarray, dtheta: np.ndarray, tgen: np.ndarray, h: float,
             double: bool, a1: Optional[np.ndarray] = None) -> Tuple[np.ndarray, np.ndarray]:
        """One classical RK4 step of (theta, theta') with constant generalised forces."""
        acc = self._accel
        if a1 is None:
            a1 = acc(theta, dtheta, tgen, double)[0]
        h2 = 0.5 * h
        w2 = dtheta + h2 * a1
        a2 = acc(theta + h2 * dtheta, w2, tgen, double)[0]
        w3 = dtheta + h2 * a2
        a3 = acc(theta + h2 * w2, w3, tgen, double)[0]
        w4 = dtheta + h * a3
        a4 = acc(theta + h * w3, w4, tgen, double)[0]
        h6 = h / 6.0
        self.steps += 1
        return (theta + h6 * (dtheta + 2.0 * (w2 + w3) + w4),
                dtheta + h6 * (a1 + 2.0 * (a2 + a3) + a4))

    def integrate(self, theta: np.ndarray, dtheta: np.ndarray, torque: np.ndarray,
                  duration: float, stance: SupportLeg = SupportLeg.LEFT,
                  mode: ContactMode = ContactMode.SINGLE,
                  step: Optional[float] = None) -> Tuple[np.ndarray, np.ndarray]:
        """Integrate one contact mode without events (the continuous part alone).

        Args:
            theta, dtheta: initial state (5,) [rad, rad/s].
            torque: joint torques (6,) [N m], held constant.
            duration: time span [s] (a whole number of steps is taken).
            stance: stance leg (for the torque map).
            mode: contact mode (double support: no constraint projection here).
            step: RK4 step [s] (default ``config.integrator_step``).

        Returns:
            theta, theta' at the end.
        """
        h = step or self.config.integrator_step
        n = max(int(round(duration / h)), 1)
        h = duration / n
        tgen = self._b[stance, mode] @ np.asarray(torque, dtype=float)
        theta = np.array(theta, dtype=float)
        dtheta = np.array(dtheta, dtype=float)
        for _ in range(n):
            theta, dtheta = self._rk4(theta, dtheta, tgen, h, mode == ContactMode.DOUBLE)
        return theta, dtheta

    def _stance_force(self, theta: np.ndarray, dtheta: np.ndarray, ddtheta: np.ndarray,
                      front: Optional[np.ndarray]) -> np.ndarray:
        """Ground force on the stance tip (2,) [N] by Newton's law of the whole body."""
        c, s = np.cos(theta), np.sin(theta)
        w2 = dtheta * dtheta
        force = np.array([self._w @ (c * ddtheta - s * w2),
                          self._mg - self._w @ (s * ddtheta + c * w2)])
        return force if front is None else force - front

    def _project(self) -> None:
        """Put the front tip back on its pinned point and its velocity to zero (D metric)."""
        for _ in range(2):
            rel = tip_offset(self._k, self.theta)
            err = np.array([self.front_x - self.stance_x, 0.0]) - rel
            c, s = np.cos(self.theta), np.sin(self.theta)
            jac = np.array([self._k * c, -self._k * s])
            d = self.dynamics.mass_matrix(self.theta)
            y = np.linalg.solve(d, jac.T)
            g = np.linalg.solve(jac @ y, np.column_stack([err, -jac @ self.dtheta]))
            self.theta = self.theta + y @ g[:, 0]
            self.dtheta = self.dtheta + y @ g[:, 1]
            if np.max(np.abs(err)) < 1e-12:
                break
