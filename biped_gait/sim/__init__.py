"""Closed-loop simulation of a synthesised gait: engines, controller and the runtime loop.

Here live the tracking controller (``controller``) and the setpoint sources it follows
(``setpoint_sources``), the hybrid simulator of (A1)-(A3) and its numba kernels
(``simulator``, ``sim_kernels``), the MuJoCo engine (``mujoco_engine``), the Poincare
return map (``stability``), the simulation loop that ``biped_sim`` runs in its child
process (``sim_runtime``, with its typed messages in ``runtime_messages`` and its
wall-clock ``pacer``) and the ahead-of-time compilation of the kernels (``fast``).
Its modules may import the top-level base modules, :mod:`biped_gait.model`,
:mod:`biped_gait.gait` and each other; nothing of :mod:`biped_gait.analysis`,
:mod:`biped_gait.bag` or :mod:`biped_gait.ros`. This file re-exports nothing.
"""
