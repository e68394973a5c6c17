"""Golden numbers of the default gait, for each robot preset: derivations and a regression net.

Two kinds of check:

* **Independent derivations** (the tests named after a closed form, a derivation or
  pinocchio): T_m = T_S/2 and the swing coefficients in closed form (S_m = 0:
  x_a = -S_L/2 + S_L (3 s^2 - 2 s^3), y_a = 16 H_m s^2 (1 - s)^2, s = t/T_S), the mean
  speed S_L/2 / (T_S + T_D), the hip cubics through eqs (16)-(23) for the reported
  V_h1, V_h2, and the peak joint torque, friction ratio and DS margin from pinocchio's
  floating-base inverse dynamics of the planned motion (``helpers/planar_pinocchio.py``).
  The cost of transport is checked the same way in ``test_energetics.py``, the
  optimality of V_h1, V_h2 by brute force in ``test_oracles_margin.py``.
* **Regression net** (``test_*_unchanged``): ``golden/<robot>_gait.json`` is the code's
  own output, written back. It proves nothing about correctness; it only makes any change
  of the method's output visible. Regenerate on purpose with
  ``python test/test_golden.py --regenerate`` and say why in the commit message.
"""

import json
from pathlib import Path
import sys

import numpy as np
import pytest

GOLDEN_DIR = Path(__file__).parent / 'golden'
KEYS = ('T_m', 'V_h1', 'V_h2', 'stability_margin', 'mean_speed', 'peak_joint_torque',
        'max_friction_ratio', 'cost_of_transport')


def golden_path(robot_name: str) -> Path:
    """The stored numbers of a preset (``paper_gait.json`` for the paper's robot)."""
    return GOLDEN_DIR / ('paper_gait.json' if robot_name == 'paper_five_link'
                         else f'{robot_name}_gait.json')


def _current(robot=None) -> dict:
    from biped_gait.gait.parameters import default_parameters
    from biped_gait.gait.synthesis import synthesize
    report = synthesize(default_parameters(), robot).report.as_dict()
    return {**{k: report[k] for k in KEYS}, 'swing': report['swing'], 'hip': report['hip']}


@pytest.fixture(scope='module')
def golden(robot):
    """The stored numbers of this robot."""
    return json.loads(golden_path(robot.name).read_text())


@pytest.fixture(scope='module')
def current(robot):
    """The numbers the code gives now."""
    return _current(robot)


@pytest.mark.parametrize('key', KEYS)
def test_scalar_unchanged(golden, current, key):
    """Regression: each key number equals the stored one to 1e-9 (relative)."""
    assert current[key] == pytest.approx(golden[key], rel=1e-9, abs=1e-12)


@pytest.mark.parametrize('group, name', [('swing', 'a'), ('swing', 'b'), ('hip', 'c'),
                                         ('hip', 'd')])
def test_coefficients_unchanged(golden, current, group, name):
    """Regression: every polynomial coefficient equals the stored one (abs 1e-9)."""
    assert current[group][name] == pytest.approx(golden[group][name], abs=1e-9)


def test_swing_and_speed_equal_their_closed_forms(current, params):
    """T_m, swing coefficients and mean speed of the S_m = 0 gait in closed form (1e-9)."""
    s_l, t_s, t_d, h_m = (params.step_length, params.single_support_duration,
                          params.double_support_duration, params.swing_clearance)
    assert params.swing_clearance_x == 0.0
    assert current['T_m'] == pytest.approx(t_s / 2, abs=1e-12)
    assert current['mean_speed'] == pytest.approx(s_l / 2 / (t_s + t_d), rel=1e-12)
    a = [-s_l / 2, 0.0, 3 * s_l / t_s ** 2, -2 * s_l / t_s ** 3]
    b = [0.0, 0.0, 16 * h_m / t_s ** 2, -32 * h_m / t_s ** 3, 16 * h_m / t_s ** 4, 0.0]
    np.testing.assert_allclose(current['swing']['a'], a, rtol=0, atol=1e-9)
    np.testing.assert_allclose(current['swing']['b'], b, rtol=0, atol=1e-9)


def test_hip_coefficients_equal_their_derivation(current, params):
    """c, d are the cubics through eqs (16)-(23) (19 corrected) for the reported V_h1, V_h2."""
    def cubic(x0, v0, x1, v1, t):
        # x0 + v0 s + c2 s^2 + c3 s^3 with x(t) = x1, x'(t) = v1
        rhs = np.array([x1 - x0 - v0 * t, v1 - v0])
        c2, c3 = np.linalg.solve([[t ** 2, t ** 3], [2 * t, 3 * t ** 2]], rhs)
        return [x0, v0, c2, c3]

    v1, v2 = current['V_h1'], current['V_h2']
    c = cubic(-params.hip_offset_single, v1, params.hip_offset_double, v2,
              params.single_support_duration)
    d = cubic(params.hip_offset_double, v2, params.step_length / 2 - params.hip_offset_single,
              v1, params.double_support_duration)
    np.testing.assert_allclose(current['hip']['c'], c, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(current['hip']['d'], d, rtol=1e-12, atol=1e-12)


@pytest.fixture(scope='module')
def pinocchio_numbers(gait, robot):
    """Peak torque, friction ratio and DS margin of one step from pinocchio (5 kHz)."""
    pytest.importorskip('pinocchio')
    from helpers.planar_pinocchio import inverse_dynamics, PlanarBiped
    from biped_gait.model.joints import JOINT_NAMES, Phase
    p = gait.parameters
    t = np.r_[np.linspace(0.0, p.single_support_duration - 1e-9, 3001),
              np.linspace(p.single_support_duration, gait.step_duration - 1e-9, 501)]
    s = gait.sample(t)
    ref = inverse_dynamics(PlanarBiped(robot), s)
    double = s.phase == Phase.DOUBLE_SUPPORT
    forces = np.concatenate([ref['left'], ref['right'][double]])
    ankle = ref['tau'][:, JOINT_NAMES.index('left_ankle')]
    cop = (s.left_tip[:, 0] * ref['left'][:, 1] + ankle + s.right_tip[:, 0]
           * ref['right'][:, 1]) / (ref['left'][:, 1] + ref['right'][:, 1])
    return {'peak_joint_torque': float(np.max(np.abs(ref['tau']))),
            'max_friction_ratio': float(np.max(np.abs(forces[:, 0] / forces[:, 1]))),
            'stability_margin': float(np.min(np.minimum(
                cop[double] - s.left_tip[double, 0], s.right_tip[double, 0] - cop[double])))}


@pytest.mark.parametrize('key, tolerance', [('peak_joint_torque', 1e-4),
                                            ('max_friction_ratio', 1e-4),
                                            ('stability_margin', 1e-5)])
def test_dynamics_numbers_equal_pinocchio(current, pinocchio_numbers, key, tolerance):
    """Peak torque, friction ratio and DS margin from pinocchio (1 kHz report vs 5 kHz)."""
    assert current[key] == pytest.approx(pinocchio_numbers[key], rel=tolerance)


if __name__ == '__main__' and '--regenerate' in sys.argv:
    from biped_gait.model.robot import load_robot
    for preset in ('paper', 'rabbit'):
        model = load_robot(preset)
        path = golden_path(model.name)
        path.write_text(json.dumps(_current(model), indent=2) + '\n')
        print(f'wrote {path}')
