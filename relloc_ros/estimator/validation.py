"""Input checks: which odometry samples and sightings the estimator refuses, and why.

Each rule is written once, as a plain scalar function (:func:`odometry_code`,
:func:`sighting_code`): the live estimator calls it for each input as it is (``*_rejection``,
where numpy calls on single rows would cost more than the filter step), and the offline fast
replay calls the same function compiled, in a loop over all inputs at once
(``*_rejections``). Each refusal has a reason, the key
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
from relloc_ros.core.compiled import jit
from relloc_ros.core.config import EstimatorConfig, MeasurementModel

FloatArray = npt.NDArray[np.float64]

#: Reasons, in the order they are checked; index 0 means accepted.
ODOMETRY_REASONS = ('', 'stamp_not_positive', 'odometry_non_finite', 'odometry_bad_variance',
                    'odometry_too_fast')
SIGHTING_REASONS = ('', 'stamp_not_positive', 'sighting_non_finite', 'range_non_positive',
                    'range_too_far', 'azimuth_out_of_range', 'elevation_out_of_range')


def odometry_code(stamp_ns: int, vx: float, vy: float, vz: float, wz: float, v0: float,
                  v1: float, v2: float, v3: float, max_speed: float,
                  max_yaw_rate: float) -> int:
    """Return the reason index (into ODOMETRY_REASONS) of one odometry sample; 0 accepts it.

    Args:
        stamp_ns: its stamp.
        vx: forward speed (m/s).
        vy: lateral speed (m/s).
        vz: vertical speed (m/s).
        wz: yaw rate (rad/s).
        v0: variance of vx; all four NaN stand for 'none given'.
        v1: variance of vy.
        v2: variance of vz.
        v3: variance of wz.
        max_speed: the config's limit on |v| (m/s).
        max_yaw_rate: the config's limit on |wz| (rad/s).
    """
    if stamp_ns <= 0:
        return 1
    isfinite = math.isfinite
    if not (isfinite(vx) and isfinite(vy) and isfinite(vz) and isfinite(wz)):
        return 2
    given = not (math.isnan(v0) and math.isnan(v1) and math.isnan(v2) and math.isnan(v3))
    if given and not (isfinite(v0) and v0 >= 0.0 and isfinite(v1) and v1 >= 0.0
                      and isfinite(v2) and v2 >= 0.0 and isfinite(v3) and v3 >= 0.0):
        return 3
    # x * x, not x ** 2: a huge component overflows to inf (too fast)
    if math.sqrt(vx * vx + vy * vy + vz * vz) > max_speed or abs(wz) > max_yaw_rate:
        return 4
    return 0


def sighting_code(stamp_ns: int, a: float, b: float, c: float, polar: bool,
                  max_range: float) -> int:
    """Return the reason index (into SIGHTING_REASONS) of one sighting; 0 accepts it.

    Args:
        stamp_ns: its stamp.
        a: x (m), or (polar) the range (m).
        b: y (m), or the azimuth (rad).
        c: z (m), or the elevation (rad).
        polar: whether it is a range-bearing sighting (own or reciprocal).
        max_range: the config's limit.
    """
    if stamp_ns <= 0:
        return 1
    if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
        return 2
    if not polar:
        return 4 if math.sqrt(a * a + b * b + c * c) > max_range else 0
    if a <= 0.0:
        return 3
    if a > max_range:
        return 4
    if abs(b) > math.pi:
        return 5
    if abs(c) > 0.5 * math.pi:
        return 6
    return 0


_odometry_code = jit(odometry_code)
_sighting_code = jit(sighting_code)


@jit
def _odometry_codes(stamps: npt.NDArray[np.int64], twists: FloatArray, variances: FloatArray,
                    max_speed: float, max_yaw_rate: float, out: npt.NDArray[np.int8]) -> None:
    for k in range(stamps.shape[0]):
        tw, v = twists[k], variances[k]
        out[k] = _odometry_code(stamps[k], tw[0], tw[1], tw[2], tw[3], v[0], v[1], v[2], v[3],
                                max_speed, max_yaw_rate)


@jit
def _sighting_codes(stamps: npt.NDArray[np.int64], values: FloatArray,
                    polar: npt.NDArray[np.bool_], max_range: float,
                    out: npt.NDArray[np.int8]) -> None:
    for k in range(stamps.shape[0]):
        out[k] = _sighting_code(stamps[k], values[k, 0], values[k, 1], values[k, 2], polar[k],
                                max_range)


def odometry_rejections(stamps_ns: npt.NDArray[np.int64], twists: FloatArray,
                        variances: FloatArray, config: EstimatorConfig) -> npt.NDArray[np.int8]:
    """Return the reason index of each odometry sample (:func:`odometry_code`, compiled).

    Args:
        stamps_ns: (N,) stamps.
        twists: (N, 4) twists.
        variances: (N, 4) variances; NaN rows stand for 'none given' and are accepted.
        config: limits max_speed and max_yaw_rate.
    """
    out = np.zeros(np.shape(stamps_ns)[0], dtype=np.int8)
    _odometry_codes(np.ascontiguousarray(stamps_ns, dtype=np.int64),
                    np.ascontiguousarray(twists, dtype=np.float64).reshape(-1, 4),
                    np.ascontiguousarray(variances, dtype=np.float64).reshape(-1, 4),
                    float(config.max_speed), float(config.max_yaw_rate), out)
    return out


def sighting_rejections(stamps_ns: npt.NDArray[np.int64], values: FloatArray,
                        models: list[MeasurementModel] | MeasurementModel,
                        config: EstimatorConfig) -> npt.NDArray[np.int8]:
    """Return the reason index of each sighting (:func:`sighting_code`, compiled).

    Args:
        stamps_ns: (N,) stamps.
        values: (N, 3) positions (m) or [range, azimuth, elevation] (m, rad).
        models: the sensor of all sightings, or of each.
        config: limit max_range.
    """
    n = np.shape(stamps_ns)[0]
    if isinstance(models, MeasurementModel):
        polar = np.full(n, models is not MeasurementModel.POSITION)
    else:
        polar = np.array([m is not MeasurementModel.POSITION for m in models], dtype=bool)
    out = np.zeros(n, dtype=np.int8)
    _sighting_codes(np.ascontiguousarray(stamps_ns, dtype=np.int64),
                    np.ascontiguousarray(values, dtype=np.float64).reshape(-1, 3), polar,
                    float(config.max_range), out)
    return out


def odometry_rejection(stamp_ns: int, twist: Sequence[float], variance: Sequence[float] | None,
                       config: EstimatorConfig) -> int:
    """Return the reason index of one odometry sample (:func:`odometry_code`); 0 accepts it.

    Args:
        stamp_ns: its stamp.
        twist: its 4 twist components.
        variance: its 4 variances, or None (none given; all NaN means the same).
        config: limits max_speed and max_yaw_rate.
    """
    vx, vy, vz, wz = twist
    v0, v1, v2, v3 = (math.nan,) * 4 if variance is None else variance
    return odometry_code(int(stamp_ns), vx, vy, vz, wz, v0, v1, v2, v3, config.max_speed,
                         config.max_yaw_rate)


def sighting_rejection(stamp_ns: int, values: Sequence[float], model: MeasurementModel,
                       config: EstimatorConfig) -> int:
    """Return the reason index of one sighting (:func:`sighting_code`); 0 accepts it.

    Args:
        stamp_ns: its stamp.
        values: position (m) or [range, azimuth, elevation] (m, rad).
        model: its sensor.
        config: limit max_range.
    """
    a, b, c = values
    return sighting_code(int(stamp_ns), a, b, c, model is not MeasurementModel.POSITION,
                         config.max_range)


def warm_up() -> None:
    """Compile (or load from numba's cache) the vectorized checks."""
    odometry_rejections(np.ones(1, dtype=np.int64), np.zeros((1, 4)), np.full((1, 4), np.nan),
                        EstimatorConfig())
    sighting_rejections(np.ones(1, dtype=np.int64), np.ones((1, 3)),
                        MeasurementModel.RANGE_BEARING, EstimatorConfig())
