"""Oracle for the choice of V_h1, V_h2: a brute-force grid through the exact ZMP.

The search in ``biped_gait/gait/hip_velocity.py`` claims the pair (V_h1, V_h2) with the
largest double-support ZMP margin. Here that margin is recomputed without the search's
machinery: the double-support hip cubic (eqs 17, 19 corrected, 21, 23) is written out as
a Hermite cubic, the leg angles and their derivatives come from the public inverse
kinematics, and the ZMP from :func:`biped_gait.model.zmp.zmp_x` (which ``test_zmp.py`` checks
against the centre of pressure of pinocchio's contact forces). A pair counts only if
every hip position of single and double support is within the leg reach of both tips.

The grid: uniform over the whole allowed range [0, 3] m/s of each velocity
(0.025 m/s), then uniform 5e-4 m/s grids +/-0.03 m/s around the best global cell and
around the chosen pair (the margin is a sharp ridge: about 2.5 m of margin per m/s
across it). The grid's best is a lower bound of the true best, so "chosen >= grid best
- 1e-4 m" can only fail when the search really missed a better pair.
"""

import numpy as np
import pytest

from biped_gait.gait.hip_velocity import MarginSearch, SEARCH_SAMPLES
from biped_gait.gait.parameters import default_parameters, GaitParameters, PARAMETER_SPECS
from biped_gait.gait.swing import solve_swing
from biped_gait.gait.synthesis import synthesize
from biped_gait.model.kinematics import leg_ik, leg_rates
from biped_gait.model.robot import load_robot
from biped_gait.model.zmp import zmp_x


def _hermite(x0, v0, x1, v1, duration, t):
    """Cubic with x(0) = x0, x'(0) = v0, x(T) = x1, x'(T) = v1: x, x', x'' at t."""
    s = t / duration
    x = ((2 * s ** 3 - 3 * s ** 2 + 1) * x0 + (s ** 3 - 2 * s ** 2 + s) * duration * v0
         + (3 * s ** 2 - 2 * s ** 3) * x1 + (s ** 3 - s ** 2) * duration * v1)
    v = ((6 * s ** 2 - 6 * s) / duration * (x0 - x1) + (3 * s ** 2 - 4 * s + 1) * v0
         + (3 * s ** 2 - 2 * s) * v1)
    a = ((12 * s - 6) / duration ** 2 * (x0 - x1) + (6 * s - 4) / duration * v0
         + (6 * s - 2) / duration * v1)
    return x, v, a


def exact_margins(p: GaitParameters, robot, v1: np.ndarray, v2: np.ndarray,
                  ds_samples: int = 41, ss_samples: int = 61) -> np.ndarray:
    """Double-support margin [m] of each pair (exact ZMP), -inf where a posture is unreachable."""
    v1, v2 = np.asarray(v1, float)[:, None], np.asarray(v2, float)[:, None]
    front = p.step_length / 2
    t_ds = np.linspace(0.0, p.double_support_duration, ds_samples)
    t_ss = np.linspace(0.0, p.single_support_duration, ss_samples)
    x, v, a = _hermite(p.hip_offset_double, v2, front - p.hip_offset_single, v1,
                       p.double_support_duration, t_ds)
    x_ss = _hermite(-p.hip_offset_single, v1, p.hip_offset_double, v2,
                    p.single_support_duration, t_ss)[0]
    tip = solve_swing(p.step_length, p.single_support_duration, p.swing_clearance,
                      p.swing_clearance_x).position(t_ss)
    h = p.hip_height

    def reachable(dx, dy):
        d = np.hypot(dx, dy)
        return np.all((d < robot.leg_reach) & (d >= robot.leg_min_reach), -1)

    ok = (reachable(x, h) & reachable(x - front, h) & reachable(x_ss, h)
          & reachable(x_ss - tip[:, 0], h - tip[:, 1]))
    hip = np.stack([x, np.full_like(x, h)], -1)
    hip_v, hip_a = np.stack([v, 0 * v], -1), np.stack([a, 0 * a], -1)
    l1, l2 = robot.shank, robot.thigh
    with np.errstate(all='ignore'):          # unreachable pairs give nan; masked below
        th1, th2 = leg_ik(hip, l1, l2, check=False)
        th5, th4 = leg_ik(hip - [front, 0.0], l1, l2, check=False)
        w12, dw12 = leg_rates(th1, th2, hip_v, hip_a, l1, l2)
        w54, dw54 = leg_rates(th5, th4, hip_v, hip_a, l1, l2)
        zero = np.zeros_like(x)
        zmp = zmp_x(np.stack([th1, th2, zero, th4, th5], -1),
                    np.stack([w12[..., 0], w12[..., 1], zero, w54[..., 1], w54[..., 0]], -1),
                    np.stack([dw12[..., 0], dw12[..., 1], zero, dw54[..., 1], dw54[..., 0]],
                             -1), robot)
        margin = np.min(np.minimum(zmp, front - zmp), -1)
    return np.where(ok & np.isfinite(margin), margin, -np.inf)


def _grid(centre, half_width, count, fixed):
    if fixed is not None:
        return np.array([fixed])
    return np.clip(centre + np.linspace(-half_width, half_width, count), 0.0, None)


