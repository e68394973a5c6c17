"""Child processes of the node tests: their logged output, and ending their groups."""

import os
import signal
import subprocess
from typing import Iterable


def output(process: subprocess.Popen) -> str:
    """Everything the process printed so far (its ``log`` file)."""
    process.log.flush()
    process.log.seek(0)
    return process.log.read()


def kill_groups(processes: Iterable[subprocess.Popen], timeout: float = 10.0) -> None:
    """SIGKILL every process still running (its whole group); close its log."""
    for process in processes:
        if process.poll() is None:
            try:
                os.killpg(process.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            process.wait(timeout=timeout)
        process.log.close()
