"""``relloc mrclam-calibrate``: the camera fits against truth that is made here, then on D6.

The synthetic pair: the target circles the observer at 2 m, its bearing
a(t) = 0.5 t + 0.5 sin(0.5 t) turning at 0.25 to 0.75 rad/s; the sightings read the bearing it
had LATENCY_S earlier, plus BEARING_BIAS and a range bias, and one misread row far off. The fit
must give back those numbers.
"""
from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest
from relloc_ros import cli
from relloc_ros.core.config import EstimatorConfig
from relloc_ros.core.errors import ConfigError
from relloc_ros.studies.mrclam import Dataset, RobotData
from relloc_ros.studies.mrclam_calibration import (_dead_reckoned, calibrate, CameraFit,
                                                   drift_table, fit, heading_drift,
                                                   pair_residuals, table)

D6 = Path(__file__).resolve().parents[3] / 'shared' / 'data' / 'mrclam' / 'MRCLAM_Dataset6'
NS = 10**9
LATENCY_S = 0.045
BEARING_BIAS = -0.01
RANGE_BIAS = 0.05
RADIUS = 2.0


def _rate(t_s: np.ndarray) -> np.ndarray:
    return 0.5 + 0.25 * np.cos(0.5 * t_s)


def _circle(t_s: np.ndarray) -> np.ndarray:
    """Give the target's pose in the observer's frame on the circle (x, y, z, heading)."""
    a = 0.5 * t_s + 0.5 * np.sin(0.5 * t_s)
    return np.column_stack([RADIUS * np.cos(a), RADIUS * np.sin(a), 0.0 * a, a])


