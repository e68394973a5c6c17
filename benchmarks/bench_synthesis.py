"""Synthesis speed: the paper's gait, V_h1/V_h2 optimisation included.

Times ``synthesize`` (swing, V_h search, hip, IK and inverse dynamics of a step
validated at 1 kHz) and sampling a full 1 kHz cycle with torques, ZMP and GRF,
and breaks the time down by stage. The same run times ``pinocchio.aba`` (see
bench_simulator) and states the median synthesis in aba calls (target <= 1,500).
"""

import time
from typing import Callable, Dict, List

import numpy as np

from biped_gait.gait.gait import evaluate_step
from biped_gait.gait.hip_velocity import optimise_hip_velocities
from biped_gait.gait.parameters import default_parameters
from biped_gait.gait.swing import solve_swing
from biped_gait.gait.synthesis import synthesize
from biped_gait.model.robot import load_robot


def _times(fn: Callable[[], object], repeat: int) -> np.ndarray:
    fn()
    out = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        out.append(time.perf_counter() - start)
    return np.array(out) * 1e3


def run(quick: bool = False) -> List[Dict[str, object]]:
    """Benchmark rows {'benchmark', 'value', 'unit', 'note'}."""
    repeat = 30 if quick else 200
    params, robot = default_parameters(), load_robot()
    result = synthesize(params, robot)
    gait = result.gait
    swing = solve_swing(params.step_length, params.single_support_duration,
                        params.swing_clearance, params.swing_clearance_x)
    full = _times(lambda: synthesize(params, robot), repeat)
    cycle = _times(lambda: gait.sample_cycle(1000.0), repeat)
    both = _times(lambda: synthesize(params, robot).gait.sample_cycle(1000.0), repeat)
    search = _times(lambda: optimise_hip_velocities(params, robot, swing), repeat)
    step = _times(lambda: evaluate_step(gait, np.linspace(0, gait.step_duration, 701)), repeat)
    aba, ratio = float('nan'), float('nan')
    try:
        from bench_simulator import _pinocchio_aba_function
        aba_fn = _pinocchio_aba_function()[0]
        aba_us, syn_ms = [], []
        for _ in range(max(repeat // 2, 10)):    # alternate: fair when the load changes
            begin = time.perf_counter()
            for _ in range(2000):
                aba_fn()
            aba_us.append((time.perf_counter() - begin) / 2000 * 1e6)
            begin = time.perf_counter()
            synthesize(params, robot)
            syn_ms.append((time.perf_counter() - begin) * 1e3)
        aba = float(np.min(aba_us))
        ratio = float(np.median(syn_ms)) * 1e3 / aba
    except ImportError:
        pass
    rows = [
        ('synthesis (validated at 1 kHz), median', np.median(full), 'target <= 2 ms'),
        ('synthesis, p95', np.percentile(full, 95), ''),
        ('synthesis + 1 kHz cycle sampled, median', np.median(both),
         '1400 samples: joints, torques, ZMP, GRF'),
        ('synthesis + 1 kHz cycle sampled, p95', np.percentile(both, 95), ''),
        ('  of which V_h1/V_h2 search, median', np.median(search), 'zoomed grid, ZMP table'),
        ('  of which one step IK + ID at 1 kHz, median', np.median(step), '701 samples'),
        ('  sampling a 1 kHz cycle alone, median', np.median(cycle), ''),
    ]
    out = [{'benchmark': name, 'value': float(v), 'unit': 'ms', 'note': note}
           for name, v, note in rows]
    out.append({'benchmark': 'pinocchio.aba on urdf/biped.urdf', 'value': float(aba),
                'unit': 'us/call', 'note': 'this run, best of blocks of 2000 calls'})
    out.append({'benchmark': 'synthesis median in pinocchio.aba calls', 'value': ratio,
                'unit': 'calls', 'note': 'synthesis timed alternately with aba; target <= 1500'})
    return out


if __name__ == '__main__':
    for row in run():
        print(f"{row['benchmark']:48s} {row['value']:9.3f} {row['unit']:4s} {row['note']}")
