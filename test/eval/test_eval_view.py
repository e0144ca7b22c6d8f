"""relloc_ros.eval.view: the ellipses, fans, sigmas and errors the live view streams."""
from __future__ import annotations

import math

import numpy as np
import pytest
from relloc_ros.core.errors import ConfigError
from relloc_ros.eval import metrics, view


def mahalanobis(points, center, cov):
    d = np.asarray(points)[:, :2] - np.asarray(center)[:2]
    return np.einsum('ni,ij,nj->n', d, np.linalg.inv(cov[:2, :2]), d)


def covariance(sx, sy, rho, sz=0.1, st=0.2):
    cov = np.diag([sx ** 2, sy ** 2, sz ** 2, st ** 2])
    cov[0, 1] = cov[1, 0] = rho * sx * sy
    return cov


@pytest.mark.parametrize('rho', [0.0, 0.6, -0.9])
def test_ellipse_points_lie_at_two_sigma(rho):
    cov = covariance(0.3, 0.1, rho)
    points = view.ellipse_points([1.0, -2.0], cov, n=40)
    assert points.shape == (41, 2)
    np.testing.assert_allclose(points[-1], points[0])
    np.testing.assert_allclose(mahalanobis(points, [1.0, -2.0], cov), 4.0, rtol=1e-12)
    # counter-clockwise: positive signed area (shoelace)
    x, y = points[:-1, 0], points[:-1, 1]
    area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    assert area > 0.0
    # the area of the k-sigma ellipse is pi k^2 sqrt(det P_xy) (the polygon slightly less)
    expected = math.pi * 4.0 * math.sqrt(np.linalg.det(cov[:2, :2]))
    assert 0.98 * expected < area < expected


