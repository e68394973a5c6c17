"""Simulator speed offline, with pinocchio's forward dynamics as the reference cost.

Times, in the same run:

* the hybrid simulator walking the paper's gait (controller, events, contact
  checks, RK4 at 2 kHz) at 1 kHz and 500 Hz control: RK4 steps per second and the
  real-time factor (simulated seconds per wall second);
* one forward-dynamics evaluation: the simulator's own (A1)/(A2) path, the generic
  :meth:`biped_gait.model.dynamics.Dynamics.forward_single`, and ``pinocchio.aba`` on the
  same URDF (``urdf/biped.urdf``: base_link fixed, the massless ankle joints locked
  with ``buildReducedModel``, i.e. the 4 hip/knee joints of a hanging torso - a
  tree of comparable size; pinocchio is the reference cost of a compiled ABA called
  from Python).

Ratios in the same run, as the targets are stated: the forward dynamics per
``pinocchio.aba`` call (target <= 2), the real-time factor at 1 kHz control (target
>= 20) and per the MuJoCo engine's on the same walk (target >= 1). The numpy
reference engine (``fast=False``) is timed too. Kernels are compiled (or loaded)
before any timing.

``python benchmarks/bench_simulator.py [--quick]`` prints the table.
"""

import argparse
import time
from typing import Callable, Dict, List

import numpy as np

from biped_gait.gait.parameters import default_parameters
from biped_gait.gait.synthesis import synthesize
from biped_gait.model.dynamics import Dynamics
from biped_gait.resources import urdf_path
from biped_gait.sim.setpoint_sources import SetpointTrack
from biped_gait.sim.sim_types import SimulatorConfig
from biped_gait.sim.simulator import HybridSimulator


def _per_call(fn: Callable[[], object], calls: int, repeat: int = 5) -> float:
    """Best-of-``repeat`` time per call [us]."""
    fn()
    best = np.inf
    for _ in range(repeat):
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - start) / calls)
    return best * 1e6


def _interleaved(fns: Dict[str, Callable[[], object]], calls: int,
                 repeat: int = 7) -> Dict[str, float]:
    """Best-of-``repeat`` time per call [us] of each function, timed in alternation.

    Alternating the functions within each repetition keeps their ratios fair when the
    machine's load changes during the run.
    """
    best = dict.fromkeys(fns, np.inf)
    for fn in fns.values():
        fn()
    for _ in range(repeat):
        for name, fn in fns.items():
            start = time.perf_counter()
            for _ in range(calls):
                fn()
            best[name] = min(best[name], (time.perf_counter() - start) / calls)
    return {name: value * 1e6 for name, value in best.items()}


def _pinocchio_aba_function():
    """(pinocchio.aba call on the URDF with fixed arguments, nv): the reference cost."""
    import pinocchio as pin
    full = pin.buildModelFromXML(urdf_path().read_text(encoding='utf-8'))
    ankles = [full.getJointId(name) for name in ('left_ankle', 'right_ankle')]
    model = pin.buildReducedModel(full, ankles, pin.neutral(full))
    data = model.createData()
    rng = np.random.default_rng(0)
    q = rng.uniform(-0.5, 0.5, model.nq)
    v = rng.uniform(-1, 1, model.nv)
    tau = rng.uniform(-10, 10, model.nv)
    return (lambda: pin.aba(model, data, q, v, tau)), model.nv


def _walk(gait, track: SetpointTrack, control_rate: float, duration: float,
          engine=HybridSimulator, **options) -> Dict[str, float]:
    """Wall time of walking ``duration`` [s] of the plan at ``control_rate`` [Hz]."""
    sim = engine(gait.robot, config=SimulatorConfig(integrator_step=5e-4), **options)
    sim.reset_from_setpoint(track(0.0))
    period = 1.0 / control_rate
    ticks = int(round(duration * control_rate))
    start = time.perf_counter()
    for _ in range(ticks):
        sim.advance(track, period)
    wall = time.perf_counter() - start
    return {'wall': wall, 'steps': sim.steps, 'sim': sim.time, 'fallen': sim.fallen}


def _pinocchio_aba() -> Dict[str, float]:
    """Per-call time [us] of pinocchio.aba on the URDF (fixed base, ankles locked)."""
    fn, nv = _pinocchio_aba_function()
    return {'us': _per_call(fn, 20000), 'nv': nv}


