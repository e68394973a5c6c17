"""The typed messages between the biped_sim node and its simulation process.

The node starts the process with :class:`RuntimeSettings`, then puts the messages
"into the loop" on the process's inbox (:class:`StreamPoints`, :class:`GainsUpdate`,
:class:`ResetRequest`, :class:`StartPermit`); the loop
(:class:`~biped_gait.sim.sim_runtime.SimulationLoop`) sends the messages "out of the
loop" back (:class:`Ready`, :class:`TickReport` or :class:`TickBatch` per tick,
:class:`EventReport`, :class:`ClockRepeat`, :class:`LogRecord`, :class:`RateReport`,
:class:`FinalStats` last, or :class:`Failure`).
They are frozen dataclasses of numpy arrays and plain values that cross the process
boundary by pickling; each is built by one side and only read by the other. Joint
arrays are in :data:`~biped_gait.model.joints.JOINT_NAMES` order; times are ROS
time [ns] (``*_ns``) or simulator time [s].
"""

from dataclasses import dataclass, field
import enum
from typing import Any, Dict, List, Optional

import numpy as np

from biped_gait.sim.controller import ControllerGains
from biped_gait.sim.sim_types import SimEvent, SimState, SimulatorConfig


class ClockMode(enum.Enum):
    """Who owns time (:mod:`biped_gait.sim.sim_runtime`): the simulation or the wall clock."""

    SIM = 'sim'
    WALL = 'wall'


@dataclass(frozen=True)
class RuntimeSettings:
    """Everything the loop needs, from the node's parameters (units: s, Hz, N m, m).

    Handed to the simulation process when it is started (the first message).

    Attributes mirror the ``biped_sim`` parameters of the same names.
    """

    clock_mode: ClockMode = ClockMode.SIM
    real_time_factor: float = 1.0
    control_rate: float = 500.0
    integrator_step: float = 5e-4
    stream_timeout: float = 1.0
    stream_delay: float = 0.02
    max_lag: float = 1.0
    start_delay: float = 1.0
    hold_time_constant: float = 0.05
    resume_blend: float = 0.5
    snapshot_every: int = 1
    publish_batch: int = 1
    tick_sleep: float = 0.0
    robot: str = 'paper'
    engine: str = 'paper'
    gains: ControllerGains = field(default_factory=ControllerGains)
    simulator: SimulatorConfig = field(default_factory=SimulatorConfig)


# -- messages into the loop -------------------------------------------------------------
@dataclass(frozen=True)
class StreamPoints:
    """Points of one streamed message (JOINT_NAMES order).

    Attributes:
        times_ns: ROS time of each point (N,) [ns].
        positions, velocities, accelerations: (N, 6) [rad, rad/s, rad/s^2].
        efforts: (N, 6) [N m] or None.
        received: ``time.monotonic()`` when the node received it [s].
    """

    times_ns: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    efforts: Optional[np.ndarray]
    received: float


@dataclass(frozen=True)
class GainsUpdate:
    """New controller gains."""

    gains: ControllerGains


@dataclass(frozen=True)
class ResetRequest:
    """Restart the simulation from the current setpoint."""


@dataclass(frozen=True)
class StartPermit:
    """SIM mode: the node is ready (its recorder receives the stream); time may start."""


# -- messages out of the loop -----------------------------------------------------------
@dataclass(frozen=True)
class Ready:
    """The loop is built and waits for the stream."""


@dataclass(frozen=True)
class TickReport:
    """One simulated tick.

    Attributes:
        tick: tick index (``stamp_ns`` = its simulated time in SIM mode).
        stamp_ns: ROS time of the state [ns].
        time: simulator time [s].
        joints: joint positions, velocities, torques (18,) (JOINT_NAMES order).
        state: a full snapshot, every ``snapshot_every`` ticks, else None.
        setpoint: (positions, velocities) of the setpoint with ``state``, else None.
        events: the tick's events, in time order.
        clock: publish ``stamp_ns`` as ``/clock`` (SIM mode).
    """

    tick: int
    stamp_ns: int
    time: float
    joints: np.ndarray
    state: Optional[SimState]
    setpoint: Optional[tuple]
    events: List[SimEvent]
    clock: bool


@dataclass(frozen=True)
class TickBatch:
    """Consecutive simulated ticks, sent together (SIM mode).

    Up to ``publish_batch`` ticks, held at most
    :data:`~biped_gait.sim.sim_runtime.BATCH_LATENCY` of wall time. One pickle,
    one pipe write and one wake-up of the node's publishing thread for several
    ticks; the node publishes them one by one, in order, as if each came in its
    own :class:`TickReport`.

    Attributes:
        ticks: tick indices, consecutive (B,).
        stamps_ns: ROS time of each state [ns] (B,).
        times: simulator time of each state [s] (B,).
        joints: joint positions, velocities, torques (B, 18) (JOINT_NAMES order).
        snapshots: position in the batch -> (state, setpoint) of the ticks with a full
            snapshot (see :class:`TickReport`).
        events: position in the batch -> the tick's events (ticks without none).
        clock: publish each stamp as ``/clock`` (SIM mode).
    """

    ticks: List[int]
    stamps_ns: List[int]
    times: List[float]
    joints: np.ndarray
    snapshots: Dict[int, tuple]
    events: Dict[int, List[SimEvent]]
    clock: bool

    def reports(self) -> List[TickReport]:
        """The batch as one :class:`TickReport` per tick."""
        out = []
        for i, tick in enumerate(self.ticks):
            state, setpoint = self.snapshots.get(i, (None, None))
            out.append(TickReport(tick, self.stamps_ns[i], self.times[i], self.joints[i],
                                  state, setpoint, self.events.get(i, []), self.clock))
        return out


@dataclass(frozen=True)
class EventReport:
    """Events outside a tick (``stamp_ns`` [ns] is the ROS time of simulator ``time``)."""

    stamp_ns: int
    time: float
    events: List[SimEvent]


@dataclass(frozen=True)
class ClockRepeat:
    """The clock again, unchanged (the loop is waiting)."""

    stamp_ns: int


@dataclass(frozen=True)
class LogRecord:
    """A line for the node's log (severity: 'info', 'warning' or 'error')."""

    severity: str
    text: str


@dataclass(frozen=True)
class RateReport:
    """Achieved real-time factor over the last window (requested 0 = unpaced)."""

    achieved: float
    requested: float
    sim_time: float


@dataclass(frozen=True)
class FinalStats:
    """Counters of the run, sent last."""

    stats: Dict[str, Any]


@dataclass(frozen=True)
class Failure:
    """The loop failed; ``text`` is the traceback."""

    text: str
