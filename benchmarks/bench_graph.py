"""The live graph on simulated time: CPU per process and thread, and the achieved speed.

``gait_server`` and ``biped_sim`` (recording on, its embedded recorder and its child
simulation process) run as in the demo: ``use_sim_time`` true, biped_sim owns
``/clock``, lockstep. The window is measured between two touchdowns reported on
``/biped_sim/events`` (their ``time`` values give the simulated time exactly; the
first touchdown ends the warm-up: kernels compiled, recorder subscribed):

* at ``real_time_factor`` 1: the CPU of every process and thread (utime + stime from
  ``/proc/<pid>/task/<tid>/stat``, thread names from ``comm``) per second of
  simulated time, 100 % = one core for the whole window when the graph keeps real
  time (target at 1 kHz: the whole graph within one core);
* at ``real_time_factor`` 0 (as fast as the host allows): the achieved real-time
  factor (simulated over wall time of the window) and the CPU per simulated second.

Both control rates, 500 Hz and 1 kHz, in one run. Every ratio is of the same run.
Each graph runs on its own ROS_DOMAIN_ID (180 + pid % 20, LOCALHOST discovery); the
benchmark process only subscribes to the events (a few messages per step).

Run ``python benchmarks/bench_graph.py [--quick]``; :func:`run` returns the rows.
"""

import argparse
import collections
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Dict, List, Optional, Sequence, Tuple

REPO = Path(__file__).resolve().parent.parent
DOMAIN = 180 + os.getpid() % 20
_CLK_TCK = os.sysconf('SC_CLK_TCK')
#: Bound [s] of wall time for any wait (a slow host only takes longer).
WAIT = 300.0


def _env() -> Dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(DOMAIN), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1',
               PYTHONPATH=os.pathsep.join(filter(None, [str(REPO), env.get('PYTHONPATH')])))
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    return env


def _start(args: Sequence[str], log: Path) -> subprocess.Popen:
    out = open(log, 'wb')
    process = subprocess.Popen([sys.executable, *args], cwd=REPO, env=_env(), stdout=out,
                               stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                               start_new_session=True)
    process.log_path = log
    process.log_file = out
    return process


def _log(process: subprocess.Popen) -> str:
    if not process.log_file.closed:
        process.log_file.flush()
    return process.log_path.read_text(errors='replace')


def _stop(process: subprocess.Popen, sig: int = signal.SIGINT) -> None:
    if process.poll() is None:
        try:
            os.killpg(process.pid, sig)
        except ProcessLookupError:
            pass
    try:
        process.wait(timeout=30.0)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait(timeout=10.0)
    process.log_file.close()


def _stat_fields(path: str) -> Tuple[str, List[str]]:
    text = Path(path).read_text()
    head, tail = text.rsplit(')', 1)
    return head.split('(', 1)[1], tail.split()


def _cpu(fields: List[str]) -> float:
    return (int(fields[11]) + int(fields[12])) / _CLK_TCK        # utime + stime [s]


def _children(pid: int) -> List[int]:
    out = []
    for entry in os.listdir('/proc'):
        if entry.isdigit():
            try:
                _, fields = _stat_fields(f'/proc/{entry}/stat')
            except (OSError, IndexError):
                continue
            if int(fields[1]) == pid:
                out.append(int(entry))
    return out


def _process_name(pid: int, default: str) -> str:
    try:
        cmdline = Path(f'/proc/{pid}/cmdline').read_bytes().replace(b'\0', b' ').decode()
    except OSError:
        return default
    if 'resource_tracker' in cmdline:
        return 'biped_sim/resource_tracker'
    if 'multiprocessing' in cmdline:
        return 'biped_sim/child'
    return default


class CpuSample:
    """utime + stime [s] of processes (totals) and of each of their threads, at one instant."""

    def __init__(self, processes: Dict[str, int]) -> None:
        self.wall = time.monotonic()
        self.process: Dict[str, float] = {}
        self.threads: Dict[Tuple[str, int], Tuple[str, float]] = {}
        for name, pid in processes.items():
            try:
                self.process[name] = _cpu(_stat_fields(f'/proc/{pid}/stat')[1])
                tids = os.listdir(f'/proc/{pid}/task')
            except OSError:
                continue
            for tid in tids:
                try:
                    comm, fields = _stat_fields(f'/proc/{pid}/task/{tid}/stat')
                except OSError:
                    continue
                # The main thread keeps the process's name: call it main.
                self.threads[(name, int(tid))] = ('main' if int(tid) == pid else comm,
                                                  _cpu(fields))


def cpu_between(a: CpuSample, b: CpuSample) -> Tuple[Dict[str, float], Dict[str, float]]:
    """CPU seconds per process and per (process, thread name) between two samples."""
    processes = {name: b.process[name] - a.process.get(name, 0.0) for name in b.process}
    threads: Dict[str, float] = collections.defaultdict(float)
    for key, (comm, cpu) in b.threads.items():
        threads[f'{key[0]}:{comm}'] += cpu - a.threads.get(key, (comm, 0.0))[1]
    return processes, dict(threads)


