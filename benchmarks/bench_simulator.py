"""Simulator speed offline, with pinocchio's forward dynamics as the reference cost.

Times, in the same run:

* the hybrid simulator walking the paper's gait (controller, events, contact
  checks, RK4 at 2 kHz) at 1 kHz and 500 Hz control: RK4 steps per second and the
  real-time factor (simulated seconds per wall second);
* one forward-dynamics evaluation: the simulator's own (A1)/(A2) path, the generic
  :meth:`biped_gait.dynamics.Dynamics.forward_single`, and ``pinocchio.aba`` on the
  same URDF (``urdf/biped.urdf``: base_link fixed, the massless ankle joints locked
  with ``buildReducedModel``, i.e. the 4 hip/knee joints of a hanging torso - a
  tree of comparable size; pinocchio is the reference cost of a compiled ABA called
  from Python).

``python benchmarks/bench_simulator.py [--quick]`` prints the table.
"""

import argparse
import time
from typing import Callable, Dict, List

import numpy as np

from biped_gait.controller import SetpointTrack
from biped_gait.dynamics import Dynamics
from biped_gait.parameters import default_parameters
from biped_gait.resources import urdf_path
from biped_gait.simulator import HybridSimulator, SimulatorConfig
from biped_gait.synthesis import synthesize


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


def _walk(gait, track: SetpointTrack, control_rate: float,
          duration: float) -> Dict[str, float]:
    """Wall time of walking ``duration`` [s] of the plan at ``control_rate`` [Hz]."""
    sim = HybridSimulator(gait.robot, config=SimulatorConfig(integrator_step=5e-4))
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
    import pinocchio as pin
    full = pin.buildModelFromXML(urdf_path().read_text(encoding='utf-8'))
    ankles = [full.getJointId(name) for name in ('left_ankle', 'right_ankle')]
    model = pin.buildReducedModel(full, ankles, pin.neutral(full))
    data = model.createData()
    rng = np.random.default_rng(0)
    q = rng.uniform(-0.5, 0.5, model.nq)
    v = rng.uniform(-1, 1, model.nv)
    tau = rng.uniform(-10, 10, model.nv)
    return {'us': _per_call(lambda: pin.aba(model, data, q, v, tau), 20000), 'nv': model.nv}


def run(quick: bool = False) -> List[Dict[str, object]]:
    """Benchmark rows {'benchmark', 'value', 'unit', 'note'}."""
    duration = 2.8 if quick else 14.0
    calls = 5000 if quick else 20000
    gait = synthesize(default_parameters()).gait
    track = SetpointTrack.from_gait(gait, duration + 0.1, rate=1000.0)
    rows = []
    for rate in (1000.0, 500.0):
        result = _walk(gait, track, rate, duration)
        note = f'{result["sim"]:.1f} s of walking, RK4 2 kHz' + (
            ', FELL' if result['fallen'] else '')
        rows.append((f'simulator at {rate:g} Hz control: RK4 steps/s',
                     result['steps'] / result['wall'], 'steps/s', note))
        rows.append((f'simulator at {rate:g} Hz control: real-time factor',
                     result['sim'] / result['wall'], 'x', 'simulated s per wall s'))

    sim = HybridSimulator(gait.robot)
    s = gait.sample([0.3, 0.65])
    th, w, t5 = s.theta[0], s.dtheta[0], np.linspace(-20, 20, 5)
    rows.append(('simulator forward dynamics, single support (A1)',
                 _per_call(lambda: sim._accel(th, w, t5, False), calls), 'us/call',
                 '5 absolute angles, the RK4 stage function'))
    rows.append(('simulator forward dynamics, double support (A2)',
                 _per_call(lambda: sim._accel(s.theta[1], s.dtheta[1], t5, True), calls),
                 'us/call', 'with the two tip multipliers'))
    dyn = Dynamics(gait.robot)
    rows.append(('Dynamics.forward_single (generic, broadcasting)',
                 _per_call(lambda: dyn.forward_single(th, w, t5), calls), 'us/call', ''))
    try:
        aba = _pinocchio_aba()
        rows.append(('pinocchio.aba on urdf/biped.urdf', aba['us'], 'us/call',
                     f'fixed base, ankles locked: {aba["nv"]} DOF'))
    except ImportError as err:
        rows.append(('pinocchio.aba on urdf/biped.urdf', float('nan'), 'us/call',
                     f'pinocchio not installed ({err})'))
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
