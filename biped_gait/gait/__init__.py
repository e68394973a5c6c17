"""The synthesis of a gait (paper Section 2) and the tick schedule that streams it.

Here live the gait parameters and their limits (``parameters``), the swing-tip and hip
trajectories (``swing``, ``hip``), the V_h1/V_h2 search (``hip_velocity``), the
assembly of a cycle (``gait``), validation and the report (``synthesis``, with its numba
kernels in ``synthesis_kernels``; the report as text key/values and back in
``report_payload``), the 'auto' open parameters (``open_parameters``),
the setpoints of control ticks and the gait prepared at a rate (``setpoints``), the
per-tick setpoint schedule (``stream``) and the one blend between setpoint sources
(``blend``). Its modules may import the top-level base modules,
:mod:`biped_gait.model` and each other; nothing of :mod:`biped_gait.sim`,
:mod:`biped_gait.analysis`, :mod:`biped_gait.bag` or :mod:`biped_gait.ros`. This file
re-exports nothing.
"""
