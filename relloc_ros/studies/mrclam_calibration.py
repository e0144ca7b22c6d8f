"""``relloc mrclam-calibrate``: each robot's camera against the Vicon truth of an MRCLAM dataset.

For every sighting that robot L makes of robot I, the truth gives where I was in L's frame at
the sighting's stamp t: range rho(t) and bearing beta(t). With the range calibrated as the
estimator does it (``range_correction``: r' = r (1 + k0 + k2 a^2)), the residuals are

    d_r = r' - rho(t),        d_a = wrap(a - beta(t)).

A camera whose image was taken at t - tau reads beta(t - tau) ~ beta(t) - tau beta'(t), so the
bearing residual is fitted by least squares as

    d_a = b + (-tau) beta'(t),

with beta'(t) the truth's bearing rate, a central difference over +-RATE_STEP_S. tau is the
camera latency (the estimator's ``sighting_delay``: a sighting stamped t was taken at t - tau),
b a bearing bias. The range bias is the median of d_r. Rows with |d_r| > MAX_RANGE_ERROR_M or
|d_a| > MAX_BEARING_ERROR_RAD (misread barcodes, occlusions) are left out of every fit and
counted. One fit per observer, and one over the sightings of all of them.

The odometry (:func:`odometry_growth`): over windows of W seconds, each robot's pose is dead
reckoned from the truth at the window's start with its calibrated odometry (as the estimator
takes it, engine.calibrate_rows: ``odometry_scale``, ``odometry_delay``, each twist held from
its stamp), and its
error at the end is taken along and across the truth's heading at the start, and in heading.
Divided by W, each error's mean square is what a white-noise model's density would have to be
over that horizon; beside it, the density the configuration gives (``local_twist_variance``
times the mean odometry period, as the engine derives it). Equal at every W, the noise is
white; growing with W, it is correlated over the horizon.

The heading drift (:func:`heading_drift`): the heading error of the same dead reckoning over
windows of W seconds laid end to end, against the angle the robot turned in each (the
integral of its odometry's |yaw rate|): per band of TURN_BANDS_RAD, the mean square over W,
and a least-squares fit ``e^2 = q W + g |turn|`` (q the density while driving straight, g the
variance per radian turned: ``*_twist_variance`` and ``*_twist_noise_gain`` of wz). Over
windows of BIAS_WINDOW_S each robot's mean drift rate is the constant yaw-rate bias it
would take out, and ``bias_share`` the part of the mean square heading error it explains
(``1 - mean((e - b W)^2) / mean(e^2)``): what a bias state in the filter could at best remove.
"""
from __future__ import annotations

from collections.abc import Sequence
import dataclasses
import math

import numpy as np
import numpy.typing as npt
from relloc_ros.core.config import EstimatorConfig
from relloc_ros.core.errors import ConfigError
from relloc_ros.core.geometry import wrap_angles
from relloc_ros.studies.mrclam import Dataset, pair, robot_twists, ROBOTS

FloatArray = npt.NDArray[np.float64]

#: Half-width (s) of the central difference that gives the truth's bearing rate.
RATE_STEP_S = 0.05
#: Residuals beyond these are outliers (misreads, occlusions), left out of the fits.
MAX_RANGE_ERROR_M = 0.5
MAX_BEARING_ERROR_RAD = 0.1


@dataclasses.dataclass(frozen=True)
class CameraFit:
    """One camera's (or, observer 0, every camera's) residuals against the truth.

    Attributes:
        observer: the robot whose camera it is (0: all of them together).
        sightings: sightings inside the truth and the outlier bounds (the fit's rows).
        outliers: sightings inside the truth left out by the bounds.
        range_bias_m: median of r' - rho.
        range_rms_m: RMS of r' - rho.
        bearing_bias_rad: b of the fit.
        latency_s: tau of the fit.
        bearing_std_rad: standard deviation of d_a.
        bearing_fit_std_rad: standard deviation of what the fit leaves of d_a.
    """

    observer: int
    sightings: int
    outliers: int
    range_bias_m: float
    range_rms_m: float
    bearing_bias_rad: float
    latency_s: float
    bearing_std_rad: float
    bearing_fit_std_rad: float