class EventWatch:
    """Touchdowns of ``/biped_sim/events`` with the wall time they arrived."""

    def __init__(self) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.experimental import EventsExecutor
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=DOMAIN)
        self.node = Node('bench_graph_events', context=self.context)
        self.cond = threading.Condition()
        self.touchdowns: List[Tuple[float, float]] = []       # (simulated s, monotonic s)
        self.samples: List[Optional[CpuSample]] = []
        self.processes: Dict[str, int] = {}
        self.node.create_subscription(DiagnosticArray, '/biped_sim/events', self._on_events,
                                      QoSProfile(depth=100,
                                                 reliability=ReliabilityPolicy.RELIABLE))
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._halt = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._halt.is_set() and self.context.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def _on_events(self, msg) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if values.get('kind') == 'touchdown':
                # Sampled here, at once: the window's ends are the touchdowns' arrivals.
                sample = CpuSample(self.processes) if self.processes else None
                with self.cond:
                    self.touchdowns.append((float(values['time']), time.monotonic()))
                    self.samples.append(sample)
                    self.cond.notify_all()
            elif values.get('kind') in ('fall', 'slip', 'stream_lost', 'overrun'):
                with self.cond:
                    self.touchdowns.append((float('nan'), time.monotonic()))
                    self.samples.append(None)
                    self.cond.notify_all()

    def wait(self, count: int, alive) -> None:
        """Wait until ``count`` touchdowns arrived (RuntimeError on a failure)."""
        end = time.monotonic() + WAIT
        with self.cond:
            while len(self.touchdowns) < count:
                if time.monotonic() > end:
                    raise RuntimeError(f'only {len(self.touchdowns)} of {count} touchdowns')
                problem = alive()
                if problem:
                    raise RuntimeError(problem)
                self.cond.wait(0.2)
            if any(t != t for t, _ in self.touchdowns):
                raise RuntimeError('the walk failed (fall, slip, stream lost or overrun)')

    def close(self) -> None:
        """Stop spinning, shut the context down."""
        self._halt.set()
        self._thread.join(timeout=2.0)
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


def measure_graph(rate: int, factor: float, steps: int, record: bool = True,
                  sim_params: Sequence[str] = (), server_params: Sequence[str] = ()
                  ) -> Dict[str, object]:
    """Walk; CPU per process and thread and the real-time factor over ``steps`` steps."""
    with tempfile.TemporaryDirectory(prefix='bench_graph_') as tmp:
        tmp = Path(tmp)
        watch = EventWatch()
        server = sim = None
        try:
            server = _start(['-m', 'biped_gait.ros.gait_server', '--ros-args', '--params-file',
                             'config/gait.yaml', '-p', 'use_sim_time:=true',
                             '-p', f'control_rate:={rate}',
                             *[a for p in server_params for a in ('-p', p)]],
                            tmp / 'gait_server.log')
            sim = _start(['-m', 'biped_gait.ros.biped_sim', '--ros-args',
                          '-p', 'use_sim_time:=true', '-p', f'control_rate:={rate}',
                          '-p', f'real_time_factor:={factor}', '-p', 'start_delay:=0.5',
                          '-p', f'record:={"true" if record else "false"}',
                          '-p', f'bag_dir:={tmp / "bag"}',
                          *[a for p in sim_params for a in ('-p', p)]], tmp / 'biped_sim.log')

            def alive() -> Optional[str]:
                for name, process in (('gait_server', server), ('biped_sim', sim)):
                    if process.poll() is not None:
                        return f'{name} ended ({process.returncode}): {_log(process)[-2000:]}'
                return None
            processes = {'gait_server': server.pid, 'biped_sim': sim.pid}
            end = time.monotonic() + WAIT
            while ('biped_sim/child' not in processes and time.monotonic() < end
                   and not alive()):
                for child in _children(sim.pid):
                    processes[_process_name(child, f'biped_sim/{child}')] = child
                time.sleep(0.05)
            with watch.cond:
                watch.processes = processes
            watch.wait(1, alive)
            with watch.cond:
                first = len(watch.touchdowns)       # the first sampled touchdown
            watch.wait(first + steps, alive)
            with watch.cond:
                t0, t1 = watch.touchdowns[first - 1][0], watch.touchdowns[-1][0]
                a, b = watch.samples[first - 1], watch.samples[-1]
            _stop(sim)
            _stop(server)
            sim_log, server_log = _log(sim), _log(server)
        finally:
            watch.close()
            for process in (sim, server):
                if process is not None and process.poll() is None:
                    _stop(process, signal.SIGKILL)
    if a is None or b is None:
        raise RuntimeError('no CPU sample at the touchdowns')
    simulated, wall = t1 - t0, b.wall - a.wall
    processes, threads = cpu_between(a, b)
    match = re.search(r'(\d+) waits for the stream', sim_log)
    dropped = sum(int(d) for d in re.findall(r'dropped (\d+)', sim_log))
    return {'rate': rate, 'factor': factor, 'simulated_s': simulated, 'wall_s': wall,
            'achieved': simulated / wall, 'processes': processes, 'threads': threads,
            'stream_waits': int(match.group(1)) if match else None, 'dropped': dropped,
            'ticks': int(round(simulated * rate)), 'server_log': server_log[-2000:]}


