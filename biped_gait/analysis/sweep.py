"""Parameter maps: feasibility and stability margin over a grid of two gait parameters.

:func:`sweep` runs :func:`~biped_gait.gait.synthesis.synthesize` at every cell of an
``x_name`` x ``y_name`` grid (all other parameters from a base gait) and records
whether the gait is feasible, its double-support ZMP stability margin [m], and where
it is not, which condition failed, as one short label of :data:`FAILURE_CATEGORIES`
(see :func:`classify_failure`). The grid is cut into chunks (blocks of consecutive
cells, one grid row each by default) handed to a standard
:class:`concurrent.futures.Executor` through ``submit``: the same call runs serially
(no executor), on a :class:`~concurrent.futures.ProcessPoolExecutor`, or on a Dask
cluster through ``distributed.Client(address).get_executor()``. The chunk function
:func:`evaluate_chunk` is a top-level function of plain, picklable data (parameter
dicts, float lists and the :class:`~biped_gait.model.robot.RobotModel`, which pickles), so a
remote worker needs this package but none of the caller's files.

Each cell is one full synthesis at the validation rate of
:data:`~biped_gait.gait.synthesis.VALIDATION_RATE` (the same numbers as ``biped-gait
synthesize``); infeasible cells usually stop early, at the first violated check.
Measured with ``benchmarks/bench_sweep.py`` on the 2-core development machine (default
gait, V_h1 and V_h2 'auto'; step_length 0.3-0.9 m x single_support_duration 0.3-1.0 s):
41 x 41 = 1681 cells in 7.4 s serial (4.4 ms per cell), 3.8 s on 2 processes
(ProcessPoolExecutor, start-up included) and about 5 s on a local Dask cluster of 2
single-thread worker processes (:data:`MEASURED`, quoted by ``biped-gait sweep --help``).
A base gait with H_h, S_s0 or S_D0 'auto' runs the open-parameter search in every cell:
expect tenths of a second per cell.
"""

import argparse
import concurrent.futures
import csv
from dataclasses import dataclass
import os
from pathlib import Path
import sys
import textwrap
import time
from typing import Any, Dict, List, Mapping, NamedTuple, Optional, Sequence, Tuple, Union

import numpy as np

from biped_gait.analysis.command_line import add_parameter_arguments, parameters_from_args
from biped_gait.arrays import readonly
from biped_gait.exceptions import InvalidParameterError, UnknownParameterError
from biped_gait.gait.parameters import GaitParameters, PARAMETER_SPECS
from biped_gait.gait.synthesis import synthesize
from biped_gait.model.robot import load_robot, RobotModel

#: Measured time of a 41 x 41 sweep (benchmarks/bench_sweep.py; quoted by ``--help``).
MEASURED = ('41 x 41 = 1681 cells in 7.4 s serial (4.4 ms per cell), 3.8 s with '
            '--workers 2, about 5 s on a local 2-worker Dask cluster (2-core machine)')


class FailureCategory(NamedTuple):
    """One label of the map's failing regions.

    Attributes:
        label: short, stable label (CSV ``failure`` column, PNG legend).
        description: what failed, in words.
        fragments: substrings of :attr:`InvalidParameterError.condition` that select
            this category (first category with a matching fragment wins).
        colour: matplotlib colour of the region in the PNG.
    """

    label: str
    description: str
    fragments: Tuple[str, ...]
    colour: str


#: Every failure label, in matching order (the one place that lists them).
FAILURE_CATEGORIES: Tuple[FailureCategory, ...] = (
    FailureCategory('T_m', '|S_m| < S_L/2 needed for 0 < T_m < T_S (eq 4)',
                    ('T_m',), '#ff7f00'),
    FailureCategory('ground', 'swing tip dips below the ground', ('below the ground',),
                    '#b15928'),
    FailureCategory('reach', 'a posture is out of the leg reach (eq 24)',
                    ('leg reach', 'hip-to-tip distance'), '#cab2d6'),
    FailureCategory('zmp_margin', 'double-support ZMP leaves the support segment',
                    ('ZMP',), '#fb9a99'),
    FailureCategory('normal_force', 'a tip in contact would pull on the ground',
                    ('normal force',), '#6a3d9a'),
    FailureCategory('friction', 'a tip would slip: |F_x/F_y| >= mu',
                    ('slip', 'F_x/F_y'), '#1f78b4'),
    FailureCategory('auto', "no 'auto' choice of H_h, S_s0, S_D0 gives a feasible gait",
                    ('automatic choice',), '#08306b'),
    FailureCategory('range', 'a value outside its limits in PARAMETER_SPECS',
                    ('must be', 'missing'), '#d9d9d9'),
    FailureCategory('other', 'any other violated condition', (), '#525252'),
)

