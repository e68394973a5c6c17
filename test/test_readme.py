"""The README's tables agree with the code (parameters, defaults, ranges, topics)."""

from pathlib import Path
import re

from biped_gait.gait.parameters import default_parameters, PARAMETER_SPECS
from biped_gait.ros.conversions import STREAM_PARAMETERS

README = (Path(__file__).resolve().parent.parent / 'README.md').read_text()


def _row(name):
    match = re.search(rf'^\| `{name}` \|(.*)\|$', README, re.MULTILINE)
    assert match, f'{name} missing from the README parameter table'
    return [cell.strip() for cell in match.group(1).split('|')]


def test_every_gait_parameter_is_documented_with_its_range_and_default():
    """Each PARAMETER_SPECS entry has a README row with unit, symbol, range and default."""
    defaults = default_parameters().as_dict()
    for name, spec in PARAMETER_SPECS.items():
        unit, symbol, limits, default = _row(name)[:4]
        assert unit == spec.unit and symbol == spec.symbol
        assert limits.startswith(f'[{spec.minimum:g}, {spec.maximum:g}]')
        assert ('`auto`' in limits) == spec.auto
        value = defaults[name]
        assert default == (f'`{value}`' if isinstance(value, str) else f'{value:g}')


def test_stream_format_parameters_are_documented_with_their_values_and_default():
    """Each STREAM_PARAMETERS entry has a README row: its type, every value, its default."""
    for name, spec in STREAM_PARAMETERS.items():
        kind, values, default = _row(name)[:3]
        assert kind == ('string array' if spec.array else 'string')
        assert re.findall(r'`(\w+)`', values.split(';')[0]) == list(spec.choices)
        expected = f'[{", ".join(spec.default)}]' if spec.array else spec.default
        assert default == f'`{expected}`'


def test_documented_topics_exist_in_the_nodes():
    """Every topic and service the README lists appears in a node's source."""
    sources = ''.join(p.read_text() for p in
                      (Path(__file__).resolve().parent.parent / 'biped_gait' / 'ros').glob('*.py'))
    for name in ('~/synthesize', '~/validate', '~/start', '~/stop', 'joint_trajectory',
                 '~/gait', '~/zmp', '~/com', '~/report', '/robot_description', '~/markers',
                 '~/stream_stats', 'joint_states', '~/base_pose', '~/tracking', '~/events',
                 '~/reset', '/clock', '~/real_time_factor', '/diagnostics'):
        assert f'`{name}`' in README, name
        assert f"'{name}'" in sources, name
