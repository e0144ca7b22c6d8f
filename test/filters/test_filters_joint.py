"""The joint filter of team mode (filters.joint) against the single-pair filters and the truth.

- with one target, every step equals the single-pair IEKF and EKF (filters.iekf, filters.ekf)
  to 1e-9: predictions in each noise mode, with dropout, and every sighting (without the
  transport after a teammate's sighting, which the pair filter does not have);
- the sighting Jacobians, direct, reciprocal and between two teammates, against finite
  differences of the measurement through each filter's error;
- the process noise's coupling through the local robot's odometry against a Monte Carlo of
  the noisy twists;
- a team of three targets, sighted by the local robot and by each other, is consistent (with
  the transport, as the team estimator runs): its NEES lies in the chi-square band,
  including a target the local robot never sees itself.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from relloc_ros.core import models
from relloc_ros.core.config import MeasurementModel, ProcessNoiseMode
from relloc_ros.core.errors import ConfigError
from relloc_ros.core.geometry import arc_increment, rot_z, wrap_angle
from relloc_ros.filters import ekf, iekf, joint
from relloc_ros.filters.joint import Kind, LOCAL
from relloc_ros.filters.kalman import ProcessNoise
from scipy import stats

KINDS = (Kind.IEKF, Kind.EKF)
NOISE = ProcessNoise(np.diag([5e-3, 1e-5, 1e-5, 2e-2]), np.diag([1e-4, 1e-6, 1e-6, 1e-4]),
                     ProcessNoiseMode.AUTO)
RB_NOISE = np.diag([0.05 ** 2, 0.02 ** 2, 0.02 ** 2])


def _single(kind: Kind):
    return iekf if kind is Kind.IEKF else ekf


def _random_state(rng: np.random.Generator, n: int) -> np.ndarray:
    x = np.empty((n, 4))
    x[:, :2] = rng.uniform(-5.0, 5.0, (n, 2))
    x[:, :2] += np.sign(x[:, :2]) * 0.5  # never overhead
    x[:, 2] = rng.uniform(-0.5, 0.5, n)
    x[:, 3] = rng.uniform(-math.pi, math.pi, n)
    return x.reshape(-1)


def _random_covariance(rng: np.random.Generator, size: int) -> np.ndarray:
    a = rng.normal(size=(size, size)) * 0.1
    return a @ a.T + 0.01 * np.eye(size)


# --- one target: the single-pair filters ---

@pytest.mark.parametrize('kind', KINDS)
@pytest.mark.parametrize('case', ['fixed', 'odometry', 'auto_one_sided', 'dropout'])
def test_one_target_predicts_as_the_single_filter(kind, case):
    rng = np.random.default_rng(hash(case) % 2**32)
    for _ in range(20):
        x = _random_state(rng, 1)
        p = _random_covariance(rng, 4)
        u = rng.normal(size=8)
        density = dropout = None
        mode = ProcessNoiseMode.AUTO
        if case == 'odometry':
            density = rng.uniform(1e-4, 1e-2, 8)
        elif case == 'auto_one_sided':  # AUTO with no target variance: the fixed density
            density = np.concatenate([rng.uniform(1e-4, 1e-2, 4), np.zeros(4)])
        elif case == 'dropout':
            density = rng.uniform(1e-4, 1e-2, 8)
            dropout = np.concatenate([np.zeros(4), rng.uniform(0.1, 1.0, 4)])
        elif case == 'fixed':
            mode = ProcessNoiseMode.FIXED
            density = rng.uniform(1e-4, 1e-2, 8)
        noise = NOISE._replace(mode=mode)
        want_x, want_p = _single(kind).predict(x, p, u, 0.05, noise, density, dropout)
        got_x, got_p = joint.predict(kind, x, p, u[:4], u[4:].reshape(1, 4), 0.05, noise,
                                     density, dropout)
        np.testing.assert_allclose(got_x, want_x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(got_p, want_p, rtol=0, atol=1e-9)


@pytest.mark.parametrize('kind', KINDS)
@pytest.mark.parametrize('model, direct', [
    (MeasurementModel.RANGE_BEARING, True), (MeasurementModel.RANGE_BEARING, False),
    (MeasurementModel.POSITION, True), (MeasurementModel.RECIPROCAL, True)])
def test_one_target_updates_as_the_single_filter(kind, model, direct):
    rng = np.random.default_rng(7)
    for _ in range(20):
        x = _random_state(rng, 1)
        p = _random_covariance(rng, 4)
        if model is MeasurementModel.POSITION:
            z, noise = x[:3] + rng.normal(size=3) * 0.1, np.eye(3) * 0.01
        elif model is MeasurementModel.RECIPROCAL:
            z = models.range_bearing(models.reciprocal_position(x)) + rng.normal(size=3) * 0.05
            noise = RB_NOISE
        else:
            z, noise = models.range_bearing(x[:3]) + rng.normal(size=3) * 0.05, RB_NOISE
        if kind is Kind.IEKF:
            want_x, want_p, want = iekf.update(x, p, model, z, noise, 0.0, direct)
        else:
            want_x, want_p, want = ekf.update(x, p, model, z, noise, 0.0)
        observer, target = (0, LOCAL) if model is MeasurementModel.RECIPROCAL else (LOCAL, 0)
        got_x, got_p, got = joint.update(
            kind, x, p, observer, target, z, noise, 0.0,
            MeasurementModel.RANGE_BEARING if model is MeasurementModel.RECIPROCAL else model,
            direct, transport=False)
        np.testing.assert_allclose(got_x, want_x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(got_p, want_p, rtol=0, atol=1e-9)
        assert got.nis == pytest.approx(want.nis, rel=1e-9)


@pytest.mark.parametrize('kind', KINDS)
def test_one_target_sequence_equals_the_single_filter(kind):
    """A run of 300 steps with sightings both ways: the same estimate to 1e-9."""
    rng = np.random.default_rng(3)
    x = np.array([3.0, 1.0, 0.2, 0.4])
    p = np.diag([0.1, 0.1, 0.01, 0.2])
    xj, pj = x.copy(), p.copy()
    for k in range(300):
        u = np.array([0.5, 0.0, 0.0, 0.2, 0.4, 0.1, 0.0, -0.3]) + rng.normal(size=8) * 0.05
        density = rng.uniform(1e-4, 1e-3, 8)
        x, p = _single(kind).predict(x, p, u, 0.01, NOISE, density)
        xj, pj = joint.predict(kind, xj, pj, u[:4], u[4:].reshape(1, 4), 0.01, NOISE, density)
        if k % 5 == 0:
            z = models.range_bearing(x[:3]) + rng.normal(size=3) * 0.03
            x, p, _ = _single(kind).update(x, p, MeasurementModel.RANGE_BEARING, z, RB_NOISE,
                                           16.0, *([] if kind is Kind.EKF else [False]))
            xj, pj, _ = joint.update(kind, xj, pj, LOCAL, 0, z, RB_NOISE, 16.0,
                                     direct=kind is Kind.EKF)
        if k % 7 == 3:
            z = (models.range_bearing(models.reciprocal_position(x))
                 + rng.normal(size=3) * 0.03)
            x, p, _ = _single(kind).update(x, p, MeasurementModel.RECIPROCAL, z, RB_NOISE, 16.0)
            xj, pj, _ = joint.update(kind, xj, pj, 0, LOCAL, z, RB_NOISE, 16.0,
                                     transport=False)
    np.testing.assert_allclose(xj, x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(pj, p, rtol=0, atol=1e-9)


# --- Jacobians against finite differences ---

def _perturbed(kind: Kind, xs: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Return the true state whose error from xs is delta (each block in its coordinates)."""
    x = xs.reshape(-1, 4).copy()
    d = delta.reshape(-1, 4)
    if kind is Kind.IEKF:
        for j in range(x.shape[0]):
            x[j, :3] = x[j, :3] + rot_z(x[j, 3]) @ d[j, :3]
    else:
        x[:, :3] += d[:, :3]
    x[:, 3] += d[:, 3]
    return x.reshape(-1)


