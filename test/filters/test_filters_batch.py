"""BatchFilter: N filters at once equal N separate IEKF/EKF objects, and its algebra."""
from __future__ import annotations

import numpy as np
import pytest
from relloc_ros.core.config import EstimatorConfig, MeasurementModel
from relloc_ros.core.geometry import wrap_angles
from relloc_ros.core.models import converted_position, J_rb_p, range_bearing
from relloc_ros.estimator.timeline import make_filter
from relloc_ros.filters import batch, segments


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
@pytest.mark.parametrize('model,form', [('position', 'converted'),
                                        ('range_bearing', 'converted'),
                                        ('range_bearing', 'direct')])
@pytest.mark.parametrize('isotropic', [True, False])
def test_batch_filter_equals_separate_filters(name: str, model: str, form: str,
                                              isotropic: bool) -> None:
    """Random segments of steps (some of zero length) and sightings; every step compared."""
    rng = np.random.default_rng(3)
    n = 6
    cfg = EstimatorConfig(filter=name, measurement_model=model, process_noise_mode='fixed',
                          range_bearing_form=form)
    x0 = rng.normal(0.0, 1.0, (n, 4)) + np.array([3.0, 0.0, 0.5, 0.0])
    x0[:, 3] *= 3.0  # some headings outside [-pi, pi)
    p0 = (np.repeat(np.diag([0.5, 0.5, 0.2, 0.3])[None], n, axis=0) if isotropic
          else np.array([np.diag(rng.uniform(0.1, 1.0, 4)) for _ in range(n)]))
    bf = batch.BatchFilter(cfg, x0, p0)
    assert bf.shared == (isotropic and name == 'iekf' and model == 'position')
    filters = []
    for r in range(n):
        f = make_filter(cfg)
        f.reset(x0[r], p0[r])
        filters.append(f)
    mm = MeasurementModel(model)
    for _ in range(25):
        k = int(rng.integers(1, 8))
        dt = rng.uniform(0.0, 0.02, k)
        dt[rng.random(k) < 0.2] = 0.0
        u = rng.normal(0.0, 0.6, (k, 8))
        bf.predict(bf.composites(dt[None], u[None])[0, k - 1])
        for f in filters:
            for j in range(k):
                f.predict(float(dt[j]), u[j])
        z = np.array([f.state[:3] for f in filters]) + rng.normal(0.0, 0.2, (n, 3))
        if model == 'range_bearing':
            z = batch.range_bearing_rows(z)
        res = bf.update(mm, z)
        for r, f in enumerate(filters):
            ref = f.update(mm, z[r])
            np.testing.assert_allclose(res.gain[r], ref.gain, atol=1e-11)
            assert res.nis[r] == pytest.approx(ref.nis, rel=1e-9, abs=1e-11)
            dx = bf.state[r] - f.state
            dx[3] = wrap_angles(dx[3])
            np.testing.assert_allclose(dx, 0.0, atol=1e-11)
            np.testing.assert_allclose(bf.covariance[r], f.covariance, atol=1e-11)
            np.testing.assert_allclose(bf.error_covariance[r], f.error_covariance, atol=1e-11)


def test_start_frame_covariances_equal_predict_many() -> None:
    """W (B + C) W^T and D_l^-1 x0 D_i at every step, for both filters."""
    rng = np.random.default_rng(5)
    dt = rng.uniform(0.0, 0.02, 40)
    u = rng.normal(0.0, 0.5, (40, 8))
    x0 = np.array([2.0, -1.0, 0.4, 2.5])
    p0 = np.diag([0.3, 0.2, 0.1, 0.4]) + 0.01
    for name in ('iekf', 'ekf'):
        cfg = EstimatorConfig(filter=name, process_noise_mode='fixed')
        f = make_filter(cfg)
        f.reset(x0, p0)
        states, covs = f.predict_many(dt, u)
        local = f.local_covariances(states, covs)
        bf = batch.BatchFilter(cfg, x0[None], p0[None])
        comp = bf.composites(dt, u)
        b = bf.start_frame_covariance()[0]
        np.testing.assert_allclose(batch.start_frame_states(x0, comp), states, atol=1e-12)
        np.testing.assert_allclose(batch.start_frame_covariances(np.array(x0[3]), b, comp),
                                   local, atol=1e-12)


