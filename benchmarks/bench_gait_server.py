"""The gait_server node over real DDS: service latency, stream rate and jitter, CPU.

* **service -> new gait**: ``~/synthesize`` calls (step_length alternating 0.70 /
  0.72 m) from a client in this process; latency from sending the request to
  receiving the new ``~/gait`` (raw subscription, no deserialization), p50/p99 over
  ~50 calls, next to the in-process ``synthesize()`` time it contains.
* **stream**: the server at 500 Hz and 1 kHz, recorded by
  ``benchmarks/stream_subscriber.py`` in another process: achieved rate, missing
  ticks, inter-arrival of header stamps (exactly 1/rate when no tick is missing) and
  of receive times (period error |dt - 1/rate|, p50/p99/max), and the server's CPU
  (utime + stime from ``/proc/<pid>/stat`` over the window, 100 % = one core) and
  peak RSS (VmHWM).
* full mode also: 1 kHz with the subscriber at SCHED_FIFO (as a real-time
  controller runs), 1 kHz with the server's stream thread not SCHED_FIFO, and server
  CPU at 1 kHz for horizons 0 and 50 (10 is the default).

Run ``python benchmarks/bench_gait_server.py [--quick]``; :func:`run` returns the rows.
Each server runs on its own ROS_DOMAIN_ID (200 + pid % 20, LOCALHOST discovery).
"""

import argparse
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Dict, List, Optional, Sequence

import numpy as np

REPO = Path(__file__).resolve().parent.parent
HERE = Path(__file__).resolve().parent
DOMAIN = 200 + os.getpid() % 20
_CLK_TCK = os.sysconf('SC_CLK_TCK')


def _env() -> Dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(DOMAIN), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONPATH=os.pathsep.join([str(REPO), env.get('PYTHONPATH', '')]))
    return env


def _server(rate: int, horizon: int = 10, priority: int = 50) -> subprocess.Popen:
    args = [sys.executable, '-m', 'biped_gait.ros.gait_server', '--ros-args',
            '--params-file', 'config/gait.yaml', '-p', f'control_rate:={rate}',
            '-p', f'horizon:={horizon}', '-p', f'realtime_priority:={priority}']
    # stderr to a file: a pipe nobody reads could fill and block the server.
    errors = tempfile.TemporaryFile(mode='w+')
    process = subprocess.Popen(args, cwd=REPO, env=_env(), stdout=subprocess.DEVNULL,
                               stderr=errors, text=True, start_new_session=True)
    process.errors = errors
    return process


def _stderr(process: subprocess.Popen) -> str:
    process.errors.seek(0)
    return process.errors.read()[-1000:]


