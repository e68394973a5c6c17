"""The main job: walk the simulated biped, record the bag, draw the figures.

``make demo`` (or ``python -m biped_gait.ros.demo``) starts ``gait_server`` and
``biped_sim`` as separate processes over DDS (an own ROS_DOMAIN_ID, discovery on
localhost), on simulated time: ``biped_sim`` owns ``/clock`` and runs at
``--real-time-factor`` (0 = as fast as the host allows), the gait server loads the
gait of the params file and walks it from the first clock tick (``autostart``), so
the walk is a function of the gait alone and a slower host only takes longer. After
``--steps`` touchdowns and the double support that follows, it stops both nodes with
SIGINT and writes ``runs/<timestamp>/``; the analysis covers the walk up to the end of
that double support (simulated time), whatever was recorded after it:

* ``bag/`` — the rosbag2/MCAP recording (open it in Foxglove),
* ``figures/`` — the paper's figures 3-6 and the simulated-vs-planned figures,
* ``summary.json`` — the numbers of the table printed at the end,
* ``logs/`` — the nodes' output.

Exit status 0 when the walk succeeded; 1 with a message on stderr when something
failed (a fall, a dropped message, a node that died, a rejected gait, a timeout on
the simulated clock, or simulated time standing still for ``--stall-timeout``
seconds of wall time).
"""

import argparse
import datetime
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Dict, List, Mapping, Optional

from biped_gait.analysis.figures import write_figures
from biped_gait.analysis.walk_analysis import crop, read_walk, summarize, write_walk_figures
from biped_gait.exceptions import BipedGaitError
from biped_gait.gait.parameters import default_parameters, GaitParameters, read_parameter_file
from biped_gait.gait.synthesis import synthesize
from biped_gait.resources import config_path
from biped_gait.sim.engine import ENGINES
from biped_gait.sim.stability import analyse

NODES = {'gait_server': 'biped_gait.ros.gait_server', 'biped_sim': 'biped_gait.ros.biped_sim'}


class Supervisor:
    """The node processes of one run, with their logs."""

    def __init__(self, run_dir: Path, env: Dict[str, str]) -> None:
        """Prepare ``run_dir/logs``."""
        self.logs = run_dir / 'logs'
        self.logs.mkdir(parents=True, exist_ok=True)
        self.env = env
        self.procs: Dict[str, subprocess.Popen] = {}

    def start(self, name: str, ros_args: List[str]) -> None:
        """Start ``python -m <module> --ros-args ...`` with its output in logs/<name>.log."""
        log = open(self.logs / f'{name}.log', 'wb')
        self.procs[name] = subprocess.Popen(
            [sys.executable, '-m', NODES[name], '--ros-args', *ros_args],
            stdout=log, stderr=subprocess.STDOUT, env=self.env, stdin=subprocess.DEVNULL)

    def died(self) -> Optional[str]:
        """A message if a node has exited, else None."""
        for name, proc in self.procs.items():
            if proc.poll() is not None:
                return (f'{name} died (exit code {proc.returncode}); see '
                        f'{self.logs / (name + ".log")}')
        return None

    def memory_mb(self, name: str, field: str = 'VmHWM') -> Optional[float]:
        """Peak (VmHWM) or current (VmRSS) resident memory of a running node [MB]."""
        proc = self.procs.get(name)
        try:
            for line in Path(f'/proc/{proc.pid}/status').read_text().splitlines():
                if line.startswith(field + ':'):
                    return int(line.split()[1]) / 1024.0
        except (AttributeError, OSError, ValueError):
            pass
        return None

    def stop(self, name: str, timeout: float = 20.0) -> Optional[int]:
        """SIGINT, then wait; SIGKILL after ``timeout``. Return the exit code."""
        proc = self.procs.get(name)
        if proc is None:
            return None
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        return proc.returncode

    def kill_all(self) -> None:
        """End every process still running."""
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()


def _environment(domain_id: Optional[int]) -> Dict[str, str]:
    env = dict(os.environ)
    if domain_id is None:
        domain_id = int(env.get('ROS_DOMAIN_ID', 0)) or 20 + os.getpid() % 70
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    env['PYTHONUNBUFFERED'] = '1'
    return env