def _polar_at(truth_ns: npt.NDArray[np.int64], truth: FloatArray,
              query: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Range and bearing of the truth's relative position, interpolated at query stamps (ns)."""
    x = np.interp(query, truth_ns.astype(np.float64), truth[:, 0])
    y = np.interp(query, truth_ns.astype(np.float64), truth[:, 1])
    return np.hypot(x, y), np.arctan2(y, x)


def pair_residuals(truth_ns: npt.NDArray[np.int64], truth: FloatArray,
                   sighting_ns: npt.NDArray[np.int64], sightings: FloatArray,
                   config: EstimatorConfig) -> FloatArray:
    """Residuals of one pair's sightings inside its truth, as rows (d_r, d_a, beta').

    Args:
        truth_ns: the truth's stamps (K,), ascending.
        truth: the target's pose in the observer's frame there (K, 4).
        sighting_ns: the observer's sightings' stamps (M,).
        sightings: the sightings (M, 3) [range, azimuth, elevation].
        config: gives ``range_correction``.
    """
    if truth_ns.size < 2 or sighting_ns.size == 0:
        return np.zeros((0, 3))
    step = RATE_STEP_S * 1e9
    t = sighting_ns.astype(np.float64)
    inside = (t - step >= truth_ns[0]) & (t + step <= truth_ns[-1])
    t = t[inside]
    z, _ = config.range_bearing_sightings(sightings[inside])
    rho, beta = _polar_at(truth_ns, truth, t)
    _, ahead = _polar_at(truth_ns, truth, t + step)
    _, behind = _polar_at(truth_ns, truth, t - step)
    rate = wrap_angles(ahead - behind) / (2.0 * RATE_STEP_S)
    return np.column_stack([z[:, 0] - rho, wrap_angles(z[:, 1] - beta), rate])


def fit(observer: int, rows: FloatArray) -> CameraFit:
    """Fit one camera's residual rows (d_r, d_a, beta'), see the module docstring.

    Raises:
        ConfigError: fewer than 3 rows inside the outlier bounds (nothing to fit).
    """
    keep = (np.abs(rows[:, 0]) <= MAX_RANGE_ERROR_M) & (np.abs(rows[:, 1])
                                                        <= MAX_BEARING_ERROR_RAD)
    good = rows[keep]
    if good.shape[0] < 3:
        raise ConfigError(f'robot {observer}: {good.shape[0]} sightings inside the truth and '
                          'the outlier bounds, too few to fit')
    design = np.column_stack([np.ones(good.shape[0]), good[:, 2]])
    coef, *_ = np.linalg.lstsq(design, good[:, 1], rcond=None)
    left = good[:, 1] - design @ coef
    return CameraFit(observer=observer, sightings=int(good.shape[0]),
                     outliers=int(rows.shape[0] - good.shape[0]),
                     range_bias_m=float(np.median(good[:, 0])),
                     range_rms_m=math.sqrt(float(np.mean(good[:, 0] ** 2))),
                     bearing_bias_rad=float(coef[0]), latency_s=float(-coef[1]),
                     bearing_std_rad=float(np.std(good[:, 1])),
                     bearing_fit_std_rad=float(np.std(left)))


def calibrate(dataset: Dataset, config: EstimatorConfig,
              observers: Sequence[int] = ROBOTS) -> list[CameraFit]:
    """Fit every observer's camera, then all of them together (observer 0).

    Raises:
        ConfigError: the dataset has no ground truth, or a camera has too few sightings.
    """
    if not dataset.has_ground_truth:
        raise ConfigError(f'{dataset.path}: no ground truth (RobotN_Groundtruth.dat) to '
                          'calibrate against')
    per: list[FloatArray] = []
    fits = []
    for observer in observers:
        parts = [pair_residuals(d.truth_ns, d.truth, d.sighting_ns, d.sightings, config)
                 for d in (pair(dataset, observer, target) for target in ROBOTS
                           if target != observer)]
        rows = np.concatenate(parts) if parts else np.zeros((0, 3))
        per.append(rows)
        fits.append(fit(observer, rows))
    fits.append(fit(0, np.concatenate(per)))
    return fits


def table(fits: Sequence[CameraFit]) -> str:
    """Format the fits in plain text, one line each (angles in degrees, latency in ms)."""
    lines = ['camera   sightings  outliers  range bias  range RMS  bearing bias  latency  '
             'bearing std  after fit']
    for f in fits:
        name = 'all' if f.observer == 0 else f'robot{f.observer}'
        lines.append(f'{name:<8} {f.sightings:>9d} {f.outliers:>9d} {f.range_bias_m:>+9.3f} m '
                     f'{f.range_rms_m:>7.3f} m {math.degrees(f.bearing_bias_rad):>+10.2f} deg '
                     f'{f.latency_s * 1e3:>+5.0f} ms {math.degrees(f.bearing_std_rad):>8.2f} deg '
                     f'{math.degrees(f.bearing_fit_std_rad):>6.2f} deg')
    return '\n'.join(lines)


#: Horizons (s) of :func:`odometry_growth`.
HORIZONS_S = (0.25, 1.0, 5.0, 10.0, 30.0, 60.0)
#: At most this many windows per robot and horizon, spread over its run.
MAX_WINDOWS = 400


@dataclasses.dataclass(frozen=True)
class OdometryGrowth:
    """Dead-reckoning error per horizon, all robots together (:func:`odometry_growth`).

    Attributes:
        horizon_s: W.
        windows: windows measured.
        along, across: mean square position error along / across the heading, over W (m^2/s).
        heading: mean square heading error over W (rad^2/s).
        model_along, model_across, model_heading: the configured densities (vx, vy, wz
            twist variances times the mean odometry period).
    """

    horizon_s: float
    windows: int
    along: float
    across: float
    heading: float
    model_along: float
    model_across: float
    model_heading: float


def _dead_reckoned(t: FloatArray, v: FloatArray, w: FloatArray, t0: float, t1: float,
                   pose0: tuple[float, float, float]) -> tuple[float, float, float]:
    """Integrate held twists (v, w from t[k]) from t0 to t1 from pose0; return the pose.

    Each held interval is one step along its mid-point heading.
    """
    k0 = int(np.searchsorted(t, t0, side='right')) - 1
    k1 = int(np.searchsorted(t, t1, side='left'))
    edges = np.concatenate([[t0], t[k0 + 1:k1], [t1]])
    dt = np.diff(edges)
    vs, ws = v[k0:k1], w[k0:k1]
    heading = pose0[2] + np.concatenate([[0.0], np.cumsum(ws * dt)])
    mid = heading[:-1] + 0.5 * ws * dt
    return (pose0[0] + float(np.sum(vs * dt * np.cos(mid))),
            pose0[1] + float(np.sum(vs * dt * np.sin(mid))), float(heading[-1]))


Track = tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray,
              FloatArray, float]