def _h(xs: np.ndarray, observer: int, target: int) -> np.ndarray:
    return models.range_bearing(joint.relative_position(xs, observer, target))


@pytest.mark.parametrize('kind', KINDS)
@pytest.mark.parametrize('observer, target', [(LOCAL, 1), (2, LOCAL), (0, 2), (2, 0), (1, 0)])
def test_sighting_jacobian_against_finite_differences(kind, observer, target):
    rng = np.random.default_rng(11)
    for _ in range(10):
        xs = _random_state(rng, 3)
        z = _h(xs, observer, target)
        _, H, _ = joint.linearize(kind, xs, observer, target, z, RB_NOISE)
        eps = 1e-6
        numeric = np.zeros_like(H)
        for i in range(xs.size):
            e = np.zeros(xs.size)
            e[i] = eps
            hi, lo = _h(_perturbed(kind, xs, e), observer, target), _h(
                _perturbed(kind, xs, -e), observer, target)
            diff = hi - lo
            diff[1:] = [wrap_angle(v) for v in diff[1:]]
            numeric[:, i] = diff / (2 * eps)
        np.testing.assert_allclose(H, numeric, rtol=1e-5, atol=1e-7)
        # the blocks of robots not in the sighting are zero
        for j in range(3):
            if j not in (observer, target):
                assert not np.any(H[:, 4 * j:4 * j + 4])


