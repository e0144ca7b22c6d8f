"""Bad inputs are refused and counted, never reach the filter; the estimate stays finite."""
from __future__ import annotations

import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from relloc_ros.core.config import EstimatorConfig, MeasurementModel
from relloc_ros.estimator import validation
from relloc_ros.estimator.timeline import RelativeEstimator, Robot

MS = 1_000_000
GOOD_TWIST = np.array([0.5, 0.0, 0.0, 0.2])


@pytest.mark.parametrize('twist,variance,reason', [
    ([math.nan, 0, 0, 0], None, 'odometry_non_finite'),
    ([0, 0, 0, math.inf], None, 'odometry_non_finite'),
    ([0.1, 0, 0], None, 'odometry_non_finite'),
    ([0.1, 0, 0, 0], [0.1, -1.0, 0, 0], 'odometry_bad_variance'),
    ([0.1, 0, 0, 0], [0.1, math.nan, 0, 0], 'odometry_bad_variance'),
    ([80.0, 0, 0, 0], None, 'odometry_too_fast'),
    ([0.0, 0, 0, -30.0], None, 'odometry_too_fast'),
])
def test_bad_odometry_is_refused(twist: list[float], variance: list[float] | None,
                                 reason: str) -> None:
    est = RelativeEstimator(EstimatorConfig())
    var = None if variance is None else np.array(variance, dtype=float)
    assert est.add_odometry(Robot.LOCAL, 10 * MS, np.array(twist, dtype=float), var) == reason
    assert est.counters[reason] == 1 and est.pending == 0


@pytest.mark.parametrize('model,z,reason', [
    ('range_bearing', [math.nan, 0.1, 0.0], 'sighting_non_finite'),
    ('range_bearing', [0.0, 0.1, 0.0], 'range_non_positive'),
    ('range_bearing', [-2.0, 0.1, 0.0], 'range_non_positive'),
    ('range_bearing', [5000.0, 0.1, 0.0], 'range_too_far'),
    ('range_bearing', [2.0, 3.5, 0.0], 'azimuth_out_of_range'),
    ('range_bearing', [2.0, 0.1, 1.7], 'elevation_out_of_range'),
    ('position', [1e4, 0.0, 0.0], 'range_too_far'),
    ('position', [1.0, math.inf, 0.0], 'sighting_non_finite'),
])
def test_bad_sightings_are_refused(model: str, z: list[float], reason: str) -> None:
    est = RelativeEstimator(EstimatorConfig(measurement_model=model))
    assert est.add_sighting(10 * MS, np.array(z, dtype=float)) == reason
    assert est.counters[reason] == 1 and est.pending == 0


def test_zero_stamp_is_refused() -> None:
    est = RelativeEstimator(EstimatorConfig())
    assert est.add_odometry(Robot.LOCAL, 0, GOOD_TWIST) == 'stamp_not_positive'
    assert est.add_sighting(0, np.array([2.0, 0.1, 0.0])) == 'stamp_not_positive'


FLOATS = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                   st.floats(-10.0, 10.0))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(['local', 'target', 'rb', 'recip']),
                          st.integers(1, 2_000), st.lists(FLOATS, min_size=4, max_size=4),
                          st.booleans()),
                min_size=1, max_size=40))
def test_estimate_stays_finite_and_spd_under_any_input(
        inputs: list[tuple[str, int, list[float], bool]]) -> None:
    """Whatever arrives, every estimate is finite with a symmetric positive definite covariance."""
    est = RelativeEstimator(EstimatorConfig(use_reciprocal=True, gate_threshold=16.0))
    t = 1000 * MS
    est.add_sighting(t, np.array([2.0, 0.3, 0.0]))
    for kind, dt_ms, values, with_var in inputs:
        t += dt_ms * MS
        v = np.array(values, dtype=float)
        if kind in ('local', 'target'):
            est.add_odometry(Robot.LOCAL if kind == 'local' else Robot.TARGET, t, v,
                             np.abs(v) if with_var else None)
        else:
            model = MeasurementModel.RECIPROCAL if kind == 'recip' else None
            est.add_sighting(t, v[:3], model)
        est.advance(t)
        e = est.estimate_at(t + 5 * MS)
        assert e is not None
        assert np.all(np.isfinite(e.state)) and np.all(np.isfinite(e.covariance))
        np.testing.assert_allclose(e.covariance, e.covariance.T, atol=1e-12)
        assert np.linalg.eigvalsh(e.covariance).min() > 0.0


# --- the scalar checks (live estimator) equal the vectorized ones (fast replay) ---

