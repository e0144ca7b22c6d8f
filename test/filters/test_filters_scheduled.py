"""The scheduled observer's table: the DARE against the IEKF's own recursion, lookup, storage."""
from __future__ import annotations

import json
import math
from pathlib import Path
import shutil
import subprocess

import numpy as np
import pytest
from relloc_ros.core import models
from relloc_ros.core.config import EstimatorConfig
from relloc_ros.core.errors import ConfigError
from relloc_ros.filters import iekf, kernels, scheduled
from relloc_ros.filters.kalman import ProcessNoise

POSITION = EstimatorConfig(filter='iekf_scheduled', measurement_model='position',
                           process_noise_mode='fixed')
RANGE_BEARING = POSITION.replace(measurement_model='range_bearing')
SMALL = {'vx': (-0.5, 0.0, 0.5, 1.0), 'vy': (-0.1, 0.0, 0.1), 'w': (-0.5, 0.0, 0.5),
         'period': (0.05, 0.1), 'range': (1.0, 3.0)}


@pytest.fixture(scope='module')
def table() -> scheduled.GainTable:
    return scheduled.build(POSITION, SMALL)


@pytest.mark.parametrize('twist', [(0.5, 0.0, 0.5), (-0.8, 0.1, -0.3), (0.3, -0.2, 0.0)])
def test_the_steady_state_is_the_limit_of_the_iekf_recursion(twist):
    """Iterate the numpy IEKF (iekf.predict, iekf.update) at a constant twist: DARE, 1e-9.

    Position sightings every 0.05 s, odometry steps of 0.01 s: the recursion's covariance
    before and after the sighting and its gain converge to the table's entry.
    """
    vx, vy, w = twist
    u = np.array([0.3, 0.0, 0.0, -0.2, vx, vy, 0.0, w])
    noise = ProcessNoise.from_config(POSITION)
    r = POSITION.position_noise_matrix()
    rng = np.random.default_rng(0)
    x = np.array([2.0, 1.0, 0.1, 0.3])
    p = np.diag(POSITION.initial_covariance)
    for _ in range(3000):
        for _ in range(5):
            x, p = iekf.predict(x, p, u, 0.01, noise)
        prior = p.copy()
        z = x[:3] + rng.normal(0.0, 0.2, 3)  # the covariance does not depend on z or x
        x, p, res = iekf.update(x, p, POSITION.measurement_model, z, r, 0.0)
    ss = scheduled.steady_state(*scheduled.cycle(vx, vy, w, 0.05, 0.01, POSITION.process_noise),
                                r)
    assert ss is not None
    gain, post, pri = ss
    np.testing.assert_allclose(pri, prior, atol=1e-9, rtol=0)
    np.testing.assert_allclose(post, p, atol=1e-9, rtol=0)
    np.testing.assert_allclose(gain, res.gain, atol=1e-9, rtol=0)


def test_without_translation_the_heading_has_no_steady_state(table):
    assert scheduled.steady_state(*scheduled.cycle(0.0, 0.0, 0.4, 0.05, 0.01,
                                                   POSITION.process_noise),
                                  POSITION.position_noise_matrix()) is None
    vx0, vy0 = table.axis('vx').index(0.0), table.axis('vy').index(0.0)
    assert np.all(np.isnan(table.gain[vx0, vy0]))
    assert table.covered == int(np.prod(table.shape)) - 3 * 2  # w x period at v = 0
    assert table.lookup(0.0, 0.0, 0.2, 0.05) is None
    assert table.lookup(0.25, 0.05, 0.2, 0.07) is None  # a corner at v = 0
    assert table.lookup(0.75, 0.05, 0.2, 0.07) is not None


def test_lookup_is_exact_at_grid_points_and_linear_between(table):
    i = (3, 1, 2, 1, 0)
    point = [table.axes[a][k] for a, k in enumerate(i)]
    gain, post, prior = table.lookup(*point[:4])
    np.testing.assert_array_equal(gain, table.gain[i])
    np.testing.assert_array_equal(post, table.posterior[i])
    np.testing.assert_array_equal(prior, table.prior[i])
    # halfway along w between two entries: their mean
    j = (3, 1, 1, 1, 0)
    mid = table.lookup(point[0], point[1], 0.25, point[3])[0]
    np.testing.assert_allclose(mid, 0.5 * (table.gain[i] + table.gain[j]), atol=1e-15)
    # halfway along the period in sqrt coordinates: their mean too
    k = (3, 1, 2, 0, 0)
    half = (0.5 * (math.sqrt(0.05) + math.sqrt(0.1))) ** 2
    mid = table.lookup(point[0], point[1], point[2], half)[0]
    np.testing.assert_allclose(mid, 0.5 * (table.gain[i] + table.gain[k]), atol=1e-15)


