"""Metrics: hand-computed values, angle wrapping, NEES statistics, chi-square bands, gains."""
from __future__ import annotations

import math

import numpy as np
import pytest
from relloc_ros.core.errors import ConfigError
from relloc_ros.eval import (
    chi2_bounds, fraction_inside, gain_spread, heading_rmse, interpolate_truth, metrics, nees,
    position_rmse, state_errors)
from scipy import stats

NS = 1_000_000_000


def test_errors_and_rmse_hand_computed() -> None:
    truth = np.array([[1.0, 2.0, 2.0, 0.1], [0.0, 0.0, 0.0, -0.1], [3.0, 0.0, 4.0, 0.0]])
    est = np.array([[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
    e = state_errors(truth, est)
    np.testing.assert_allclose(e, truth, atol=1e-15)
    # |e_p|^2 = 9, 0, 25.
    assert position_rmse(e) == pytest.approx(math.sqrt(34.0 / 3.0))
    assert heading_rmse(e) == pytest.approx(math.sqrt(0.02 / 3.0))
    assert position_rmse(e[:1]) == pytest.approx(3.0)


def test_heading_error_wraps() -> None:
    e = state_errors(np.array([[0.0, 0.0, 0.0, 3.1]]), np.array([[0.0, 0.0, 0.0, -3.1]]))
    assert e[0, 3] == pytest.approx(6.2 - 2 * math.pi)
    assert e[0, 3] == pytest.approx(-0.0832, abs=1e-4)
    e = state_errors(np.array([[0.0, 0.0, 0.0, -3.1]]), np.array([[0.0, 0.0, 0.0, 3.1]]))
    assert e[0, 3] == pytest.approx(2 * math.pi - 6.2)
    assert heading_rmse(e) == pytest.approx(2 * math.pi - 6.2)


def test_shape_errors() -> None:
    with pytest.raises(ConfigError, match='shape'):
        state_errors(np.zeros((2, 4)), np.zeros((3, 4)))
    with pytest.raises(ConfigError, match='shape'):
        position_rmse(np.zeros((2, 3)))
    with pytest.raises(ConfigError):
        heading_rmse(np.zeros((0, 4)))


def test_nees_hand_computed() -> None:
    e = np.array([[1.0, 2.0, 0.0, 0.5], [0.0, 0.0, 3.0, 0.0]])
    p = np.stack([np.diag([1.0, 4.0, 1.0, 0.25]), np.diag([2.0, 2.0, 9.0, 1.0])])
    np.testing.assert_allclose(nees(e, p), [1.0 + 1.0 + 0.0 + 1.0, 1.0])
    np.testing.assert_allclose(nees(e, p, dims=slice(0, 3)), [2.0, 1.0])
    np.testing.assert_allclose(nees(e, p, dims=[3]), [1.0, 0.0])
    # Correlated 2x2 block: e = [1, 1], P = [[2, 1], [1, 2]] -> e^T P^-1 e = 2/3.
    p2 = np.eye(4)[None].repeat(1, axis=0)
    p2[0, :2, :2] = [[2.0, 1.0], [1.0, 2.0]]
    assert nees(np.array([[1.0, 1.0, 0.0, 0.0]]), p2, dims=[0, 1])[0] == pytest.approx(2 / 3)


def test_nees_of_gaussian_sample_averages_dof() -> None:
    rng = np.random.default_rng(42)
    n = 20000
    a = rng.normal(size=(n, 4, 4))
    p = a @ np.swapaxes(a, 1, 2) + 0.1 * np.eye(4)
    e = (np.linalg.cholesky(p) @ rng.normal(size=(n, 4, 1)))[:, :, 0]
    for dims, dof in ((None, 4), (slice(0, 3), 3), ([3], 1), ([0, 2], 2)):
        v = nees(e, p, dims=dims)
        lo, hi = chi2_bounds(dof, n, 0.999)
        assert lo < float(np.mean(v)) < hi
        assert fraction_inside(v, dof, 0.95) == pytest.approx(0.95, abs=0.01)
    # Overconfident covariances (half the true size) double the NEES.
    assert np.mean(nees(e, 0.5 * p)) == pytest.approx(8.0, rel=0.05)


def test_nees_rejects_bad_covariance() -> None:
    e = np.zeros((1, 4))
    not_pd = np.diag([1.0, -1.0, 1.0, 1.0])[None]
    with pytest.raises(ConfigError, match='positive definite'):
        nees(e, not_pd)
    singular = np.diag([1.0, 0.0, 1.0, 1.0])[None]
    with pytest.raises(ConfigError, match='positive definite'):
        nees(e, singular)
    asym = np.eye(4)[None].copy()
    asym[0, 0, 1] = 0.5
    with pytest.raises(ConfigError, match='symmetric'):
        nees(e, asym)
    with pytest.raises(ConfigError, match='finite'):
        nees(e, np.full((1, 4, 4), np.nan))
    # Only the selected block has to be SPD.
    assert nees(e, not_pd, dims=[0, 2, 3])[0] == 0.0
    with pytest.raises(ConfigError, match='dims'):
        nees(e, np.eye(4)[None], dims=[0, 4])
    with pytest.raises(ConfigError, match='dims'):
        nees(e, np.eye(4)[None], dims=[1, 1])
    with pytest.raises(ConfigError, match='shape'):
        nees(e, np.eye(4))


def test_chi2_bounds() -> None:
    lo, hi = chi2_bounds(1, 1, 0.95)
    assert lo == pytest.approx(0.000982, rel=1e-3)
    assert hi == pytest.approx(5.0239, rel=1e-4)
    lo, hi = chi2_bounds(4, 50, 0.95)
    assert lo == pytest.approx(stats.chi2.ppf(0.025, 200) / 50)
    assert hi == pytest.approx(stats.chi2.ppf(0.975, 200) / 50)
    widths = []
    for n in (1, 10, 100, 1000):
        lo, hi = chi2_bounds(4, n, 0.95)
        assert lo < 4.0 < hi
        widths.append(hi - lo)
    assert widths == sorted(widths, reverse=True)
    assert widths[-1] < 0.1 * widths[0]
    with pytest.raises(ConfigError, match='dof'):
        chi2_bounds(0, 10)
    with pytest.raises(ConfigError, match='n_runs'):
        chi2_bounds(4, 0)
    with pytest.raises(ConfigError, match='prob'):
        chi2_bounds(4, 10, 1.0)


def test_fraction_inside() -> None:
    bound = metrics.chi2_quantile(0.95, 3)  # (held to scipy's below)
    v = np.array([0.0, bound, bound + 1e-9, np.inf, np.nan])
    assert fraction_inside(v, 3) == pytest.approx(0.5)
    with pytest.raises(ConfigError):
        fraction_inside(np.array([np.nan]), 3)


def test_gain_spread_converging_and_not() -> None:
    t = np.arange(0.0, 30.0 + 1e-9, 0.01)
    stamps = 1_700_000_000 * NS + np.round(t * NS).astype(np.int64)
    converging = np.empty((t.size, 4, 3))
    moving = np.empty((t.size, 4, 3))
    for i in range(4):
        for j in range(3):
            converging[:, i, j] = (i + j) + (1 + i) * np.exp(-t)
            moving[:, i, j] = 0.1 * j + 0.01 * np.sin(t + i)
    # The largest entry (i = 3) moves by 4 (e^-25 - e^-30) over the last 5 s.
    assert gain_spread(stamps, converging) == pytest.approx(4 * (math.exp(-25) - math.exp(-30)))
    assert gain_spread(stamps, converging) < 1e-9
    # A sine of amplitude 0.01 over 5 s (more than pi/2 of a period): spread close to 0.02.
    assert 0.01 < gain_spread(stamps, moving) <= 0.02
    # A shorter window sees less movement.
    assert gain_spread(stamps, converging, window_s=1.0) < gain_spread(stamps, converging)
    with pytest.raises(ConfigError, match='2 samples'):
        gain_spread(stamps[::1000], converging[::1000], window_s=5.0)
    with pytest.raises(ConfigError, match='shape'):
        gain_spread(stamps, converging[:-1])


def test_interpolation_across_the_seam() -> None:
    truth_ns = np.array([0, NS, 2 * NS], dtype=np.int64)
    truth = np.array([[0.0, 0.0, 0.0, 3.0], [1.0, 2.0, -1.0, -3.0], [1.0, 2.0, -1.0, -2.0]])
    q = np.array([0, NS // 4, 3 * NS // 4, NS, 3 * NS // 2, 2 * NS], dtype=np.int64)
    out = interpolate_truth(q, truth_ns, truth)
    step = 2 * math.pi - 6.0  # shortest arc from 3.0 to -3.0, through pi
    np.testing.assert_allclose(out[:, 3], [
        3.0, 3.0 + 0.25 * step, 3.0 + 0.75 * step - 2 * math.pi, -3.0, -2.5, -2.0], atol=1e-12)
    np.testing.assert_allclose(out[1, :3], [0.25, 0.5, -0.25])
    np.testing.assert_allclose(out[4, :3], [1.0, 2.0, -1.0])
    assert np.all((out[:, 3] >= -math.pi) & (out[:, 3] < math.pi))
    # Halfway through the seam lands on -pi (wrapped), not +pi.
    half = interpolate_truth(np.array([NS // 2]), truth_ns, truth)
    assert half[0, 3] == pytest.approx(-math.pi)


def test_interpolation_outside_is_nan_and_epoch_precise() -> None:
    t0 = 1_700_000_000 * NS
    truth_ns = np.array([t0, t0 + 10], dtype=np.int64)
    truth = np.array([[0.0, 0.0, 0.0, 0.0], [10.0, 0.0, 0.0, 1.0]])
    out = interpolate_truth(np.array([t0 - 1, t0 + 3, t0 + 11]), truth_ns, truth)
    assert np.all(np.isnan(out[0])) and np.all(np.isnan(out[2]))
    # 3 ns out of 10: exact despite stamps of about 1.7e18 ns.
    np.testing.assert_allclose(out[1], [3.0, 0.0, 0.0, 0.3], atol=1e-12)
    single = interpolate_truth(np.array([5, 6]), np.array([5]), truth[:1])
    np.testing.assert_array_equal(single[0], truth[0])
    assert np.all(np.isnan(single[1]))
    with pytest.raises(ConfigError, match='ascending'):
        interpolate_truth(np.array([0]), np.array([2, 1]), truth)
    with pytest.raises(ConfigError, match='nanoseconds'):
        interpolate_truth(np.array([0.5]), truth_ns, truth)


@pytest.mark.parametrize('dof', [1, 2, 3, 4, 7, 40, 400, 4000, 40000])
def test_chi2_quantile_matches_scipy(dof):
    for prob in (1e-6, 0.001, 0.025, 0.05, 0.3, 0.5, 0.95, 0.975, 0.999, 1.0 - 1e-6):
        ours = metrics.chi2_quantile(prob, dof)
        assert ours == pytest.approx(stats.chi2.ppf(prob, dof), rel=1e-11), (prob, dof)


def test_chi2_quantile_refuses_what_has_none():
    for prob, dof in ((0.0, 4), (1.0, 4), (0.5, 0), (math.nan, 4)):
        with pytest.raises(ConfigError):
            metrics.chi2_quantile(prob, dof)