def print_table(summary: Dict[str, object]) -> None:
    """The summary as a readable table on stdout."""
    def fmt(v):
        if isinstance(v, float):
            return f'{v:.4g}'
        return 'n/a' if v is None else str(v)

    def pair(a, b, spec):
        return ' / '.join('n/a' if v is None else format(v, spec) for v in (a, b))
    sim_torques = [v for v in summary['peak_torques_sim'].values() if v is not None]
    rows = [
        ('steps walked', summary['steps']), ('falls', summary['falls']),
        ('stability margin (plan) [m]', summary['plan']['stability_margin']),
        ('DS ZMP margin (simulated) [m]', summary['ds_zmp_margin_min_m']),
        ('mean speed plan / sim [m/s]',
         pair(summary['plan']['mean_speed'], summary['mean_speed_sim'], '.4f')),
        ('impact velocity jump (max) [rad/s]', summary['impact_velocity_jump_max']),
        ('peak joint torque (plan) [N m]', summary['plan']['peak_joint_torque']),
        ('peak joint torque (sim) [N m]', max(sim_torques, default=None)),
        ('tracking RMS (max over joints) [rad]', summary['tracking_rms_max_rad']),
        ('max friction ratio (sim) / mu',
         pair(summary['max_friction_ratio'], summary['friction_coefficient'], '.4g')),
        ('touchdown timing error mean / max [ms]',
         pair(summary['touchdown_timing_error_mean_ms'],
              summary['touchdown_timing_error_max_ms'], '.3f')),
        ('orbit spectral radius (Poincare map)',
         summary.get('orbital_stability', {}).get('spectral_radius', '?')),
        ('mechanical cost of transport (plan)', summary['plan']['cost_of_transport']),
        ('messages recorded', summary['messages_recorded']),
        ('messages dropped', summary['recorder'].get('dropped', '?')),
        ('simulated time [s]', summary.get('simulated_time_s')),
        ('real-time factor', summary.get('real_time_factor')),
        ('wall time [s]', summary['wall_time_s']),
    ]
    width = max(len(r[0]) for r in rows)
    print('\n'.join(f'  {name:{width}s}  {fmt(value)}' for name, value in rows))


