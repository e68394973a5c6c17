"""Parameter maps: feasibility and stability margin over a grid of two gait parameters.

:func:`sweep` runs :func:`~biped_gait.gait.synthesis.synthesize` at every cell of an
``x_name`` x ``y_name`` grid (all other parameters from a base gait) and records
whether the gait is feasible, its double-support ZMP stability margin [m], and where
it is not, which condition failed, as one short label
(:mod:`biped_gait.analysis.sweep_failures`). The grid is cut into chunks (blocks of consecutive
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
single-thread worker processes (quoted by ``biped-gait sweep --help``,
:mod:`biped_gait.analysis.sweep_cli`). A base gait with H_h, S_s0 or S_D0 'auto' runs
the open-parameter search in every cell: expect tenths of a second per cell. The
result, :class:`SweepResult`, writes a CSV and a PNG
(:mod:`biped_gait.analysis.sweep_png`).
"""

import concurrent.futures
import csv
from dataclasses import dataclass
from pathlib import Path
import time
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from biped_gait.analysis.sweep_failures import classify_failure, FAILURE_LABELS
from biped_gait.analysis.sweep_png import draw_map
from biped_gait.arrays import readonly
from biped_gait.exceptions import InvalidParameterError, UnknownParameterError
from biped_gait.gait.parameters import GaitParameters, PARAMETER_SPECS
from biped_gait.gait.synthesis import synthesize
from biped_gait.model.robot import load_robot, RobotModel

#: Columns of :meth:`SweepResult.to_csv` after the two parameter columns.
CSV_COLUMNS = ('feasible', 'margin', 'failure', 'mean_speed', 'peak_joint_torque',
               'max_friction_ratio')

_NAN = float('nan')
Cell = Tuple[bool, float, str, float, float, float]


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
        """Draw the map (:func:`~biped_gait.analysis.sweep_png.draw_map`).

        Args:
            path: the PNG file to write.
            dpi: resolution [dots per inch].

        Returns:
            The path written.
        """
        return draw_map(self, path, dpi)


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