def _tracks(dataset: Dataset, config: EstimatorConfig) -> list[Track]:
    """Each robot's calibrated odometry and truth.

    (odometry stamps s, v, w, truth stamps s, x, y, unwrapped yaw, mean odometry period s):
    the twists as the estimator takes them (engine.calibrate_rows), each held from its stamp.

    Raises:
        ConfigError: the dataset has no ground truth.
    """
    if not dataset.has_ground_truth:
        raise ConfigError(f'{dataset.path}: no ground truth (RobotN_Groundtruth.dat) to '
                          'measure the odometry against')
    from relloc_ros.estimator import engine
    lin, ang = config.odometry_scale
    delay_ns = int(round(config.odometry_delay * 1e9))
    tracks = []
    for robot in dataset.robots.values():
        stamps = robot.odom_ns.copy()
        twists = robot_twists(robot.odom)
        engine.calibrate_rows(stamps, twists, np.zeros_like(twists),
                              np.arange(stamps.size, dtype=np.int64), lin, ang, delay_ns)
        tracks.append((stamps.astype(np.float64) * 1e-9, twists[:, 0], twists[:, 3],
                       robot.truth_ns.astype(np.float64) * 1e-9, robot.truth[:, 0],
                       robot.truth[:, 1], np.unwrap(robot.truth[:, 2]),
                       float(np.mean(np.diff(robot.odom_ns))) * 1e-9))
    return tracks


