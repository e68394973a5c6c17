"""Hip trajectory: eqs (13)-(23) of the paper, eq (19) corrected."""

import numpy as np
import pytest

from biped_gait.gait.hip import solve_hip


@pytest.mark.parametrize('v1, v2', [(0.5, 0.5), (0.2, 0.9), (1.1, 0.1)])
def test_constraint_residuals(v1, v2):
    """Eqs (14)-(23) (eq 19 as x_hd'(T_D) = V_h1) hold to 1e-9."""
    s_l, t_s, t_d, h, s_s0, s_d0 = 0.72, 0.6, 0.1, 0.56, 0.154, 0.15
    hip = solve_hip(s_l, t_s, t_d, h, s_s0, s_d0, v1, v2)
    res = [hip.single(0.0)[0] + s_s0,             # (16)
           hip.double(t_d)[0] - (s_l / 2 - s_s0),  # (17)
           hip.single(0.0, 1)[0] - v1,             # (18)
           hip.double(t_d, 1)[0] - v1,             # (19) corrected
           hip.single(t_s)[0] - s_d0,              # (20)
           hip.double(0.0)[0] - s_d0,              # (21)
           hip.single(t_s, 1)[0] - v2,             # (22)
           hip.double(0.0, 1)[0] - v2,             # (23)
           hip.single(0.3)[1] - h, hip.double(0.05)[1] - h]   # (14), (15)
    assert np.max(np.abs(res)) <= 1e-9


def test_hip_position_velocity_continuous_across_steps():
    """End of double support equals the next step's start, shifted by S_L/2 (repeatable)."""
    hip = solve_hip(0.72, 0.6, 0.1, 0.56, 0.154, 0.154, 0.55, 0.5)
    assert hip.double(0.1)[0] - 0.36 == pytest.approx(hip.single(0.0)[0], abs=1e-12)
    assert hip.double(0.1, 1)[0] == pytest.approx(hip.single(0.0, 1)[0], abs=1e-12)


def test_vertical_hip_velocity_zero():
    """y_h is constant, so its derivatives vanish."""
    hip = solve_hip(0.72, 0.6, 0.1, 0.56, 0.154, 0.154, 0.55, 0.5)
    t = np.linspace(0, 0.6, 7)
    assert np.all(hip.single(t, 1)[:, 1] == 0.0) and np.all(hip.single(t, 2)[:, 1] == 0.0)
