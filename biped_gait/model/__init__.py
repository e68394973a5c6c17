"""The robot and its equations: what the paper's Table I, eq (24) and Appendix define.

Here live the robot model and its dimensions (``robot``), joint naming and mirroring
(``joints``), forward and inverse kinematics (``kinematics``), the dynamics (A1)-(A3) and
their numba kernels (``dynamics``, ``dynamics_kernels``), inverse dynamics, the ZMP and
ground forces (``inverse_dynamics``, ``zmp``), work and cost of transport
(``energetics``), the URDF generator (``urdf``), smoothstep (``polynomial``) and the
numba switch (``jit``). Its modules may import only the top-level base modules
(``biped_gait.exceptions``, ``resources``, ``arrays``, ``thread_names``) and each other;
nothing of :mod:`biped_gait.gait`, :mod:`biped_gait.sim`, :mod:`biped_gait.analysis`,
:mod:`biped_gait.bag` or :mod:`biped_gait.ros`. This file re-exports nothing.
"""
