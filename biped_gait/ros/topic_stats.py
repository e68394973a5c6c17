"""Per-topic recording counters (received, written, dropped), exact under threads.

The recorder's subscription callbacks (executor threads), ``write_direct`` callers and
its writer thread all count into one :class:`TopicStats` per topic; one lock per topic
makes every update atomic, so the dropped count that decides a demo's pass is exact.
"""

import threading
from typing import List, Sequence, Tuple

from diagnostic_msgs.msg import KeyValue


class TopicStats:
    """Counters of one topic, exact under concurrent updates (one lock).

    The subscription callbacks (executor threads), ``write_direct`` callers and the
    writer thread all count; read the three together with :meth:`snapshot`.

    Attributes:
        received: messages taken from DDS (or passed to ``write_direct``).
        written: messages written to the bag.
        dropped: messages lost because the queue was full or a write failed.
    """

    __slots__ = ('_received', '_written', '_dropped', '_lock')

    def __init__(self) -> None:
        self._received = 0
        self._written = 0
        self._dropped = 0
        self._lock = threading.Lock()

    def add(self, received: int = 0, written: int = 0, dropped: int = 0) -> None:
        """Add to the counters (one atomic update)."""
        with self._lock:
            self._received += received
            self._written += written
            self._dropped += dropped

    def snapshot(self) -> Tuple[int, int, int]:
        """``(received, written, dropped)``, read together."""
        with self._lock:
            return self._received, self._written, self._dropped

    @property
    def received(self) -> int:
        """Messages received."""
        return self._received

    @property
    def written(self) -> int:
        """Messages written."""
        return self._written

    @property
    def dropped(self) -> int:
        """Messages dropped."""
        return self._dropped


def totals(stats: Sequence[TopicStats]) -> TopicStats:
    """One TopicStats with the sums of ``stats``."""
    total = TopicStats()
    for one in stats:
        received, written, dropped = one.snapshot()
        total.add(received, written, dropped)
    return total


def counter_values(stats: TopicStats) -> List[KeyValue]:
    """The counters as diagnostic key-values (``received``, ``written``, ``dropped``)."""
    return [KeyValue(key=key, value=str(value))
            for key, value in zip(('received', 'written', 'dropped'), stats.snapshot())]