@pytest.mark.parametrize('cfg', [POSITION, RANGE_BEARING], ids=['position', 'range_bearing'])
def test_the_compiled_lookup_equals_the_numpy_one(cfg):
    """kernels.schedule_lookup against GainTable.lookup: 1e-12, outside alike, at the edges."""
    tab = scheduled.build(cfg, SMALL)
    row = tab.flat()
    rng = np.random.default_rng(1)
    # most inside the grid, where no corner is at v = 0 (vx 0.5 .. 1); the rest anywhere
    points = rng.uniform([0.5, -0.1, -0.5, 0.05, 1.0], [1.0, 0.1, 0.5, 0.1, 3.0], (400, 5))
    points[300:] = rng.uniform([-0.7, -0.15, -0.6, 0.04, 0.5], [1.1, 0.15, 0.6, 0.11, 3.5],
                               (100, 5))
    points[:20, 3] = 0.05 * (1.0 - 1e-12)  # a period measured a hair below the axis' end
    inside = 0
    out = np.empty(kernels.TABLE_ENTRY)
    for point in points:
        ref = tab.lookup(*point)
        ok = kernels.schedule_lookup(row, point, 0, kernels.TABLE_ENTRY, out)
        assert ok == (ref is not None), point
        if ref is None:
            continue
        inside += 1
        np.testing.assert_allclose(out[:12].reshape(4, 3), ref[0], atol=1e-12, rtol=0)
        np.testing.assert_allclose(out[21:37].reshape(4, 4), ref[1], atol=1e-12, rtol=0)
        np.testing.assert_allclose(out[37:].reshape(4, 4), ref[2], atol=1e-12, rtol=0)
        # S^-1 of the interpolated entry's corners, interpolated
        assert np.all(np.isfinite(out[12:21]))
    assert 300 <= inside < 400
    part = np.empty(12)
    point = points[np.flatnonzero([tab.lookup(*q) is not None for q in points])[0]]
    assert kernels.schedule_lookup(row, point, kernels.T_GAIN, 12, part)
    np.testing.assert_allclose(part.reshape(4, 3), tab.lookup(*point)[0], atol=1e-12)


def test_the_range_bearing_noise_is_bounded_in_every_direction():
    """lambda_max I3 - R_hat^T J R_rb J^T R_hat is positive semi-definite (module docstring)."""
    sigma = RANGE_BEARING.measurement_noise
    rng = np.random.default_rng(2)
    for _ in range(200):
        r, az, el, theta = rng.uniform([0.3, -math.pi, -1.2, -math.pi],
                                       [8.0, math.pi, 1.2, math.pi])
        _, cov = models.converted_position(np.array([r, az, el]), np.diag(sigma))
        rot = np.eye(3)
        rot[:2, :2] = [[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]]
        actual = rot.T @ cov @ rot
        bound = scheduled.sensor_noise_matrix('range_bearing', sigma, r)
        assert np.linalg.eigvalsh(bound - actual).min() > -1e-12


def test_json_round_trip(table, tmp_path):
    path = tmp_path / 'gains.json'
    table.write(path)
    back = scheduled.load(path)
    assert back.axes == table.axes and back.measurement_model == 'position'
    np.testing.assert_array_equal(back.gain, table.gain)  # NaN where NaN
    np.testing.assert_array_equal(back.prior, table.prior)
    np.testing.assert_array_equal(back.flat(), table.flat())
    data = json.loads(path.read_text())
    assert data['entries'] == table.covered and data['format'] == scheduled.FORMAT


@pytest.mark.parametrize('damage,message', [
    (lambda d: d.update(format=99), 'not a gain table'),
    (lambda d: d['gain'].pop(), 'gain has shape'),
    (lambda d: d['axes'].update(w=[0.5, 0.0, 1.0]), 'ascending'),
    (lambda d: d.pop('prior'), 'malformed'),
])
def test_a_malformed_table_is_refused_with_what_is_wrong(table, tmp_path, damage, message):
    data = table.as_json()
    damage(data)
    path = tmp_path / 'bad.json'
    path.write_text(json.dumps(data))
    with pytest.raises(ConfigError, match=message):
        scheduled.load(path)
    with pytest.raises(ConfigError, match='cannot read'):
        scheduled.load(tmp_path / 'missing.json')


