"""Soak run (``make soak``, not part of the tests): walk at 1 kHz with recording.

Runs gait_server and biped_sim (recording) for ``--minutes`` (default 10) at
``--rate`` (default 1000 Hz), then reports: messages dropped by the recorder
(target 0), missed setpoint ticks in the recorded stream (gaps in the
``/joint_trajectory`` stamps; target 0), falls, and the resident-memory growth
of each process between the end of the warm-up and the end (target < 5 MB).
The bag is split with the writer's default limits (a new file every 64 MiB or
10 min, :data:`biped_gait.bag.DEFAULT_MAX_BAG_SIZE`); it is read file by file.

A short smoke run: ``python benchmarks/soak.py --minutes 0.5 --warmup 5``.
"""

import argparse
import os
from pathlib import Path
import sys
import tempfile
import time
from typing import Dict

import numpy as np


def soak(minutes: float, rate: int, warmup: float = 30.0, quiet: bool = False) -> Dict:
    """Walk ``minutes`` at ``rate`` with recording; return drops, missed ticks, RSS growth."""
    from biped_gait.bag import bag_files
    from biped_gait.ros.demo import _environment, Supervisor
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp)
        env = _environment(None)
        procs = Supervisor(run_dir, env)
        # On simulated time (the project's default), paced at real time.
        procs.start('gait_server', ['-p', f'control_rate:={rate}', '-p', 'use_sim_time:=true'])
        procs.start('biped_sim', ['-p', f'control_rate:={rate}', '-p', 'use_sim_time:=true',
                                  '-p', f'bag_dir:={run_dir / "bag"}'])
        if not quiet:
            print(f'[soak] {minutes:g} min at {rate} Hz, ROS_DOMAIN_ID={env["ROS_DOMAIN_ID"]}',
                  flush=True)
        time.sleep(warmup)
        base = {n: procs.memory_mb(n, 'VmRSS') for n in procs.procs}
        end = time.monotonic() + 60 * minutes
        died = None
        trace = []
        while time.monotonic() < end and not died:
            died = procs.died()
            time.sleep(min(5.0, max(end - time.monotonic(), 0.0)))
            trace.append({n: procs.memory_mb(n, 'VmRSS') for n in procs.procs})
            if not quiet and len(trace) % 6 == 0:
                print('[soak] RSS ' + ', '.join(f'{n} {v:.1f} MB' for n, v in trace[-1].items()
                                                if v is not None), flush=True)
        final = {n: procs.memory_mb(n, 'VmRSS') for n in procs.procs}
        codes = {n: procs.stop(n, 60) for n in ('biped_sim', 'gait_server')}
        procs.kill_all()
        stamps, falls, meta = [], 0, {}
        files = bag_files(run_dir / 'bag')
        for path in files:  # in recording order; recorder_stats is in the last one
            with open(path, 'rb') as f:
                reader = make_reader(f, decoder_factories=[DecoderFactory()])
                for _, ch, _, msg in reader.iter_decoded_messages(
                        topics=['/joint_trajectory', '/biped_sim/events']):
                    if ch.topic == '/joint_trajectory':
                        stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
                    else:
                        falls += sum(1 for s in msg.status if s.name.endswith('fall'))
                meta.update({m.name: m.metadata for m in reader.iter_metadata()})
        bag_bytes = sum(p.stat().st_size for p in files)
    period = round(1e9 / rate)
    gaps = np.diff(np.array(stamps, dtype=np.int64)) if len(stamps) > 1 else np.array([])
    return {
        'setpoints': len(stamps), 'falls': falls, 'died': died, 'exit_codes': codes,
        'bag_files': len(files), 'bag_bytes': bag_bytes,
        'missed_ticks': int(np.sum(np.maximum(np.round(gaps / period) - 1, 0))),
        'dropped': int(meta.get('recorder_stats', {}).get('dropped', -1)),
        'received': int(meta.get('recorder_stats', {}).get('received', -1)),
        'rss_start': base, 'rss_end': final, 'rss_trace': trace,
        'rss_growth': {n: (final[n] - base[n]) if final[n] and base[n] else None
                       for n in base},
    }


def main(argv=None) -> int:
    """Run the soak; exit 1 if a target is missed."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--minutes', type=float, default=10.0)
    parser.add_argument('--rate', type=int, default=1000)
    parser.add_argument('--warmup', type=float, default=30.0, help='[s] before the RSS baseline')
    args = parser.parse_args(argv)
    r = soak(args.minutes, args.rate, args.warmup)
    print(f"[soak] setpoints recorded {r['setpoints']}, missed ticks {r['missed_ticks']}, "
          f"dropped {r['dropped']}, falls {r['falls']}, exit codes {r['exit_codes']}")
    print(f"[soak] bag: {r['bag_files']} files, {r['bag_bytes'] / 1e6:.1f} MB")
    for name, g in r['rss_growth'].items():
        print(f"[soak] RSS {name}: {r['rss_start'][name]:.1f} -> {r['rss_end'][name]:.1f} MB "
              f'(growth {g:+.2f} MB)')
    ok = (r['missed_ticks'] == 0 and r['dropped'] == 0 and r['falls'] == 0 and not r['died']
          and all(g is not None and g < 5.0 for g in r['rss_growth'].values()))
    print('[soak] PASS' if ok else '[soak] FAIL')
    return 0 if ok else 1


if __name__ == '__main__':
    sys.path.insert(0, os.getcwd())
    sys.exit(main())