def test_vectorized_models_and_algebra() -> None:
    rng = np.random.default_rng(7)
    p = rng.normal(0.0, 2.0, (20, 3))
    z = batch.range_bearing_rows(p)
    jac = batch.J_rb_p_rows(p)
    noise = np.diag([0.01, 0.0025, 0.0025])
    y, r = batch.converted_position_rows(z, noise)
    for k in range(20):
        np.testing.assert_allclose(z[k], range_bearing(p[k]), atol=1e-14)
        np.testing.assert_allclose(jac[k], J_rb_p(p[k]), atol=1e-14)
        ref_y, ref_r = converted_position(z[k], noise)
        np.testing.assert_allclose(y[k], ref_y, atol=1e-13)
        np.testing.assert_allclose(r[k], ref_r, atol=1e-14)
    a = rng.normal(size=(20, 4, 4))
    spd = a @ np.swapaxes(a, 1, 2) + np.eye(4)
    v = rng.normal(size=(20, 4))
    np.testing.assert_allclose(batch.inverse_sym3(spd[:, :3, :3]),
                               np.linalg.inv(spd[:, :3, :3]), atol=1e-12)
    ref = np.sum(v * np.linalg.solve(spd, v[:, :, None])[:, :, 0], axis=1)
    np.testing.assert_allclose(
        batch.quadratic_inverse4(np.moveaxis(spd, 0, 2), v.T), ref, rtol=1e-12)
    theta = rng.uniform(-4.0, 4.0, 20)
    t = segments.heading_frames(theta)
    np.testing.assert_allclose(batch.rotated_to_frame(spd, theta),
                               np.swapaxes(t, 1, 2) @ spd @ t, atol=1e-12)
    np.testing.assert_allclose(batch.rotated_to_frame(spd[:, :3, :3], theta),
                               (np.swapaxes(t, 1, 2) @ spd @ t)[:, :3, :3], atol=1e-12)
    assert batch.turn_invariant(np.diag([0.05, 0.05, 0.1]))
    assert not batch.turn_invariant(np.diag([0.05, 0.06, 0.1]))
    with pytest.raises(batch.MeasurementError):
        batch.J_rb_p_rows(np.array([[0.0, 0.0, 1.0]]))


def test_segments_rows_equal_one_row_at_a_time() -> None:
    """Leading axes of filters.segments are independent rows (the batch composes segments so)."""
    rng = np.random.default_rng(9)
    u = rng.normal(size=(5, 30, 4))
    dt = rng.uniform(0.0, 0.03, (5, 30))
    d, psi = segments.cumulative(*segments.arcs(u, dt))
    a = rng.normal(size=(5, 30))
    g = rng.normal(size=(5, 30, 4, 4))
    q = g @ np.swapaxes(g, -1, -2)
    noise = segments.accumulated_noise(a, d, q)
    for r in range(5):
        d1, psi1 = segments.cumulative(*segments.arcs(u[r], dt[r]))
        np.testing.assert_array_equal(d[r], d1)
        np.testing.assert_array_equal(psi[r], psi1)
        np.testing.assert_array_equal(
            segments.propagate_covariance(np.zeros((4, 4)), a[r], d1, q[r]),
            segments.propagate_covariance(np.zeros((4, 4)), a[r], d[r], q[r]))
        phi = segments.transitions(a[r], d1)
        np.testing.assert_allclose(phi @ noise[r] @ np.swapaxes(phi, 1, 2),
                                   segments.propagate_covariance(np.zeros((4, 4)), a[r], d1,
                                                                 q[r]), atol=1e-12)
