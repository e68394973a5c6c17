"""The gait-parameter options shared by the ``biped-gait`` subcommands.

``--params-file`` (a ROS 2 params file), ``--set NAME=VALUE`` (repeatable) and
``--robot``: :func:`add_parameter_arguments` declares them on a subparser,
:func:`parameters_from_args` turns the parsed options into a
:class:`~biped_gait.gait.parameters.GaitParameters` (the defaults, then the file, then
each ``--set`` in order).
"""

import argparse

from biped_gait.gait.parameters import (default_parameters, GaitParameters, PARAMETER_SPECS,
                                        parse_value, read_parameter_file)


def add_parameter_arguments(parser: argparse.ArgumentParser, what: str = 'parameter') -> None:
    """Declare ``--params-file``, ``--set`` and ``--robot`` on ``parser``.

    Args:
        parser: a (sub)parser.
        what: what ``--set`` overrides, for its help text (e.g. 'base parameter').
    """
    parser.add_argument('--params-file', help='ROS 2 params file (gait_server: ros__parameters)')
    parser.add_argument('--set', action='append', metavar='NAME=VALUE',
                        help=f'override one {what} (repeatable); names: '
                        + ', '.join(PARAMETER_SPECS))
    parser.add_argument('--robot', default=None,
                        help="robot name or YAML path (default 'paper')")


def parameters_from_args(args: argparse.Namespace) -> GaitParameters:
    """The gait parameters of the options of :func:`add_parameter_arguments`.

    Raises:
        argparse.ArgumentTypeError: a ``--set`` item without '='.
        UnknownParameterError: a ``--set`` name that is not a gait parameter.
        InvalidParameterError: a value that is not a number (or 'auto' where allowed),
            or out of its limits.
    """
    params = default_parameters()
    if args.params_file:
        params = GaitParameters.from_mapping(read_parameter_file(args.params_file), params)
    changes = {}
    for item in args.set or []:
        name, sep, value = item.partition('=')
        if not sep:
            raise argparse.ArgumentTypeError(f'--set expects NAME=VALUE, got {item!r}')
        changes[name.strip()] = parse_value(name.strip(), value)
    return GaitParameters.from_mapping(changes, params)
