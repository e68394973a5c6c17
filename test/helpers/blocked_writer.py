"""A BagWriter that blocks: a stuck disk, for tests that need exact drop counts."""

import threading
from typing import Any

from biped_gait.bag import BagWriter


class BlockedWriter(BagWriter):
    """A BagWriter whose write() waits until ``release`` is set (a stuck disk)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        """Create the writer; ``release`` starts cleared."""
        super().__init__(*args, **kwargs)
        self.release = threading.Event()

    def write(self, *args: Any, **kwargs: Any) -> None:
        """Wait for ``release`` (bounded), then write."""
        assert self.release.wait(timeout=60)
        super().write(*args, **kwargs)