@pytest.mark.parametrize('kind', KINDS)
def test_converted_teammate_sighting_jacobian(kind):
    rng = np.random.default_rng(5)
    xs = _random_state(rng, 2)
    q = joint.relative_position(xs, 0, 1)
    nu, H, N = joint.linearize(kind, xs, 0, 1, models.range_bearing(q), RB_NOISE,
                               direct=False)
    want = joint.position_jacobian(kind, xs, 0, 1)
    if kind is Kind.IEKF:
        np.testing.assert_allclose(H, want, atol=1e-12)
        np.testing.assert_allclose(nu, 0.0, atol=1e-12)
        assert np.all(np.linalg.eigvalsh(N) > 0)
    else:  # the EKF linearizes range-bearing directly
        np.testing.assert_allclose(H, models.J_rb_p(q) @ want, atol=1e-12)


def test_bad_pairs_are_refused():
    xs = np.zeros(8) + 1.0
    with pytest.raises(ConfigError, match='no target 2'):
        joint.linearize(Kind.IEKF, xs, LOCAL, 2, np.ones(3), RB_NOISE)
    with pytest.raises(ConfigError, match='does not sight itself'):
        joint.linearize(Kind.IEKF, xs, 1, 1, np.ones(3), RB_NOISE)
    with pytest.raises(ConfigError, match='4 numbers per target'):
        joint.transition(Kind.IEKF, np.zeros(6), np.zeros(4), np.zeros((1, 4)), 0.1)


# --- the local robot's odometry noise couples the targets ---

def _move(pose: np.ndarray, twist: np.ndarray, dt: float) -> np.ndarray:
    """World pose (x, y, z, yaw) moved along its body twist's arc over dt."""
    d, psi = arc_increment(twist, dt)
    out = pose.copy()
    out[:3] = pose[:3] + rot_z(pose[3]) @ d
    out[3] = pose[3] + psi
    return out


def _relative(local: np.ndarray, other: np.ndarray) -> np.ndarray:
    return np.concatenate([rot_z(local[3]).T @ (other[:3] - local[:3]),
                           [wrap_angle(other[3] - local[3])]])


def _errors(kind: Kind, truth: np.ndarray, xs: np.ndarray) -> np.ndarray:
    t, e = truth.reshape(-1, 4), xs.reshape(-1, 4)
    out = np.empty_like(t)
    for j in range(t.shape[0]):
        dp = t[j, :3] - e[j, :3]
        out[j, :3] = rot_z(e[j, 3]).T @ dp if kind is Kind.IEKF else dp
        out[j, 3] = wrap_angle(t[j, 3] - e[j, 3])
    return out.reshape(-1)