def _overlap(track: Track) -> tuple[float, float]:
    """Return the span (s) where a track has odometry and truth, a second in from each end."""
    t, tt = track[0], track[3]
    return float(max(t[0], tt[0])) + 1.0, float(min(t[-1], tt[-1])) - 1.0


def _held_integral(t: FloatArray, values: FloatArray, at: FloatArray) -> FloatArray:
    """Integrate values held from their stamps t (ascending) from t[0] to each of at.

    Exact for a zero-order hold: the integral is linear between stamps.
    """
    knots = np.concatenate([[0.0], np.cumsum(values[:-1] * np.diff(t))])
    return np.asarray(np.interp(at, t, knots), dtype=np.float64)


#: Bands of the angle turned in a window (rad) that :func:`heading_drift` reports.
TURN_BANDS_RAD = (0.0, 0.1, 0.5, 1.0, math.inf)
#: Window (s) of :func:`heading_drift`'s bands and fit, and of its bias estimate.
DRIFT_WINDOW_S = 5.0
BIAS_WINDOW_S = 60.0


@dataclasses.dataclass(frozen=True)
class HeadingDrift:
    """How the odometry's heading error grows with turning (:func:`heading_drift`).

    Attributes:
        window_s: W of the bands and the fit.
        bands: per band of TURN_BANDS_RAD (lo, hi, windows, mean square heading error over W,
            rad^2/s; NaN without windows); hi None for the last, unbounded band.
        straight_density: q of the fit ``e^2 = q W + g |turn|`` (rad^2/s).
        turn_gain: g (rad^2 per radian turned).
        bias_window_s: the window of the bias estimate.
        bias_rad_s: per robot, its mean heading drift rate (truth minus odometry, rad/s).
        bias_share: the part of the mean square heading error over bias_window_s that each
            robot's constant bias explains, all robots together.
    """

    window_s: float
    bands: list[tuple[float, float | None, int, float]]
    straight_density: float
    turn_gain: float
    bias_window_s: float
    bias_rad_s: dict[int, float]
    bias_share: float


