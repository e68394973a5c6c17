"""The wire layer against the one it replaced (git 3e305df), in the same run.

Hot paths of the stream: building a 64-tick chunk of ``joint_trajectory`` (11 points:
setpoint plus a horizon of 10, all four fields) with its ``~/zmp`` and ``~/com``
blocks as the gait server's producer does; encoding one ``joint_states`` and one
``/clock`` message as biped_sim does; reading one ``/clock`` as the gait server
does; decoding one streamed message as the simulation process does; and the
template of a 1400-point cycle (the ``~/gait`` service path). The old modules are
loaded from a ``git worktree add /tmp/wire_base 3e305df`` when it exists
(``--base``), else from ``git show 3e305df:...`` into a temporary directory. Times
are the best of interleaved rounds; the ratio new/old (the median of the rounds'
ratios) is what counts (<= 1: at least as fast).
"""

import argparse
import importlib.util
from pathlib import Path
import subprocess
import sys
import tempfile
import time
from types import ModuleType, SimpleNamespace
from typing import Callable, Dict, List, Tuple

import numpy as np

REPO = Path(__file__).resolve().parent.parent
BASE_REVISION = '3e305df'
DEFAULT_BASE = Path('/tmp/wire_base')
_OLD_FILES = ('conversions', 'wire', 'clock_source')


def load_old(base: Path = DEFAULT_BASE) -> Dict[str, ModuleType]:
    """The old ``ros/conversions.py``, ``ros/wire.py``, ``ros/clock_source.py``, by name.

    They are imported under private names (``_wire_base_<name>``), so they sit beside
    the new modules; their own imports of ``biped_gait`` resolve to the current tree.
    """
    folder = base / 'biped_gait' / 'ros'
    if not folder.is_dir():
        folder = Path(tempfile.mkdtemp(prefix='wire_base_'))
        for name in _OLD_FILES:
            text = subprocess.run(
                ['git', '-C', str(REPO), 'show', f'{BASE_REVISION}:biped_gait/ros/{name}.py'],
                check=True, capture_output=True, text=True).stdout
            (folder / f'{name}.py').write_text(text)
    out = {}
    for name in _OLD_FILES:
        spec = importlib.util.spec_from_file_location(f'_wire_base_{name}',
                                                      folder / f'{name}.py')
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        out[name] = module
    return out


def best(cases: Dict[str, Callable[[], object]], number: int, rounds: int
         ) -> Tuple[Dict[str, float], float]:
    """Best mean time [us] per call of each case, and the median ratio new/old.

    The cases are timed one after the other in each of ``rounds`` rounds; the ratio
    of a round compares two runs a few milliseconds apart (a shared machine's load
    drifts more slowly than that).
    """
    times = {name: float('inf') for name in cases}
    ratios = []
    for _ in range(rounds):
        this = {}
        for name, call in cases.items():
            start = time.perf_counter()
            for _ in range(number):
                call()
            this[name] = (time.perf_counter() - start) / number * 1e6
            times[name] = min(times[name], this[name])
        ratios.append(this['new'] / this['old'])
    return times, float(np.median(ratios))


def _window(points: int, ticks: int) -> SimpleNamespace:
    rng = np.random.default_rng(1)
    return SimpleNamespace(**{name: rng.normal(size=(ticks + points - 1, 6)) for name in (
        'positions', 'velocities', 'accelerations', 'efforts')},
        zmp=rng.normal(size=ticks + points - 1), com=rng.normal(size=(ticks + points - 1, 2)))


def _producer(trajectory, point, conv, wire_module, window, stamps) -> Callable[[], object]:
    """One chunk as gait_server._produce builds it (trajectory, zmp, com; stamps, split)."""
    def produce():
        blocks = [trajectory.build_window(window, 64),
                  point.build(conv.zmp_points(window.zmp[:64])),
                  point.build(conv.ros_points(window.com[:64]))]
        stamped = [trajectory.stamped(blocks[0], stamps)] + \
            [wire_module.with_stamps(block, stamps) for block in blocks[1:]]
        return [wire_module.split(block) for block in stamped]
    return produce