def run(quick: bool = False) -> List[Dict[str, object]]:
    """Benchmark rows {'benchmark', 'value', 'unit', 'note'}."""
    duration = 2.8 if quick else 14.0
    calls = 5000 if quick else 20000
    gait = synthesize(default_parameters()).gait
    track = SetpointTrack.from_gait(gait, duration + 0.1, rate=1000.0)
    _walk(gait, track, 1000.0, 0.05)            # compile or load the kernels first
    rows = []
    rtf = {}
    for rate in (1000.0, 500.0):
        result = _walk(gait, track, rate, duration)
        note = f'{result["sim"]:.1f} s of walking, RK4 2 kHz' + (
            ', FELL' if result['fallen'] else '')
        rows.append((f'simulator at {rate:g} Hz control: RK4 steps/s',
                     result['steps'] / result['wall'], 'steps/s', note))
        rtf[rate] = result['sim'] / result['wall']
        rows.append((f'simulator at {rate:g} Hz control: real-time factor',
                     rtf[rate], 'x', 'simulated s per wall s' + (
                         '; target >= 20' if rate == 1000.0 else '')))
    ref = _walk(gait, track, 1000.0, min(duration, 2.8), fast=False)
    rows.append(('numpy reference simulator at 1000 Hz control: real-time factor',
                 ref['sim'] / ref['wall'], 'x', 'fast=False (the test oracle)'))
    try:
        from biped_gait.sim.mujoco_engine import MujocoSimulator
        mj = _walk(gait, track, 1000.0, duration, MujocoSimulator)
        mj_rtf = mj['sim'] / mj['wall']
        rows.append(('mujoco engine at 1000 Hz control: real-time factor', mj_rtf, 'x',
                     'same walk, same controller, this run' + (
                         ', FELL' if mj['fallen'] else '')))
        rows.append(('simulator / mujoco real-time factor at 1000 Hz control',
                     rtf[1000.0] / mj_rtf, 'ratio', 'target >= 1'))
    except ImportError as err:
        rows.append(('mujoco engine at 1000 Hz control: real-time factor', float('nan'), 'x',
                     f'mujoco not installed ({err})'))

    sim = HybridSimulator(gait.robot)
    s = gait.sample([0.3, 0.65])
    th, w, t5 = s.theta[0], s.dtheta[0], np.linspace(-20, 20, 5)
    dyn = Dynamics(gait.robot)
    fns = {'A1': lambda: sim._accel(th, w, t5, False),
           'A2': lambda: sim._accel(s.theta[1], s.dtheta[1], t5, True),
           'generic': lambda: dyn.forward_single(th, w, t5)}
    try:
        fns['aba'], nv = _pinocchio_aba_function()
    except ImportError as err:
        missing = str(err)
    times = _interleaved(fns, calls)
    rows.append(('simulator forward dynamics, single support (A1)', times['A1'], 'us/call',
                 '5 absolute angles, the RK4 stage function'))
    rows.append(('simulator forward dynamics, double support (A2)', times['A2'], 'us/call',
                 'with the two tip multipliers'))
    rows.append(('Dynamics.forward_single (generic, broadcasting)', times['generic'], 'us/call',
                 'the numpy reference'))
    if 'aba' in times:
        rows.append(('pinocchio.aba on urdf/biped.urdf', times['aba'], 'us/call',
                     f'fixed base, ankles locked: {nv} DOF; timed alternately with the above'))
        for key, name in (('A1', 'single support (A1)'), ('A2', 'double support (A2)')):
            rows.append((f'simulator forward dynamics, {name} / pinocchio.aba',
                         times[key] / times['aba'], 'ratio', 'target <= 2'))
    else:
        rows.append(('pinocchio.aba on urdf/biped.urdf', float('nan'), 'us/call',
                     f'pinocchio not installed ({missing})'))
    return [{'benchmark': name, 'value': float(value), 'unit': unit, 'note': note}
            for name, value, unit, note in rows]


def main() -> None:
    """Print the benchmark table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='shorter runs')
    args = parser.parse_args()
    for row in run(quick=args.quick):
        print(f"{row['benchmark']:52s} {row['value']:10.3f} {row['unit']:8s} {row['note']}")


if __name__ == '__main__':
    main()
