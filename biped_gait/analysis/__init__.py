"""What is computed from gaits and walks for people: figures, sweeps, bag analysis, the CLI.

Here live the paper's figures 3-6 (``figures``), the analysis of a recorded walk
(``walk_analysis``), parameter sweeps and their maps (``sweep``), the shared
command-line helpers (``command_line``) and the ``biped-gait`` command (``cli``, also
``python -m biped_gait``). Its modules may import the top-level base modules,
:mod:`biped_gait.model`, :mod:`biped_gait.gait`, :mod:`biped_gait.sim` and each other;
nothing of :mod:`biped_gait.bag` or :mod:`biped_gait.ros`. This file re-exports nothing.
"""