@pytest.mark.parametrize('kind', KINDS)
def test_shared_odometry_noise_correlates_targets_as_a_monte_carlo_does(kind):
    """Propagate from a known state with noisy twists; the sample covariance is P's."""
    rng = np.random.default_rng(21)
    world = [np.zeros(4), np.array([4.0, 1.0, 0.3, 0.5]), np.array([-2.0, 3.0, 0.0, -1.0])]
    u_l = np.array([0.6, 0.0, 0.0, 0.3])
    u_t = np.array([[0.4, 0.1, 0.0, -0.2], [0.2, 0.0, 0.0, 0.5]])
    density = np.concatenate([[4e-3, 4e-3, 1e-6, 2e-3], [2e-3, 2e-3, 1e-6, 1e-3] * 2])
    noise = NOISE._replace(floor=np.zeros((4, 4)), mode=ProcessNoiseMode.ODOMETRY)
    xs0 = np.concatenate([_relative(world[0], world[1]), _relative(world[0], world[2])])
    dt, steps, runs = 0.02, 25, 3000
    xs, p = xs0.copy(), np.zeros((8, 8))
    for _ in range(steps):
        xs, p = joint.predict(kind, xs, p, u_l, u_t, dt, noise, density)
    errors = np.empty((runs, 8))
    for r in range(runs):
        poses = [w.copy() for w in world]
        for _ in range(steps):
            noisy = rng.normal(size=12) * np.sqrt(density / dt)
            poses[0] = _move(poses[0], u_l + noisy[0:4], dt)
            poses[1] = _move(poses[1], u_t[0] + noisy[4:8], dt)
            poses[2] = _move(poses[2], u_t[1] + noisy[8:12], dt)
        truth = np.concatenate([_relative(poses[0], poses[1]), _relative(poses[0], poses[2])])
        errors[r] = _errors(kind, truth, xs)
    sample = np.cov(errors.T)
    cross = p[0:4, 4:8]
    assert np.abs(cross).max() > 0.2 * np.abs(p).max()  # the coupling is not small
    # the sample covariance's own spread: about sqrt(2/runs) of the diagonal scale
    scale = np.sqrt(np.outer(np.diag(p), np.diag(p)))
    np.testing.assert_array_less(np.abs(sample - p), 0.1 * scale + 1e-9)


# --- consistency of a team ---

def _team_nees(kind: Kind, runs: int, seed: int,
               teammates: bool) -> tuple[np.ndarray, np.ndarray]:
    """NEES per run at the end, and the final variance of the target L never sees (T2)."""
    rng = np.random.default_rng(seed)
    q = np.array([2e-3, 2e-3, 1e-6, 1e-3])  # target motion noise, own frame
    noise = ProcessNoise(np.diag(q), np.zeros((4, 4)), ProcessNoiseMode.FIXED)
    u_l = np.array([0.5, 0.0, 0.0, 0.1])
    u_t = np.array([[0.5, 0.0, 0.0, -0.2], [0.4, 0.1, 0.0, 0.3], [0.3, 0.0, 0.0, 0.2]])
    dt, steps = 0.05, 200
    nees, hidden = np.empty(runs), np.empty(runs)
    for r in range(runs):
        world = [np.zeros(4), np.array([3.0, 1.0, 0.2, 0.3]), np.array([2.0, -3.0, 0.0, 1.0]),
                 np.array([5.0, -1.0, 0.4, -2.0])]
        p = np.diag([0.2, 0.2, 0.02, 0.3] * 3)
        truth = np.concatenate([_relative(world[0], w) for w in world[1:]])
        xs = _perturbed(kind, truth, rng.multivariate_normal(np.zeros(12), p))
        for k in range(steps):
            world[0] = _move(world[0], u_l, dt)
            for j in range(3):
                world[j + 1] = _move(world[j + 1], u_t[j], dt)
                w = rng.normal(size=4) * np.sqrt(q * dt)  # in the target's own frame
                world[j + 1][:3] += rot_z(world[j + 1][3]) @ w[:3]
                world[j + 1][3] += w[3]
            xs, p = joint.predict(kind, xs, p, u_l, u_t, dt, noise)
            truth = np.concatenate([_relative(world[0], w) for w in world[1:]])
            # L sees T0 and T1; T0 sees T2 and T1 sees L; T2 sees T1
            pairs = [(LOCAL, 0), (LOCAL, 1), (1, LOCAL)]
            if teammates:
                pairs += [(0, 2), (2, 1)]
            for observer, target in pairs:
                if (k + observer + 2 * target) % 4:
                    continue
                zt = _h(truth, observer, target)
                z = zt + rng.multivariate_normal(np.zeros(3), RB_NOISE)
                xs, p, _ = joint.update(kind, xs, p, observer, target, z, RB_NOISE, 0.0)
        e = _errors(kind, truth, xs)
        nees[r] = float(e @ np.linalg.solve(p, e))
        hidden[r] = float(np.trace(p[8:11, 8:11]))
    return nees, hidden


