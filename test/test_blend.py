"""The one blend of biped_gait (gait/blend.py): exact ends, C2 joins, consistent derivatives."""

import numpy as np
import pytest

from biped_gait.gait.blend import Blend, crossfade

T = 0.4


@pytest.fixture(scope='module')
def blend():
    """A blend of a random 6-vector difference with random rate and curvature."""
    d0, d1, d2 = np.random.default_rng(7).normal(size=(3, 6))
    return Blend(T, d0, d1, d2)


def _sources():
    """Two moving sources (pos, vel, acc) of time [s]: a sine and a quadratic, 3 columns."""
    omega = np.array([3.0, 5.0, 7.0])

    def old(t):
        return np.sin(omega * t), omega * np.cos(omega * t), -omega ** 2 * np.sin(omega * t)

    def new(t):
        c = np.array([0.2, -0.5, 1.0])
        return 1.0 + c * t * t, 2 * c * t, 2 * c
    return old, new


def _crossfaded(s):
    """The crossfade of :func:`_sources` at times ``s`` (N,), stacked (N, 3) each."""
    old, new = _sources()
    rows = [crossfade(x, T, old(x), new(x)) for x in s]
    return tuple(np.array([r[i] for r in rows]) for i in range(3))


def test_ends_are_exact(blend):
    """b, b', b'' are exactly (d0, d1, d2) at s <= 0 and exactly zero from s = T on."""
    d0, d1, d2 = blend.d0, blend.d1, blend.d2
    pos, vel, acc = blend.evaluate(np.array([-0.1, 0.0, T, T + 1e-3, 10.0]))
    for i in (0, 1):
        np.testing.assert_array_equal([pos[i], vel[i], acc[i]], [d0, d1, d2])
    for array in (pos, vel, acc):
        assert np.all(array[2:] == 0.0)


def test_derivatives_are_consistent(blend):
    """Central differences of b give b', of b' give b'' inside the blend."""
    h = 1e-6
    s = np.linspace(0.01, T - 0.01, 37)
    pos, vel, acc = blend.evaluate(s)
    plus, minus = blend.evaluate(s + h), blend.evaluate(s - h)
    np.testing.assert_allclose((plus[0] - minus[0]) / (2 * h), vel, atol=1e-6)
    np.testing.assert_allclose((plus[1] - minus[1]) / (2 * h), acc, atol=1e-5)


@pytest.mark.parametrize('end', ['start', 'end'])
def test_joins_are_c2(blend, end):
    """At s = 0 the blend continues the difference (d0, d1, d2); at s = T, zero; C2 at both.

    One-sided differences into the blend approach the values outside it: the gap of
    the value, rate and curvature shrinks as eps^3, eps^2 and eps (halving eps
    divides it by about 8, 4, 2).
    """
    d0, d1, d2 = blend.d0, blend.d1, blend.d2
    gaps = []
    for eps in (1e-2, 5e-3):
        if end == 'start':
            pos, vel, acc = blend.evaluate(np.array([eps]))
            outside = (d0 + d1 * eps + 0.5 * d2 * eps ** 2, d1 + d2 * eps, d2)
        else:
            pos, vel, acc = blend.evaluate(np.array([T - eps]))
            outside = (0.0, 0.0, 0.0)
        gaps.append([np.abs(pos[0] - outside[0]).max(), np.abs(vel[0] - outside[1]).max(),
                     np.abs(acc[0] - outside[2]).max()])
    ratio = np.array(gaps[0]) / np.array(gaps[1])
    np.testing.assert_allclose(ratio, [8.0, 4.0, 2.0], rtol=0.1)


def test_columns_are_independent():
    """Each column of a blend is the blend of that column alone."""
    rng = np.random.default_rng(3)
    d0, d1, d2 = rng.normal(size=(3, 4))
    s = np.linspace(0.0, T, 11)
    together = Blend(T, d0, d1, d2).evaluate(s)
    for j in range(4):
        alone = Blend(T, d0[j:j + 1], d1[j:j + 1], d2[j:j + 1]).evaluate(s)
        for a, b in zip(together, alone):
            np.testing.assert_allclose(a[:, j], b[:, 0], rtol=1e-12, atol=1e-12)


def test_crossfade_ends_are_exact():
    """The crossfade is the old source until it starts and the new one from T on."""
    old, new = _sources()
    for s in (-0.2, 0.0):
        np.testing.assert_array_equal(crossfade(s, T, old(s), new(s)), old(s))
    for s in (T, T + 0.3):
        np.testing.assert_array_equal(crossfade(s, T, old(s), new(s)), new(s))


def test_crossfade_derivatives_are_consistent():
    """Central differences of the crossfaded position and velocity give its velocity, acc."""
    h = 1e-6
    s = np.linspace(0.01, T - 0.01, 23)
    pos, vel, acc = _crossfaded(s)
    plus, minus = _crossfaded(s + h), _crossfaded(s - h)
    np.testing.assert_allclose((plus[0] - minus[0]) / (2 * h), vel, atol=1e-6)
    np.testing.assert_allclose((plus[1] - minus[1]) / (2 * h), acc, atol=1e-5)


@pytest.mark.parametrize('end', ['start', 'end'])
def test_crossfade_joins_are_c2(end):
    """The crossfade meets the old source at 0 and the new at T with value, rate, curvature.

    The gaps shrink as eps^3, eps^2, eps (see :func:`test_joins_are_c2`).
    """
    old, new = _sources()
    gaps = []
    for eps in (1e-2, 5e-3):
        s = eps if end == 'start' else T - eps
        mixed = crossfade(s, T, old(s), new(s))
        outside = old(s) if end == 'start' else new(s)
        gaps.append([np.abs(m - o).max() for m, o in zip(mixed, outside)])
    ratio = np.array(gaps[0]) / np.array(gaps[1])
    np.testing.assert_allclose(ratio, [8.0, 4.0, 2.0], rtol=0.15)


def test_crossfade_of_a_constant_difference_is_the_blend_of_it():
    """One mechanism: two sources a fixed d0 apart cross-fade as the new one plus Blend(d0)."""
    old, new = _sources()
    d0 = np.array([0.3, -1.2, 0.7])
    s = np.linspace(0.0, T + 0.1, 29)
    offset = Blend(T, d0).evaluate(s)
    for i, x in enumerate(s):
        n = new(x)
        mixed = crossfade(x, T, (n[0] + d0, n[1], n[2]), n)
        for k in range(3):
            np.testing.assert_allclose(mixed[k], n[k] + offset[k][i], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize('duration', [0.0, -1.0, float('nan'), float('inf')])
def test_bad_duration_is_refused(duration):
    """A duration that is not a finite positive number of seconds is a clear error."""
    with pytest.raises(ValueError, match='blend duration'):
        Blend(duration, np.zeros(3))
    with pytest.raises(ValueError, match='blend duration'):
        crossfade(0.1, duration, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0))


def test_rate_of_another_shape_is_refused():
    """d1 must have the shape of d0."""
    with pytest.raises(ValueError, match='d1'):
        Blend(T, np.zeros(3), np.zeros(2))
