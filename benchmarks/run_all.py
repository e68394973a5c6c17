"""Run every benchmark of benchmarks/ in one go and print one table (``make bench``).

Each ``bench_*.py`` module exposes ``run(quick=False) -> list of rows`` with keys
benchmark, value, unit, note. The table is printed and written to
benchmarks/results.md together with the machine it ran on.
"""

import argparse
import datetime
import importlib
import os
from pathlib import Path
import platform
import sys
import time
from typing import Dict, List

HERE = Path(__file__).resolve().parent
SUITES = ('bench_synthesis', 'bench_gait_server', 'bench_simulator', 'bench_engines',
          'bench_recorder', 'bench_graph', 'bench_sweep', 'bench_demo', 'bench_wire')


def machine() -> Dict[str, str]:
    """A short description of the machine and software."""
    cpu = platform.processor() or ''
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                cpu = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    import numpy
    return {'cpu': cpu, 'cores': str(os.cpu_count()), 'python': platform.python_version(),
            'numpy': numpy.__version__, 'os': platform.platform()}


def table(rows: List[Dict[str, object]]) -> str:
    """Markdown table of benchmark rows."""
    lines = ['| suite | benchmark | value | unit | note |', '|---|---|---:|---|---|']
    for r in rows:
        value = r['value']
        text = f'{value:.4g}' if isinstance(value, float) else str(value)
        note = str(r['note']).replace('|', '\\|')
        lines.append(f"| {r['suite']} | {r['benchmark']} | {text} | {r['unit']} | {note} |")
    return '\n'.join(lines)


def targets(rows: List[Dict[str, object]]) -> str:
    """Markdown table of the rows that state a target (their note says 'target')."""
    lines = ['| suite | figure | value | unit | target |', '|---|---|---:|---|---|']
    for r in rows:
        note = str(r['note'])
        if 'target' not in note or not isinstance(r['value'], float):
            continue
        goal = note[note.index('target'):].replace('|', '\\|')
        lines.append(f"| {r['suite']} | {r['benchmark']} | {r['value']:.4g} | {r['unit']} "
                     f'| {goal} |')
    return '\n'.join(lines)


def main(argv=None) -> int:
    """Run the suites; exit 1 if one failed (the others still run)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='fewer repetitions')
    parser.add_argument('--only', nargs='*', default=None, help='suite names to run')
    parser.add_argument('--no-write', action='store_true', help='do not write results.md')
    args = parser.parse_args(argv)
    sys.path.insert(0, str(HERE))
    rows, failed = [], []
    for name in args.only or SUITES:
        start = time.perf_counter()
        print(f'[bench] {name} ...', flush=True)
        try:
            module = importlib.import_module(name)
            for row in module.run(quick=args.quick):
                rows.append({'suite': name.removeprefix('bench_'), **row})
        except Exception as err:   # one failing suite must not hide the others' numbers
            failed.append(name)
            rows.append({'suite': name.removeprefix('bench_'), 'benchmark': 'FAILED',
                         'value': '-', 'unit': '', 'note': f'{type(err).__name__}: {err}'})
        print(f'[bench] {name} done in {time.perf_counter() - start:.1f} s', flush=True)
    info = machine()
    text = (table(rows) + '\n\nTargets (each figure with its reference measured in the same '
            'run):\n\n' + targets(rows))
    print(text)
    if not args.no_write:
        stamp = datetime.datetime.now().strftime('%Y-%m-%d %H:%M')
        header = ['# Benchmark results', '',
                  f'Run {stamp} with `make bench`' + (' (--quick)' if args.quick else '') + '.',
                  '', '| machine | |', '|---|---|']
        header += [f'| {k} | {v} |' for k, v in info.items()]
        (HERE / 'results.md').write_text('\n'.join(header) + '\n\n' + text + '\n')
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
