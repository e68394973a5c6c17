"""The demo's cross-check of its own plan against the server's recorded report."""

import pytest

pytest.importorskip('rclpy')

from biped_gait.gait.parameters import default_parameters  # noqa: E402
from biped_gait.gait.synthesis import synthesize  # noqa: E402
from biped_gait.ros.demo import CROSS_CHECKED, plan_mismatches  # noqa: E402


@pytest.fixture(scope='module')
def plan():
    """The report of the default gait."""
    return synthesize(default_parameters()).report.as_dict()


def test_a_report_agrees_with_itself(plan):
    """The same report gives no failure."""
    assert plan_mismatches(plan, dict(plan)) == []


@pytest.mark.parametrize('key', CROSS_CHECKED)
def test_a_changed_value_is_named(plan, key):
    """A served value off by 1e-6 relative is a failure that names the value."""
    served = dict(plan, **{key: plan[key] * (1 + 1e-6)})
    failures = plan_mismatches(plan, served)
    assert len(failures) == 1 and key in failures[0]


def test_a_missing_value_is_named(plan):
    """A served report without the margin is a failure that names it."""
    served = {k: v for k, v in plan.items() if k != 'stability_margin'}
    assert any('stability_margin' in f for f in plan_mismatches(plan, served))


def test_no_recorded_report_is_a_failure(plan):
    """An empty served report (not recorded) is a failure."""
    assert plan_mismatches(plan, {}) != []
