"""The simulation process of biped_sim: its handle, entry point, inbox and settings.

The node (:mod:`biped_gait.ros.biped_sim`) starts :func:`worker` in a child process
(``multiprocessing``, spawn) that runs :class:`~biped_gait.sim.sim_runtime.SimulationLoop`;
:class:`SimulationProcess` is the node's handle on it (spawn, inbox queue, result
pipe, the Ready handshake, stop/kill/join at the end). The stream reaches it as raw
bytes (:class:`StreamMessage`, no pickled arrays) and is decoded there
(:class:`StreamInbox`); :func:`runtime_settings` turns the node's parameter values
into the loop's settings.
"""

import math
import multiprocessing
import os
import signal
import threading
import time
import traceback
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from biped_gait.model.joints import JOINT_NAMES
from biped_gait.ros.trajectory_wire import TrajectoryDecoder
from biped_gait.sim.controller import ControllerGains
from biped_gait.sim.runtime_messages import (ClockMode, Failure, FinalStats, LogRecord, Ready,
                                             RuntimeSettings, StreamPoints)
from biped_gait.sim.sim_runtime import SimulationLoop
from biped_gait.sim.sim_types import SimulatorConfig
from biped_gait.thread_names import name_os_threads


class StreamMessage:
    """A streamed ``joint_trajectory`` message as received (raw CDR), for the child process.

    Bytes pickle for the pipe at the cost of a copy, where decoded arrays cost a
    pickle each; :class:`StreamInbox` decodes them in the simulation process.

    Attributes:
        data: the serialised JointTrajectory.
        received: ``time.monotonic()`` when the node received it [s].
    """

    __slots__ = ('data', 'received')

    def __init__(self, data: bytes, received: float) -> None:
        self.data = data
        self.received = received

    def __reduce__(self) -> tuple:
        return StreamMessage, (self.data, self.received)


class StreamInbox:
    """The simulation process's inbox: :class:`StreamMessage` s come out as StreamPoints.

    Decodes with :class:`TrajectoryDecoder` and orders the joints as JOINT_NAMES; a
    message that cannot be used is dropped with a warning (one per
    :data:`WARNING_PERIOD` s per kind) sent as a :class:`LogRecord`, and comes out as
    None (the loop ignores it). Other messages pass unchanged.

    Args:
        inbox: the queue from the node (``get(timeout)``, ``get_nowait()``).
        send: sends a message to the node.
    """

    WARNING_PERIOD = 5.0

    def __init__(self, inbox: Any, send: Any) -> None:
        self._inbox = inbox
        self._send = send
        self._decoder = TrajectoryDecoder()
        self._names: Optional[Tuple[str, ...]] = None
        self._index: Optional[List[int]] = None
        self._warned: Dict[str, float] = {}

    def get(self, timeout: Optional[float] = None) -> Any:
        """The next message (waiting up to ``timeout`` [s]; queue.Empty if none)."""
        return self._convert(self._inbox.get(timeout=timeout))

    def get_nowait(self) -> Any:
        """The next message if there is one (else queue.Empty)."""
        return self._convert(self._inbox.get_nowait())

    def _warn(self, kind: str, text: str) -> None:
        now = time.monotonic()
        if now - self._warned.get(kind, -math.inf) >= self.WARNING_PERIOD:
            self._warned[kind] = now
            self._send(LogRecord('warning', text))

    def _convert(self, message: Any) -> Any:
        if not isinstance(message, StreamMessage):
            return message
        try:
            _, names, times, (pos, vel, acc, eff) = self._decoder.decode(message.data)
        except ValueError as err:
            self._warn('malformed', f'joint_trajectory ignored: {err}')
            return None
        if names != self._names:
            missing = [j for j in JOINT_NAMES if j not in names]
            if missing:
                self._warn('names', f'joint_trajectory lacks {missing}: ignored')
                return None
            self._names, self._index = names, [names.index(j) for j in JOINT_NAMES]
        if pos is None or vel is None or not len(times):
            self._warn('fields', 'joint_trajectory points need positions and velocities for '
                                 'every joint: ignored')
            return None
        index = self._index
        pos, vel = pos[:, index], vel[:, index]
        acc = np.zeros_like(pos) if acc is None else acc[:, index]
        eff = None if eff is None else eff[:, index]
        return StreamPoints(times, pos, vel, acc, eff, message.received)