#: Failure labels in the order of :data:`FAILURE_CATEGORIES`.
FAILURE_LABELS: Tuple[str, ...] = tuple(c.label for c in FAILURE_CATEGORIES)

#: Columns of :meth:`SweepResult.to_csv` after the two parameter columns.
CSV_COLUMNS = ('feasible', 'margin', 'failure', 'mean_speed', 'peak_joint_torque',
               'max_friction_ratio')

_NAN = float('nan')
Cell = Tuple[bool, float, str, float, float, float]


def classify_failure(error: InvalidParameterError) -> str:
    """The failure label of ``error`` (one of :data:`FAILURE_LABELS`).

    Args:
        error: raised by :class:`~biped_gait.gait.parameters.GaitParameters` or by
            :func:`~biped_gait.gait.synthesis.synthesize`.

    Returns:
        The label of the first category one of whose fragments occurs in
        ``error.condition``; 'other' if none does.
    """
    condition = str(getattr(error, 'condition', error))
    for category in FAILURE_CATEGORIES:
        if any(fragment in condition for fragment in category.fragments):
            return category.label
    return 'other'


def evaluate_cell(values: Mapping[str, float], base: GaitParameters,
                  robot: RobotModel) -> Cell:
    """Synthesise one cell.

    Args:
        values: parameter name -> value overriding ``base``.
        base: the other parameters.
        robot: the robot model.

    Returns:
        (feasible, stability margin [m], failure label ('' if feasible), mean speed
        [m/s], peak joint torque [N m], max friction ratio [-]); the numbers are nan
        where infeasible.
    """
    try:
        report = synthesize(GaitParameters.from_mapping(values, base), robot).report
    except InvalidParameterError as err:
        return False, _NAN, classify_failure(err), _NAN, _NAN, _NAN
    return (True, float(report.stability_margin), '', float(report.mean_speed),
            float(report.peak_joint_torque), float(report.max_friction_ratio))


def evaluate_chunk(task: Mapping[str, Any]) -> List[Cell]:
    """Evaluate a block of cells (the picklable unit of work sent to executors).

    Args:
        task: plain data: ``x_name``, ``y_name`` (str), ``cells`` (list of (x, y)
            float pairs), ``base`` (name -> value, as from
            :meth:`GaitParameters.as_dict`) and ``robot`` (a :class:`RobotModel`, or
            a robot name or YAML path for :func:`~biped_gait.model.robot.load_robot`).

    Returns:
        One :func:`evaluate_cell` tuple per cell, in order.
    """
    robot = task['robot']
    if not isinstance(robot, RobotModel):
        robot = load_robot(robot)
    base = GaitParameters.from_mapping(task['base'])
    x_name, y_name = task['x_name'], task['y_name']
    return [evaluate_cell({x_name: x, y_name: y}, base, robot) for x, y in task['cells']]


