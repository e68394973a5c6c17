"""Compile the fast paths now: ``python -m biped_gait.sim.fast``.

Runs one synthesis and a short simulated walk with the compiled kernels, which
compiles them (or loads them from numba's cache in ``__pycache__``). For a CI step
or a service start: the first use otherwise pays the compilation (tens of seconds
on a cold cache) wherever it happens. The switch between the kernels and the
numpy reference is :mod:`biped_gait.model.jit`.
"""

import time

from biped_gait.gait.parameters import default_parameters
from biped_gait.gait.synthesis import synthesize
from biped_gait.model.jit import kernels, synthesis_kernels
from biped_gait.sim.setpoint_sources import SetpointTrack
from biped_gait.sim.simulator import HybridSimulator


def warm_up() -> float:
    """Compile (or load from the cache) every kernel now; returns the time taken [s].

    Without numba (or with ``BIPED_GAIT_JIT=0``) there is nothing to compile and it
    returns at once.
    """
    start = time.perf_counter()
    if kernels() is None or synthesis_kernels() is None:
        return time.perf_counter() - start
    gait = synthesize(default_parameters()).gait
    track = SetpointTrack.from_gait(gait, 0.75, rate=500.0)
    sim = HybridSimulator(gait.robot)
    sim.reset_from_setpoint(track(0.0))
    for _ in range(350):
        sim.advance(track, 2e-3)
    return time.perf_counter() - start


if __name__ == '__main__':
    print(f'biped_gait kernels ready in {warm_up():.1f} s '
          f'(compiled paths {"on" if kernels() is not None else "off"})')
