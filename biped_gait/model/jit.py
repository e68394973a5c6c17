"""Switch between the compiled fast paths (numba) and the numpy reference.

The paper engine, its controller and the synthesis have two implementations of
their inner loops: the numpy reference (the readable one, and the tests' oracle)
and compiled kernels (:mod:`biped_gait.sim.sim_kernels`,
:mod:`biped_gait.gait.synthesis_kernels`, both built on
:mod:`biped_gait.model.dynamics_kernels`) that need numba. The kernels are used when
numba imports, unless the environment variable ``BIPED_GAIT_JIT`` is ``0``
(``false``, ``no``, ``off``). The first use compiles them (tens of seconds) and
caches the machine code in ``__pycache__`` (numba's ``cache=True``), so later
processes load it in well under a second; ``python -m biped_gait.sim.fast`` compiles
them ahead of time (:mod:`biped_gait.sim.fast`).

The kernel modules are loaded by name on first use (:func:`importlib.import_module`):
numba is an optional heavy dependency, and they import nothing of biped_gait but
:mod:`biped_gait.model.dynamics_kernels`, so loading them cannot close an import cycle.
"""

import importlib
import os
from types import ModuleType
from typing import Dict, Optional

import numpy as np

from biped_gait.arrays import readonly
from biped_gait.model.robot import RobotModel

_OFF = ('0', 'false', 'no', 'off')
_LOADED: Dict[str, Optional[ModuleType]] = {}


def enabled() -> bool:
    """Whether the environment allows the compiled paths (``BIPED_GAIT_JIT``)."""
    return os.environ.get('BIPED_GAIT_JIT', '1').strip().lower() not in _OFF


def _load(name: str) -> Optional[ModuleType]:
    if name not in _LOADED:
        module = None
        if enabled():
            try:
                module = importlib.import_module(name)
            except ImportError:          # numba missing (or broken): the numpy reference runs
                module = None
        _LOADED[name] = module
    return _LOADED[name]


def kernels(fast: Optional[bool] = None) -> Optional[ModuleType]:
    """The simulator kernels module, or None for the numpy reference.

    Args:
        fast: None: the kernels if available; True: the kernels (error if
            unavailable); False: None.

    Raises:
        RuntimeError: ``fast`` is True but numba is not installed or disabled.
    """
    return _resolve('biped_gait.sim.sim_kernels', fast)


def synthesis_kernels(fast: Optional[bool] = None) -> Optional[ModuleType]:
    """The synthesis kernels module, or None (as :func:`kernels`)."""
    return _resolve('biped_gait.gait.synthesis_kernels', fast)


def _resolve(name: str, fast: Optional[bool]) -> Optional[ModuleType]:
    if fast is False:
        return None
    module = _load(name)
    if fast and module is None:
        raise RuntimeError(f'fast=True needs numba (pip install numba) and BIPED_GAIT_JIT '
                           f'not set to 0 (it is {os.environ.get("BIPED_GAIT_JIT")!r})')
    return module


def model_vector(robot: RobotModel) -> np.ndarray:
    """The packed robot constants of the kernels (layout in :mod:`dynamics_kernels`)."""
    k = robot.com_coefficients()
    m = k.T @ np.diag(robot.mass) @ k
    m = 0.5 * (m + m.T)
    w = robot.mass @ k
    out = np.concatenate([m.ravel(), robot.inertia, robot.gravity * w, w,
                          robot.tip_coefficients(), [robot.total_mass * robot.gravity],
                          robot.length[:2]])
    return readonly(out, copy=False)
