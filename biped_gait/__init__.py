"""biped_gait: gait synthesis, dynamics and simulation of a planar five-link biped.

The core (this package's top-level modules) is plain numpy; ROS 2 adapters live in
:mod:`biped_gait.ros`. Start with :func:`biped_gait.synthesis.synthesize`.
"""

__version__ = '0.1.0'