def _drift_windows(track: Track, window_s: float) -> tuple[FloatArray, FloatArray]:
    """Return the heading errors (truth minus dead reckoning) and turned angles per window."""
    t, _, w, tt, _, _, yaw, _ = track
    lo, hi = _overlap(track)
    starts = lo + window_s * np.arange(max(0, int((hi - lo) // window_s)), dtype=np.float64)
    ends = starts + window_s
    odo = _held_integral(t, w, ends) - _held_integral(t, w, starts)
    turned = _held_integral(t, np.abs(w), ends) - _held_integral(t, np.abs(w), starts)
    truth = np.interp(ends, tt, yaw) - np.interp(starts, tt, yaw)
    return np.asarray(truth - odo, dtype=np.float64), turned


def heading_drift(dataset: Dataset, config: EstimatorConfig,
                  window_s: float = DRIFT_WINDOW_S,
                  bias_window_s: float = BIAS_WINDOW_S) -> HeadingDrift:
    """Measure the odometry's heading drift against turning, and its constant part.

    Raises:
        ConfigError: the dataset has no ground truth, or too few windows to fit.
    """
    tracks = _tracks(dataset, config)
    errs, turns = [], []
    for track in tracks:
        e, turned = _drift_windows(track, window_s)
        errs.append(e)
        turns.append(turned)
    e2, turned = np.concatenate(errs) ** 2, np.concatenate(turns)
    if e2.size < 2:
        raise ConfigError(f'{dataset.path}: too few {window_s:g} s windows of odometry and '
                          'truth to measure the heading drift')
    bands = []
    for lo, hi in zip(TURN_BANDS_RAD[:-1], TURN_BANDS_RAD[1:]):
        m = (turned >= lo) & (turned < hi)
        bands.append((lo, hi if math.isfinite(hi) else None, int(m.sum()),
                      float(np.mean(e2[m]) / window_s) if m.any() else math.nan))
    design = np.column_stack([np.full(e2.size, window_s), turned])
    (q, g), *_ = np.linalg.lstsq(design, e2, rcond=None)
    bias, before, after = {}, 0.0, 0.0
    for robot, track in zip(dataset.robots, tracks):
        e, _ = _drift_windows(track, bias_window_s)
        if e.size == 0:
            continue
        b = float(np.mean(e)) / bias_window_s
        bias[robot] = b
        before += float(np.sum(e ** 2))
        after += float(np.sum((e - b * bias_window_s) ** 2))
    share = 1.0 - after / before if before > 0 else math.nan
    return HeadingDrift(window_s, bands, float(q), float(g), bias_window_s, bias, share)


def drift_table(drift: HeadingDrift) -> str:
    """Format the heading drift in plain text: the bands, the fit, the per-robot biases."""
    lines = [f'turned in {drift.window_s:g} s   windows  heading rad^2/s']
    for lo, hi, n, density in drift.bands:
        span = f'{lo:.1f}+ rad' if hi is None else f'{lo:.1f}-{hi:.1f} rad'
        lines.append(f'{span:>15}  {n:>7d}  {density:.2e}')
    lines.append(f'fit: {drift.straight_density:.2e} rad^2/s + {drift.turn_gain:.2e} rad^2 per '
                 'radian turned')
    biases = ', '.join(f'robot{r} {math.degrees(b):+.3f}' for r, b in drift.bias_rad_s.items())
    lines.append(f'constant bias over {drift.bias_window_s:g} s windows (deg/s): {biases}; '
                 f'it explains {100 * drift.bias_share:.0f}% of the mean square heading error')
    return '\n'.join(lines)


def odometry_growth(dataset: Dataset, config: EstimatorConfig,
                    horizons: Sequence[float] = HORIZONS_S) -> list[OdometryGrowth]:
    """Measure how every robot's dead-reckoning error grows with the horizon (module doc).

    Raises:
        ConfigError: the dataset has no ground truth.
    """
    tracks = _tracks(dataset, config)
    period = float(np.mean([track[-1] for track in tracks]))
    var = config.local_twist_variance
    out = []
    for horizon in horizons:
        errs = []
        for track in tracks:
            t, v, w, tt, xs, ys, yaw, _ = track
            lo, end = _overlap(track)
            hi = end - horizon
            if hi <= lo:
                continue
            count = min(MAX_WINDOWS, int((hi - lo) // max(horizon, 1.0)) + 1)
            for t0 in np.linspace(lo, hi, count):
                t1 = t0 + horizon
                start = (float(np.interp(t0, tt, xs)), float(np.interp(t0, tt, ys)),
                         float(np.interp(t0, tt, yaw)))
                x, y, th = _dead_reckoned(t, v, w, t0, t1, start)
                ex = x - float(np.interp(t1, tt, xs))
                ey = y - float(np.interp(t1, tt, ys))
                c, s = math.cos(start[2]), math.sin(start[2])
                errs.append((c * ex + s * ey, -s * ex + c * ey,
                             th - float(np.interp(t1, tt, yaw))))
        e = np.array(errs).reshape(-1, 3)
        ms = np.mean(e ** 2, axis=0) / horizon if e.size else np.full(3, math.nan)
        out.append(OdometryGrowth(float(horizon), int(e.shape[0]), float(ms[0]), float(ms[1]),
                                  float(ms[2]), var[0] * period, var[1] * period,
                                  var[3] * period))
    return out


def growth_table(rows: Sequence[OdometryGrowth]) -> str:
    """Format the odometry's error growth in plain text, one horizon per line."""
    lines = ['horizon  windows  along m^2/s (model)    across m^2/s (model)   '
             'heading rad^2/s (model)']
    for r in rows:
        lines.append(f'{r.horizon_s:>6.2f} s {r.windows:>7d}  {r.along:.2e} ({r.model_along:.1e})'
                     f'   {r.across:.2e} ({r.model_across:.1e})'
                     f'   {r.heading:.2e} ({r.model_heading:.1e})')
    return '\n'.join(lines)