def test_a_table_for_other_noise_or_sensor_is_refused_naming_the_mismatch(table, tmp_path):
    path = tmp_path / 'gains.json'
    table.write(path)
    ok = POSITION.replace(gain_table=str(path))
    assert scheduled.table_for(ok).shape == table.shape
    for change, name in (({'process_noise': (1e-2, 1e-5, 1e-5, 2e-2)}, 'process_noise'),
                         ({'position_noise': (0.02, 0.02, 0.05)}, 'position_noise'),
                         ({'measurement_model': 'range_bearing'}, 'measurement_model')):
        with pytest.raises(ConfigError, match=name):
            scheduled.table_for(ok.replace(**change))
    with pytest.raises(ConfigError, match='needs a gain table'):
        scheduled.table_for(POSITION)


@pytest.mark.parametrize('change,why', [
    ({'process_noise_mode': 'odometry'}, 'odometry'),
    ({'measurement_model': 'range_bearing', 'range_bearing_form': 'direct'}, 'direct'),
    ({'position_noise': (0.05, 0.02, 0.05)}, 'x and y differ'),
    ({'use_reciprocal': True}, 'use_reciprocal'),
    ({'measurement_model': 'range_bearing', 'range_noise_model': (0.0, 0.05)}, 'range_noise'),
])
def test_cases_the_table_cannot_cover_are_refused(change, why):
    with pytest.raises(ConfigError, match=why):
        scheduled.build(POSITION.replace(**change), SMALL)


def test_the_c_header_compiles_and_holds_the_table(table, tmp_path):
    header = tmp_path / 'relloc_gains.h'
    header.write_text(table.c_header())
    text = header.read_text()
    assert '#define RELLOC_GAINS_N_VX 4' in text and '#define RELLOC_GAINS_ENTRIES 72' in text
    compiler = shutil.which('cc') or shutil.which('gcc')
    if compiler is None:
        pytest.skip('no C compiler on this machine')
    i = (3, 1, 2, 1, 0)
    flat_index = int(np.ravel_multi_index(i, table.shape))
    source = tmp_path / 'main.c'
    source.write_text('#include <stdio.h>\n#include "relloc_gains.h"\n'
                      'int main(void) { for (int k = 0; k < RELLOC_GAINS_ENTRY_FLOATS; ++k) '
                      f'printf("%.9g\\n", relloc_gains_entries[{flat_index}][k]); '
                      'printf("%.9g\\n", relloc_gains_w[2]); return 0; }\n')
    exe = tmp_path / 'main'
    subprocess.run([compiler, '-std=c99', '-Wall', '-Werror', '-o', str(exe), str(source)],
                   check=True, cwd=tmp_path)
    values = np.array([float(v) for v in subprocess.run(
        [str(exe)], check=True, capture_output=True, text=True).stdout.split()])
    upper, upper3 = np.triu_indices(4), np.triu_indices(3)
    entry = table.entries()[flat_index]
    want = np.concatenate([table.gain[i].ravel(), entry[12:21].reshape(3, 3)[upper3],
                           table.posterior[i][upper], table.prior[i][upper], [0.5]])
    np.testing.assert_allclose(values, want.astype(np.float32), rtol=1e-6, atol=1e-12)


def test_the_table_hardly_depends_on_the_odometry_step():
    """Change the odometry step 5x: the gain moves by less than 1% (measured 0.3%).

    The odometry period is the table's only rate besides the sighting period.
    """
    r = POSITION.position_noise_matrix()
    a = scheduled.steady_state(*scheduled.cycle(0.5, 0.0, 0.5, 0.05, 0.01,
                                                POSITION.process_noise), r)
    b = scheduled.steady_state(*scheduled.cycle(0.5, 0.0, 0.5, 0.05, 0.05,
                                                POSITION.process_noise), r)
    assert a is not None and b is not None
    change = np.linalg.norm(a[0] - b[0]) / np.linalg.norm(a[0])
    assert 1e-4 < change < 1e-2


def test_building_writes_a_grid_of_the_named_axes(tmp_path: Path):
    tab = scheduled.build(RANGE_BEARING, SMALL)
    assert tab.shape == (4, 3, 3, 2, 2)
    assert tab.measurement_model == 'range_bearing'
    # more noise at 3 m than at 1 m: a smaller position gain
    far, near = tab.gain[3, 1, 1, 0, 1], tab.gain[3, 1, 1, 0, 0]
    assert np.linalg.norm(far[:3]) < np.linalg.norm(near[:3])
    with pytest.raises(ConfigError, match='ascending'):
        scheduled.build(POSITION, {'w': (0.5, 0.1)})
