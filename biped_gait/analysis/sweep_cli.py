"""The ``biped-gait sweep`` subcommand: its parser, and the run writing sweep.csv and sweep.png.

:func:`add_sweep_parser` declares the two swept parameters (``NAME START STOP
COUNT`` each, ``np.linspace`` grids), the base-gait options shared by the
subcommands, ``--out`` and where the cells run (serial, ``--workers`` processes or
a Dask ``--scheduler``); the command runs :func:`~biped_gait.analysis.sweep.sweep`,
writes the CSV and the PNG into ``--out`` and prints the summary. Its ``--help``
quotes the measured speed, :data:`MEASURED`.
"""

import argparse
import concurrent.futures
import os
from pathlib import Path
import sys
import textwrap
from typing import Any

import numpy as np

from biped_gait.analysis.command_line import add_parameter_arguments, parameters_from_args
from biped_gait.analysis.sweep import sweep
from biped_gait.analysis.sweep_failures import FAILURE_LABELS
from biped_gait.exceptions import UnknownParameterError
from biped_gait.gait.parameters import PARAMETER_SPECS
from biped_gait.model.robot import load_robot

#: Measured time of a 41 x 41 sweep (benchmarks/bench_sweep.py; quoted by ``--help``).
MEASURED = ('41 x 41 = 1681 cells in 7.4 s serial (4.4 ms per cell), 3.8 s with '
            '--workers 2, about 5 s on a local 2-worker Dask cluster (2-core machine)')


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected a positive integer, got {text!r}') from None
    if value < 1:
        raise argparse.ArgumentTypeError(f'expected a positive integer, got {text!r}')
    return value


def add_sweep_parser(sub: Any) -> argparse.ArgumentParser:
    """Add the ``sweep`` subcommand to the ``biped-gait`` subparsers ``sub``.

    Args:
        sub: the object returned by ``ArgumentParser.add_subparsers``.

    Returns:
        The new subparser.
    """
    p = sub.add_parser(
        'sweep', help='feasibility / stability-margin map over two parameters (CSV, PNG)',
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description='Synthesise the gait at every cell of an X_COUNT x Y_COUNT grid of two '
        'parameters\n(np.linspace(START, STOP, COUNT) each; the others from the defaults, '
        '--params-file\nand --set) and write sweep.csv and sweep.png into --out.',
        epilog='\n'.join(textwrap.fill(text, 79) for text in (
            f'Measured: {MEASURED}.', 'Failure labels: ' + ', '.join(FAILURE_LABELS) + '.',
            'Parameter names: ' + ', '.join(PARAMETER_SPECS) + '.')))
    for axis in ('x', 'y'):
        up = axis.upper()
        p.add_argument(f'{axis}_name', metavar=f'{up}_NAME', help=f'parameter along {axis}')
        p.add_argument(f'{axis}_start', metavar=f'{up}_START', type=float,
                       help='first value (parameter unit)')
        p.add_argument(f'{axis}_stop', metavar=f'{up}_STOP', type=float,
                       help='last value (parameter unit)')
        p.add_argument(f'{axis}_count', metavar=f'{up}_COUNT', type=_count,
                       help='number of values')
    add_parameter_arguments(p, 'base parameter')
    p.add_argument('--out', default='sweep', help="output directory (default 'sweep')")
    where = p.add_mutually_exclusive_group()
    where.add_argument('--workers', type=_count, default=1,
                       help='processes (ProcessPoolExecutor; default 1: serial)')
    where.add_argument('--scheduler', metavar='ADDRESS',
                       help='Dask scheduler, e.g. tcp://host:8786 (needs dask, distributed)')
    p.set_defaults(func=_cmd_sweep)
    return p


def _cmd_sweep(args: argparse.Namespace) -> int:
    for name in (args.x_name, args.y_name):
        if name not in PARAMETER_SPECS:
            raise UnknownParameterError(name, list(PARAMETER_SPECS))
    base = parameters_from_args(args)
    robot = load_robot(args.robot)
    xs = np.linspace(args.x_start, args.x_stop, args.x_count)
    ys = np.linspace(args.y_start, args.y_stop, args.y_count)
    if args.scheduler:
        try:
            from distributed import Client
        except ImportError:
            print('biped-gait: error: --scheduler needs the dask extra '
                  "(pip install 'biped_gait[dask]' or dask distributed)", file=sys.stderr)
            return 1
        with Client(args.scheduler) as client:
            result = sweep(args.x_name, xs, args.y_name, ys, base, robot,
                           client.get_executor())
        where = f'Dask scheduler {args.scheduler}'
    elif args.workers > 1:
        with concurrent.futures.ProcessPoolExecutor(args.workers) as pool:
            result = sweep(args.x_name, xs, args.y_name, ys, base, robot, pool)
        where = f'{args.workers} processes'
    else:
        result = sweep(args.x_name, xs, args.y_name, ys, base, robot)
        where = 'serial'
    os.makedirs(args.out, exist_ok=True)
    paths = [result.to_csv(Path(args.out) / 'sweep.csv'),
             result.to_png(Path(args.out) / 'sweep.png')]
    print(result.summary() + f' [{where}]')
    for path in paths:
        print(f'  wrote             {path}')
    return 0
