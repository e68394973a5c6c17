"""The simulation runtime's tick batches and biped_sim's decoding inbox, without ROS.

SimulationLoop (SIM mode, unpaced) follows one long setpoint message of the paper's
gait; the ticks it sends must not depend on how they are grouped for the node.
"""

import queue
import threading
from typing import Any, List

import numpy as np
import pytest
from rclpy.serialization import serialize_message
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from biped_gait.gait.parameters import default_parameters
from biped_gait.gait.setpoints import PreparedGait
from biped_gait.gait.stream import GaitStream, stamp_ns
from biped_gait.gait.synthesis import synthesize
from biped_gait.model.joints import JOINT_NAMES
from biped_gait.ros.sim_process import StreamInbox, StreamMessage
from biped_gait.sim.runtime_messages import (LogRecord, RuntimeSettings, StartPermit,
                                             StreamPoints, TickBatch, TickReport)
from biped_gait.sim.sim_runtime import SimulationLoop

RATE = 500
TICKS = 120


@pytest.fixture(scope='module')
def window():
    """Setpoints of the first 0.4 s of the paper's gait at 500 Hz."""
    prepared = PreparedGait(synthesize(default_parameters()).gait, RATE)
    return GaitStream(prepared, 0, True).window(0, 200)


def _points(window) -> StreamPoints:
    times = np.array([stamp_ns(0, int(k), RATE) for k in window.tick], dtype=np.int64)
    return StreamPoints(times, window.positions, window.velocities, window.accelerations,
                        window.efforts, 0.0)


def _run(window, batch: int) -> List[Any]:
    """Messages the loop sends for the first TICKS ticks (unpaced, lockstep)."""
    inbox: 'queue.Queue[Any]' = queue.Queue()
    inbox.put(_points(window))
    inbox.put(StartPermit())
    stop = threading.Event()
    sent: List[Any] = []

    def send(message: Any) -> None:
        sent.append(message)
        ticks = sum(len(m.ticks) if isinstance(m, TickBatch) else 1
                    for m in sent if isinstance(m, (TickBatch, TickReport)))
        if ticks >= TICKS:
            stop.set()
    settings = RuntimeSettings(real_time_factor=0.0, control_rate=float(RATE),
                               start_delay=0.0, snapshot_every=5, publish_batch=batch)
    SimulationLoop(settings, inbox, send, stop).run()
    return sent


def _ticks(sent: List[Any]) -> List[TickReport]:
    out: List[TickReport] = []
    for message in sent:
        if isinstance(message, TickBatch):
            out += message.reports()
        elif isinstance(message, TickReport):
            out.append(message)
    return out


def test_batched_ticks_are_the_unbatched_ticks(window):
    """Batches of 4 carry the same ticks, stamps, states, snapshots and events, in order."""
    single, batched = _run(window, 1), _run(window, 4)
    assert any(isinstance(m, TickBatch) and len(m.ticks) > 1 for m in batched)
    a, b = _ticks(single)[:TICKS], _ticks(batched)[:TICKS]
    assert len(a) == len(b) == TICKS
    assert [t.tick for t in b] == list(range(b[0].tick, b[0].tick + TICKS))
    for x, y in zip(a, b):
        assert (x.tick, x.stamp_ns, x.time, x.clock) == (y.tick, y.stamp_ns, y.time, y.clock)
        np.testing.assert_array_equal(x.joints, y.joints)
        assert (x.state is None) == (y.state is None)
        if x.state is not None:
            np.testing.assert_array_equal(x.state.positions, y.state.positions)
            np.testing.assert_array_equal(x.setpoint[0], y.setpoint[0])
        assert [(e.kind, e.time) for e in x.events] == [(e.kind, e.time) for e in y.events]


def _serialised(window, names=JOINT_NAMES, rows=slice(0, 11)) -> bytes:
    msg = JointTrajectory(joint_names=list(names))
    for j, k in enumerate(range(rows.start, rows.stop)):
        point = JointTrajectoryPoint(positions=window.positions[k].tolist(),
                                     velocities=window.velocities[k].tolist(),
                                     accelerations=window.accelerations[k].tolist(),
                                     effort=window.efforts[k].tolist())
        point.time_from_start.nanosec = j * 2_000_000
        msg.points.append(point)
    msg.header.stamp.sec = 3
    return serialize_message(msg)


def test_the_inbox_decodes_raw_messages_in_joint_order(window):
    """A raw message with the joints in another order comes out as JOINT_NAMES arrays."""
    order = [5, 0, 3, 1, 4, 2]
    names = [JOINT_NAMES[i] for i in order]
    shuffled = type(window)(**{**window.__dict__,
                               **{k: getattr(window, k)[:, order] for k in (
                                   'positions', 'velocities', 'accelerations', 'efforts')}})
    raw: 'queue.Queue[Any]' = queue.Queue()
    raw.put(StreamMessage(_serialised(shuffled, names), 12.5))
    points = StreamInbox(raw, lambda m: None).get(timeout=1.0)
    assert isinstance(points, StreamPoints) and points.received == 12.5
    np.testing.assert_array_equal(points.positions, window.positions[:11])
    np.testing.assert_array_equal(points.efforts, window.efforts[:11])
    assert points.times_ns[0] == 3_000_000_000
    assert np.all(np.diff(points.times_ns) == 2_000_000)


def test_the_inbox_drops_a_message_without_all_joints_and_warns(window):
    """A message lacking a joint comes out as None, with one warning naming the joint."""
    raw: 'queue.Queue[Any]' = queue.Queue()
    logs: List[Any] = []
    data = _serialised(type(window)(**{**window.__dict__, 'positions': window.positions[:, :5],
                                       'velocities': window.velocities[:, :5],
                                       'accelerations': window.accelerations[:, :5],
                                       'efforts': window.efforts[:, :5]}), JOINT_NAMES[:5])
    for _ in range(3):
        raw.put(StreamMessage(data, 0.0))
    inbox = StreamInbox(raw, logs.append)
    assert [inbox.get_nowait() for _ in range(3)] == [None, None, None]
    assert len(logs) == 1 and isinstance(logs[0], LogRecord)
    assert JOINT_NAMES[5] in logs[0].text
