"""Pre-serialised stream chunks: CHUNK_TICKS ticks of gait_server's three hot topics as bytes.

A :class:`Chunk` holds, for ticks ``first .. first + CHUNK_TICKS - 1``, the serialised
``joint_trajectory`` (setpoint plus horizon), ``~/zmp`` and ``~/com`` messages, their
header stamps already written for the stamp of tick 0 the chunk was built with
(``t0``), and the setpoints they came from (for the markers). :class:`ChunkBuilder`
makes one from a :meth:`biped_gait.gait.stream.GaitStream.window` with the
templates of :mod:`biped_gait.ros.trajectory_wire` and
:mod:`biped_gait.ros.wire`; what ``publish`` takes is then one
``bytes`` per message. Stamps [ns] on the stream's clock; points in the ROS frame
(x forward, z up) [m]. :class:`ChunkPublisher` sends one tick of a chunk.
"""

from typing import Any, Callable, List, Optional

import numpy as np

from biped_gait.gait.setpoints import Setpoints
from biped_gait.gait.stream import stamp_ns
from biped_gait.ros import conversions
from biped_gait.ros.trajectory_wire import TrajectoryTemplate
from biped_gait.ros.wire import PointTemplate, restamp, split, with_stamps

#: Ticks pre-built per chunk.
CHUNK_TICKS = 64


class Chunk:
    """CHUNK_TICKS pre-built ticks: serialised messages (stamps set) and their setpoints.

    Built by one thread and then only read (by the stream thread and the producer's
    markers): it is never modified after construction.

    Attributes:
        first: the first tick of the chunk.
        trajectories: serialised ``JointTrajectory`` per tick (CHUNK_TICKS).
        zmp: serialised ``PointStamped`` of the planned ZMP per tick.
        com: serialised ``PointStamped`` of the planned CoM per tick.
        window: the setpoints of the ticks (and the horizon after them).
        t0: the stamp of tick 0 [ns] the messages' stamps were computed from.
    """

    __slots__ = ('first', 'trajectories', 'zmp', 'com', 'window', 't0')

    def __init__(self, first: int, trajectories: List[bytes], zmp: List[bytes],
                 com: List[bytes], window: Setpoints, t0: int = 0) -> None:
        self.t0 = t0
        self.first = first
        self.trajectories = trajectories
        self.zmp = zmp
        self.com = com
        self.window = window


class ChunkBuilder:
    """Serialises CHUNK_TICKS ticks of a window into a :class:`Chunk`.

    Args:
        trajectory: the template of a ``joint_trajectory`` message (horizon + 1 points).
        point: the template of the ``~/zmp`` and ``~/com`` messages.
        rate: the control rate [Hz] (tick spacing of the stamps).
    """

    def __init__(self, trajectory: TrajectoryTemplate, point: PointTemplate,
                 rate: int) -> None:
        self._trajectory = trajectory
        self._point = point
        self._rate = rate

    def build(self, first: int, window: Setpoints, t0: int) -> Chunk:
        """The chunk of ticks ``first ..`` from their ``window``, stamped from ``t0`` [ns].

        Args:
            first: the first tick.
            window: setpoints of ticks ``first .. first + CHUNK_TICKS + horizon - 1``.
            t0: the stamp of tick 0 [ns]; tick ``k`` is stamped ``stamp_ns(t0, k, rate)``.

        Returns:
            The chunk (one message per tick and topic).
        """
        stamps = np.array([stamp_ns(t0, k, self._rate)
                           for k in range(first, first + CHUNK_TICKS)])
        blocks = [self._trajectory.build_window(window, CHUNK_TICKS),
                  self._point.build(conversions.zmp_points(window.zmp[:CHUNK_TICKS])),
                  self._point.build(conversions.ros_points(window.com[:CHUNK_TICKS]))]
        stamped = [self._trajectory.stamped(blocks[0], stamps)] + \
            [with_stamps(block, stamps) for block in blocks[1:]]
        return Chunk(first, *[split(block) for block in stamped], window, t0)


class ChunkPublisher:
    """Sends one tick of a chunk: ``joint_trajectory`` every tick, ``~/zmp``, ``~/com`` every n.

    The ``publish(tick, chunk, row, stamp)`` callable of
    :class:`~biped_gait.ros.tick_streamer.TickStreamer` (called by its stream thread
    only). ``stamp`` [ns] is None when the chunk's stamps are right, else the stamp to
    write (a chunk built before a re-anchor); the trajectory is restamped only when
    its stamp is the setpoint's (``stamp_mode`` setpoint), the points always.

    Args:
        trajectory: publishes serialised ``joint_trajectory`` bytes.
        zmp: publishes ``~/zmp`` bytes.
        com: publishes ``~/com`` bytes.
        aux_every: ticks between ``~/zmp`` and ``~/com`` messages (1: every tick).
        restamp_trajectory: restamp the trajectory too (``stamp_mode`` setpoint).
    """

    def __init__(self, trajectory: Callable[[bytes], Any], zmp: Callable[[bytes], Any],
                 com: Callable[[bytes], Any], aux_every: int = 1,
                 restamp_trajectory: bool = True) -> None:
        self._trajectory = trajectory
        self._zmp = zmp
        self._com = com
        self._aux_every = max(int(aux_every), 1)
        self._restamp_trajectory = restamp_trajectory

    def __call__(self, tick: int, chunk: Chunk, row: int, stamp: Optional[int]) -> None:
        """Publish tick ``tick`` (row ``row`` of ``chunk``), restamped to ``stamp`` if given."""
        data = chunk.trajectories[row]
        self._trajectory(data if stamp is None or not self._restamp_trajectory
                         else restamp(data, stamp))
        if tick % self._aux_every:
            return
        if stamp is None:
            self._zmp(chunk.zmp[row])
            self._com(chunk.com[row])
        else:
            self._zmp(restamp(chunk.zmp[row], stamp))
            self._com(restamp(chunk.com[row], stamp))
