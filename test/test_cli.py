"""The ``biped-gait`` command line, run as a user runs it (a real subprocess)."""

import json
import subprocess
import sys

import pytest

from biped_gait.gait.parameters import default_parameters
from biped_gait.gait.synthesis import synthesize


def _run(*args):
    return subprocess.run([sys.executable, '-m', 'biped_gait', *args], capture_output=True,
                          text=True, timeout=120)


@pytest.fixture(scope='module')
def report_json():
    """The JSON printed by ``biped-gait synthesize --json``."""
    proc = _run('synthesize', '--json')
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_json_has_the_documented_keys(report_json):
    """--json prints one object with the report's keys and the coefficients."""
    for key in ('T_m', 'V_h1', 'V_h2', 'stability_margin', 'mean_speed',
                'impact_velocity_jump', 'peak_joint_torque', 'max_friction_ratio'):
        assert isinstance(report_json[key], float)
    assert len(report_json['swing']['a']) == 4 and len(report_json['swing']['b']) == 6
    assert len(report_json['hip']['c']) == 4 and len(report_json['hip']['d']) == 4


def test_json_equals_the_library(report_json):
    """The CLI reports exactly what the library computes for config/gait.yaml."""
    lib = synthesize(default_parameters()).report.as_dict()
    assert report_json['swing'] == lib['swing'] and report_json['hip'] == lib['hip']
    assert report_json['stability_margin'] == lib['stability_margin']


def test_set_overrides_one_parameter():
    """--set NAME=VALUE changes that parameter (and the mean speed follows)."""
    proc = _run('synthesize', '--json', '--set', 'single_support_duration=0.7')
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)['mean_speed'] == pytest.approx(0.36 / 0.8)


def test_infeasible_exits_2_with_message():
    """An infeasible set exits with status 2 and names the parameter on stderr."""
    proc = _run('synthesize', '--set', 'hip_height=0.7')
    assert proc.returncode == 2
    assert 'hip_height' in proc.stderr and 'leg reach' in proc.stderr and not proc.stdout


@pytest.mark.parametrize('arg, fragment', [('stride=1', 'unknown parameter'),
                                           ('step_length=abc', 'must be a number'),
                                           ('step_length', 'NAME=VALUE')])
def test_bad_arguments_exit_2(arg, fragment):
    """Unknown names and malformed values are clear errors."""
    proc = _run('synthesize', '--set', arg)
    assert proc.returncode == 2 and fragment in proc.stderr


def test_params_file_is_read(tmp_path):
    """--params-file reads the ROS 2 params layout."""
    f = tmp_path / 'p.yaml'
    f.write_text('gait_server:\n  ros__parameters:\n    swing_clearance: 0.06\n')
    proc = _run('synthesize', '--json', '--params-file', str(f))
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)['parameters']['swing_clearance'] == 0.06


def test_figures_written(tmp_path):
    """``figures --out DIR`` writes the paper's figures as PNG files."""
    proc = _run('figures', '--out', str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    names = {p.name for p in tmp_path.glob('*.png')}
    for fig in ('fig3a_x_t.png', 'fig3b_swing_path.png', 'fig4_joint_angles_rates.png',
                'fig5_double_support_zmp.png', 'fig6_stick_diagram.png'):
        assert fig in names
        assert (tmp_path / fig).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_stability_reports_the_library_analysis():
    """``stability --json``: exit 0, a stable orbit, the numbers of ``stability.analyse``."""
    from biped_gait.sim.stability import analyse
    proc = _run('stability', '--json')
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    lib = analyse(synthesize(default_parameters()).gait)
    assert out['stable'] is True and out['spectral_radius'] < 1e-3
    assert out['spectral_radius'] == pytest.approx(max(out['eigenvalue_moduli']), rel=1e-12)
    assert len(out['eigenvalues']) == 10 and (out['kp'], out['kd']) == (2500.0, 100.0)
    assert out['plan_deviation'] == pytest.approx(lib.plan_deviation, rel=1e-6)
    assert out['fixed_point_residual'] < 1e-9


def test_stability_soft_gains_print_an_unstable_orbit():
    """``stability --kp 100 --kd 20`` (text): the README's unstable orbit, |lambda| ~ 3.6."""
    proc = _run('stability', '--kp', '100', '--kd', '20')
    assert proc.returncode == 0, proc.stderr
    assert 'orbit UNSTABLE' in proc.stdout and 'kp=100, kd=20' in proc.stdout
    radius = float(proc.stdout.split('spectral radius')[1].split()[0])
    assert 3.0 < radius < 4.5


def test_stability_infeasible_exits_2():
    """An infeasible gait exits with status 2 and the parameter on stderr, before any walk."""
    proc = _run('stability', '--set', 'hip_height=0.7')
    assert proc.returncode == 2
    assert 'hip_height' in proc.stderr and not proc.stdout
