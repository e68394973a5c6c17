"""Health on ``/diagnostics``: status builders and thresholds of the package's nodes.

gait_server, biped_sim and recorder publish a ``diagnostic_msgs/DiagnosticArray`` on
``/diagnostics`` every :data:`PERIOD` seconds of **wall** time (a timer on the steady
clock: simulated time can stand still, a health report must not), stamped with the node's clock
(simulated time with ``use_sim_time``). Each status is named ``<node>: <part>``, its
``hardware_id`` is the robot's name and its values are ``KeyValue`` strings. Levels:

=============================  ===============================================================
status                         level
=============================  ===============================================================
``gait_server: stream``        ERROR: a stream thread stopped on an exception; WARN: on
                               simulated time no ``/clock`` for ``diagnostics.clock_timeout``
                               [s] while streaming, on the wall clock more than
                               ``diagnostics.max_late_ticks`` ticks later than a period
                               within the last report period or a p99 lateness above
                               ``diagnostics.max_lateness`` [s]; else OK
``gait_server: gait``          WARN: the double-support ZMP margin of the streamed gait is
                               below ``diagnostics.min_stability_margin`` [m]; else OK
``biped_sim: real-time         WARN: the achieved real-time factor is below
factor``                       ``diagnostics.min_real_time_fraction`` times the requested
                               ``real_time_factor``; else OK (and always with 0 = unpaced)
``biped_sim: simulation``      ERROR: a fall (until ``~/reset``), an overrun or a failed
                               simulation process; WARN: the stream is lost (until it
                               resumes); else OK
``biped_sim: recorder``        ERROR: more than ``diagnostics.dropped_error`` messages
                               dropped or a write error; WARN: more than
                               ``diagnostics.dropped_warn`` dropped; else OK
``recorder: bag``              the same, for the ``recorder`` node's bag
=============================  ===============================================================

The thresholds are read-only node parameters with ranged descriptors
(:data:`GAIT_SERVER_THRESHOLDS`, :data:`BIPED_SIM_THRESHOLDS`, :data:`RECORDER_THRESHOLDS`);
:func:`publish_periodically` is the timer of all three nodes (gait_server, biped_sim, recorder).
"""

import math
import threading
from typing import Any, Callable, Dict, Iterable, List, Mapping, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType

from biped_gait.ros.conversions import stamp_header
from biped_gait.ros.param_specs import INT64_MAX, NodeParameter

#: Report period [s] of wall time.
PERIOD = 1.0
#: The levels (``DiagnosticStatus`` byte constants).
OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR

#: gait_server's thresholds: parameter name -> declaration (read-only).
GAIT_SERVER_THRESHOLDS: Dict[str, NodeParameter] = {
    'diagnostics.clock_timeout': NodeParameter(
        2.0, 'use_sim_time: stream WARN when no /clock arrived for this long [s] of wall '
             'time while streaming', limits=(0.1, 3600.0)),
    'diagnostics.max_late_ticks': NodeParameter(
        10, 'wall clock: stream WARN when more ticks than this were published later than '
            'one control period within one report period (1 s)', limits=(0, INT64_MAX)),
    'diagnostics.max_lateness': NodeParameter(
        0.01, 'wall clock: stream WARN when the p99 lateness of the last 1000 ticks is '
              'above this [s]', limits=(0.0, 10.0)),
    'diagnostics.min_stability_margin': NodeParameter(
        0.02, 'gait WARN when the double-support ZMP stability margin of the streamed gait '
              'is below this [m]', limits=(0.0, 1.0)),
}

#: biped_sim's thresholds: parameter name -> declaration (read-only).
BIPED_SIM_THRESHOLDS: Dict[str, NodeParameter] = {
    'diagnostics.min_real_time_fraction': NodeParameter(
        0.9, 'real-time factor WARN when the achieved factor is below this fraction of '
             'real_time_factor [-]', limits=(0.0, 1.0)),
    'diagnostics.dropped_warn': NodeParameter(
        0, 'recorder WARN when more messages than this were dropped', limits=(0, INT64_MAX)),
    'diagnostics.dropped_error': NodeParameter(
        1000, 'recorder ERROR when more messages than this were dropped',
        limits=(0, INT64_MAX)),
}

