"""biped_gait: gait synthesis, dynamics and simulation of a planar five-link biped.

The core is plain numpy, in subpackages by concern: :mod:`biped_gait.model` (the robot
and its equations), :mod:`biped_gait.gait` (the synthesis), :mod:`biped_gait.sim` (the
simulation), :mod:`biped_gait.analysis` (figures, sweeps, the command line) and
:mod:`biped_gait.bag` (the bag writer), over the top-level base modules (exceptions,
resource paths, read-only arrays, thread names); ROS 2 adapters live in
:mod:`biped_gait.ros`. Start with :func:`biped_gait.gait.synthesis.synthesize`.
"""

__version__ = '0.1.0'
