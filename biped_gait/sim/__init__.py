"""Closed-loop simulation of a synthesised gait: engines, controller and the runtime loop.

Here live the tracking controller (``controller``) and the setpoint sources it follows
(``setpoint_sources``); the one interface of an engine and the registry that builds
one by name (``engine``), the types every engine shares (``sim_types``) and the rules
they apply alike (``engine_rules``); the paper's hybrid simulator of (A1)-(A3)
(``simulator``, on its continuous phases ``paper_dynamics`` and its event rules
``hybrid_events``) and its numba kernels (``sim_kernels``); the MuJoCo engine
(``mujoco_engine``, on the MJCF model of ``mujoco_model``); the Poincare return map
(``stability``); the simulation loop that ``biped_sim`` runs in its child process
(``sim_runtime``, with its typed messages in ``runtime_messages`` and its wall-clock
``pacer``) and the ahead-of-time compilation of the kernels (``fast``). Its modules
may import the top-level base modules, :mod:`biped_gait.model`, :mod:`biped_gait.gait`
and each other; nothing of :mod:`biped_gait.analysis`, :mod:`biped_gait.bag` or
:mod:`biped_gait.ros`. This file re-exports nothing.
"""