def _synthetic(config: EstimatorConfig) -> np.ndarray:
    truth_ns = np.arange(0, 60 * NS + 1, NS // 100, dtype=np.int64)
    truth = _circle(truth_ns / NS)
    sighting_ns = np.arange(NS, 59 * NS, NS // 5, dtype=np.int64)
    taken = _circle(sighting_ns / NS - LATENCY_S)
    z = np.column_stack([np.hypot(taken[:, 0], taken[:, 1]) + RANGE_BIAS,
                         np.arctan2(taken[:, 1], taken[:, 0]) + BEARING_BIAS,
                         np.zeros(sighting_ns.size)])
    # The estimator's range correction is undone first, so that the calibrated range is the
    # biased one: r' = r (1 + k0 + k2 a^2).
    k0, k2 = config.range_correction
    z[:, 0] /= 1.0 + k0 + k2 * z[:, 1] ** 2
    z[5, 1] += 0.5  # a misread: 29 degrees off
    return pair_residuals(truth_ns, truth, sighting_ns, z, config)


@pytest.mark.parametrize('correction', [(0.0, 0.0), (-0.042, 0.473)])
def test_fit_gives_back_latency_and_biases(correction):
    config = EstimatorConfig(range_correction=correction)
    rows = _synthetic(config)
    # The truth's bearing rate is the circle's (to the central difference's error).
    stamps = np.arange(NS, 59 * NS, NS // 5) / NS
    np.testing.assert_allclose(rows[:, 2], _rate(stamps), atol=1e-3)
    result = fit(3, rows)
    assert result.observer == 3 and result.outliers == 1
    assert result.sightings == rows.shape[0] - 1
    # The lag is linear in the rate to first order: tau^2 / 2 a'' is 1.3e-4 rad at most.
    assert result.latency_s == pytest.approx(LATENCY_S, abs=1e-3)
    assert result.bearing_bias_rad == pytest.approx(BEARING_BIAS, abs=1e-4)
    assert result.range_bias_m == pytest.approx(RANGE_BIAS, abs=1e-9)
    assert result.range_rms_m == pytest.approx(RANGE_BIAS, abs=1e-9)
    # The residual is the latency's lag and the bias, nothing else: the fit leaves almost
    # nothing of a spread that the varying rate makes.
    assert result.bearing_std_rad > 0.003
    assert result.bearing_fit_std_rad < 2e-4


def test_latency_of_the_opposite_sign_is_a_lead():
    config = EstimatorConfig()
    rows = _synthetic(config)
    flipped = rows.copy()
    flipped[:, 2] *= -1.0  # the same residuals with the bearing turning the other way
    assert fit(1, flipped).latency_s == pytest.approx(-LATENCY_S, abs=1e-3)


def test_too_few_sightings_is_a_clear_error():
    rows = np.array([[0.0, 0.0, 0.1], [0.0, 0.01, 0.2], [2.0, 0.0, 0.3]])
    with pytest.raises(ConfigError, match='robot 2: 2 sightings'):
        fit(2, rows)
    empty = pair_residuals(np.zeros(0, dtype=np.int64), np.zeros((0, 4)),
                           np.array([1], dtype=np.int64), np.zeros((1, 3)), EstimatorConfig())
    assert empty.shape == (0, 3)


def test_sightings_outside_the_truth_are_not_fitted():
    config = EstimatorConfig()
    truth_ns = np.array([0, NS], dtype=np.int64)
    truth = np.array([[1.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]])
    stamps = np.array([0, NS // 2, NS], dtype=np.int64)  # the ends lack the rate's half-step
    rows = pair_residuals(truth_ns, truth, stamps, np.array([[1.0, 0.0, 0.0]] * 3), config)
    assert rows.shape == (1, 3)


def test_calibrate_refuses_a_dataset_without_truth(tmp_path):
    empty = np.zeros(0, dtype=np.int64)
    robot = RobotData(empty, np.zeros((0, 2)), empty, empty, np.zeros((0, 2)), empty,
                      np.zeros((0, 3)))
    dataset = Dataset(tmp_path, {n: n for n in range(1, 6)}, {n: robot for n in range(1, 6)})
    with pytest.raises(ConfigError, match='no ground truth'):
        calibrate(dataset, EstimatorConfig())
    with pytest.raises(ConfigError, match='no ground truth'):
        heading_drift(dataset, EstimatorConfig())


def test_table_names_every_camera():
    fits = [CameraFit(1, 10, 0, 0.01, 0.02, 0.001, 0.04, 0.01, 0.008),
            CameraFit(0, 10, 0, 0.01, 0.02, 0.001, 0.04, 0.01, 0.008)]
    lines = table(fits).splitlines()
    assert lines[1].startswith('robot1') and lines[2].startswith('all')
    assert '+40 ms' in lines[1]


def test_cli_on_dataset6():
    """The D6 fits that set config/mrclam.yaml's sighting_delay (0.04 s)."""
    if not (D6 / 'Barcodes.dat').is_file():
        pytest.skip(f'MRCLAM Dataset 6 not found at {D6}')
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert cli.main(['mrclam-calibrate', str(D6), '--json']) == 0
    result = json.loads(out.getvalue())
    fits = result['cameras']
    assert [f['observer'] for f in fits] == [1, 2, 3, 4, 5, 0]
    everyone = fits[-1]
    assert everyone['sightings'] == sum(f['sightings'] for f in fits[:-1])
    assert 0.03 <= everyone['latency_s'] <= 0.05
    # The latency explains part of the bearing residual, never adds to it.
    for f in fits:
        assert f['bearing_fit_std_rad'] <= f['bearing_std_rad']
        assert abs(f['range_bias_m']) < 0.1 and math.degrees(f['bearing_std_rad']) < 2.0
    # The odometry: the along-track error at 0.25 s is far below the configured white
    # density and grows with the horizon (correlated errors), to about it at a minute.
    growth = result['odometry']
    assert [g['horizon_s'] for g in growth] == [0.25, 1.0, 5.0, 10.0, 30.0, 60.0]
    along = [g['along'] for g in growth]
    assert along == sorted(along) and along[0] < 0.1 * growth[0]['model_along']
    assert 0.5 < along[-1] / growth[-1]['model_along'] < 3.0
    assert all(g['windows'] > 20 for g in growth)
    # The heading drift grows with the angle turned (measured 1.9e-4, 5.3e-4, 1.3e-3 and
    # 1.9e-3 rad^2/s from straight to more than a radian in 5 s), and a constant bias per
    # robot explains little of it over a minute (26%).
    drift = result['heading_drift']
    density = [band[3] for band in drift['bands']]
    assert density == sorted(density) and density[-1] > 5 * density[0]
    assert drift['bands'][-1][1] is None and all(band[2] > 50 for band in drift['bands'])
    assert drift['turn_gain'] > 0 and 0.0 < drift['bias_share'] < 0.5


def test_dead_reckoning_of_held_twists():
    """A twist held from its stamp: 1 m/s for 1 s, then turning in place; mid-point headings."""
    t = np.array([0.0, 1.0, 2.0])
    v, w = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.5, 0.0])
    x, y, th = _dead_reckoned(t, v, w, 0.5, 2.5, (0.0, 0.0, math.pi / 2))
    assert (x, y, th) == pytest.approx((0.0, 0.5, math.pi / 2 + 0.5), abs=1e-12)
    # one held interval is one step at its mid-point heading (the odometry's are 10 ms)
    x, y, th = _dead_reckoned(np.array([0.0]), np.array([1.0]), np.array([1.0]), 0.0,
                              math.pi / 2, (0.0, 0.0, 0.0))
    assert th == pytest.approx(math.pi / 2)
    assert (x, y) == pytest.approx((math.pi / 2 * math.cos(math.pi / 4),
                                    math.pi / 2 * math.sin(math.pi / 4)), rel=1e-12)


def _robot(w_odometry, w_truth, step_s=0.01):
    """Make a robot turning in place: odometry yaw rates w_odometry, truth w_truth per step."""
    stamps = np.arange(w_odometry.size, dtype=np.int64) * int(step_s * NS)
    yaw = np.concatenate([[0.0], np.cumsum(w_truth[:-1] * step_s)])
    empty = np.zeros(0, dtype=np.int64)
    return RobotData(stamps, np.column_stack([np.zeros(w_odometry.size), w_odometry]), empty,
                     empty, np.zeros((0, 2)), stamps,
                     np.column_stack([np.zeros((yaw.size, 2)), np.angle(np.exp(1j * yaw))]))


def test_heading_drift_of_a_constant_bias(tmp_path):
    """A yaw-rate bias b alone: every window's error b W, the bias given back, all of it."""
    t = np.arange(0.0, 600.0, 0.01)
    w = np.where((t // 7) % 2 == 1, 0.4, 0.0)  # turning 7 s in 14: every band of turn filled
    robots = {1: _robot(w, w + 0.002), 2: _robot(w, w - 0.003)}
    drift = heading_drift(Dataset(tmp_path, {}, robots), EstimatorConfig())
    assert drift.bias_rad_s == {1: pytest.approx(0.002, rel=1e-6),
                                2: pytest.approx(-0.003, rel=1e-6)}
    assert drift.bias_share == pytest.approx(1.0, abs=1e-9)
    assert drift.turn_gain == pytest.approx(0.0, abs=1e-12)
    # b^2 W^2 / W, the robots' windows pooled
    assert drift.straight_density == pytest.approx(5.0 * (0.002 ** 2 + 0.003 ** 2) / 2, rel=1e-6)
    assert [band[2] > 0 for band in drift.bands] == [True] * 4


def test_heading_drift_of_a_turn_scale_error(tmp_path):
    """Turning at 0.3 rad/s read 10% short: no error going straight, (0.1 turned)^2 turning."""
    t = np.arange(0.0, 300.0, 0.01)
    # 5 s straight, 5 s turning, the windows' edges (1 s after the start) on the segments'
    turning = ((t - 1.0) // 5.0) % 2 == 1
    w = np.where(turning, 0.3, 0.0)
    drift = heading_drift(Dataset(tmp_path, {}, {1: _robot(w, 1.1 * w)}), EstimatorConfig())
    straight, _, _, sharp = drift.bands
    assert straight[3] == pytest.approx(0.0, abs=1e-8)
    assert sharp[0] == 1.0 and sharp[3] == pytest.approx((0.1 * 1.5) ** 2 / 5.0, rel=1e-3)
    # e^2 = g |turn| with 1.5 rad turned per turning window
    assert drift.turn_gain == pytest.approx(0.15 ** 2 / 1.5, rel=1e-3)
    assert drift.straight_density == pytest.approx(0.0, abs=1e-7)
    text = drift_table(drift)
    assert '1.0+ rad' in text and 'per radian turned' in text and 'robot1' in text
