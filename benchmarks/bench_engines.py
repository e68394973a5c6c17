"""Both simulation engines side by side: the paper's hybrid model and MuJoCo.

Each engine walks the paper's gait from its planned setpoints (offline, no DDS) with
the same tracking controller at 500 Hz control and 2 kHz integration (paper: RK4
at 0.5 ms; MuJoCo: ``implicitfast`` at 0.5 ms, see :mod:`biped_gait.sim.mujoco_engine`).
Reported per engine: the real-time factor (simulated seconds per wall second, best
of ``repeat`` runs) and the wall time per control period; for MuJoCo also the bare
``mj_step`` cost (the engine's share, without the Python controller and events).

``python benchmarks/bench_engines.py [--quick]`` prints the table.
"""

import argparse
import time
from typing import Dict, List

from biped_gait.gait.parameters import default_parameters
from biped_gait.gait.synthesis import synthesize
from biped_gait.sim.setpoint_sources import SetpointTrack
from biped_gait.sim.sim_types import SimulatorConfig
from biped_gait.sim.simulator import HybridSimulator

RATE = 500.0


def _walk(cls, gait, track: SetpointTrack, duration: float, repeat: int) -> Dict[str, float]:
    """Best wall time [s] of walking ``duration`` [s] of the plan at 500 Hz control."""
    best, result = float('inf'), {}
    ticks = int(round(duration * RATE))
    for _ in range(repeat):
        sim = cls(gait.robot, config=SimulatorConfig(integrator_step=5e-4))
        sim.reset_from_setpoint(track(0.0))
        start = time.perf_counter()
        for _ in range(ticks):
            sim.advance(track, 1.0 / RATE)
        wall = time.perf_counter() - start
        if wall < best:
            best = wall
            result = {'wall': wall, 'sim': sim.time, 'fallen': sim.fallen,
                      'steps': sim.steps}
    return result


def run(quick: bool = False) -> List[Dict[str, object]]:
    """Benchmark rows {'benchmark', 'value', 'unit', 'note'}."""
    duration = 2.8 if quick else 14.0
    repeat = 1 if quick else 3
    gait = synthesize(default_parameters()).gait
    track = SetpointTrack.from_gait(gait, duration + 0.1, rate=RATE)
    _walk(HybridSimulator, gait, track, 0.05, 1)        # compile or load the kernels first
    engines = [('paper', HybridSimulator)]
    try:
        from biped_gait.sim.mujoco_engine import MujocoSimulator
        engines.append(('mujoco', MujocoSimulator))
    except ImportError as err:
        missing = str(err)
    rows = []
    for name, cls in engines:
        r = _walk(cls, gait, track, duration, repeat)
        note = (f'{r["sim"]:.1f} s of walking, 500 Hz control, 2 kHz integration'
                + (', FELL' if r['fallen'] else ''))
        rows.append((f'{name} engine: real-time factor', r['sim'] / r['wall'], 'x', note))
        rows.append((f'{name} engine: wall time per control period',
                     r['wall'] / (r['sim'] * RATE) * 1e6, 'us', 'controller + 4 steps + events'))
    if len(engines) == 1:
        rows.append(('mujoco engine: real-time factor', float('nan'), 'x',
                     f'mujoco not installed ({missing})'))
    else:
        rows.append(('paper / mujoco real-time factor', rows[0][1] / rows[2][1], 'ratio',
                     'same walk, same run; target >= 1'))
        import mujoco
        sim = engines[1][1](gait.robot)
        sim.reset_from_setpoint(track(0.3), time=0.3)
        calls = 2000 if quick else 20000
        start = time.perf_counter()
        for _ in range(calls):
            mujoco.mj_step(sim.model, sim.data)
        rows.append(('mujoco mj_step alone', (time.perf_counter() - start) / calls * 1e6,
                     'us/step', 'passive, from mid-swing (the C engine share)'))
    return [{'benchmark': name, 'value': float(value), 'unit': unit, 'note': note}
            for name, value, unit, note in rows]


def main() -> None:
    """Print the benchmark table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='shorter runs')
    args = parser.parse_args()
    for row in run(quick=args.quick):
        print(f"{row['benchmark']:48s} {row['value']:10.3f} {row['unit']:8s} {row['note']}")


if __name__ == '__main__':
    main()