@dataclass(frozen=True, eq=False)
class SweepResult:
    """A feasibility / margin map over ``x_name`` x ``y_name`` (arrays read-only).

    Grids have shape (len(y_values), len(x_values)): row j is ``y_values[j]``,
    column i is ``x_values[i]``.

    Attributes:
        x_name, y_name: the swept parameters.
        x_values, y_values: grid values, in the parameters' units.
        feasible: whether synthesis succeeded (bool).
        margin: double-support ZMP stability margin [m], nan where infeasible.
        failure: failure label of :data:`FAILURE_LABELS`, '' where feasible.
        mean_speed: mean forward speed [m/s], nan where infeasible.
        peak_joint_torque: max |tau| over joints and a cycle [N m], nan where infeasible.
        max_friction_ratio: max |F_x/F_y| of the tips in contact [-], nan where infeasible.
        base: the parameters of every cell apart from the two swept ones.
        robot: the robot's name.
        elapsed: wall-clock time of the sweep [s].
    """

    x_name: str
    y_name: str
    x_values: np.ndarray
    y_values: np.ndarray
    feasible: np.ndarray
    margin: np.ndarray
    failure: np.ndarray
    mean_speed: np.ndarray
    peak_joint_torque: np.ndarray
    max_friction_ratio: np.ndarray
    base: GaitParameters
    robot: str
    elapsed: float

    _GRIDS = ('feasible', 'margin', 'failure', 'mean_speed', 'peak_joint_torque',
              'max_friction_ratio')

    def __post_init__(self) -> None:
        for name in ('x_values', 'y_values') + self._GRIDS:
            object.__setattr__(self, name, readonly(getattr(self, name)))

    @property
    def shape(self) -> Tuple[int, int]:
        """(number of y values, number of x values)."""
        return int(self.y_values.size), int(self.x_values.size)

    @property
    def feasible_fraction(self) -> float:
        """Fraction of feasible cells [-]."""
        return float(np.mean(self.feasible)) if self.feasible.size else 0.0

    def best(self) -> Optional[Tuple[float, float, float]]:
        """(margin [m], x, y) of the feasible cell with the largest margin, or None."""
        if not np.any(self.feasible):
            return None
        j, i = np.unravel_index(int(np.nanargmax(np.where(self.feasible, self.margin,
                                                          -np.inf))), self.shape)
        return float(self.margin[j, i]), float(self.x_values[i]), float(self.y_values[j])

    def failure_counts(self) -> Dict[str, int]:
        """Failure label -> number of cells, for the labels that occur (fixed order)."""
        counts = {label: int(np.sum(self.failure == label)) for label in FAILURE_LABELS}
        return {label: n for label, n in counts.items() if n}

    def same_values(self, other: 'SweepResult') -> bool:
        """Whether ``other`` holds the same grid and cell values (timing ignored)."""
        if (self.x_name, self.y_name, self.shape) != (other.x_name, other.y_name, other.shape):
            return False
        return all(np.array_equal(getattr(self, n), getattr(other, n), equal_nan=n not in (
            'feasible', 'failure')) for n in ('x_values', 'y_values') + self._GRIDS)

    def summary(self) -> str:
        """A few lines: grid, feasible fraction, best margin and where, failures, time."""
        ny, nx = self.shape
        lines = [f'biped_gait: sweep {self.x_name} x {self.y_name} '
                 f'({nx} x {ny} = {nx * ny} cells, robot {self.robot})',
                 f'  feasible          {int(np.sum(self.feasible))} / {nx * ny} '
                 f'({100 * self.feasible_fraction:.1f} %)']
        best = self.best()
        if best is None:
            lines.append('  best margin       none (no feasible cell)')
        else:
            margin, x, y = best
            sx, sy = PARAMETER_SPECS[self.x_name], PARAMETER_SPECS[self.y_name]
            lines.append(f'  best margin       {margin:.4f} m at {self.x_name} = {x:.6g} '
                         f'{sx.unit}, {self.y_name} = {y:.6g} {sy.unit}')
        counts = self.failure_counts()
        if counts:
            lines.append('  failures          ' + ', '.join(
                f'{label} {n}' for label, n in counts.items()))
        per_cell = 1e3 * self.elapsed / max(nx * ny, 1)
        lines.append(f'  time              {self.elapsed:.2f} s ({per_cell:.2f} ms per cell)')
        return '\n'.join(lines)

    def to_csv(self, path: Union[str, Path]) -> Path:
        """Write one row per cell (y-major), floats as exact ``repr``.

        Columns: ``x_name``, ``y_name``, then :data:`CSV_COLUMNS` (``feasible`` as 1/0,
        ``failure`` empty where feasible, nan where a number is undefined).

        Returns:
            The path written.
        """
        path = Path(path)
        with open(path, 'w', newline='', encoding='utf-8') as stream:
            writer = csv.writer(stream)
            writer.writerow((self.x_name, self.y_name) + CSV_COLUMNS)
            for j, y in enumerate(self.y_values):
                for i, x in enumerate(self.x_values):
                    writer.writerow((
                        repr(float(x)), repr(float(y)), int(bool(self.feasible[j, i])),
                        repr(float(self.margin[j, i])), str(self.failure[j, i]),
                        repr(float(self.mean_speed[j, i])),
                        repr(float(self.peak_joint_torque[j, i])),
                        repr(float(self.max_friction_ratio[j, i]))))
        return path

    def to_png(self, path: Union[str, Path], dpi: int = 120) -> Path:
        """Draw the map (matplotlib Agg, no display needed).

        The margin [m] is a colour map over the feasible cells; failing cells are
        coloured by category (legend with cell counts); the base gait's point is a
        star and the best margin a circle.

        Returns:
            The path written.
        """
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.colors import BoundaryNorm, ListedColormap
        from matplotlib.figure import Figure
        from matplotlib.lines import Line2D
        from matplotlib.patches import Patch

        path = Path(path)
        fig = Figure(figsize=(8.0, 6.4), layout='constrained')
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
        xe, ye = _edges(self.x_values), _edges(self.y_values)
        margin = np.ma.masked_where(~self.feasible, self.margin)
        if np.any(self.feasible):
            mesh = ax.pcolormesh(xe, ye, margin, cmap='YlGn',
                                 vmin=float(np.nanmin(self.margin)),
                                 vmax=float(np.nanmax(self.margin)))
            fig.colorbar(mesh, ax=ax, label='double-support stability margin [m]')
        index = np.full(self.shape, -1)
        for k, label in enumerate(FAILURE_LABELS):
            index[self.failure == label] = k
        if np.any(index >= 0):
            colours = ListedColormap([c.colour for c in FAILURE_CATEGORIES])
            norm = BoundaryNorm(np.arange(len(FAILURE_LABELS) + 1) - 0.5, len(FAILURE_LABELS))
            ax.pcolormesh(xe, ye, np.ma.masked_where(index < 0, index), cmap=colours,
                          norm=norm)
        handles: List[Any] = [
            Patch(facecolor=c.colour, edgecolor='0.3', label=f'{c.label} ({n})')
            for c in FAILURE_CATEGORIES for label, n in self.failure_counts().items()
            if c.label == label]
        bx, by = getattr(self.base, self.x_name), getattr(self.base, self.y_name)
        if bx is not None and by is not None:
            inside = xe[0] <= bx <= xe[-1] and ye[0] <= by <= ye[-1]
            handles.append(Line2D([], [], ls='none', marker='*', ms=14, mfc='white',
                                  mec='black', label='base gait' + (
                                      '' if inside else ' (outside the map)')))
            if inside:
                ax.plot([bx], [by], ls='none', marker='*', ms=14, mfc='white', mec='black')
        best = self.best()
        if best is not None:
            ax.plot([best[1]], [best[2]], ls='none', marker='o', ms=8, mfc='none',
                    mec='red', mew=2)
            handles.append(Line2D([], [], ls='none', marker='o', ms=8, mfc='none',
                                  mec='red', mew=2, label=f'best margin {best[0]:.3f} m'))
        ax.set_xlim(xe[0], xe[-1])
        ax.set_ylim(ye[0], ye[-1])
        ax.set_xlabel(axis_label(self.x_name))
        ax.set_ylabel(axis_label(self.y_name))
        ny, nx = self.shape
        ax.set_title(f'robot {self.robot}: feasibility and stability margin\n'
                     f'{nx} x {ny} grid, {100 * self.feasible_fraction:.0f} % feasible, '
                     f'{self.elapsed:.1f} s')
        if handles:
            fig.legend(handles=handles, loc='outside lower center', ncol=4, fontsize='small')
        fig.savefig(path, dpi=dpi)
        return path


