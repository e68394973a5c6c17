"""The paper's figures 3-6, plus torques and ground forces, drawn from a gait (PNG).

Fig. 3a x-t of the hip and both tips; 3b swing-tip path y-x; 4a/4b joint angles and
angular velocities over two steps; 5 CoM, hip and ZMP in double support with the
stability region; 6 stick diagram; plus joint torques and ground reaction forces
over a cycle. World frame x forward, y up [m]; times [s].
"""

from pathlib import Path
from types import ModuleType
from typing import List, Union

import numpy as np

from biped_gait.gait.gait import evaluate_step, Gait, GaitSamples
from biped_gait.model.joints import JOINT_NAMES, Phase
from biped_gait.model.kinematics import points

_RATE = 500.0


def pyplot() -> ModuleType:
    """``matplotlib.pyplot`` on the Agg backend (no display needed), imported on first use.

    matplotlib is imported here, not with this module: it takes a noticeable
    fraction of a second, which the commands that draw nothing should not pay.
    """
    import matplotlib                     # optional heavy dependency: only when drawing
    matplotlib.use('Agg')                 # before pyplot
    import matplotlib.pyplot as plt
    return plt


def _shade_double_support(ax, samples: GaitSamples) -> None:
    double = samples.phase == Phase.DOUBLE_SUPPORT
    edges = np.flatnonzero(np.diff(np.r_[0, double.astype(int), 0]))
    for start, stop in zip(edges[::2], edges[1::2]):
        ax.axvspan(samples.time[start], samples.time[stop - 1], color='0.9', lw=0)


def fig3a(gait: Gait, ax) -> None:
    """Horizontal displacement of hip and tips versus time (two steps)."""
    s = gait.sample_cycle(_RATE)
    _shade_double_support(ax, s)
    ax.plot(s.time, s.hip[:, 0], label='hip')
    ax.plot(s.time, s.left_tip[:, 0], label='left tip')
    ax.plot(s.time, s.right_tip[:, 0], '--', label='right tip')
    ax.set(xlabel='t [s]', ylabel='x [m]', title='Fig. 3a: x-t of hip and tips')
    ax.legend()


def fig3b(gait: Gait, ax) -> None:
    """Swing-tip path y versus x in the step frame."""
    t = np.linspace(0.0, gait.parameters.single_support_duration, 200)
    p = gait.swing.position(t)
    ax.plot(p[:, 0], p[:, 1])
    ax.plot([gait.parameters.swing_clearance_x], [gait.parameters.swing_clearance], 'o',
            label='(S_m, H_m)')
    ax.set(xlabel='x [m]', ylabel='y [m]', title='Fig. 3b: swing tip y-x')
    ax.set_aspect('equal', adjustable='datalim')
    ax.legend()


def leg_angles(samples: GaitSamples) -> np.ndarray:
    """Absolute angles (N, 5) of the physical links.

    Order: left shank, left thigh, torso, right thigh, right shank (the paper's
    theta_1..theta_5 in left stance).
    """
    right = samples.stance.astype(bool)[:, None]
    return np.where(right, samples.theta[:, ::-1], samples.theta)


def fig4(gait: Gait, ax_angle, ax_rate) -> None:
    """Absolute link angles and rates over two steps (left stance, then right)."""
    s = gait.sample_cycle(_RATE)
    for axis in (ax_angle, ax_rate):
        _shade_double_support(axis, s)
    names = ('left shank', 'left thigh', 'torso', 'right thigh', 'right shank')
    angles = leg_angles(s)
    rates = np.where(s.stance.astype(bool)[:, None], s.dtheta[:, ::-1], s.dtheta)
    for i, name in enumerate(names):
        ax_angle.plot(s.time, angles[:, i], label=f'{name} (theta_{i + 1} in left stance)')
        ax_rate.plot(s.time, rates[:, i], label=name)
    ax_angle.set(xlabel='t [s]', ylabel='[rad]', title='Fig. 4a: joint angles (absolute)')
    ax_rate.set(xlabel='t [s]', ylabel='[rad/s]', title='Fig. 4b: angular velocities')
    ax_angle.legend(fontsize='small')
    ax_rate.legend(fontsize='small')


