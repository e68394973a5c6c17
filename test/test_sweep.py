"""Parameter maps (analysis.sweep*): executors agree, cells match synthesize, files, CLI."""

from concurrent.futures import ProcessPoolExecutor
import csv
import math
import os
from pathlib import Path
import pickle
import subprocess
import sys

import numpy as np
import pytest

from biped_gait.analysis.sweep import CSV_COLUMNS, evaluate_chunk, sweep, SweepResult
from biped_gait.analysis.sweep_failures import (classify_failure, FAILURE_CATEGORIES,
                                                FAILURE_LABELS)
from biped_gait.analysis.sweep_png import axis_label
from biped_gait.exceptions import InvalidParameterError, UnknownParameterError
from biped_gait.gait.parameters import GaitParameters, PARAMETER_SPECS
from biped_gait.gait.synthesis import synthesize
from biped_gait.model.robot import load_robot

REPO = Path(__file__).resolve().parent.parent
X_NAME, Y_NAME = 'step_length', 'single_support_duration'
# 5 x 4 around the default gait: feasible cells, ZMP-margin and friction failures, and
# S_L = 1.25 m, beyond the 1.2 m limit of PARAMETER_SPECS ('range').
X_VALUES = (0.5, 0.65, 0.8, 0.95, 1.25)
Y_VALUES = (0.3, 0.5, 0.7, 0.9)


@pytest.fixture(scope='module')
def serial(params, robot) -> SweepResult:
    """The 5 x 4 map computed serially."""
    return sweep(X_NAME, X_VALUES, Y_NAME, Y_VALUES, params, robot)


def test_shape_and_read_only(serial: SweepResult) -> None:
    """Grids are (ny, nx), read-only, and NaN exactly where infeasible."""
    assert serial.shape == (len(Y_VALUES), len(X_VALUES))
    for name in ('feasible', 'margin', 'failure', 'mean_speed', 'peak_joint_torque',
                 'max_friction_ratio', 'x_values', 'y_values'):
        array = getattr(serial, name)
        assert not array.flags.writeable, name
    with pytest.raises(ValueError):
        serial.margin[0, 0] = 1.0
    assert serial.feasible.any() and not serial.feasible.all()
    for name in ('margin', 'mean_speed', 'peak_joint_torque', 'max_friction_ratio'):
        grid = getattr(serial, name)
        assert np.array_equal(np.isnan(grid), ~serial.feasible), name
    assert np.all(serial.margin[serial.feasible] > 0)
    assert set(serial.failure[serial.feasible]) == {''}
    assert set(serial.failure[~serial.feasible]) <= set(FAILURE_LABELS) - {'other'}
    assert set(serial.failure[:, -1]) == {'range'}            # S_L = 1.25 m > 1.2 m


def test_cells_match_synthesize(serial: SweepResult, params, robot) -> None:
    """Feasible cells: synthesize succeeds with that margin; others raise that category."""
    for j, y in enumerate(Y_VALUES):
        for i, x in enumerate(X_VALUES):
            try:
                report = synthesize(GaitParameters.from_mapping({X_NAME: x, Y_NAME: y},
                                                                params), robot).report
            except InvalidParameterError as err:
                assert not serial.feasible[j, i], (x, y)
                assert serial.failure[j, i] == classify_failure(err), (x, y, err)
            else:
                assert serial.feasible[j, i], (x, y)
                assert serial.margin[j, i] == report.stability_margin
                assert serial.mean_speed[j, i] == report.mean_speed
                assert serial.peak_joint_torque[j, i] == report.peak_joint_torque
                assert serial.max_friction_ratio[j, i] == report.max_friction_ratio


def test_process_pool_matches_serial(serial: SweepResult, params, robot) -> None:
    """Two processes, cell-sized and odd-sized chunks: the same map, bit for bit."""
    with ProcessPoolExecutor(max_workers=2) as pool:
        for chunks in (None, 3, 100):
            result = sweep(X_NAME, X_VALUES, Y_NAME, Y_VALUES, params, robot, pool, chunks)
            assert result.same_values(serial), chunks
    assert sweep(X_NAME, X_VALUES, Y_NAME, Y_VALUES, params, robot,
                 chunks=7).same_values(serial)


#: Bounded waits [s] of the Dask tests: hang guards, generous for a loaded host (they
#: judge nothing; the tests wait on events: workers registered, futures done, exit).
DASK_WAIT = 600.0


