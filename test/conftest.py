"""Shared fixtures of the test suite."""

import pytest

from biped_gait.parameters import default_parameters
from biped_gait.robot import load_robot
from biped_gait.synthesis import synthesize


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
