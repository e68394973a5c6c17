"""How the package's recording nodes spin: the executor, and the loop until shutdown.

:func:`make_executor` picks rclpy's ``EventsExecutor`` (far cheaper per message)
when there is one; :func:`spin_until_shutdown` spins until SIGINT/SIGTERM shut the
context down; :func:`run_until_shutdown` is the life of a node's process after its
construction (spin, finish, destroy, exit code), shared by ``recorder`` and
``biped_sim``.
"""

from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

from biped_gait.exceptions import BagError


def make_executor() -> Any:
    """An rclpy ``EventsExecutor`` (far cheaper per message), else a single-threaded one."""
    try:
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    except (ImportError, AttributeError, RuntimeError):
        return SingleThreadedExecutor()


def spin_until_shutdown(executor: Any) -> None:
    """Spin until the context shuts down (SIGINT/SIGTERM raise as usual).

    Not ``executor.spin()``: rclpy 7.1's EventsExecutor.spin() does not return when a
    signal shuts the context down (it busy-loops); spin_once raises as it should.
    """
    while rclpy.ok():
        executor.spin_once(timeout_sec=0.1)


def run_until_shutdown(node: Any) -> int:
    """Spin ``node`` until SIGINT/SIGTERM, then finish it, destroy it and shut down.

    Args:
        node: an ``rclpy.node.Node`` with a ``finish()`` that finishes its bag (it
            logs and raises :class:`~biped_gait.exceptions.BagError` if it cannot).

    Returns:
        The process's exit code: 0, or 1 when the bag could not be finished.
    """
    executor = make_executor()
    executor.add_node(node)
    code = 0
    try:
        spin_until_shutdown(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        try:
            node.finish()
        except BagError:
            code = 1                                 # already logged
        node.destroy_node()
        rclpy.try_shutdown()
    return code
