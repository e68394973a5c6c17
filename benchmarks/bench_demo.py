"""The main job end to end on simulated time, at real-time factors 1 and 0.

Wall time of ``make demo`` at factor 1 and as fast as possible (0), the achieved
factors, whether the physics agree, and the nodes' peak RSS.
"""

import json
from pathlib import Path
import subprocess
import sys
import tempfile
import time
from typing import Dict, List, Tuple


def _demo(steps: int, factor: float) -> Tuple[float, Dict[str, object]]:
    """Wall time [s] and summary of one demo run at real-time factor ``factor``."""
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        proc = subprocess.run([sys.executable, '-m', 'biped_gait.ros.demo', '--steps',
                               str(steps), '--out', out, '--real-time-factor', str(factor)],
                              capture_output=True, text=True, timeout=1800)
        wall = time.perf_counter() - start
        summaries = list(Path(out).glob('*/summary.json'))
        if proc.returncode != 0 or not summaries:
            raise RuntimeError(f'demo failed ({proc.returncode}): {proc.stderr[-500:]}')
        return wall, json.loads(summaries[0].read_text())


def run(quick: bool = False) -> List[Dict[str, object]]:
    """Run the demo at real-time factors 1 and 0 (8 steps when quick, else 20)."""
    steps = 8 if quick else 20
    wall_rt, s = _demo(steps, 1.0)
    wall_fast, fast = _demo(steps, 0.0)
    same = all(fast[k] == s[k] for k in ('steps', 'ds_zmp_margin_min_m',
                                         'touchdown_timing_error_max_ms', 'analysed_until_s'))
    rows = [
        (f'demo wall time, {steps} steps', wall_rt, 's',
         'real_time_factor 1; target <= 60 s for 20 steps'),
        (f'demo wall time, {steps} steps, real_time_factor 0', wall_fast, 's',
         f'{wall_rt / wall_fast:.2f}x faster than real_time_factor 1 in this run'),
        ('demo achieved real-time factor, requested 1', s['real_time_factor'], 'x',
         'simulated / wall time of the walk'),
        ('demo achieved real-time factor, requested 0', fast['real_time_factor'], 'x',
         'the whole graph unpaced, recording on'),
        ('demo physics equal at factors 1 and 0', float(same), 'bool', 'target 1'),
        ('messages recorded', s['messages_recorded'], 'msgs', ''),
        ('messages dropped', int(s['recorder'].get('dropped', -1)), 'msgs', 'target 0'),
        ('tracking RMS, max over joints', s['tracking_rms_max_rad'], 'rad', ''),
        ('touchdown timing error, max', s['touchdown_timing_error_max_ms'], 'ms', ''),
    ]
    rows += [(f'peak RSS {name}', mb, 'MB', '') for name, mb in s['peak_rss_mb'].items()]
    return [{'benchmark': n, 'value': float(v) if v is not None else float('nan'),
             'unit': u, 'note': note} for n, v, u, note in rows]


if __name__ == '__main__':
    for row in run('--quick' in sys.argv):
        print(f"{row['benchmark']:48s} {row['value']:10.4g} {row['unit']:5s} {row['note']}")