def run(args: argparse.Namespace) -> int:
    """Run the main job; return the exit status."""
    wall = time.monotonic()
    params_file = Path(args.params_file) if args.params_file else config_path('gait.yaml')
    values = read_parameter_file(params_file)
    try:
        params = GaitParameters.from_mapping(values, default_parameters())
        planned = synthesize(params)
    except BipedGaitError as err:
        print(f'[demo] the parameters of {params_file} give no gait: {err}', file=sys.stderr)
        return 1
    stamp = datetime.datetime.now().strftime('%Y%m%d-%H%M%S')
    run_dir = Path(args.out) / stamp
    suffix = 1
    while run_dir.exists():
        run_dir = Path(args.out) / f'{stamp}_{suffix}'
        suffix += 1
    run_dir.mkdir(parents=True)
    bag_dir = run_dir / 'bag'
    env = _environment(args.domain_id)
    print(f'[demo] run directory {run_dir} (ROS_DOMAIN_ID={env["ROS_DOMAIN_ID"]}, '
          f'discovery {env["ROS_AUTOMATIC_DISCOVERY_RANGE"]})', flush=True)
    os.environ.update({k: env[k] for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE',
                                           'RMW_IMPLEMENTATION')})
    procs = Supervisor(run_dir, env)
    rate = str(args.rate)
    procs.start('gait_server', ['--params-file', str(params_file), '-p', 'autostart:=true',
                                '-p', 'use_sim_time:=true',
                                '-p', f'control_rate:={rate}'])
    procs.start('biped_sim', ['-p', f'bag_dir:={bag_dir}', '-p', f'control_rate:={rate}',
                              '-p', f'friction_coefficient:={params.friction_coefficient}',
                              '-p', f'engine:={args.engine}', '-p', 'use_sim_time:=true',
                              '-p', f'real_time_factor:={args.real_time_factor}',
                              *[arg for extra in args.sim_param for arg in ('-p', extra)]])
    failures: List[str] = []
    clock: Dict[str, float] = {}
    # rclpy binds the RMW implementation when it is imported: only now, with the
    # environment above set (not a cycle: walk_driver imports rclpy).
    import rclpy
    from rclpy.parameter import Parameter
    from biped_gait.ros.walk_driver import WalkDriver
    rclpy.init(args=[])
    driver = WalkDriver(parameter_overrides=[
        Parameter('use_sim_time', value=True),
        Parameter('stall_timeout', value=float(args.stall_timeout))])
    step = planned.gait.step_duration
    timeout = args.timeout if args.timeout is not None else 2.0 * args.steps * step + 10.0
    try:
        def progress(event: Dict[str, str]) -> None:
            kind = event.get('kind')
            if kind == 'touchdown':
                jumps = [abs(float(v)) for k, v in event.items()
                         if k.startswith('velocity_jump.')]
                t = float(event.get('time', 0))
                print(f'[demo] step {driver.outcome.steps:3d}/{args.steps}  t={t:7.3f} s'
                      f'  impact jump {max(jumps, default=0.0):.2e} rad/s', flush=True)
            elif kind not in ('liftoff',):
                print(f'[demo] {kind}: {event.get("message", "")}', flush=True)
        driver.on_event = progress
        print(f'[demo] walking {args.steps} steps at {rate} Hz on simulated time '
              f'(real-time factor {args.real_time_factor:g}) ...', flush=True)
        walk_wall = time.monotonic()
        outcome = driver.walk(args.steps, None, timeout, procs.died, start=False, stop=False,
                              startup_timeout=args.stall_timeout)
        if outcome.failure:
            failures.append(outcome.failure)
        else:
            # Until the last double support is recorded. The driver may have joined after
            # the first touchdowns (the simulator does not wait for it): its N-th is at
            # or after the walk's N-th, so this waits at least long enough.
            touchdowns = [e for e in outcome.events if e.get('kind') == 'touchdown']
            end = int(touchdowns[args.steps - 1]['stamp_ns']) * 1e-9 + \
                planned.gait.parameters.double_support_duration
            driver.wait_clock(end + 0.05 - driver.now())
        simulated = driver.now()
        clock['simulated_time_s'] = round(simulated, 6)
        clock['real_time_factor'] = round(simulated / (time.monotonic() - walk_wall), 3)
    except (RuntimeError, TimeoutError) as err:
        failures.append(str(err))
    finally:
        driver.destroy_node()
        rclpy.try_shutdown()
        peak_rss = {name: procs.memory_mb(name) for name in NODES}
        codes = {name: procs.stop(name) for name in ('biped_sim', 'gait_server')}
        procs.kill_all()
    for name, code in codes.items():
        if code not in (0, None, -signal.SIGINT):
            failures.append(f'{name} exited with code {code}; see {procs.logs / name}.log')
    summary = _analyse(run_dir, bag_dir, planned, params, args, failures,
                       walked=not failures)
    summary.update(clock)
    summary['wall_time_s'] = round(time.monotonic() - wall, 2)
    summary['peak_rss_mb'] = peak_rss
    summary['failures'] = failures
    (run_dir / 'summary.json').write_text(json.dumps(summary, indent=2) + '\n')
    if 'steps' in summary:
        print_table(summary)
    print(f'[demo] wrote {run_dir}/ (bag/, figures/, summary.json)')
    if failures:
        print('[demo] FAILED:\n  ' + '\n  '.join(failures), file=sys.stderr)
        return 1
    return 0


#: Report values the demo's own synthesis and the server's ``~/report`` in the bag must share.
CROSS_CHECKED = ('T_m', 'V_h1', 'V_h2', 'stability_margin', 'mean_speed', 'peak_joint_torque')


def plan_mismatches(plan: Mapping[str, object], served: Mapping[str, object],
                    tolerance: float = 1e-9) -> List[str]:
    """Where the gait the server streamed is not the demo's plan.

    The demo synthesises the plan itself (the paper's figures and the return map need
    the whole gait, which no topic carries); this checks that the server's ``~/report``
    recorded in the bag describes the same gait, so a figure never shows another one.

    Args:
        plan: the demo's report (``SynthesisReport.as_dict()``).
        served: the decoded ``~/report`` of the bag (empty: not recorded).
        tolerance: largest accepted relative difference of a value.

    Returns:
        One failure text per differing or missing value; empty if they agree.
    """
    if not served:
        return ['the bag holds no ~/report of the gait server']
    failures = []
    for key in CROSS_CHECKED:
        mine, theirs = plan.get(key), served.get(key)
        if not isinstance(theirs, (int, float)) or not isinstance(mine, (int, float)) \
                or abs(theirs - mine) > tolerance * max(1.0, abs(mine)):
            failures.append(f'the served gait is not the plan: {key} {theirs!r} in the bag, '
                            f'{mine!r} planned')
    return failures