def axis_label(name: str) -> str:
    """Axis label of parameter ``name``: name, paper symbol (mathtext) and unit."""
    spec = PARAMETER_SPECS[name]
    head, _, tail = spec.symbol.partition('_')
    symbol = {'mu': r'\mu'}.get(head, head) + (f'_{{{tail}}}' if tail else '')
    unit = f' [{spec.unit}]' if spec.unit != '-' else ' [-]'
    return f'{name.replace("_", " ")} ${symbol}${unit}'


def _edges(values: np.ndarray) -> np.ndarray:
    """Cell edges around sorted or unsorted grid values (midpoints; +-5 % for one)."""
    v = np.asarray(values, dtype=float)
    if v.size == 1:
        half = 0.05 * abs(v[0]) or 0.05
        return np.array([v[0] - half, v[0] + half])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def _axis(name: str, values: Sequence[float]) -> np.ndarray:
    if name not in PARAMETER_SPECS:
        raise UnknownParameterError(name, list(PARAMETER_SPECS))
    array = np.asarray(values, dtype=float)
    if array.ndim != 1 or array.size == 0 or not np.all(np.isfinite(array)):
        raise InvalidParameterError([name], 'sweep values must be a non-empty 1-D list of '
                                    'finite numbers', f'shape {array.shape}')
    return array


