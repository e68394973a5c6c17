"""biped_sim's handle on its simulation process (``biped_gait.ros.sim_process``).

Each test spawns a real child process (``multiprocessing``, spawn) and ends it.
"""

from typing import Any, List

import pytest

from biped_gait.ros.sim_process import every_ticks, SimulationProcess
from biped_gait.sim.runtime_messages import FinalStats, RuntimeSettings

#: Bound [s] on a wait for the child (a slow host only takes longer).
WAIT = 120.0


def _until_final(process: SimulationProcess) -> List[Any]:
    """What the process sends until its FinalStats (bounded by the pipe's poll)."""
    got: List[Any] = []
    while not got or not isinstance(got[-1], FinalStats):
        got.append(process.recv())
    return got


@pytest.mark.timeout(300)
def test_stop_ends_the_loop_with_its_final_stats_and_close_ends_the_process():
    """A started process waits for the stream; stop() ends it with FinalStats, 0 ticks."""
    process = SimulationProcess(RuntimeSettings(), start_timeout=WAIT)
    try:
        assert process.pid is not None
        process.stop()
        got = _until_final(process)
    finally:
        process.close(timeout=WAIT)
    assert got[-1].stats.get('ticks', 0) == 0
    with pytest.raises((EOFError, OSError)):   # the child's end of the pipe is closed
        process.recv()


@pytest.mark.timeout(300)
def test_a_failing_start_is_an_error_with_the_childs_reason():
    """A robot file that does not exist: RuntimeError carrying the child's traceback."""
    with pytest.raises(RuntimeError, match='simulation process failed') as info:
        SimulationProcess(RuntimeSettings(robot='/nonexistent/robot.yaml'), start_timeout=WAIT)
    assert 'nonexistent' in str(info.value)


@pytest.mark.timeout(300)
def test_send_after_close_is_dropped_without_error():
    """Messages sent while the node shuts down go nowhere, and do not raise."""
    process = SimulationProcess(RuntimeSettings(), start_timeout=WAIT)
    process.stop()
    process.close(timeout=WAIT)
    process.send('late')


@pytest.mark.parametrize('rate, value, every', [(500, 100, 5), (500, 0, 1), (1000, 300, 3),
                                                (500, 1000, 1)])
def test_every_ticks_is_the_rounded_ratio_and_at_least_one(rate, value, every):
    """Ticks between publications at ``value`` Hz: round(rate / value), >= 1; 0 = each."""
    assert every_ticks(rate, value) == every
