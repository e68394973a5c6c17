"""Parameter-map speed: a 41 x 41 sweep serial, on 2 processes and on a local Dask cluster.

The grid is step_length in [0.3, 0.9] m x single_support_duration in [0.3, 1.0] s
around the default gait (V_h1, V_h2 'auto'): 1681 syntheses validated at 1 kHz,
about a third of them feasible. The process pool is created inside the timed
region (worker start-up included); the Dask cluster (2 worker processes, 1 thread
each) is started first, then timed twice: cold (first sweep, the workers import the
package) and warm. Each time is the best of two runs (the machine may be shared);
``quick`` uses a 21 x 21 grid and one run.
"""

from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
import time
from typing import Dict, List

import numpy as np

from biped_gait.analysis.sweep import sweep, SweepResult
from biped_gait.gait.parameters import default_parameters
from biped_gait.model.robot import load_robot

X_NAME, Y_NAME = 'step_length', 'single_support_duration'
X_RANGE, Y_RANGE = (0.3, 0.9), (0.3, 1.0)


def _pooled(xs: np.ndarray, ys: np.ndarray, params, robot) -> SweepResult:
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=2) as pool:
        result = sweep(X_NAME, xs, Y_NAME, ys, params, robot, pool)
    return replace(result, elapsed=time.perf_counter() - start)   # with pool shut-down


def _dask_rows(xs: np.ndarray, ys: np.ndarray, params, robot, reference: SweepResult,
               repeat: int) -> List[tuple]:
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        return [('Dask local cluster', float('nan'), 's', 'skipped: dask not installed')]
    start = time.perf_counter()
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        up = time.perf_counter() - start
        executor = client.get_executor()
        cold = sweep(X_NAME, xs, Y_NAME, ys, params, robot, executor)
        warm = min((sweep(X_NAME, xs, Y_NAME, ys, params, robot, executor)
                    for _ in range(repeat)), key=lambda r: r.elapsed)
    same = cold.same_values(reference) and warm.same_values(reference)
    return [
        ('Dask local cluster start-up', up, 's', '2 workers x 1 thread, processes'),
        ('sweep on Dask, cold', cold.elapsed, 's', 'first sweep after start-up'),
        ('sweep on Dask, warm (best)', warm.elapsed, 's',
         'same map as serial' if same else 'MAP DIFFERS FROM SERIAL'),
    ]


def run(quick: bool = False) -> List[Dict[str, object]]:
    """Benchmark rows {'benchmark', 'value', 'unit', 'note'}."""
    n = 21 if quick else 41
    xs, ys = np.linspace(*X_RANGE, n), np.linspace(*Y_RANGE, n)
    params, robot = default_parameters(), load_robot()
    grid = f'{n} x {n} = {n * n} cells'
    repeat = 1 if quick else 2
    serial = min((sweep(X_NAME, xs, Y_NAME, ys, params, robot) for _ in range(repeat)),
                 key=lambda r: r.elapsed)
    pooled = min((_pooled(xs, ys, params, robot) for _ in range(repeat)),
                 key=lambda r: r.elapsed)
    rows = [
        (f'sweep serial, {grid}', serial.elapsed, 's',
         f'{100 * serial.feasible_fraction:.0f} % feasible'),
        ('  per cell, serial', 1e3 * serial.elapsed / (n * n), 'ms', 'one synthesize each'),
        ('sweep on 2 processes', pooled.elapsed, 's',
         'ProcessPoolExecutor, start-up and shut-down included'
         + ('' if pooled.same_values(serial) else '; MAP DIFFERS FROM SERIAL')),
        ('  speed-up, 2 processes', serial.elapsed / pooled.elapsed, 'x', 'of serial'),
    ]
    rows += _dask_rows(xs, ys, params, robot, serial, repeat)
    return [{'benchmark': name, 'value': float(v), 'unit': unit, 'note': note}
            for name, v, unit, note in rows]


if __name__ == '__main__':
    for row in run():
        print(f"{row['benchmark']:40s} {row['value']:9.3f} {row['unit']:3s} {row['note']}")
