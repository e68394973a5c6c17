"""OS-level thread names from Python thread names (for ``top -H`` and per-thread CPU).

CPython before 3.14 leaves every thread it starts with the process's name in
``/proc/<pid>/task/<tid>/comm``, so per-thread CPU figures (``benchmarks/bench_graph.py``)
and ``top -H`` cannot tell the threads apart. :func:`name_os_threads` writes each
live :class:`threading.Thread`'s name there (Linux keeps 15 bytes); the main thread
keeps the process name. Elsewhere than Linux it does nothing.
"""

import threading

#: Bytes of a Linux thread name (``TASK_COMM_LEN`` - 1).
COMM_LENGTH = 15


def name_os_threads() -> int:
    """Name every running Python thread (but the main one) after its ``threading`` name.

    Returns:
        The number of threads named (0 where ``/proc/self/task`` is not writable).
    """
    named = 0
    for thread in threading.enumerate():
        tid = getattr(thread, 'native_id', None)
        if thread is threading.main_thread() or tid is None:
            continue
        try:
            with open(f'/proc/self/task/{tid}/comm', 'w', encoding='utf-8') as comm:
                comm.write(thread.name.encode('utf-8')[:COMM_LENGTH].decode('utf-8', 'ignore'))
            named += 1
        except OSError:
            pass                    # not Linux, or the thread just ended
    return named
