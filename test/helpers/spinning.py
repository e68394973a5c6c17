"""Spin a test's executor in a background thread until stopped."""

import threading
from typing import Any


class BackgroundSpin:
    """``executor.spin_once`` in a daemon thread while ``context`` is ok."""

    def __init__(self, executor: Any, context: Any) -> None:
        """Start spinning ``executor`` (bound to ``context``)."""
        self.executor = executor
        self.context = context
        self._halt = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._halt.is_set() and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:       # noqa: B902 -- shutdown
                return

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the thread (waits up to ``timeout`` [s])."""
        self._halt.set()
        self._thread.join(timeout=timeout)