def _end(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
    try:
        process.communicate(timeout=10.0)
    except subprocess.TimeoutExpired:
        process.kill()
        process.communicate(timeout=5.0)
    process.errors.close()


def _cpu_seconds(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _CLK_TCK      # utime + stime


def _peak_rss(pid: int) -> float:
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmHWM:'):
            return int(line.split()[1]) / 1024.0                # MiB
    return float('nan')


def _percentiles(values: np.ndarray) -> Dict[str, float]:
    return {'p50': float(np.percentile(values, 50)), 'p99': float(np.percentile(values, 99)),
            'max': float(np.max(values))}


def measure_stream(rate: int, seconds: float, horizon: int = 10, priority: int = 50,
                   subscriber_priority: int = 0) -> Dict[str, object]:
    """Stream statistics seen by a subscriber process, and the server's CPU and RSS."""
    server = _server(rate, horizon, priority)
    with tempfile.TemporaryDirectory(prefix='bench_gait_server_') as tmp:
        out = Path(tmp) / 'stream.npz'
        subscriber = subprocess.Popen(
            [sys.executable, str(HERE / 'stream_subscriber.py'), '--duration', str(seconds),
             '--out', str(out), '--realtime-priority', str(subscriber_priority)],
            cwd=REPO, env=_env(), stdout=subprocess.PIPE, text=True, start_new_session=True)
        try:
            line = subscriber.stdout.readline().strip()
            if line != 'recording':
                raise RuntimeError(f'no stream at {rate} Hz: {_stderr(server)}')
            cpu0, wall0 = _cpu_seconds(server.pid), time.monotonic()
            subscriber.stdout.readline()
            cpu1, wall1 = _cpu_seconds(server.pid), time.monotonic()
            rss = _peak_rss(server.pid)
            subscriber.wait(timeout=30.0)
            data = np.load(out)
            stamps, received = data['stamp'], data['received']
            stats = json.loads(str(data['stats']))
        finally:
            if subscriber.poll() is None:
                subscriber.kill()
            _end(server)
    period = 1e9 / rate
    ticks = np.round((stamps - stamps[0]) / period).astype(np.int64)
    span = ticks[-1] - ticks[0] + 1
    stamp_error = np.abs(np.diff(stamps) - period) / 1e6
    receive_error = np.abs(np.diff(received) - period) / 1e6
    return {'rate': rate, 'messages': len(stamps), 'missing': int(span - len(np.unique(ticks))),
            'achieved_hz': (len(stamps) - 1) / ((received[-1] - received[0]) / 1e9),
            'stamp_error_ms': _percentiles(stamp_error),
            'receive_error_ms': _percentiles(receive_error),
            'latency_ms': _percentiles((received - stamps) / 1e6),
            'cpu_percent': 100.0 * (cpu1 - cpu0) / (wall1 - wall0), 'rss_mib': rss,
            'server': stats}


def measure_latency(calls: int) -> Dict[str, object]:
    """Request -> new ~/gait latency of ~/synthesize, and the round trip."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParametersAtomically
    from trajectory_msgs.msg import JointTrajectory

    from biped_gait.gait.parameters import default_parameters, GaitParameters
    from biped_gait.gait.synthesis import synthesize

    server = _server(500)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=DOMAIN)
    node = Node('bench_gait_server_client', context=context)
    arrivals: List[float] = []
    arrived = threading.Condition()

    def on_gait(_: bytes) -> None:
        with arrived:
            arrivals.append(time.perf_counter())
            arrived.notify_all()

    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    node.create_subscription(JointTrajectory, '/gait_server/gait', on_gait, qos, raw=True)
    client = node.create_client(SetParametersAtomically, '/gait_server/synthesize')
    executor = EventsExecutor(context=context)
    executor.add_node(node)
    halt = threading.Event()

    def spin() -> None:
        while not halt.is_set() and context.ok():
            executor.spin_once(timeout_sec=0.05)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    latency, round_trip = [], []
    try:
        if not client.wait_for_service(timeout_sec=30.0):
            raise RuntimeError(f'no ~/synthesize: {_stderr(server)}')
        with arrived:
            arrived.wait_for(lambda: arrivals, timeout=10.0)
        for i in range(calls + 1):
            value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                   double_value=0.70 if i % 2 == 0 else 0.72)
            request = SetParametersAtomically.Request(
                parameters=[Parameter(name='step_length', value=value)])
            count = len(arrivals)
            done = threading.Event()
            sent = time.perf_counter()
            future = client.call_async(request)
            future.add_done_callback(lambda _: done.set())
            if not done.wait(10.0) or not future.result().result.successful:
                raise RuntimeError(f'~/synthesize failed: {future.result()}')
            answered = time.perf_counter()
            with arrived:
                if not arrived.wait_for(lambda: len(arrivals) > count, timeout=10.0):
                    raise RuntimeError('no new ~/gait')
                received = arrivals[count]
            if i > 0:               # the first call warms up the client
                latency.append(received - sent)
                round_trip.append(answered - sent)
            time.sleep(0.05)
    finally:
        halt.set()
        thread.join(timeout=2.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        _end(server)
    base = default_parameters()
    synth = []
    for i in range(20):
        params = GaitParameters.from_mapping({'step_length': 0.70 + 0.02 * (i % 2)}, base)
        start = time.perf_counter()
        synthesize(params)
        synth.append(time.perf_counter() - start)
    return {'latency_ms': _percentiles(1e3 * np.array(latency)),
            'round_trip_ms': _percentiles(1e3 * np.array(round_trip)),
            'synthesize_ms': _percentiles(1e3 * np.array(synth)), 'calls': calls}


def measure_template(points: int, rate: int, repeats: int = 30) -> float:
    """Median time [ms] to build the serialised-JointTrajectory template of a cycle."""
    from biped_gait.model.joints import JOINT_NAMES
    from biped_gait.ros.trajectory_wire import TrajectoryTemplate
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        TrajectoryTemplate(JOINT_NAMES, points, rate)
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


def _stream_rows(result: Dict[str, object], label: str) -> List[Dict[str, object]]:
    rate = result['rate']
    server = result['server']
    note = (f'{result["messages"]} msgs, subscriber in another process; server: '
            f'{server.get("late_ticks", "?")} late ticks of {server.get("ticks_published", "?")}'
            f', lateness p99 {1e3 * float(server.get("lateness_p99_s", "nan")):.3f} ms '
            f'(last 1000) max {1e3 * float(server.get("max_lateness_s", "nan")):.2f} ms, '
            f'SCHED_FIFO {server.get("realtime", "?")}')
    rows = [
        {'benchmark': f'{label}.achieved_rate', 'value': result['achieved_hz'], 'unit': 'Hz',
         'note': note},
        {'benchmark': f'{label}.missing_ticks', 'value': result['missing'], 'unit': 'ticks',
         'note': 'gaps in the header stamps t0 + k/rate'},
        {'benchmark': f'{label}.stamp_period_error.max', 'unit': 'ms',
         'value': result['stamp_error_ms']['max'],
         'note': 'header stamp inter-arrival - 1/rate (0: every tick, exact times)'},
    ]
    for key in ('p50', 'p99', 'max'):
        rows.append({'benchmark': f'{label}.receive_period_error.{key}', 'unit': 'ms',
                     'value': result['receive_error_ms'][key],
                     'note': f'|receive inter-arrival - {1e3 / rate:g} ms|'})
    rows += [
        {'benchmark': f'{label}.latency.p50', 'value': result['latency_ms']['p50'],
         'unit': 'ms', 'note': 'receive time - header stamp'},
        {'benchmark': f'{label}.server_cpu', 'value': result['cpu_percent'], 'unit': '%',
         'note': 'utime+stime over the window, 100 % = one core'},
        {'benchmark': f'{label}.server_peak_rss', 'value': result['rss_mib'], 'unit': 'MiB',
         'note': 'VmHWM'},
    ]
    return rows


def run(quick: bool = False) -> List[Dict[str, object]]:
    """Measure; rows ``{'benchmark', 'value', 'unit', 'note'}``."""
    seconds = 3.0 if quick else 10.0
    rows: List[Dict[str, object]] = []
    latency = measure_latency(20 if quick else 50)
    for key in ('p50', 'p99'):
        rows.append({'benchmark': f'gait_server.synthesize_to_gait.{key}', 'unit': 'ms',
                     'value': latency['latency_ms'][key],
                     'note': f'{latency["calls"]} calls: request sent -> new ~/gait received; '
                             f'in-process synthesize() {latency["synthesize_ms"][key]:.1f} ms'})
    rows.append({'benchmark': 'gait_server.synthesize_round_trip.p50', 'unit': 'ms',
                 'value': latency['round_trip_ms']['p50'], 'note': 'request -> response'})
    rows.append({'benchmark': 'gait_server.cycle_template_1400_points', 'unit': 'ms',
                 'value': measure_template(1400, 1000),
                 'note': 'median TrajectoryTemplate of a 1 kHz cycle (built when a gait '
                         'change brings a new cycle length; ~/gait is published from it)'})
    for rate in (500, 1000):
        rows += _stream_rows(measure_stream(rate, seconds), f'gait_server.stream_{rate}hz')
    if not quick:
        rows += _stream_rows(measure_stream(1000, seconds, subscriber_priority=60),
                             'gait_server.stream_1000hz_fifo_subscriber')
        rows += _stream_rows(measure_stream(1000, seconds, priority=0),
                             'gait_server.stream_1000hz_no_fifo')
        for horizon in (0, 50):
            result = measure_stream(1000, seconds / 2, horizon=horizon)
            rows.append({'benchmark': f'gait_server.stream_1000hz_horizon_{horizon}.server_cpu',
                         'value': result['cpu_percent'], 'unit': '%',
                         'note': f'horizon {horizon}; receive period error p99 '
                                 f'{result["receive_error_ms"]["p99"]:.3f} ms, '
                                 f'{result["missing"]} missing'})
    return rows


def _print(rows: Sequence[Dict[str, object]]) -> None:
    width = max(len(str(r['benchmark'])) for r in rows)
    for r in rows:
        value = r['value']
        text = f'{value:10.4g}' if isinstance(value, float) else f'{value!s:>10}'
        print(f'{r["benchmark"]:<{width}}  {text} {r["unit"]:<5}  {r["note"]}')


def main(argv: Optional[List[str]] = None) -> int:
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='shorter windows, fewer calls')
    args = parser.parse_args(argv)
    _print(run(quick=args.quick))
    return 0


if __name__ == '__main__':
    sys.exit(main())
