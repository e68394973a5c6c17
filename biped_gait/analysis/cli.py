"""Command line ``biped-gait``: synthesize, figures, sweep, stability (``python -m biped_gait``).

Exit status 0 on success, 2 when the parameters are invalid or infeasible (the
validation message goes to stderr), 1 on other errors.
"""

import argparse
import json
import sys
from typing import List, Optional

from biped_gait.analysis.command_line import add_parameter_arguments, parameters_from_args
from biped_gait.analysis.figures import write_figures
from biped_gait.analysis.sweep_cli import add_sweep_parser
from biped_gait.exceptions import BipedGaitError
from biped_gait.gait.parameters import PARAMETER_SPECS
from biped_gait.gait.synthesis import GaitReport, synthesize
from biped_gait.model.robot import load_robot
from biped_gait.sim.controller import ControllerGains
from biped_gait.sim.stability import analyse


def format_report(report: GaitReport) -> str:
    """Human-readable report of a synthesised gait."""
    r = report
    lines = [
        'biped_gait: synthesised gait',
        f'  T_m                   {r.t_m:10.4f} s',
        f'  V_h1 / V_h2           {r.v_h1:10.4f} / {r.v_h2:.4f} m/s',
        f'  stability margin      {r.stability_margin:10.4f} m  (upper bound S_L/4 = '
        f'{r.parameters["step_length"] / 4:.4f} m)',
        f'  mean speed            {r.mean_speed:10.4f} m/s',
        f'  impact velocity jump  {r.impact_velocity_jump:10.3g} rad/s',
        f'  peak joint torque     {r.peak_joint_torque:10.3f} N m',
        f'  max friction ratio    {r.max_friction_ratio:10.4f}  (mu = '
        f'{r.parameters["friction_coefficient"]:g})',
        f'  min normal force      {r.min_normal_force:10.2f} N',
        f'  mechanical work       {r.mechanical_work:10.3f} J per step',
        f'  cost of transport     {r.cost_of_transport:10.4f}',
        '  peak powers [W]       ' + ', '.join(f'{k} {v:.1f}' for k, v in r.peak_powers.items()),
        '  peak torques          ' + ', '.join(
            f'{k} {v:.2f}' for k, v in r.peak_torques.items()),
        '  swing x_a(t) a = ' + ', '.join(f'{c:.6g}' for c in r.swing_a),
        '  swing y_a(t) b = ' + ', '.join(f'{c:.6g}' for c in r.swing_b),
        '  hip x_hs(t)  c = ' + ', '.join(f'{c:.6g}' for c in r.hip_c),
        '  hip x_hd(t)  d = ' + ', '.join(f'{c:.6g}' for c in r.hip_d),
        '  parameters:',
    ]
    for name, value in r.parameters.items():
        spec = PARAMETER_SPECS[name]
        auto = ' (auto)' if name in r.chosen else ''
        lines.append(f'    {name:26s} {value:<10.6g} {spec.unit:4s} ({spec.symbol}){auto}'
                     if not isinstance(value, str) else f'    {name:26s} {value}')
    return '\n'.join(lines)


def _cmd_synthesize(args: argparse.Namespace) -> int:
    result = synthesize(parameters_from_args(args), load_robot(args.robot))
    if args.json:
        print(json.dumps(result.report.as_dict(), indent=2))
    else:
        print(format_report(result.report))
    return 0


def _cmd_figures(args: argparse.Namespace) -> int:
    result = synthesize(parameters_from_args(args), load_robot(args.robot))
    for path in write_figures(result.gait, args.out):
        print(path)
    return 0


def _cmd_stability(args: argparse.Namespace) -> int:
    result = synthesize(parameters_from_args(args), load_robot(args.robot))
    r = analyse(result.gait, ControllerGains(kp=args.kp, kd=args.kd))
    out = {'stable': bool(r.stable), 'spectral_radius': r.spectral_radius,
           'eigenvalue_moduli': [float(abs(v)) for v in r.eigenvalues],
           'eigenvalues': [[float(v.real), float(v.imag)] for v in r.eigenvalues],
           'fixed_point_residual': r.residual, 'plan_deviation': r.plan_deviation,
           'kp': args.kp, 'kd': args.kd}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f'Poincare return map (section {0.02:g} s after each step start), '
              f'kp={args.kp:g}, kd={args.kd:g}:')
        print(f'  orbit {"STABLE" if r.stable else "UNSTABLE"}: spectral radius '
              f'{r.spectral_radius:.4g}')
        print('  |eigenvalues|: ' + ', '.join(f'{abs(v):.3g}' for v in r.eigenvalues))
        print(f'  fixed point residual {r.residual:.2g}, deviation from the plan '
              f'{r.plan_deviation:.3g} (rad, rad/s)')
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``biped-gait``."""
    parser = argparse.ArgumentParser(prog='biped-gait', description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest='command', required=True)

    p_syn = sub.add_parser('synthesize', help='synthesise a gait and print its report')
    add_parameter_arguments(p_syn)
    p_syn.add_argument('--json', action='store_true', help='print one JSON object')
    p_syn.set_defaults(func=_cmd_synthesize)
    p_fig = sub.add_parser('figures', help="write the paper's figures 3-6 and more as PNG")
    add_parameter_arguments(p_fig)
    p_fig.add_argument('--out', default='figures', help='output directory')
    p_fig.set_defaults(func=_cmd_figures)
    p_stab = sub.add_parser('stability', help='Poincare return map of the simulated '
                            'closed loop: fixed point and eigenvalues (|lambda| < 1: stable)')
    add_parameter_arguments(p_stab)
    p_stab.add_argument('--kp', type=float, default=2500.0, help='PD gain [1/s^2]')
    p_stab.add_argument('--kd', type=float, default=100.0, help='PD gain [1/s]')
    p_stab.add_argument('--json', action='store_true', help='print one JSON object')
    p_stab.set_defaults(func=_cmd_stability)
    add_sweep_parser(sub)
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point of ``biped-gait``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except argparse.ArgumentTypeError as err:
        print(f'biped-gait: error: {err}', file=sys.stderr)
        return 2
    except BipedGaitError as err:
        print(f'biped-gait: {type(err).__name__}: {err}', file=sys.stderr)
        return 2
    except (OSError, ValueError, RuntimeError) as err:
        print(f'biped-gait: error: {err}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(main())
