"""gait_server's reports: ``~/report`` of an adopted gait, ``~/stream_stats``, ``/diagnostics``.

:class:`ServerReports` builds the three messages from the synthesis result and the
stream's statistics (:meth:`biped_gait.ros.tick_streamer.TickStreamer.statistics`):
the latched ``~/report`` (every report field, the requested parameters and the
switch), the 1 Hz ``~/stream_stats`` and the node's ``/diagnostics`` statuses (levels
and thresholds: :mod:`biped_gait.ros.diagnostics`). Stamps [ns] on the node's clock.
"""

from typing import Dict, List, Mapping, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

from biped_gait.gait.parameters import GaitParameters
from biped_gait.gait.setpoints import PreparedGait
from biped_gait.gait.synthesis import SynthesisResult
from biped_gait.ros import conversions, diagnostics


class ServerReports:
    """The report messages of one gait_server.

    Owned by the node's executor thread (the apply path and the 1 Hz timers call
    it): the health of the gait streamed and the counts at the previous
    ``/diagnostics`` report live here and nowhere else.

    Args:
        hardware_id: the robot's name.
        sim_time: the stream follows ``/clock``.
        rate: control rate [Hz].
        horizon: look-ahead points per message.
        thresholds: the values of :data:`diagnostics.GAIT_SERVER_THRESHOLDS`.
        now: ``time.monotonic()`` at construction [s] (the first report period's start).
    """

    def __init__(self, hardware_id: str, sim_time: bool, rate: int, horizon: int,
                 thresholds: Mapping[str, object], now: float) -> None:
        self._hardware_id = hardware_id
        self._sim_time = sim_time
        self._rate = rate
        self._horizon = horizon
        self._thresholds = dict(thresholds)
        self._last: Tuple[float, int, int] = (now, 0, 0)    # (wall [s], ticks, late)
        self._gait_health: Tuple[Dict[str, object], float] = ({}, 0.0)

    def report(self, stamp: int, prepared: PreparedGait, result: SynthesisResult,
               params: GaitParameters, tick: Optional[int], switch_stamp: Optional[int]
               ) -> DiagnosticArray:
        """``~/report`` of a gait made current; it becomes the gait ``/diagnostics`` judges.

        Args:
            stamp: the message's stamp [ns].
            prepared: the gait at the control rate.
            result: its synthesis.
            params: the requested parameters.
            tick: the tick it is streamed from (None: on ``~/start``).
            switch_stamp: the stamp of that tick [ns] (None with ``tick``).

        Returns:
            The message.
        """
        stream = {'switch_tick': 'on start' if tick is None else tick,
                  'switch_stamp_ns': '' if switch_stamp is None else switch_stamp,
                  'control_rate': self._rate, 'horizon': self._horizon,
                  'cycle_ticks': prepared.cycle_ticks, 'periodic': prepared.periodic}
        report = result.report.as_dict()
        self._gait_health = (report, params.friction_coefficient)
        return conversions.report_array(stamp, report, params.as_dict(), stream,
                                        self._hardware_id)

    def stream_stats(self, stamp: int, stats: Mapping[str, object]) -> DiagnosticArray:
        """``~/stream_stats``: the stream's statistics, ERROR on a stopped stream thread."""
        level = 2 if stats['stream_error'] else 0 if stats['late_ticks'] == 0 else 1
        return diagnostics.diagnostic_array(stamp, [DiagnosticStatus(
            level=bytes([level]), name='gait_server: stream',
            message=f'{stats["ticks_published"]} ticks, {stats["late_ticks"]} late',
            hardware_id=self._hardware_id, values=conversions.flatten(stats))])

    def statuses(self, stats: Mapping[str, object], clock_age: Optional[float], now: float
                 ) -> List[DiagnosticStatus]:
        """The ``/diagnostics`` statuses now: the stream and the gait.

        Args:
            stats: the stream's statistics.
            clock_age: wall time [s] since the last ``/clock`` (None: none yet).
            now: ``time.monotonic()`` [s]; the period since the previous call is judged.

        Returns:
            ``gait_server: stream`` and ``gait_server: gait``.
        """
        then, ticks, late = self._last
        self._last = (now, int(stats['ticks_published']), int(stats['late_ticks']))
        report, mu = self._gait_health
        return [diagnostics.stream_status(
                    'gait_server: stream', self._hardware_id, stats, sim_time=self._sim_time,
                    clock_age=clock_age, late_in_period=int(stats['late_ticks']) - late,
                    ticks_in_period=int(stats['ticks_published']) - ticks,
                    period=now - then, thresholds=self._thresholds),
                diagnostics.gait_status(
                    'gait_server: gait', self._hardware_id, report, mu,
                    float(self._thresholds['diagnostics.min_stability_margin']))]