def _analyse(run_dir: Path, bag_dir: Path, planned, params, args, failures: List[str],
             walked: bool) -> Dict[str, object]:
    """Figures and summary of the run.

    A walk that ``walked`` is analysed up to the end of its ``args.steps``-th double
    support, found in the bag's own (complete) events.
    """
    write_figures(planned.gait, run_dir / 'figures')
    plan = planned.report.as_dict()
    try:
        record = read_walk(bag_dir)
    except (OSError, ValueError) as err:
        failures.append(f'cannot read the bag {bag_dir}: {err}')
        return {'plan': plan}
    end = None
    stamps = sorted(int(e['stamp_ns']) for e in record.events
                    if e.get('kind') == 'touchdown' and 'stamp_ns' in e)
    if walked and len(stamps) >= args.steps:
        end = stamps[args.steps - 1] * 1e-9 + planned.gait.parameters.double_support_duration
        record = crop(record, end)
    failures.extend(plan_mismatches(plan, record.report))
    summary = summarize(record, planned.gait.robot, params.friction_coefficient)
    summary['analysed_until_s'] = None if end is None else round(end, 9)
    summary['plan'] = {k: plan[k] for k in ('stability_margin', 'mean_speed', 'T_m', 'V_h1',
                                            'V_h2', 'peak_joint_torque', 'max_friction_ratio',
                                            'cost_of_transport')}
    write_walk_figures(record, planned.gait.robot, params.friction_coefficient,
                       run_dir / 'figures')
    try:
        orbit = analyse(planned.gait)
        summary['orbital_stability'] = {'stable': bool(orbit.stable),
                                        'spectral_radius': orbit.spectral_radius}
    except RuntimeError as err:
        summary['orbital_stability'] = {'stable': False, 'error': str(err)}
    if summary['steps'] < args.steps:
        failures.append(f"walked {summary['steps']} of {args.steps} steps")
    if summary['falls']:
        failures.append('the biped fell')
    dropped = int(summary['recorder'].get('dropped', 0) or 0)
    if dropped:
        failures.append(f'{dropped} messages dropped by the recorder')
    if not summary['recorder']:
        failures.append('the bag has no recorder statistics (was it finished?)')
    return summary


def build_parser() -> argparse.ArgumentParser:
    """Arguments of the main job."""
    parser = argparse.ArgumentParser(prog='biped-gait-demo',
                                     description=__doc__.splitlines()[0])
    parser.add_argument('--steps', type=int, default=20, help='steps to walk (default 20)')
    parser.add_argument('--params-file', default=None,
                        help='ROS 2 params file with the gait (default config/gait.yaml)')
    parser.add_argument('--rate', type=int, default=500, help='control rate [Hz] (default 500)')
    parser.add_argument('--out', default='runs', help='parent of the run directory')
    parser.add_argument('--timeout', type=float, default=None,
                        help='walk timeout [s] of simulated time (default: twice the '
                             'duration of the steps, plus 10 s)')
    parser.add_argument('--stall-timeout', type=float, default=120.0,
                        help='fail when simulated time stands still this long [s] of wall '
                             'time (default 120)')
    parser.add_argument('--sim-param', action='append', default=[], metavar='NAME:=VALUE',
                        help='an extra biped_sim parameter (repeatable), e.g. '
                             'kp:=1000.0')
    parser.add_argument('--real-time-factor', type=float, default=1.0,
                        help='simulated time per wall time (default 1; 0 = as fast as the '
                             'host allows)')
    parser.add_argument('--domain-id', type=int, default=None, help='ROS_DOMAIN_ID to use')
    parser.add_argument('--engine', choices=tuple(ENGINES), default='paper',
                        help='dynamics engine of biped_sim (default: the paper model)')
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point of ``make demo``."""
    return run(build_parser().parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