@pytest.fixture(scope='module')
def dask_client():
    """A client of a local Dask cluster (2 worker processes), shut down afterwards."""
    distributed = pytest.importorskip('distributed')
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None, timeout=DASK_WAIT) as cluster:
        with distributed.Client(cluster, timeout=DASK_WAIT) as client:
            client.wait_for_workers(2, timeout=DASK_WAIT)      # the event, not a time
            yield client


@pytest.mark.timeout(3 * DASK_WAIT)
def test_dask_cluster_matches_serial(serial: SweepResult, params, robot, dask_client) -> None:
    """A local two-process Dask cluster through Client.get_executor(): the same map."""
    executor = dask_client.get_executor()
    result = sweep(X_NAME, X_VALUES, Y_NAME, Y_VALUES, params, robot, executor)
    assert result.same_values(serial)
    assert sweep(X_NAME, X_VALUES, Y_NAME, Y_VALUES, params, robot, executor,
                 chunks=1).same_values(serial)


def test_chunk_task_is_plain_picklable_data(params, robot) -> None:
    """The unit of work pickles and evaluates the same after a round trip."""
    task = {'x_name': X_NAME, 'y_name': Y_NAME, 'cells': [(0.72, 0.6), (1.25, 0.6)],
            'base': params.as_dict(), 'robot': robot}
    copy = pickle.loads(pickle.dumps(task))
    assert pickle.loads(pickle.dumps(evaluate_chunk)) is evaluate_chunk
    cells = evaluate_chunk(copy)
    assert cells[0][0] and cells[0][1] == synthesize(params, robot).report.stability_margin
    assert (cells[1][0], cells[1][2]) == (False, 'range')
    assert all(math.isnan(v) for v in cells[1][1:2] + cells[1][3:])
    by_name = evaluate_chunk(dict(task, robot=None))          # None or a name: loaded
    by_model = evaluate_chunk(dict(task, robot=load_robot()))
    np.testing.assert_array_equal(np.array([c[1] for c in by_name]),
                                  np.array([c[1] for c in by_model]))


@pytest.mark.parametrize(('condition', 'label'), [
    ('|S_m| < S_L/2 needed for 0 < T_m < T_S', 'T_m'),
    ('swing tip dips below the ground', 'ground'),
    ('hip_height < leg reach l1 + l2 needed', 'reach'),
    ('start of double support, rear tip: hip-to-tip distance must lie in [0.03, 0.6) m',
     'reach'),
    ('no hip velocities keep every posture within the leg reach', 'reach'),
    ('double-support ZMP leaves the support segment [0, S_L/2] (margin > 0 needed)',
     'zmp_margin'),
    ('a tip in contact would pull on the ground (normal force F_y > 0 needed)',
     'normal_force'),
    ('tip would slip: |F_x/F_y| < mu needed', 'friction'),
    ('no automatic choice gives a feasible gait', 'auto'),
    ('must be <= 1.2 m', 'range'),
    ('must be a number', 'range'),
    ('something new', 'other'),
])
def test_classify_failure(condition: str, label: str) -> None:
    """Each condition text of the core maps to its label."""
    assert classify_failure(InvalidParameterError(['step_length'], condition)) == label
    assert label in FAILURE_LABELS
    assert len(set(FAILURE_LABELS)) == len(FAILURE_CATEGORIES)


def test_bad_sweeps_raise(params) -> None:
    """Unknown names, equal names and empty or non-finite values are rejected up front."""
    with pytest.raises(UnknownParameterError):
        sweep('step_lenght', [0.5], Y_NAME, [0.6], params)
    with pytest.raises(InvalidParameterError):
        sweep(X_NAME, [0.5], X_NAME, [0.6], params)
    with pytest.raises(InvalidParameterError):
        sweep(X_NAME, [], Y_NAME, [0.6], params)
    with pytest.raises(InvalidParameterError):
        sweep(X_NAME, [0.5, math.nan], Y_NAME, [0.6], params)


def test_csv_round_trip(serial: SweepResult, tmp_path) -> None:
    """CSV: header, one row per cell (y-major), exact values back."""
    path = serial.to_csv(tmp_path / 'sweep.csv')
    with open(path, newline='', encoding='utf-8') as stream:
        rows = list(csv.reader(stream))
    assert tuple(rows[0]) == (X_NAME, Y_NAME) + CSV_COLUMNS
    body = rows[1:]
    ny, nx = serial.shape
    assert len(body) == ny * nx and all(len(row) == 8 for row in body)

    def grid(k: int, kind=float) -> np.ndarray:
        return np.array([kind(row[k]) for row in body]).reshape(ny, nx)

    np.testing.assert_array_equal(grid(0)[0], serial.x_values)
    np.testing.assert_array_equal(grid(1)[:, 0], serial.y_values)
    np.testing.assert_array_equal(grid(2, int).astype(bool), serial.feasible)
    np.testing.assert_array_equal(grid(3), serial.margin)
    np.testing.assert_array_equal(grid(4, str), serial.failure)
    np.testing.assert_array_equal(grid(5), serial.mean_speed)
    np.testing.assert_array_equal(grid(6), serial.peak_joint_torque)
    np.testing.assert_array_equal(grid(7), serial.max_friction_ratio)