#: recorder's thresholds: biped_sim's for its embedded recorder (one declaration).
RECORDER_THRESHOLDS: Dict[str, NodeParameter] = {
    name: BIPED_SIM_THRESHOLDS[name]
    for name in ('diagnostics.dropped_warn', 'diagnostics.dropped_error')}


def _text(value: object) -> str:
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    return str(value)


def status(name: str, level: bytes, message: str, hardware_id: str,
           values: Mapping[str, object]) -> DiagnosticStatus:
    """A DiagnosticStatus; ``values`` become KeyValue strings (floats in full precision)."""
    return DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id,
                            values=[KeyValue(key=str(k), value=_text(v))
                                    for k, v in values.items()])


def diagnostic_array(stamp_ns: int, statuses: Iterable[DiagnosticStatus]) -> DiagnosticArray:
    """The ``/diagnostics`` message: ``statuses`` stamped ``stamp_ns`` [ns] (node clock)."""
    msg = DiagnosticArray()
    stamp_header(msg, stamp_ns)
    msg.status = list(statuses)
    return msg


def publish_periodically(node: Any, statuses: Callable[[], List[DiagnosticStatus]],
                         stamp_ns: Callable[[], int]) -> Any:
    """Publish ``statuses()`` on ``/diagnostics`` every :data:`PERIOD` s of wall time.

    The timer runs on the steady clock (simulated time can stand still); nothing is
    published when ``statuses()`` is empty (e.g. the node is finishing).

    Args:
        node: the ``rclpy.node.Node``.
        statuses: the node's statuses now.
        stamp_ns: the stamp [ns] on the node's clock (simulated time or wall clock).

    Returns:
        The timer.
    """
    publisher = node.create_publisher(DiagnosticArray, '/diagnostics', 10)

    def publish() -> None:
        now = statuses()
        if now:
            publisher.publish(diagnostic_array(stamp_ns(), now))
    return node.create_timer(PERIOD, publish, clock=Clock(clock_type=ClockType.STEADY_TIME))


def stream_status(name: str, hardware_id: str, stats: Mapping[str, object], *,
                  sim_time: bool, clock_age: Optional[float], late_in_period: int,
                  ticks_in_period: int, period: float,
                  thresholds: Mapping[str, object]) -> DiagnosticStatus:
    """gait_server's stream: ticks, lateness (wall clock) or the age of ``/clock``.

    Args:
        name: status name.
        hardware_id: the robot's name.
        stats: :meth:`GaitServer.stream_statistics`.
        sim_time: the stream follows ``/clock``.
        clock_age: wall time [s] since the last ``/clock`` (None: none yet).
        late_in_period: ticks later than one period since the previous report.
        ticks_in_period: ticks published since the previous report.
        period: wall time [s] since the previous report.
        thresholds: values of :data:`GAIT_SERVER_THRESHOLDS`.

    Returns:
        The status (levels: module docstring).
    """
    ticks = int(stats['ticks_published'])
    values: Dict[str, object] = {
        'ticks_published': ticks, 'ticks_in_period': ticks_in_period,
        'rate_hz': ticks_in_period / period if period > 0 else 0.0,
        'control_rate_hz': stats['control_rate_hz'], 'horizon': stats['horizon'],
        'clock': 'sim' if sim_time else 'wall', 'stream_error': stats['stream_error']}
    if stats['stream_error']:
        return status(name, ERROR, f'stream thread stopped: {stats["stream_error"]}',
                      hardware_id, values)
    if sim_time:
        timeout = float(thresholds['diagnostics.clock_timeout'])
        values.update(clock_age_s=-1.0 if clock_age is None else clock_age,
                      clock_timeout_s=timeout)
        if ticks == 0:
            return status(name, OK, 'waiting for /clock and a joint_trajectory subscriber',
                          hardware_id, values)
        if clock_age is None or clock_age > timeout:
            return status(name, WARN, f'no /clock for {clock_age or 0.0:.1f} s (more than '
                          f'{timeout:g} s): the stream stands still', hardware_id, values)
        return status(name, OK, f'{ticks} ticks on /clock', hardware_id, values)
    max_late = int(thresholds['diagnostics.max_late_ticks'])
    max_lateness = float(thresholds['diagnostics.max_lateness'])
    p99 = float(stats['lateness_p99_s'])
    values.update(late_ticks=stats['late_ticks'], late_in_period=late_in_period,
                  max_late_ticks=max_late, lateness_p50_s=stats['lateness_p50_s'],
                  lateness_p99_s=p99, max_lateness_s=stats['max_lateness_s'],
                  lateness_limit_s=max_lateness, realtime=stats['realtime'])
    if late_in_period > max_late:
        return status(name, WARN, f'{late_in_period} ticks late in the last {period:.1f} s '
                      f'(more than {max_late})', hardware_id, values)
    if p99 > max_lateness:
        return status(name, WARN, f'p99 lateness {p99 * 1e3:.2f} ms (above '
                      f'{max_lateness * 1e3:g} ms)', hardware_id, values)
    return status(name, OK, f'{ticks} ticks, {stats["late_ticks"]} late', hardware_id, values)