@pytest.mark.parametrize('kind', KINDS)
def test_team_is_consistent_with_sightings_between_teammates(kind):
    runs = 60
    nees, hidden = _team_nees(kind, runs, 1, teammates=True)
    lo, hi = stats.chi2.ppf([0.005, 0.995], 12 * runs) / runs
    assert lo <= nees.mean() <= hi, (nees.mean(), lo, hi)
    _, unseen = _team_nees(kind, 5, 2, teammates=False)
    # T2, never sighted by L, is held by T0's sightings: its variance stays bounded
    assert np.median(hidden) < 0.1 * np.median(unseen), (np.median(hidden), np.median(unseen))


@pytest.mark.parametrize('kind', KINDS)
def test_consistent_on_a_simulated_team_with_every_robot_s_odometry_noisy(kind):
    """Robot 0 tracks three teammates from every sighting of a simulated team (sim.team).

    Every robot's true twist strays from its odometry with the density the filter is told,
    the local robot's too: only the joint covariance's cross terms make that consistent.
    (At four times this density, 0.45 m/s of twist noise per 20 ms step, both filters' mean
    NEES rose to about 14.5 over 30 runs: first order no longer holds as well there.)
    """
    from relloc_ros.sim.team import simulate_team, TeamSimConfig
    q = np.array([1e-3, 1e-3, 1e-6, 1e-3])
    noise = ProcessNoise(np.diag(q), np.zeros((4, 4)), ProcessNoiseMode.ODOMETRY)
    density = np.tile(q, 4)
    runs, nees = 20, []
    for seed in range(runs):
        sim = simulate_team(TeamSimConfig(duration_s=15.0, process_noise=tuple(q),
                                          field_of_view=math.pi, miss_probability=0.3),
                            np.random.default_rng(seed))
        rng = np.random.default_rng(100 + seed)
        dt = 1.0 / sim.config.odom_rate_hz
        p = np.diag([0.1, 0.1, 0.01, 0.1] * 3)
        truth = np.concatenate([sim.relative(0, t)[0] for t in (1, 2, 3)])
        xs = _perturbed(kind, truth, rng.multivariate_normal(np.zeros(12), p))
        by_row: dict[int, list[int]] = {}
        for m, stamp in enumerate(sim.sighting_stamps_ns.tolist()):
            by_row.setdefault(sim.index(stamp), []).append(m)
        noise_rb = np.diag(sim.config.range_bearing_noise)
        last = sim.stamps_ns.size - 1
        for k in range(last + 1):
            for m in by_row.get(k, []):
                o, t = (int(sim.observer[m]) - 1, int(sim.target[m]) - 1)
                xs, p, _ = joint.update(kind, xs, p, o, t, sim.z[m], noise_rb, 0.0)
            if k < last:
                xs, p = joint.predict(kind, xs, p, sim.odometry[0, k], sim.odometry[1:, k], dt,
                                      noise, density)
        truth = np.concatenate([sim.relative(0, t)[last] for t in (1, 2, 3)])
        e = _errors(kind, truth, xs)
        nees.append(float(e @ np.linalg.solve(p, e)))
    lo, hi = stats.chi2.ppf([0.005, 0.995], 12 * runs) / runs
    assert lo <= np.mean(nees) <= hi, (np.mean(nees), lo, hi)
