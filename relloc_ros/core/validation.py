"""Input checks: which odometry samples and sightings the estimator refuses, and why.

The vectorized checks (``*_rejections``) serve the offline fast replay (all inputs at once);
the scalar ones (``*_rejection``) the live estimator, one input at a time, where numpy calls on
single rows cost more than the filter step. Tests hold the two equal on every reason and its
edge cases, so both paths refuse exactly the same inputs. Each refusal has a reason, the key
under which the estimator counts it. Where several apply, the first in the order below wins.

Odometry (twist [vx, vy, vz, wz], variances)
    odometry_non_finite     a twist component is NaN or infinite
    odometry_bad_variance   a variance is NaN, infinite or negative
    odometry_too_fast       |v| > max_speed or |wz| > max_yaw_rate
Sightings
    sighting_non_finite     a component is NaN or infinite
    range_non_positive      range <= 0 (range-bearing and reciprocal)
    range_too_far           range, or |position|, > max_range
    azimuth_out_of_range    |azimuth| > pi
    elevation_out_of_range  |elevation| > pi / 2
Both
    stamp_not_positive      a stamp <= 0 (unset header)
"""
from __future__ import annotations

from collections.abc import Sequence
import math

import numpy as np
import numpy.typing as npt
from relloc_ros.core.config import EstimatorConfig, MeasurementModel

FloatArray = npt.NDArray[np.float64]

#: Reasons, in the order they are checked; index 0 means accepted.
ODOMETRY_REASONS = ('', 'stamp_not_positive', 'odometry_non_finite', 'odometry_bad_variance',
                    'odometry_too_fast')
SIGHTING_REASONS = ('', 'stamp_not_positive', 'sighting_non_finite', 'range_non_positive',
                    'range_too_far', 'azimuth_out_of_range', 'elevation_out_of_range')


def odometry_rejections(stamps_ns: npt.NDArray[np.int64], twists: FloatArray,
                        variances: FloatArray, config: EstimatorConfig) -> npt.NDArray[np.int8]:
    """Reason index (into ODOMETRY_REASONS) of each odometry sample; 0 accepts it.

    Args:
        stamps_ns: (N,) stamps.
        twists: (N, 4) twists.
        variances: (N, 4) variances; NaN rows stand for 'none given' and are accepted.
        config: limits max_speed and max_yaw_rate.
    """
    out = np.zeros(stamps_ns.size, dtype=np.int8)
    with np.errstate(over='ignore'):  # a huge component overflows to inf: too fast anyway
        speed = np.sqrt(np.sum(np.nan_to_num(twists[:, :3], nan=0.0, posinf=0.0,
                                             neginf=0.0) ** 2, axis=1))
    given = ~np.all(np.isnan(variances), axis=1)
    checks = (
        stamps_ns <= 0,
        ~np.all(np.isfinite(twists), axis=1),
        given & ~np.all(np.isfinite(variances) & (np.nan_to_num(variances) >= 0.0), axis=1),
        (speed > config.max_speed) | (np.abs(np.nan_to_num(twists[:, 3])) > config.max_yaw_rate),
    )
    for code, bad in reversed(list(enumerate(checks, start=1))):
        out[bad] = code
    return out


def sighting_rejections(stamps_ns: npt.NDArray[np.int64], values: FloatArray,
                        models: list[MeasurementModel] | MeasurementModel,
                        config: EstimatorConfig) -> npt.NDArray[np.int8]:
    """Reason index (into SIGHTING_REASONS) of each sighting; 0 accepts it.

    Args:
        stamps_ns: (N,) stamps.
        values: (N, 3) positions (m) or [range, azimuth, elevation] (m, rad).
        models: the sensor of all sightings, or of each.
        config: limit max_range.
    """
    n = stamps_ns.size
    if isinstance(models, MeasurementModel):
        polar = np.full(n, models is not MeasurementModel.POSITION)
    else:
        polar = np.array([m is not MeasurementModel.POSITION for m in models], dtype=bool)
    v = np.nan_to_num(values, nan=0.0, posinf=0.0, neginf=0.0)
    with np.errstate(over='ignore'):
        rng = np.where(polar, v[:, 0], np.sqrt(np.sum(v ** 2, axis=1)))
    checks = (
        stamps_ns <= 0,
        ~np.all(np.isfinite(values), axis=1),
        polar & (v[:, 0] <= 0.0),
        rng > config.max_range,
        polar & (np.abs(v[:, 1]) > math.pi),
        polar & (np.abs(v[:, 2]) > 0.5 * math.pi),
    )
    out = np.zeros(n, dtype=np.int8)
    for code, bad in reversed(list(enumerate(checks, start=1))):
        out[bad] = code
    return out


def odometry_rejection(stamp_ns: int, twist: Sequence[float], variance: Sequence[float] | None,
                       config: EstimatorConfig) -> int:
    """Reason index of one odometry sample, as :func:`odometry_rejections` gives it; 0 accepts.

    Args:
        stamp_ns: its stamp.
        twist: its 4 twist components.
        variance: its 4 variances, or None (none given; all NaN means the same).
        config: limits max_speed and max_yaw_rate.
    """
    if stamp_ns <= 0:
        return 1
    isfinite = math.isfinite
    if not all(isfinite(c) for c in twist):
        return 2
    if variance is not None and not all(math.isnan(v) for v in variance) and \
            not all(isfinite(v) and v >= 0.0 for v in variance):
        return 3
    vx, vy, vz, wz = twist
    # x * x, not x ** 2: a huge component overflows to inf (too fast), as in numpy
    if math.sqrt(vx * vx + vy * vy + vz * vz) > config.max_speed or abs(wz) > config.max_yaw_rate:
        return 4
    return 0


def sighting_rejection(stamp_ns: int, values: Sequence[float], model: MeasurementModel,
                       config: EstimatorConfig) -> int:
    """Reason index of one sighting, as :func:`sighting_rejections` gives it; 0 accepts it.

    Args:
        stamp_ns: its stamp.
        values: position (m) or [range, azimuth, elevation] (m, rad).
        model: its sensor.
        config: limit max_range.
    """
    if stamp_ns <= 0:
        return 1
    if not all(math.isfinite(c) for c in values):
        return 2
    a, b, c = values
    if model is MeasurementModel.POSITION:
        return 4 if math.sqrt(a * a + b * b + c * c) > config.max_range else 0
    if a <= 0.0:
        return 3
    if a > config.max_range:
        return 4
    if abs(b) > math.pi:
        return 5
    if abs(c) > 0.5 * math.pi:
        return 6
    return 0
