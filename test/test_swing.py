"""Swing-tip trajectory: eqs (1)-(12) of the paper."""

import numpy as np
import pytest

from biped_gait.exceptions import InfeasibleGaitError
from biped_gait.gait.swing import solve_swing

CASES = [(0.72, 0.6, 0.05, 0.0), (0.5, 0.8, 0.08, 0.05), (0.3, 0.4, 0.02, -0.03),
         (1.0, 1.2, 0.15, 0.1)]


@pytest.mark.parametrize('s_l, t_s, h_m, s_m', CASES)
def test_constraint_residuals(s_l, t_s, h_m, s_m):
    """Eqs (2)-(12) hold to 1e-9 at the solved coefficients and T_m."""
    sw = solve_swing(s_l, t_s, h_m, s_m)
    p0, p1 = sw.position(0.0), sw.position(t_s)
    v0, v1 = sw.position(0.0, 1), sw.position(t_s, 1)
    pm, vm = sw.position(sw.t_m), sw.position(sw.t_m, 1)
    residuals = [p0[1], p1[1],                      # (2), (3)
                 pm[0] - s_m, pm[1] - h_m, vm[1],   # (4), (5), (6)
                 p0[0] + s_l / 2, p1[0] - s_l / 2,  # (7), (8)
                 v0[0], v0[1], v1[0], v1[1]]        # (9), (10), (11), (12)
    assert np.max(np.abs(residuals)) <= 1e-9


@pytest.mark.parametrize('s_l, t_s, h_m, s_m', CASES)
def test_t_m_inside_single_support(s_l, t_s, h_m, s_m):
    """The unknown T_m lies strictly inside (0, T_S)."""
    sw = solve_swing(s_l, t_s, h_m, s_m)
    assert 0.0 < sw.t_m < t_s


def test_symmetric_case_is_symmetric():
    """With S_m = 0 the tip path is symmetric in time about T_S/2 (T_m = T_S/2)."""
    sw = solve_swing(0.72, 0.6, 0.05, 0.0)
    t = np.linspace(0.0, 0.6, 61)
    y, y_mirror = sw.position(t)[:, 1], sw.position(0.6 - t)[:, 1]
    assert sw.t_m == pytest.approx(0.3, abs=1e-12)
    assert np.max(np.abs(y - y_mirror)) <= 1e-12
    assert abs(sw.b[5]) <= 1e-9


def test_symmetric_case_matches_closed_form():
    """For S_m = 0, y_a = 16 H_m tau^2 (1 - tau)^2 with tau = t/T_S."""
    sw = solve_swing(0.72, 0.6, 0.05, 0.0)
    tau = np.linspace(0, 1, 101)
    expected = 16 * 0.05 * tau ** 2 * (1 - tau) ** 2
    assert np.max(np.abs(sw.position(0.6 * tau)[:, 1] - expected)) <= 1e-12


@pytest.mark.parametrize('s_l, t_s, h_m', [(0.72, 0.6, 0.05), (0.5, 0.8, 0.08),
                                           (1.0, 1.2, 0.15), (0.3, 0.4, 0.02)])
def test_apex_is_h_m_at_t_m_for_every_accepted_s_m(s_l, t_s, h_m):
    """For every S_m the solver accepts, the swing's highest point is H_m, at T_m and x = S_m."""
    t = np.linspace(0.0, t_s, 20001)
    accepted = []
    for s_m in np.linspace(-0.49, 0.49, 99) * s_l:
        try:
            sw = solve_swing(s_l, t_s, h_m, s_m)
        except InfeasibleGaitError:
            continue
        accepted.append(s_m)
        y = sw.position(t)[:, 1]
        k = int(np.argmax(y))
        assert y[k] <= h_m + 1e-12, s_m
        assert t[k] == pytest.approx(sw.t_m, abs=t_s / 20000), s_m
        assert sw.position(sw.t_m)[0] == pytest.approx(s_m, abs=1e-12)
        assert np.all(y[1:-1] > 0.0), s_m                  # above the ground in between
    assert min(accepted) < -0.05 * s_l and max(accepted) > 0.05 * s_l     # S_m != 0 covered


def test_tip_below_ground_rejected():
    """An S_m that makes the quintic dip below ground is rejected, naming S_m."""
    with pytest.raises(InfeasibleGaitError, match='swing_clearance_x'):
        solve_swing(0.72, 0.6, 0.05, 0.2)


def test_s_m_outside_step_rejected():
    """|S_m| >= S_L/2 leaves no T_m inside (0, T_S)."""
    with pytest.raises(InfeasibleGaitError, match='T_m'):
        solve_swing(0.72, 0.6, 0.05, 0.36)


def test_coefficients_read_only():
    """Stored coefficient arrays cannot be modified."""
    sw = solve_swing(0.72, 0.6, 0.05, 0.0)
    with pytest.raises(ValueError):
        sw.a[0] = 1.0