def test_ellipse_of_a_diagonal_covariance_has_its_axes():
    points = view.ellipse_points([0.0, 0.0], covariance(0.5, 0.2, 0.0), n=4)
    # first point on the major axis (x here), then a quarter turn to the minor one
    np.testing.assert_allclose(np.abs(points[0]), [1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(np.abs(points[1]), [0.0, 0.4], atol=1e-12)


def test_a_flat_covariance_gives_a_segment_not_an_error():
    cov = covariance(0.5, 0.0, 0.0)
    cov[1, 1] = -1e-18  # rounding
    points = view.ellipse_points([0.0, 0.0], cov)
    assert np.all(np.isfinite(points))
    np.testing.assert_allclose(points[:, 1], 0.0, atol=1e-9)
    assert np.max(np.abs(points[:, 0])) == pytest.approx(1.0)


@pytest.mark.parametrize('bad', [
    {'center': [np.nan, 0.0]}, {'cov': np.full((4, 4), np.inf)}, {'cov': np.eye(3)},
    {'k': 0.0}, {'n': 2}])
def test_ellipse_refuses_bad_input(bad):
    args = {'center': [0.0, 0.0], 'cov': np.eye(4), 'k': 2.0, 'n': 8} | bad
    with pytest.raises(ConfigError):
        view.ellipse_points(args['center'], args['cov'], args['k'], args['n'])


def test_heading_wedge_spans_two_sigma_either_side():
    x = np.array([1.0, 2.0, 0.5, 3.0])  # near the +-pi seam
    fan = view.heading_wedge(x, 0.1, radius=0.5, n=11)
    assert fan.shape == (13, 2)
    np.testing.assert_allclose(fan[0], x[:2])
    np.testing.assert_allclose(fan[-1], x[:2])
    arc = fan[1:-1] - x[:2]
    np.testing.assert_allclose(np.linalg.norm(arc, axis=1), 0.5)
    angles = np.arctan2(arc[:, 1], arc[:, 0])
    offsets = [metrics.wrap_angles(a - x[3]) for a in angles]
    np.testing.assert_allclose(offsets, np.linspace(-0.2, 0.2, 11), atol=1e-12)


def test_heading_wedge_is_at_most_a_full_turn():
    fan = view.heading_wedge(np.zeros(4), 10.0, radius=1.0)
    np.testing.assert_allclose(fan[1], fan[-2], atol=1e-12)  # -pi and +pi: the same ray
    with pytest.raises(ConfigError):
        view.heading_wedge(np.zeros(4), -0.1, radius=1.0)


def test_sigmas():
    cov = covariance(0.2, 0.1, 0.5, sz=0.3, st=0.05)
    s = view.sigmas(cov)
    assert (s['x_m'], s['y_m'], s['z_m'], s['heading_rad']) == pytest.approx(
        (0.2, 0.1, 0.3, 0.05))
    assert s['heading_bound_rad'] == pytest.approx(0.1)
    values = np.linalg.eigvalsh(cov[:2, :2])
    assert s['ellipse_major_m'] == pytest.approx(2 * math.sqrt(values[1]))
    assert s['ellipse_minor_m'] == pytest.approx(2 * math.sqrt(values[0]))
    # the major axis: a point along it at the semi-axis length lies on the ellipse
    a = s['ellipse_angle_rad']
    assert -math.pi / 2 <= a < math.pi / 2
    tip = s['ellipse_major_m'] * np.array([[math.cos(a), math.sin(a)]])
    assert mahalanobis(tip, [0, 0], cov)[0] == pytest.approx(4.0)


def states(stamps_ns, offset=0.0):
    t = np.asarray(stamps_ns) * 1e-9
    return np.column_stack([t, 2 * t, np.full_like(t, 0.5), 3.0 + t]) + offset


def test_matcher_scores_against_the_interpolated_truth():
    m = view.TruthMatcher(window_s=2.0)
    truth_ns = np.arange(0, 1_000_000_001, 100_000_000)  # 10 Hz
    est_ns = np.array([150_000_000, 420_000_000, 777_000_000])
    est = states(est_ns, offset=0.01)
    got = []
    # live order: each estimate arrives before the truth sample after its stamp
    for t, x in zip(truth_ns, states(truth_ns)):
        got += m.add_truth(int(t), x)
        for k in np.flatnonzero((est_ns > t) & (est_ns < t + 100_000_000)):
            assert m.add_estimate(int(est_ns[k]), est[k]) == []
            assert m.pending == 1
    assert [e.stamp_ns for e in got] == est_ns.tolist()
    expected = metrics.state_errors(
        metrics.interpolate_truth(est_ns, truth_ns, states(truth_ns)), est)
    np.testing.assert_allclose([e.error for e in got], expected, atol=1e-12)
    first = got[0].as_dict()
    assert first['position_m'] == pytest.approx(0.01 * math.sqrt(3))
    assert first['heading_rad'] == pytest.approx(-0.01)
    assert m.unmatched == 0


def test_matcher_scores_at_once_what_the_truth_covers():
    m = view.TruthMatcher()
    for t in (0, 100, 200):
        m.add_truth(t, states([t])[0])
    (e,) = m.add_estimate(150, states([150])[0])
    np.testing.assert_allclose(e.error, 0.0, atol=1e-12)
    assert m.add_estimate(250, states([250])[0]) == [] and m.pending == 1


def test_matcher_forgets_what_the_truth_never_covers():
    m = view.TruthMatcher(window_s=1.0, max_pending=5)
    assert m.add_estimate(10, np.zeros(4)) == []
    m.add_truth(500, np.zeros(4))  # the truth starts after the estimate
    assert m.pending == 0 and m.unmatched == 1
    for k in range(8):  # no truth any more: the oldest drop out
        m.add_estimate(1000 + k, np.zeros(4))
    assert m.pending == 5 and m.unmatched == 4
    m.add_estimate(1000 + 2_000_000_000, np.zeros(4))  # the truth lags by more than 1 s
    assert m.pending == 1 and m.unmatched == 9


def test_matcher_starts_afresh_when_time_goes_back():
    m = view.TruthMatcher()
    m.add_truth(1000, np.zeros(4))
    m.add_estimate(1500, np.zeros(4))
    assert m.add_truth(900, np.ones(4)) == []  # a bag played again
    assert m.restarts == 1 and m.pending == 0 and m.unmatched == 1
    m.add_truth(2000, np.ones(4))
    (e,) = m.add_estimate(1500, np.full(4, 0.5))  # only the new time line's truth is used
    np.testing.assert_allclose(e.error, 0.5)


def test_matcher_refuses_bad_input():
    with pytest.raises(ConfigError):
        view.TruthMatcher(window_s=0.0)
    with pytest.raises(ConfigError):
        view.TruthMatcher().add_truth(0, [0.0, np.nan, 0.0, 0.0])


def test_rate_counter():
    c = view.RateCounter()
    assert c.rate == 0.0
    for t in (10.0, 10.5, 11.0, 12.0):
        c.tick(t)
    assert c.count == 4 and c.rate == pytest.approx(1.5)
