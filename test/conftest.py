"""Shared fixtures of the test suite."""

import pytest

from biped_gait.gait.parameters import default_parameters
from biped_gait.gait.synthesis import synthesize
from biped_gait.model.robot import load_robot


def _pin_hypothesis_examples() -> None:
    """Keep the numeric literals of biped_gait's source out of Hypothesis' examples.

    Hypothesis (6.13x on) mixes the constants of every loaded local module into the
    values it draws, so a derandomized property test would draw other examples
    whenever any source line changes, or another test file has loaded more modules
    first (test_validation's acceptance shares moved that way). With that pool empty
    the examples depend on each test alone. Private API: without it, nothing changes.
    """
    try:
        from hypothesis.internal.conjecture import providers
        from hypothesis.internal.constants_ast import Constants
    except ImportError:
        return
    if hasattr(providers, '_get_local_constants'):
        empty = Constants()
        providers._get_local_constants = lambda: empty


_pin_hypothesis_examples()


#: Robot presets the whole suite runs over: the paper's (Table I) and a RABBIT-like one.
ROBOTS = ('paper', 'rabbit')


@pytest.fixture(scope='session', params=ROBOTS)
def robot(request):
    """Return each preset five-link model in turn."""
    return load_robot(request.param)


@pytest.fixture(scope='session')
def params():
    """The paper's gait with the documented defaults."""
    return default_parameters()


@pytest.fixture(scope='session')
def result(params, robot):
    """The synthesised default gait and its report."""
    return synthesize(params, robot)


@pytest.fixture(scope='session')
def gait(result):
    """The synthesised default gait."""
    return result.gait