def _blocks(count: int, chunks: int) -> List[Tuple[int, int]]:
    """``chunks`` contiguous (start, stop) ranges covering range(count), sizes +-1."""
    chunks = max(1, min(int(chunks), count))
    bounds = [round(k * count / chunks) for k in range(chunks + 1)]
    return [(a, b) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]


def sweep(x_name: str, x_values: Sequence[float], y_name: str, y_values: Sequence[float],
          base: GaitParameters, robot: Union[RobotModel, str, None] = None,
          executor: Optional[concurrent.futures.Executor] = None,
          chunks: Optional[int] = None) -> SweepResult:
    """Feasibility and margin map of ``x_name`` x ``y_name`` around ``base``.

    Args:
        x_name, y_name: two different gait parameters (:data:`PARAMETER_SPECS`).
        x_values, y_values: their grid values, in the parameters' units (values out
            of a parameter's limits give 'range' cells).
        base: every other parameter.
        robot: a :class:`RobotModel`, a robot name or YAML path, or None (the paper's).
        executor: where chunks run (``submit``); None runs them here, in order.
        chunks: number of chunks (default: one per grid row; capped at the cell count).

    Returns:
        The map, with the wall-clock time of the evaluation.

    Raises:
        UnknownParameterError: ``x_name`` or ``y_name`` is not a gait parameter.
        InvalidParameterError: equal names, or empty / non-finite values.
    """
    xs, ys = _axis(x_name, x_values), _axis(y_name, y_values)
    if x_name == y_name:
        raise InvalidParameterError([x_name], 'the two swept parameters must differ')
    model = robot if isinstance(robot, RobotModel) else load_robot(robot)
    start = time.perf_counter()
    cells = [(float(x), float(y)) for y in ys for x in xs]
    blocks = _blocks(len(cells), ys.size if chunks is None else chunks)
    base_values = base.as_dict()
    tasks = [{'x_name': x_name, 'y_name': y_name, 'cells': cells[a:b], 'base': base_values,
              'robot': model} for a, b in blocks]
    if executor is None:
        parts = [evaluate_chunk(task) for task in tasks]
    else:
        futures = [executor.submit(evaluate_chunk, task) for task in tasks]
        parts = [future.result() for future in futures]
    rows = [cell for part in parts for cell in part]
    elapsed = time.perf_counter() - start
    shape = (ys.size, xs.size)
    columns = list(zip(*rows))
    return SweepResult(
        x_name=x_name, y_name=y_name, x_values=xs, y_values=ys,
        feasible=np.array(columns[0], dtype=bool).reshape(shape),
        margin=np.array(columns[1], dtype=float).reshape(shape),
        failure=np.array(columns[2], dtype=str).reshape(shape),
        mean_speed=np.array(columns[3], dtype=float).reshape(shape),
        peak_joint_torque=np.array(columns[4], dtype=float).reshape(shape),
        max_friction_ratio=np.array(columns[5], dtype=float).reshape(shape),
        base=base, robot=model.name, elapsed=elapsed)


# -- command line ---------------------------------------------------------------------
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
