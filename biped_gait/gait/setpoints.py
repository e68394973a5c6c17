"""The setpoints of consecutive control ticks, and a gait prepared for streaming at a rate.

:class:`Setpoints` is what the stream hands out per tick (the joint setpoint with its
feed-forward torque and the planned CoM, ZMP, stance and phase); a
:class:`PreparedGait` is a gait with what laying it on the tick grid needs, computed
once: its cycle sampled at the control rate and the static torques of the postures a
stop holds. :func:`stick_figure` draws a setpoint's posture in the world. Numpy only.

Frames and units: joint arrays are radians (rad/s, rad/s^2, N m) in
:data:`biped_gait.model.joints.JOINT_NAMES` order; points are world (x forward, y up,
origin at the stance tip of the first step) [m]; times [s].
"""

from dataclasses import dataclass
from typing import Dict, Optional

import numpy as np

from biped_gait.gait.gait import Gait, GaitSamples
from biped_gait.model import inverse_dynamics
from biped_gait.model.joints import absolute_angles, MIRROR, SupportLeg
from biped_gait.model.kinematics import points


@dataclass(frozen=True)
class Setpoints:
    """Setpoints of consecutive ticks (all arrays have N rows).

    Attributes:
        tick: tick indices (N,).
        positions: joint positions (N, 6) [rad].
        velocities: joint velocities (N, 6) [rad/s].
        accelerations: joint accelerations (N, 6) [rad/s^2].
        efforts: feed-forward joint torques (N, 6) [N m].
        com: planned centre of mass (N, 2), world x forward, y up [m].
        zmp: planned ZMP x (N,), world [m] (on the ground, y = 0).
        stance: stance leg (N,) (:class:`~biped_gait.model.joints.SupportLeg` values).
        phase: phase (N,) (:class:`~biped_gait.model.joints.Phase` values).
        stance_tip: world x of the stance tip (N,) [m].
    """

    tick: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    efforts: np.ndarray
    com: np.ndarray
    zmp: np.ndarray
    stance: np.ndarray
    phase: np.ndarray
    stance_tip: np.ndarray

    def __len__(self) -> int:
        """Number of ticks."""
        return len(self.tick)

    def row(self, i: int) -> 'Setpoints':
        """The setpoints of row ``i`` only (arrays with one row)."""
        return Setpoints(**{name: value[i:i + 1] for name, value in self.__dict__.items()})


#: The per-tick fields of :class:`Setpoints` besides ``tick``.
SETPOINT_FIELDS = ('positions', 'velocities', 'accelerations', 'efforts', 'com', 'zmp',
                   'stance', 'phase', 'stance_tip')


def setpoint_fields(samples: GaitSamples, rows: np.ndarray,
                    shift: np.ndarray) -> Dict[str, np.ndarray]:
    """Arrays of the :class:`Setpoints` fields of ``samples[rows]``.

    Args:
        samples: gait samples.
        rows: the rows of ``samples`` to take (N,).
        shift: world x shift of each row (N,) or scalar [m] (CoM, ZMP, stance tip).
    """
    com = samples.com[rows].copy()
    com[:, 0] += shift
    return {'positions': samples.positions[rows], 'velocities': samples.velocities[rows],
            'accelerations': samples.accelerations[rows], 'efforts': samples.efforts[rows],
            'com': com, 'zmp': samples.zmp[rows] + shift,
            'stance': samples.stance[rows].astype(np.int8),
            'phase': samples.phase[rows].astype(np.int8),
            'stance_tip': samples.stance_tip[rows, 0] + shift}


class PreparedGait:
    """A gait with what streaming it at ``rate`` needs, computed once (not under a lock).

    Threads: built by one thread, then read by several (``gait_server``'s executor,
    producer and stream threads). Its two caches (:meth:`cycle_at`,
    :attr:`hold_efforts`) are filled on first use by whichever thread asks, without a
    lock: a race computes the same value twice and one dict insert or attribute store
    (atomic under the GIL) wins; nothing cached is ever changed.

    Attributes:
        gait: the synthesised gait.
        rate: control rate [Hz].
        cycle_ticks: ticks per cycle (rounded when not an integer).
        periodic: whether a cycle is a whole number of ticks (then a cached cycle
            of samples is reused forever; otherwise the gait is sampled in windows).
        cycle: the gait sampled at ``arange(cycle_ticks) / rate`` (Gait.sample_cycle).
        hold_efforts: static double-support joint torques (2, 6) [N m] of the
            postures ending step 0 (row 0) and step 1 (row 1), computed on first use
            (:meth:`~biped_gait.gait.stream.GaitStream.prepare_stop` does it outside any
            lock).
    """

    def __init__(self, gait: Gait, rate: float, cycle: Optional[GaitSamples] = None) -> None:
        self.gait = gait
        self.rate = float(rate)
        ticks = gait.cycle_duration * self.rate
        self.cycle_ticks = int(round(ticks))
        self.periodic = abs(ticks - self.cycle_ticks) < 1e-6
        if cycle is None or len(cycle) != self.cycle_ticks:
            cycle = gait.sample_cycle(self.rate)
        self.cycle = cycle
        self._shifted: Dict[float, GaitSamples] = {0.0: cycle}
        self._hold_efforts: Optional[np.ndarray] = None

    @property
    def hold_efforts(self) -> np.ndarray:
        """Static torques (2, 6) [N m] of the postures ending steps 0 and 1 (computed once)."""
        if self._hold_efforts is None:
            self._hold_efforts = static_double_support_efforts(self.gait)
        return self._hold_efforts

    def cycle_at(self, fraction: float) -> GaitSamples:
        """The cycle sampled at ``(arange(cycle_ticks) + fraction) / rate`` (cached)."""
        key = round(fraction, 9)
        if key not in self._shifted:
            times = (np.arange(self.cycle_ticks) + key) / self.rate
            self._shifted[key] = self.gait.sample(times)
        return self._shifted[key]


def static_double_support_efforts(gait: Gait) -> np.ndarray:
    """Joint torques (2, 6) [N m] holding still the postures that end steps 0 and 1.

    The rule of :func:`biped_gait.model.inverse_dynamics.double_support` with zero joint
    velocities and accelerations (both ankles free, minimum-norm hips and knees).
    """
    end = gait.step_duration - min(1e-6, 0.5 * gait.parameters.double_support_duration)
    samples = gait.sample(np.array([end, end + gait.step_duration]))
    zero = np.zeros_like(samples.theta)
    tau, _, _ = inverse_dynamics.double_support(gait.dynamics, samples.theta, zero, zero,
                                                SupportLeg.LEFT)
    tau[1] = tau[1][MIRROR]
    return tau


def stick_figure(positions: np.ndarray, stance: int, stance_tip: float,
                 robot) -> Dict[str, np.ndarray]:
    """World points (2,) of the stick figure for joint positions (6,) [rad].

    Args:
        positions: joint positions in JOINT_NAMES order [rad] (ankles unused).
        stance: stance leg (:class:`SupportLeg` value).
        stance_tip: world x of the stance tip [m] (on the ground).
        robot: the :class:`~biped_gait.model.robot.RobotModel` (link lengths).

    Returns:
        dict with 'stance_tip', 'stance_knee', 'hip', 'head', 'swing_knee', 'swing_tip'
        (upright torso, x forward, y up) [m].
    """
    theta = absolute_angles(np.asarray(positions, dtype=float), 0.0, SupportLeg(int(stance)))
    return points(theta, robot, origin=np.array([float(stance_tip), 0.0]))
