"""When a bag starts its next file: rosbag2's ``max_bagfile_size`` / ``max_bagfile_duration``.

Before a message is written, the current file is finished and
``<name>_<N+1>.mcap`` is started if the file holds at least one message and
either its closed chunks on disk are ``max_bag_size`` bytes or more, or the
message's log time is more than ``max_bag_duration`` after the file's first
message (0 disables either limit). A file therefore ends up larger than
``max_bag_size`` by at most the chunk that crossed the limit (about the chunk
size, less if compressed) and its summary. The defaults split, because an mcap
Writer keeps an index entry per chunk until its file is finished: a single file
of a long recording grows the writer's memory without bound, a file per
:data:`DEFAULT_MAX_BAG_SIZE` keeps it flat.
"""

import math

from biped_gait.bag.files import BagFile

#: Default ``max_bag_size`` [bytes]: a new file every 64 MiB on disk. It bounds the chunk
#: indexes an mcap Writer keeps for its summary (memory that grows with the chunks of one
#: file): at 1 kHz the simulator's recording (about 0.5 MB/s) starts a file every 2 min.
DEFAULT_MAX_BAG_SIZE = 64 * 1024 * 1024
#: Default ``max_bag_duration`` [s]: a new file every 10 min of log time. It bounds the chunk
#: count of slow recordings, which the crash-safety flush closes once per ``flush_period_s``
#: without ever reaching ``max_bag_size``.
DEFAULT_MAX_BAG_DURATION = 600.0


class SplitLimits:
    """The split limits of a bag, checked before each message.

    Args:
        max_bag_duration: split after this span of log time [s] per file; 0 = never
            by duration.
        max_bag_size: split once a file has this many bytes on disk; 0 = never by size.

    Attributes:
        max_bag_duration: as given [s] (float).
        max_bag_size: as given [bytes] (int).

    Raises:
        ValueError: a limit that is negative, not finite or of the wrong type (the
            message names the option and its limit).
    """

    __slots__ = ('max_bag_duration', 'max_bag_size', '_max_duration_ns')

    def __init__(self, max_bag_duration: float, max_bag_size: int) -> None:
        if (isinstance(max_bag_duration, bool)
                or not isinstance(max_bag_duration, (int, float))
                or not math.isfinite(max_bag_duration) or max_bag_duration < 0):
            raise ValueError(f'max_bag_duration={max_bag_duration!r} must be a finite number '
                             '>= 0 s (0 = no split by duration)')
        if (isinstance(max_bag_size, bool) or not isinstance(max_bag_size, int)
                or max_bag_size < 0):
            raise ValueError(f'max_bag_size={max_bag_size!r} must be an integer >= 0 bytes '
                             '(0 = no split by size)')
        self.max_bag_duration = float(max_bag_duration)
        self.max_bag_size = int(max_bag_size)
        self._max_duration_ns = round(self.max_bag_duration * 1e9)

    def due(self, current: BagFile, log_time_ns: int) -> bool:
        """Whether ``current`` (which has messages) ends before a message at ``log_time_ns``.

        Args:
            current: the file being written.
            log_time_ns: the next message's log time [ns since the epoch].
        """
        if self.max_bag_size and current.stream.written >= self.max_bag_size:
            return True
        return bool(self._max_duration_ns
                    and log_time_ns - current.first_ns > self._max_duration_ns)
