"""The ~/report payload (gait/report_payload.py): encode and decode are inverse.

The report travels as text key/values and is read back in one place; these tests hold
decode(encode(x)) == x for the synthesis report the server sends and for generated
mappings, and show that what could not be read back is refused by name.
"""

from diagnostic_msgs.msg import KeyValue
from hypothesis import given, strategies as st
import pytest

from biped_gait.gait import report_payload
from biped_gait.gait.parameters import default_parameters
from biped_gait.gait.synthesis import synthesize
from biped_gait.ros.conversions import report_array

_KEYS = st.text(st.characters(codec='ascii', categories=('L', 'N'), include_characters='_'),
                min_size=1, max_size=8)
_STRINGS = st.text(max_size=12).filter(
    lambda s: ', ' not in s and isinstance(report_payload._scalar(s), str))
_SCALARS = st.one_of(st.booleans(), st.integers(-10 ** 20, 10 ** 20),
                     st.floats(allow_nan=False), _STRINGS)
_LEAVES = st.one_of(_SCALARS, st.lists(_SCALARS, min_size=2, max_size=5))
_MAPPINGS = st.recursive(st.dictionaries(_KEYS, _LEAVES, min_size=1, max_size=4),
                         lambda inner: st.dictionaries(_KEYS, st.one_of(_LEAVES, inner),
                                                       min_size=1, max_size=4), max_leaves=12)


@given(_MAPPINGS)
def test_decode_inverts_encode(values):
    """Any mapping of numbers, bools, strings and lists that encode accepts comes back."""
    assert report_payload.decode(report_payload.encode(values)) == values


def _server_report():
    params = default_parameters()
    values = dict(synthesize(params).report.as_dict())
    values['requested'] = params.as_dict()
    values['stream'] = {'switch_tick': 'on start', 'switch_stamp_ns': '', 'control_rate': 500,
                        'horizon': 10, 'cycle_ticks': 350, 'periodic': True}
    return values


def test_the_server_report_comes_back_from_the_diagnostic_array():
    """report_array's KeyValues decode to the report, the request and the switch."""
    values = _server_report()
    msg = report_array(5, {k: v for k, v in values.items() if k not in ('requested', 'stream')},
                       values['requested'], values['stream'], 'biped')
    assert all(isinstance(kv, KeyValue) for kv in msg.status[0].values)
    assert report_payload.decode(msg.status[0].values) == values


def test_the_text_of_the_report_is_what_readers_of_the_bag_see():
    """Floats in full precision, sequences joined by ', ', 'auto' as itself."""
    pairs = dict(report_payload.encode(_server_report()))
    assert float(pairs['parameters.step_length']) == 0.72
    assert pairs['requested.hip_velocity_start'] == 'auto'
    assert len(pairs['swing.a'].split(', ')) == 4
    assert pairs['stream.periodic'] == 'True'


@pytest.mark.parametrize('values, words', [
    ({'a': '1.5'}, "a='1.5'"), ({'a': 'True'}, "a='True'"), ({'a': 'x, y'}, "a='x, y'"),
    ({'s': {'b': [1.0]}}, 's.b: a sequence needs at least 2'), ({'a.b': 1}, "'a.b'"),
    ({'': 1}, "''"), ({'a': None}, 'a=None'), ({'a': [[1, 2], [3, 4]]}, 'a=[1, 2]')])
def test_what_could_not_be_read_back_is_refused_by_name(values, words):
    """Ambiguous strings, short sequences, dotted keys, other types: ValueError naming it."""
    with pytest.raises(ValueError) as err:
        report_payload.encode(values)
    assert words in str(err.value)


@pytest.mark.parametrize('pairs', [[('a', '1'), ('a.b', '2')], [('a.b', '1'), ('a', '2')],
                                   [('a..b', '1')]])
def test_conflicting_keys_are_refused(pairs):
    """A key that is both a value and a mapping, or has an empty part: ValueError."""
    with pytest.raises(ValueError, match='report key'):
        report_payload.decode(pairs)