def brute_force_best(p: GaitParameters, robot, chosen):
    """(margin [m], V_h1, V_h2) of the best pair of the grid (see module docstring)."""
    f1, f2 = p.hip_velocity_start, p.hip_velocity_junction
    top = PARAMETER_SPECS['hip_velocity_start'].maximum
    best = (-np.inf, None, None)
    centres = [(top / 2, top / 2, top / 2, 121)]
    for k, (c1, c2, width, count) in enumerate(centres):
        g1, g2 = (a.ravel() for a in np.meshgrid(_grid(c1, width, count, f1),
                                                 _grid(c2, width, count, f2), indexing='ij'))
        m = exact_margins(p, robot, g1, g2)
        i = int(np.argmax(m))
        if m[i] > best[0]:
            best = (float(m[i]), float(g1[i]), float(g2[i]))
        if k == 0:
            centres += [(g1[i], g2[i], 0.03, 121), (chosen[0], chosen[1], 0.03, 121)]
    # the best pair again, at 2001 instants of double support
    return (float(exact_margins(p, robot, [best[1]], [best[2]], ds_samples=2001)[0]),
            best[1], best[2])


CASES = [
    pytest.param('paper', {}, id='paper-default'),
    pytest.param('paper', {'double_support_duration': 0.2, 'hip_height': 0.54},
                 id='paper-long-ds-low-hip'),
    pytest.param('paper', {'swing_clearance_x': 0.05, 'single_support_duration': 0.5},
                 id='paper-s_m-short-ss'),
    pytest.param('paper', {'hip_velocity_start': 0.5}, id='paper-v_h1-given'),
    pytest.param('rabbit', {}, id='rabbit-default'),
    pytest.param('rabbit', {'step_length': 0.6, 'hip_offset_single': 0.1,
                            'hip_offset_double': 0.12}, id='rabbit-short-step'),
    pytest.param('rabbit', {'hip_velocity_start': 0.5}, id='rabbit-v_h1-given'),
]


@pytest.mark.slow
@pytest.mark.parametrize('robot_name, changes', CASES)
def test_chosen_margin_is_the_brute_force_best(robot_name, changes):
    """The synthesised gait's DS margin is >= the best of a brute-force grid - 1e-4 m."""
    robot = load_robot(robot_name)
    p = GaitParameters.from_mapping(changes, default_parameters())
    report = synthesize(p, robot).report
    chosen = float(exact_margins(p, robot, [report.v_h1], [report.v_h2], ds_samples=2001)[0])
    best, v1, v2 = brute_force_best(p, robot, (report.v_h1, report.v_h2))
    assert chosen >= best - 1e-4, (
        f'chosen V_h1, V_h2 = {report.v_h1:.5f}, {report.v_h2:.5f} give {chosen:.6f} m; '
        f'{v1:.5f}, {v2:.5f} give {best:.6f} m')


@pytest.mark.parametrize('changes', [{}, {'double_support_duration': 0.2, 'hip_height': 0.54}])
@pytest.mark.parametrize('robot_name', ['paper', 'rabbit'])
def test_report_margin_is_the_exact_margin_of_the_chosen_pair(robot_name, changes):
    """The report's margin is the exact ZMP's margin of its V_h1, V_h2 (1e-6 m)."""
    robot = load_robot(robot_name)
    p = GaitParameters.from_mapping(changes, default_parameters())
    report = synthesize(p, robot).report
    exact = exact_margins(p, robot, [report.v_h1], [report.v_h2], ds_samples=2001)[0]
    assert report.stability_margin == pytest.approx(exact, abs=1e-6)


@pytest.mark.parametrize('changes', [{}, {'double_support_duration': 0.2, 'hip_height': 0.54}])
@pytest.mark.parametrize('robot_name', ['paper', 'rabbit'])
def test_search_table_zmp_equals_the_exact_zmp(robot_name, changes):
    """The tabulated ZMP of the search gives the exact margin to 1e-6 m over its domain.

    Domain: every reachable pair of a 0.05 m/s grid over [0, 3]^2 and of a 1e-3 m/s grid
    +/-0.05 m/s around the chosen pair, at the search's SEARCH_SAMPLES instants. Where the
    ZMP is more than S_L/2 outside the support segment (a vertical force near zero can
    put it kilometres away) the table need only agree that the margin is negative: such
    a pair can never be chosen.
    """
    robot = load_robot(robot_name)
    p = GaitParameters.from_mapping(changes, default_parameters())
    report = synthesize(p, robot).report
    coarse = np.linspace(0.0, 3.0, 61)
    local1 = report.v_h1 + np.linspace(-0.05, 0.05, 101)
    local2 = report.v_h2 + np.linspace(-0.05, 0.05, 101)
    pairs = np.concatenate([np.stack(np.meshgrid(a, b, indexing='ij'), -1).reshape(-1, 2)
                            for a, b in ((coarse, coarse), (local1, local2))])
    swing = solve_swing(p.step_length, p.single_support_duration, p.swing_clearance,
                        p.swing_clearance_x)
    with np.errstate(all='ignore'):
        table = MarginSearch(p, robot, swing).margins(pairs[:, 0], pairs[:, 1])
    exact = exact_margins(p, robot, pairs[:, 0], pairs[:, 1], ds_samples=SEARCH_SAMPLES,
                          ss_samples=25)
    both = np.isfinite(table) & np.isfinite(exact)
    assert np.count_nonzero(both) > 1000
    near = both & (exact > -p.step_length / 2)
    assert np.count_nonzero(near) > 100
    assert np.max(np.abs(table[near] - exact[near])) <= 1e-6
    assert np.all(table[both & ~near] < 0.0)
