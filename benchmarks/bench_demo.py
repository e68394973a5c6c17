"""The main job end to end: wall time of ``make demo`` (20 steps) and the nodes' peak RSS."""

import json
from pathlib import Path
import subprocess
import sys
import tempfile
import time
from typing import Dict, List


def run(quick: bool = False) -> List[Dict[str, object]]:
    """Run the demo once (8 steps when quick) and report its numbers."""
    steps = 8 if quick else 20
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        proc = subprocess.run([sys.executable, '-m', 'biped_gait.ros.demo', '--steps',
                               str(steps), '--out', out], capture_output=True, text=True,
                              timeout=300)
        wall = time.perf_counter() - start
        summaries = list(Path(out).glob('*/summary.json'))
        if proc.returncode != 0 or not summaries:
            raise RuntimeError(f'demo failed ({proc.returncode}): {proc.stderr[-500:]}')
        s = json.loads(summaries[0].read_text())
    rows = [
        (f'demo wall time, {steps} steps', wall, 's', 'target <= 60 s for 20 steps'),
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
        print(f"{row['benchmark']:40s} {row['value']:10.4g} {row['unit']:5s} {row['note']}")