def _share(cpu: float, simulated: float) -> float:
    return 100.0 * cpu / simulated


def _rows(result: Dict[str, object], top: int) -> List[Dict[str, object]]:
    rate, sim = result['rate'], result['simulated_s']
    label = f'graph {rate:g} Hz'
    processes, threads = result['processes'], result['threads']
    total = sum(processes.values())
    paced = result['factor'] > 0
    where = 'real_time_factor 1' if paced else 'real_time_factor 0'
    note = (f'{sim:.2f} s simulated in {result["wall_s"]:.2f} s wall ({where}, achieved '
            f'{result["achieved"]:.2f}x), recording; {result["stream_waits"]} lockstep waits, '
            f'{result["dropped"]} dropped')
    if not paced:
        return [
            {'benchmark': f'{label}, real_time_factor 0: achieved real-time factor',
             'value': result['achieved'], 'unit': 'x', 'note': note},
            {'benchmark': f'{label}, real_time_factor 0: CPU per simulated second',
             'value': _share(total, sim), 'unit': '%',
             'note': '100 % = one core for one simulated second; ' + ', '.join(
                 f'{n} {_share(c, sim):.0f} %' for n, c in sorted(processes.items()))}]
    target = ' target <= 100 % (one core)' if rate >= 1000 else ''
    rows = [{'benchmark': f'{label}, real time: whole graph CPU', 'value': _share(total, sim),
             'unit': '%', 'note': f'per simulated second, 100 % = one core; {note};'
             + target}]
    for name, cpu in sorted(processes.items(), key=lambda kv: -kv[1]):
        rows.append({'benchmark': f'{label}, real time:   {name}', 'value': _share(cpu, sim),
                     'unit': '%', 'note': 'process (all threads)'})
    ranked = sorted(threads.items(), key=lambda kv: -kv[1])
    for name, cpu in ranked[:top]:
        rows.append({'benchmark': f'{label}, real time:     thread {name}',
                     'value': _share(cpu, sim), 'unit': '%', 'note': 'same-named threads summed'})
    rest = sum(cpu for _, cpu in ranked[top:])
    rows.append({'benchmark': f'{label}, real time:     other threads', 'value': _share(rest, sim),
                 'unit': '%', 'note': f'{len(ranked) - top} more'})
    return rows


def run(quick: bool = False) -> List[Dict[str, object]]:
    """Measure at 500 Hz and 1 kHz, real time and unpaced; rows for run_all."""
    steps = 2 if quick else 4
    rows: List[Dict[str, object]] = []
    for rate in (500, 1000):
        rows += _rows(measure_graph(rate, 1.0, steps), top=6 if quick else 10)
    for rate in (500, 1000):
        rows += _rows(measure_graph(rate, 0.0, steps), top=0)
    return rows


def main(argv: Optional[List[str]] = None) -> int:
    """Print the table; ``--rate``/``--factor`` measure one configuration."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='2 steps per window, not 4')
    parser.add_argument('--rate', type=int, default=None, help='only this control rate [Hz]')
    parser.add_argument('--factor', type=float, default=None, help='only this real_time_factor')
    parser.add_argument('--steps', type=int, default=None, help='steps in the window')
    parser.add_argument('--sim-param', action='append', default=[], help='NAME:=VALUE')
    parser.add_argument('--server-param', action='append', default=[], help='NAME:=VALUE')
    parser.add_argument('--no-record', action='store_true')
    args = parser.parse_args(argv)
    if args.rate is None and args.factor is None and not args.sim_param:
        rows = run(quick=args.quick)
    else:
        rows = []
        for rate in [args.rate] if args.rate else [500, 1000]:
            for factor in [args.factor] if args.factor is not None else [1.0, 0.0]:
                rows += _rows(measure_graph(rate, factor, args.steps or 4, not args.no_record,
                                            args.sim_param, args.server_param), top=14)
    width = max(len(str(r['benchmark'])) for r in rows)
    for r in rows:
        print(f"{r['benchmark']:<{width}}  {r['value']:8.4g} {r['unit']:<3} {r['note']}")
    return 0


if __name__ == '__main__':
    sys.exit(main())