def run(quick: bool = False, base: Path = DEFAULT_BASE) -> List[Dict[str, object]]:
    """Rows: old and new time of each hot path, and their ratio."""
    from sensor_msgs.msg import JointState

    from biped_gait.model.joints import JOINT_NAMES
    from biped_gait.ros import conversions, trajectory_wire, wire

    old = load_old(base)
    rounds = 7 if quick else 31
    window = _window(11, 64)
    stamps = 10 ** 18 + np.arange(64, dtype=np.int64) * 2_000_000
    old_trajectory = old['conversions'].TrajectoryTemplate(JOINT_NAMES, 11, 500)
    new_trajectory = trajectory_wire.TrajectoryTemplate(JOINT_NAMES, 11, 500)
    chunk_old = _producer(old_trajectory, old['conversions'].PointTemplate('odom'),
                          old['conversions'], old['conversions'], window, stamps)
    chunk_new = _producer(new_trajectory, wire.PointTemplate('odom'), conversions, wire,
                          window, stamps)
    state = JointState(name=list(JOINT_NAMES), position=[0.0] * 6, velocity=[0.0] * 6,
                       effort=[0.0] * 6)
    js_old, js_new = old['wire'].MessageTemplate(state, 18), wire.MessageTemplate(state, 18)
    values = np.linspace(-1.0, 1.0, 18)
    clock_old, clock_new = old['clock_source'].ClockBytes(), wire.ClockBytes()
    clock_bytes = clock_new.build(10 ** 18 + 5)
    message = new_trajectory.stamped(new_trajectory.build(
        *(np.random.default_rng(2).normal(size=(1, 11, 6)) for _ in range(4))),
        stamps[:1])[0].tobytes()
    decoder_old, decoder_new = old['wire'].TrajectoryDecoder(), trajectory_wire.TrajectoryDecoder()
    decoder_old.decode(message)
    decoder_new.decode(message)
    cases = [
        ('chunk_64_ticks', 'encode 64 ticks: joint_trajectory (11 points) + zmp + com, '
         'stamped and split', chunk_old, chunk_new, 20),
        ('joint_states', 'encode one JointState (18 values)',
         lambda: js_old.build(123, values), lambda: js_new.build(123, values), 2000),
        ('clock', 'encode one /clock', lambda: clock_old.build(123),
         lambda: clock_new.build(123), 5000),
        ('read_clock', 'read the time of one /clock (raw subscription)',
         lambda: old['clock_source'].read_clock(clock_bytes), lambda: wire.read_clock(clock_bytes),
         5000),
        ('decode_trajectory', 'decode one joint_trajectory (11 points)',
         lambda: decoder_old.decode(message), lambda: decoder_new.decode(message), 1000),
        ('cycle_template', 'template of a 1400-point cycle (~/gait; warm cache)',
         lambda: old['conversions'].TrajectoryTemplate(JOINT_NAMES, 1400, 1000),
         lambda: trajectory_wire.TrajectoryTemplate(JOINT_NAMES, 1400, 1000), 5),
    ]
    rows = []
    for name, what, call_old, call_new, number in cases:
        times, ratio = best({'old': call_old, 'new': call_new},
                            max(1, number // (4 if quick else 1)), rounds)
        rows += [{'benchmark': f'wire.{name}.old', 'value': times['old'], 'unit': 'us',
                  'note': f'{what}; git {BASE_REVISION}'},
                 {'benchmark': f'wire.{name}.new', 'value': times['new'], 'unit': 'us',
                  'note': what},
                 {'benchmark': f'wire.{name}.ratio', 'value': ratio, 'unit': 'new/old',
                  'note': f'median over {rounds} interleaved rounds; target <= 1'}]
    return rows


def main(argv=None) -> int:
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='fewer repetitions')
    parser.add_argument('--base', type=Path, default=DEFAULT_BASE,
                        help=f'a worktree of git {BASE_REVISION} (default {DEFAULT_BASE})')
    args = parser.parse_args(argv)
    rows = run(args.quick, args.base)
    print('| benchmark | value | unit | note |\n|---|---:|---|---|')
    for row in rows:
        print(f"| {row['benchmark']} | {row['value']:.4g} | {row['unit']} | {row['note']} |")
    return 0


if __name__ == '__main__':
    sys.exit(main())
