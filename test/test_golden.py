"""Golden regression: the paper's gait's key numbers, stored once in golden/.

A change of any of them is a change of the method's output and must be made on
purpose: regenerate with ``python test/test_golden.py --regenerate`` and say why
in the commit message.
"""

import json
from pathlib import Path
import sys

import pytest

GOLDEN = Path(__file__).parent / 'golden' / 'paper_gait.json'
KEYS = ('T_m', 'V_h1', 'V_h2', 'stability_margin', 'mean_speed', 'peak_joint_torque',
        'max_friction_ratio', 'cost_of_transport')


def _current() -> dict:
    from biped_gait.parameters import default_parameters
    from biped_gait.synthesis import synthesize
    report = synthesize(default_parameters()).report.as_dict()
    return {**{k: report[k] for k in KEYS}, 'swing': report['swing'], 'hip': report['hip']}


@pytest.fixture(scope='module')
def golden():
    """The stored numbers."""
    return json.loads(GOLDEN.read_text())


@pytest.fixture(scope='module')
def current():
    """The numbers the code gives now."""
    return _current()


@pytest.mark.parametrize('key', KEYS)
def test_scalar_unchanged(golden, current, key):
    """Each key number equals the stored one to 1e-9 (relative)."""
    assert current[key] == pytest.approx(golden[key], rel=1e-9, abs=1e-12)


@pytest.mark.parametrize('group, name', [('swing', 'a'), ('swing', 'b'), ('hip', 'c'),
                                         ('hip', 'd')])
def test_coefficients_unchanged(golden, current, group, name):
    """Every polynomial coefficient equals the stored one (abs 1e-9)."""
    assert current[group][name] == pytest.approx(golden[group][name], abs=1e-9)


if __name__ == '__main__' and '--regenerate' in sys.argv:
    GOLDEN.write_text(json.dumps(_current(), indent=2) + '\n')
    print(f'wrote {GOLDEN}')