def gait_status(name: str, hardware_id: str, report: Mapping[str, object],
                friction_coefficient: float, min_margin: float) -> DiagnosticStatus:
    """gait_server's gait: feasible (it was accepted) with its ZMP stability margin.

    Args:
        name: status name.
        hardware_id: the robot's name.
        report: ``GaitReport.as_dict()`` of the streamed gait.
        friction_coefficient: mu of the gait's parameters [-].
        min_margin: ``diagnostics.min_stability_margin`` [m].

    Returns:
        WARN below the margin threshold, else OK.
    """
    margin = float(report['stability_margin'])
    values = {'stability_margin_m': margin, 'min_stability_margin_m': min_margin,
              'max_friction_ratio': report['max_friction_ratio'],
              'friction_coefficient': friction_coefficient,
              'min_normal_force_n': report['min_normal_force'],
              'V_h1_m_s': report['V_h1'], 'V_h2_m_s': report['V_h2'],
              'mean_speed_m_s': report['mean_speed']}
    if margin < min_margin:
        return status(name, WARN, f'feasible, but the ZMP margin {margin * 1e3:.1f} mm is '
                      f'below {min_margin * 1e3:g} mm', hardware_id, values)
    return status(name, OK, f'feasible: ZMP margin {margin * 1e3:.1f} mm', hardware_id,
                  values)


def real_time_factor_status(name: str, hardware_id: str, achieved: Optional[float],
                            requested: float, fraction: float) -> DiagnosticStatus:
    """biped_sim's achieved real-time factor against the requested one.

    Args:
        name: status name.
        hardware_id: the robot's name.
        achieved: the last reported factor (None: not simulating yet).
        requested: ``real_time_factor`` (0 = unpaced).
        fraction: ``diagnostics.min_real_time_fraction``.

    Returns:
        WARN when ``achieved < fraction * requested``, else OK.
    """
    values = {'achieved': -1.0 if achieved is None else float(achieved),
              'requested': float(requested), 'min_fraction': float(fraction)}
    if achieved is None:
        return status(name, OK, 'not simulating yet', hardware_id, values)
    if requested > 0 and achieved < fraction * requested:
        return status(name, WARN, f'{achieved:.2f}x real time, requested {requested:g}x: '
                      'the host is slower, simulated time runs slower', hardware_id, values)
    wanted = 'unpaced' if requested <= 0 else f'requested {requested:g}x'
    return status(name, OK, f'{achieved:.2f}x real time ({wanted})', hardware_id, values)