def test_png(serial: SweepResult, tmp_path) -> None:
    """PNG written; a map with no feasible cell and a one-value axis draws too."""
    path = serial.to_png(tmp_path / 'sweep.png')
    assert path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    empty = sweep(X_NAME, [1.25, 1.3], Y_NAME, [0.6], serial.base)
    assert not empty.feasible.any() and empty.best() is None
    assert empty.to_png(tmp_path / 'empty.png').read_bytes()[:4] == b'\x89PNG'


def test_summary(serial: SweepResult) -> None:
    """The summary names the grid, the feasible fraction, the best cell and the time."""
    text = serial.summary()
    margin, x, y = serial.best()
    assert margin == np.nanmax(serial.margin)
    assert f'{margin:.4f} m' in text and f'{X_NAME} = {x:.6g} m' in text
    assert f'{int(serial.feasible.sum())} / {serial.feasible.size}' in text
    assert ' s (' in text and 'range' in text


def test_axis_label() -> None:
    """Axis labels carry the name, the paper's symbol as mathtext and the unit."""
    assert axis_label('step_length') == 'step length $S_{L}$ [m]'
    assert axis_label('hip_velocity_start') == 'hip velocity start $V_{h1}$ [m/s]'
    assert axis_label('friction_coefficient') == 'friction coefficient $\\mu$ [-]'
    for name, spec in PARAMETER_SPECS.items():
        assert f'[{spec.unit}]' in axis_label(name)


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ)      # run from elsewhere: biped_gait from this checkout
    env['PYTHONPATH'] = os.pathsep.join(filter(None, [str(REPO), env.get('PYTHONPATH')]))
    return subprocess.run([sys.executable, '-m', 'biped_gait', 'sweep', *args], cwd=cwd,
                          capture_output=True, text=True, timeout=DASK_WAIT, env=env)


def test_cli_sweep(tmp_path) -> None:
    """``biped-gait sweep`` exits 0 and writes sweep.csv and sweep.png."""
    out = tmp_path / 'map'
    proc = _cli('step_length', '0.5', '0.8', '4', 'single_support_duration', '0.4', '0.8',
                '3', '--out', str(out), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (out / 'sweep.png').read_bytes()[:4] == b'\x89PNG'
    with open(out / 'sweep.csv', newline='', encoding='utf-8') as stream:
        assert len(list(csv.reader(stream))) == 1 + 4 * 3
    assert 'feasible' in proc.stdout and 'best margin' in proc.stdout


def test_cli_sweep_workers_and_set(tmp_path) -> None:
    """--workers 2 and --set (on the base gait) work together."""
    proc = _cli('swing_clearance_x', '-0.3', '0.3', '3', 'hip_height', '0.5', '0.56', '2',
                '--set', 'step_length=0.7', '--workers', '2', '--out', str(tmp_path),
                cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert '2 processes' in proc.stdout and (tmp_path / 'sweep.csv').is_file()


@pytest.mark.timeout(3 * DASK_WAIT)
def test_cli_sweep_scheduler(tmp_path, dask_client) -> None:
    """--scheduler ADDRESS runs the sweep on that Dask cluster."""
    address = dask_client.scheduler.address
    proc = _cli('step_length', '0.6', '0.8', '3', 'double_support_duration', '0.1', '0.2', '2',
                '--scheduler', address, '--out', str(tmp_path), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert f'[Dask scheduler {address}]' in proc.stdout
    assert (tmp_path / 'sweep.png').is_file()


def test_cli_sweep_unknown_name(tmp_path) -> None:
    """An unknown parameter name exits 2 with a clear message and writes nothing."""
    proc = _cli('step_lenght', '0.5', '0.8', '4', 'single_support_duration', '0.4', '0.8',
                '3', '--out', str(tmp_path / 'map'), cwd=tmp_path)
    assert proc.returncode == 2
    assert 'step_lenght: unknown parameter name' in proc.stderr
    assert not (tmp_path / 'map').exists()