class SimulationProcess:
    """The node's handle on the simulation process: started and handshaken here.

    Messages go to the child through a queue (:meth:`send`, never blocks); what it
    sends back (``sim_runtime`` messages: tick batches, events, logs, final stats)
    comes out of :meth:`recv`. :meth:`stop` asks the loop to end; :meth:`close` waits
    for the process and kills it if it does not end.

    Args:
        settings: the loop's settings (:func:`runtime_settings`).
        start_timeout: wall time [s] to wait for the child's Ready.

    Raises:
        RuntimeError: the process did not start within ``start_timeout`` or failed
            while starting (with the child's traceback).
    """

    def __init__(self, settings: RuntimeSettings, start_timeout: float = 30.0) -> None:
        context = multiprocessing.get_context('spawn')
        self._conn, child = context.Pipe(duplex=False)
        self._inbox = context.Queue()
        self._stop = context.Event()
        self._process = context.Process(target=worker,
                                        args=(settings, self._inbox, child, self._stop),
                                        name='biped_sim_dynamics', daemon=True)
        self._process.start()
        child.close()
        if not self._conn.poll(start_timeout):
            self._process.kill()
            raise RuntimeError(f'the simulation process did not start within '
                               f'{start_timeout:g} s')
        ready = self._conn.recv()
        if not isinstance(ready, Ready):
            raise RuntimeError(f'the simulation process failed:\n{getattr(ready, "text", ready)}')

    @property
    def pid(self) -> Optional[int]:
        """The child's process id."""
        return self._process.pid

    def send(self, message: Any) -> None:
        """Queue a message for the simulation process (never blocks; dropped once closed)."""
        try:
            self._inbox.put_nowait(message)
        except (ValueError, OSError):
            pass                                     # closed: shutting down

    def recv(self) -> Any:
        """The next message of the simulation process (blocks).

        Raises:
            EOFError, OSError: the process ended (its end of the pipe is closed).
        """
        return self._conn.recv()

    def stop(self) -> None:
        """Ask the simulation loop to end (it sends its FinalStats)."""
        self._stop.set()

    def close(self, timeout: float = 3.0) -> None:
        """Close the inbox, wait ``timeout`` [s] for the process, then kill it."""
        self._inbox.close()
        self._inbox.cancel_join_thread()
        self._process.join(timeout=timeout)
        if self._process.is_alive():
            self._process.kill()
            self._process.join(timeout=2.0)


def worker(settings: RuntimeSettings, inbox: Any, conn: Any, stop: Any) -> None:
    """Entry point of the simulation process (``multiprocessing``, spawn start method)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)     # the node coordinates the shutdown
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    parent = os.getppid()
    threading.Thread(target=_orphan_watch, args=(parent,), name='orphan_watch',
                     daemon=True).start()
    name_os_threads()
    try:
        loop = SimulationLoop(settings, StreamInbox(inbox, conn.send), conn.send, stop)
        conn.send(Ready())
        loop.run()
        conn.send(FinalStats(dict(loop.stats, steps=loop.sim.steps)))
    except (EOFError, BrokenPipeError, OSError):
        pass                                         # the node is gone
    except Exception:  # noqa: B902 -- the process's top level: any failure of the loop
        # (a bug, a bad robot file, the engine) goes to the node with its traceback,
        # which logs it and reports the simulation as failed on /diagnostics.
        try:
            conn.send(Failure(traceback.format_exc()))
        except (BrokenPipeError, OSError):
            pass


def _orphan_watch(parent: int) -> None:
    """End the simulation process when the node's process is gone (e.g. SIGKILL-ed)."""
    while os.getppid() == parent:
        time.sleep(0.5)
    os._exit(0)


def every_ticks(rate: float, value: float) -> int:
    """Ticks between publications at ``value`` [Hz] for a control ``rate`` (0: every tick)."""
    return 1 if value <= 0 else max(int(round(rate / float(value))), 1)


def controller_gains(p: Dict[str, Any]) -> ControllerGains:
    """The controller gains of the node's parameter values (validated by ControllerGains)."""
    return ControllerGains(kp=float(p['kp']), kd=float(p['kd']),
                           torque_limit=float(p['torque_limit']))


def runtime_settings(p: Dict[str, Any], use_sim_time: bool) -> RuntimeSettings:
    """The simulation runtime's settings from the node's parameter values."""
    rate = float(p['control_rate'])
    return RuntimeSettings(
        clock_mode=ClockMode.SIM if use_sim_time else ClockMode.WALL,
        real_time_factor=float(p['real_time_factor']), control_rate=rate,
        integrator_step=float(p['integrator_step']),
        stream_timeout=float(p['lockstep_timeout'] if use_sim_time else p['stream_timeout']),
        stream_delay=float(p['stream_delay']), max_lag=float(p['max_lag']),
        start_delay=float(p['start_delay']), hold_time_constant=float(p['hold_time_constant']),
        resume_blend=float(p['resume_blend']),
        snapshot_every=min(every_ticks(rate, p['tf_rate']), every_ticks(rate, p['aux_rate'])),
        publish_batch=int(p['publish_batch']),
        tick_sleep=float(p['tick_sleep']), robot=str(p['robot']), engine=str(p['engine']),
        gains=controller_gains(p),
        simulator=SimulatorConfig(
            integrator_step=float(p['integrator_step']),
            friction_coefficient=float(p['friction_coefficient']),
            fall_hip_height=float(p['fall_hip_height']),
            fall_torso_tilt=float(p['fall_torso_tilt']),
            scrape_clearance=float(p['scrape_clearance']),
            contact_tolerance=float(p['contact_tolerance'])))