def recorder_status(name: str, hardware_id: str, counts: Tuple[int, int, int],
                    dropped_by_topic: Mapping[str, int], dropped_warn: int,
                    dropped_error: Optional[int], write_error: str = '',
                    extra: Optional[Mapping[str, object]] = None) -> DiagnosticStatus:
    """A recorder's totals: received, written, dropped against the thresholds.

    Args:
        name: status name.
        hardware_id: the robot's name (or the bag).
        counts: ``(received, written, dropped)`` over every topic.
        dropped_by_topic: topic -> dropped, for the topics that dropped any.
        dropped_warn: WARN above this many dropped messages.
        dropped_error: ERROR above this many (None: never).
        write_error: a failed write or flush ('' if none): ERROR.
        extra: more values (bag path, queue length, ...).

    Returns:
        The status.
    """
    received, written, dropped = counts
    values: Dict[str, object] = dict(extra or {})
    values.update(received=received, written=written, dropped=dropped,
                  dropped_warn=dropped_warn,
                  dropped_error=-1 if dropped_error is None else dropped_error)
    values.update({f'dropped.{topic}': n for topic, n in sorted(dropped_by_topic.items())})
    if write_error:
        return status(name, ERROR, f'bag write failed: {write_error}', hardware_id, values)
    if dropped_error is not None and dropped > dropped_error:
        return status(name, ERROR, f'{dropped} messages dropped (more than {dropped_error})',
                      hardware_id, values)
    if dropped > dropped_warn:
        return status(name, WARN, f'{dropped} messages dropped', hardware_id, values)
    return status(name, OK, f'{written} messages written', hardware_id, values)


class SimulationHealth:
    """biped_sim's simulation state from the events it handles (thread-safe).

    A fall is an error until a reset request, an overrun (the simulation stopped) and a
    failed simulation process are errors for good, a lost stream is a warning until it
    resumes. Events are :class:`biped_gait.sim.sim_types.SimEvent`; their kinds are compared
    by value (``EventKind.FALL.value == 'fall'``), so that this module (and the recorder
    that uses it) does not import the simulator.
    """

    _COUNTED = ('touchdown', 'slip', 'fall', 'stream_lost')

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._fall: Optional[str] = None
        self._overrun: Optional[str] = None
        self._failure: Optional[str] = None
        self._lost: Optional[str] = None
        self._last = ''
        self._counts = dict.fromkeys(self._COUNTED, 0)

    def update(self, events: Iterable[Any]) -> None:
        """Take the events (``SimEvent``) of a tick, or from outside one."""
        with self._lock:
            for event in events:
                kind = event.kind.value
                text = f't={event.time:.3f} s: {event.message}'
                self._last = f'{kind} {text}'
                if kind in self._counts:
                    self._counts[kind] += 1
                if kind == 'fall':
                    self._fall = text
                elif kind == 'overrun':
                    self._overrun = text
                elif kind == 'stream_lost':
                    self._lost = text
                elif kind == 'stream_resumed':
                    self._lost = None

    def reset(self) -> None:
        """A reset was requested: the fall is over (a new one is an error again)."""
        with self._lock:
            self._fall = None

    def failed(self, text: str) -> None:
        """The simulation process failed or ended unexpectedly."""
        with self._lock:
            self._failure = text

    def status(self, name: str, hardware_id: str, sim_time: float, running: bool,
               extra: Optional[Mapping[str, object]] = None) -> DiagnosticStatus:
        """The status now.

        Args:
            name: status name.
            hardware_id: the robot's name.
            sim_time: simulated time of the last tick [s].
            running: ticks have been simulated.
            extra: more values.

        Returns:
            ERROR, WARN or OK (class docstring).
        """
        with self._lock:
            values: Dict[str, object] = {'sim_time_s': sim_time, **(extra or {})}
            values.update({f'{kind}s': n for kind, n in self._counts.items()})
            values['last_event'] = self._last
            problems: List[Tuple[bytes, str]] = []
            if self._failure is not None:
                problems.append((ERROR, f'simulation process: {self._failure}'))
            if self._overrun is not None:
                problems.append((ERROR, f'overrun {self._overrun}'))
            if self._fall is not None:
                problems.append((ERROR, f'fallen ({self._fall}); ~/reset restarts'))
            if self._lost is not None:
                problems.append((WARN, f'stream lost ({self._lost}): holding the posture'))
        if problems:
            values['state'] = 'error' if problems[0][0] == ERROR else 'stream lost'
            return status(name, problems[0][0], '; '.join(text for _, text in problems),
                          hardware_id, values)
        values['state'] = 'simulating' if running else 'waiting'
        return status(name, OK, f'simulating, t={sim_time:.2f} s' if running else
                      'waiting for joint_trajectory', hardware_id, values)
