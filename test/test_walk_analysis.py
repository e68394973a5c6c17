"""The bag analysis of the main job against closed forms of the plan."""

import numpy as np
import pytest

from biped_gait.analysis.walk_analysis import crop, planned_touchdowns, WalkRecord
from biped_gait.gait.parameters import default_parameters
from biped_gait.gait.synthesis import synthesize
from biped_gait.model.robot import load_robot


@pytest.mark.parametrize('rate', [500.0, 1000.0, 333.0])
def test_planned_touchdowns_are_at_the_end_of_single_support(rate):
    """From the sampled plan: touchdowns at T_S + k (T_S + T_D) (gait time 0 = step start)."""
    params = default_parameters()
    gait = synthesize(params).gait
    t = np.arange(0.0, 3.0, 1.0 / rate)
    found = planned_touchdowns(t, gait.sample(t).positions, load_robot('paper'))
    t_s, t_d = params.single_support_duration, params.double_support_duration
    expected = t_s + np.arange(len(found)) * (t_s + t_d)
    assert len(found) == 4
    np.testing.assert_allclose(found, expected, atol=1e-6)


def test_crop_keeps_what_was_recorded_up_to_the_end():
    """Every series and the events are cut at ``end``; other fields stay."""
    t = np.arange(10) * 0.1
    series = {name: t.copy() for name in ('plan_t', 'sim_t', 'tracking_t', 'zmp_t',
                                          'zmp_plan_t', 'grf_t', 'base_t')}
    values = {'plan_q': np.ones((10, 6)), 'plan_effort': np.ones((10, 6)),
              'sim_q': np.ones((10, 6)), 'sim_effort': np.ones((10, 6)),
              'tracking_q': np.ones((10, 6)), 'zmp_x': t.copy(), 'zmp_plan_x': t.copy(),
              'grf_left': np.ones((10, 2)), 'grf_right': np.ones((10, 2)),
              'base': np.ones((10, 3))}
    events = [{'kind': 'touchdown', 'stamp_ns': str(int(s * 1e9))} for s in (0.2, 0.6)]
    record = WalkRecord(**series, **values, events=events, recorder={'dropped': '0'},
                        counts={'/a': 10}, report={})
    cropped = crop(record, 0.45)
    assert np.array_equal(cropped.sim_t, t[:5]) and cropped.grf_left.shape == (5, 2)
    assert np.array_equal(cropped.zmp_plan_x, t[:5])
    assert cropped.events == events[:1] and cropped.counts == {'/a': 10}