def fig5(gait: Gait, ax) -> None:
    """CoM, hip and ZMP x in double support, with the stability region."""
    p = gait.parameters
    td = np.linspace(0.0, p.double_support_duration, 101)
    ev = evaluate_step(gait, p.single_support_duration + td)
    ax.fill_between(td, 0.0, p.step_length / 2, color='0.85', label='stability region')
    ax.plot(td, ev['com'][:, 0], label='CoM')
    ax.plot(td, ev['motion'].hip[:, 0], label='hip')
    ax.plot(td, ev['zmp'], label='ZMP')
    ax.set(xlabel='t in double support [s]', ylabel='x [m] (stance tip at 0)',
           title='Fig. 5: CoM, hip and ZMP in double support')
    ax.legend()


def fig6(gait: Gait, ax) -> None:
    """Stick diagram of one step: solid single support, dashed double support."""
    s = gait.sample(np.linspace(0.0, gait.step_duration, 15))
    pts = points(s.theta, gait.robot, s.stance_tip)
    chain = ['stance_tip', 'stance_knee', 'hip', 'swing_knee', 'swing_tip']
    for k in range(len(s)):
        style = '-' if s.phase[k] == Phase.SINGLE_SUPPORT else '--'
        xy = np.array([pts[name][k] for name in chain])
        ax.plot(xy[:, 0], xy[:, 1], style, color='C0', lw=1)
        torso = np.array([pts['hip'][k], pts['head'][k]])
        ax.plot(torso[:, 0], torso[:, 1], style, color='C1', lw=1)
    ax.axhline(0.0, color='k', lw=0.8)
    ax.set(xlabel='x [m]', ylabel='y [m]', title='Fig. 6: stick diagram')
    ax.set_aspect('equal', adjustable='datalim')


def fig_torques(gait: Gait, ax) -> None:
    """Joint torques over a cycle."""
    s = gait.sample_cycle(_RATE)
    _shade_double_support(ax, s)
    for j, name in enumerate(JOINT_NAMES):
        ax.plot(s.time, s.efforts[:, j], label=name)
    ax.set(xlabel='t [s]', ylabel='tau [N m]', title='Joint torques')
    ax.legend(fontsize='small', ncol=2)


def fig_grf(gait: Gait, ax_force, ax_ratio) -> None:
    """Ground reaction forces and friction ratio over a cycle."""
    s = gait.sample_cycle(_RATE)
    for axis in (ax_force, ax_ratio):
        _shade_double_support(axis, s)
    for name, f in (('left', s.grf_left), ('right', s.grf_right)):
        ax_force.plot(s.time, f[:, 0], label=f'{name} F_x')
        ax_force.plot(s.time, f[:, 1], label=f'{name} F_y')
        with np.errstate(divide='ignore', invalid='ignore'):
            ratio = np.where(f[:, 1] > 1e-6, np.abs(f[:, 0]) / f[:, 1], np.nan)
        ax_ratio.plot(s.time, ratio, label=f'{name} |F_x/F_y|')
    ax_ratio.axhline(gait.parameters.friction_coefficient, color='r', ls=':', label='mu')
    ax_force.set(xlabel='t [s]', ylabel='[N]', title='Ground reaction forces')
    ax_ratio.set(xlabel='t [s]', ylabel='[-]', title='Friction ratio')
    ax_force.legend(fontsize='small', ncol=2)
    ax_ratio.legend(fontsize='small')


def write_figures(gait: Gait, out: Union[str, Path]) -> List[Path]:
    """Write every figure as PNG into ``out``; return the paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = {
        'fig3a_x_t.png': (1, fig3a), 'fig3b_swing_path.png': (1, fig3b),
        'fig4_joint_angles_rates.png': (2, fig4), 'fig5_double_support_zmp.png': (1, fig5),
        'fig6_stick_diagram.png': (1, fig6), 'joint_torques.png': (1, fig_torques),
        'ground_reaction_forces.png': (2, fig_grf),
    }
    plt = pyplot()
    paths = []
    for name, (panels, draw) in jobs.items():
        fig, axes = plt.subplots(panels, 1, figsize=(8, 4 * panels), squeeze=False)
        draw(gait, *axes[:, 0])
        fig.tight_layout()
        fig.savefig(out / name, dpi=100)
        plt.close(fig)
        paths.append(out / name)
    return paths