EDGE = [0.0, -0.0, 1.0, -1.0, 49.999, 50.0, 50.0001, 3.0, math.pi, -math.pi,
        math.nextafter(math.pi, 4.0), 0.5 * math.pi, math.nextafter(0.5 * math.pi, 2.0),
        -1e-300, 1e200, -1e200, 1e308, math.inf, -math.inf, math.nan]
EDGE_FLOATS = st.one_of(st.sampled_from(EDGE), st.floats(allow_nan=True, allow_infinity=True),
                        st.floats(-100.0, 100.0))
LIMITS = EstimatorConfig(max_speed=50.0, max_yaw_rate=3.0, max_range=50.0)


@settings(max_examples=2000, deadline=None)
@given(st.integers(-2, 3), st.lists(EDGE_FLOATS, min_size=4, max_size=4),
       st.one_of(st.none(), st.lists(EDGE_FLOATS, min_size=4, max_size=4)))
def test_scalar_odometry_check_equals_vectorized(stamp: int, twist: list[float],
                                                 variance: list[float] | None) -> None:
    var = np.full((1, 4), np.nan) if variance is None else np.array([variance])
    vector = int(validation.odometry_rejections(np.array([stamp]), np.array([twist]), var,
                                                LIMITS)[0])
    assert validation.odometry_rejection(stamp, twist, variance, LIMITS) == vector


@pytest.mark.parametrize('twist,variance,code', [
    ([0.1, 0, 0, 0], None, 0),
    ([0.1, 0, 0, 0], [math.nan] * 4, 0),  # all NaN: none given
    ([0.1, 0, 0, 0], [0.0, 0.0, 0.0, -0.0], 0),
    ([0.1, 0, 0, 0], [math.nan, 0.1, 0.1, 0.1], 3),
    ([0.1, 0, 0, 0], [math.inf, 0.1, 0.1, 0.1], 3),
    ([30.0, 40.0, 0, 0], None, 0),  # |v| = 50 = max_speed
    ([30.0, 40.0, 1e-6, 0], None, 4),
    ([1e200, 0, 0, 0], None, 4),  # the square overflows
    ([0, 0, 0, -3.0], None, 0),
    ([0, 0, 0, math.nextafter(-3.0, -4.0)], None, 4),
    ([math.nan, 0, 0, 99.0], [-1.0] * 4, 2),  # the first reason wins
])
def test_scalar_odometry_check_edges(twist: list[float], variance: list[float] | None,
                                     code: int) -> None:
    var = np.full((1, 4), np.nan) if variance is None else np.array([variance])
    assert int(validation.odometry_rejections(np.array([5]), np.array([twist]), var,
                                              LIMITS)[0]) == code
    assert validation.odometry_rejection(5, twist, variance, LIMITS) == code


@settings(max_examples=2000, deadline=None)
@given(st.integers(-2, 3), st.lists(EDGE_FLOATS, min_size=3, max_size=3),
       st.sampled_from(list(MeasurementModel)))
def test_scalar_sighting_check_equals_vectorized(stamp: int, values: list[float],
                                                 model: MeasurementModel) -> None:
    vector = int(validation.sighting_rejections(np.array([stamp]), np.array([values]), model,
                                                LIMITS)[0])
    assert validation.sighting_rejection(stamp, values, model, LIMITS) == vector


@pytest.mark.parametrize('model,values,code', [
    (MeasurementModel.RANGE_BEARING, [50.0, math.pi, 0.5 * math.pi], 0),
    (MeasurementModel.RANGE_BEARING, [math.nextafter(50.0, 51.0), 0.0, 0.0], 4),
    (MeasurementModel.RANGE_BEARING, [2.0, math.nextafter(-math.pi, -4.0), 0.0], 5),
    (MeasurementModel.RECIPROCAL, [2.0, 0.0, math.nextafter(0.5 * math.pi, 2.0)], 6),
    (MeasurementModel.RECIPROCAL, [-0.0, 9.0, 9.0], 3),
    (MeasurementModel.POSITION, [-30.0, 40.0, 0.0], 0),  # |p| = 50
    (MeasurementModel.POSITION, [-30.0, 40.0, 1e-6], 4),
    (MeasurementModel.POSITION, [-1e200, 0.0, 0.0], 4),  # the square overflows
    (MeasurementModel.POSITION, [-5.0, 9.0, 9.0], 0),  # no polar checks
])
def test_scalar_sighting_check_edges(model: MeasurementModel, values: list[float],
                                     code: int) -> None:
    assert int(validation.sighting_rejections(np.array([5]), np.array([values]), model,
                                              LIMITS)[0]) == code
    assert validation.sighting_rejection(5, values, model, LIMITS) == code
