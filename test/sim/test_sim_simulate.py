"""Simulator: analytic trajectories, relative dynamics, noise statistics, stamps, validation."""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from relloc_ros.core import geometry
from relloc_ros.core.errors import ConfigError
from relloc_ros.sim import (
    integrate_twist, range_bearing_of, relative_pose, SCENARIO_NAMES, SimConfig, simulate,
    simulate_runs, VelocitySchedule)

NS = 1_000_000_000
QUIET: dict[str, Any] = {
    'process_noise': (0.0, 0.0, 0.0, 0.0), 'position_noise': (0.0, 0.0, 0.0),
    'range_bearing_noise': (0.0, 0.0, 0.0)}


def seconds(stamps_ns: np.ndarray, start_ns: int = SimConfig().start_ns) -> np.ndarray:
    return (stamps_ns - start_ns) / NS


def test_noise_free_permanent_circles() -> None:
    """Both robots on circles of radius v/|w| = 1 m; world poses match the closed form."""
    res = simulate(VelocitySchedule.permanent(), SimConfig(**QUIET), np.random.default_rng(0))
    t = seconds(res.truth_stamps_ns)
    loc, tgt = res.truth_local_world, res.truth_target_world
    # Local: v = 0.5, w = -0.5 from the origin heading 0: centre (0, -1), radius 1.
    np.testing.assert_allclose(loc[:, 0], np.sin(0.5 * t), atol=1e-9)
    np.testing.assert_allclose(loc[:, 1], -(1.0 - np.cos(0.5 * t)), atol=1e-9)
    np.testing.assert_allclose(loc[:, 2], 0.0, atol=0.0)
    np.testing.assert_allclose(np.hypot(loc[:, 0], loc[:, 1] + 1.0), 1.0, atol=1e-9)
    np.testing.assert_allclose(geometry.wrap_angles(loc[:, 3] + 0.5 * t), 0.0, atol=1e-9)
    # Target: v = 0.5, w = 0.5 from (2, 0, 0.5) heading 0: centre (2, 1), radius 1.
    np.testing.assert_allclose(tgt[:, 0], 2.0 + np.sin(0.5 * t), atol=1e-9)
    np.testing.assert_allclose(tgt[:, 1], 1.0 - np.cos(0.5 * t), atol=1e-9)
    np.testing.assert_allclose(tgt[:, 2], 0.5, atol=1e-12)
    np.testing.assert_allclose(np.hypot(tgt[:, 0] - 2.0, tgt[:, 1] - 1.0), 1.0, atol=1e-9)
    assert np.all((loc[:, 3] >= -math.pi) & (loc[:, 3] < math.pi))
    np.testing.assert_array_equal(res.truth[0], [2.0, 0.0, 0.5, 0.0])


def test_relative_truth_hand_computed() -> None:
    """At t = pi: l at (1, -1) yaw -pi/2, i at (3, 1) yaw pi/2, so p = R(pi/2)(2, 2) = (-2, 2).

    At t = 2 pi: l at (0, -2) yaw -pi, i at (2, 2) yaw pi, so p = R(pi)(2, 4) = (-2, -4).
    The odometry rate 100/pi Hz puts both instants on stamps (to 0.5 ns).
    """
    rate = 100.0 / math.pi
    cfg = SimConfig(duration_s=2 * math.pi + 0.05, odom_rate_hz=rate, sighting_rate_hz=rate,
                    **QUIET)
    res = simulate(VelocitySchedule.permanent(), cfg, np.random.default_rng(0))
    t = seconds(res.truth_stamps_ns)
    k1 = int(np.argmin(np.abs(t - math.pi)))
    k2 = int(np.argmin(np.abs(t - 2 * math.pi)))
    np.testing.assert_allclose(res.truth[k1, :3], [-2.0, 2.0, 0.5], atol=1e-8)
    assert abs(geometry.wrap_angle(res.truth[k1, 3] - math.pi)) < 1e-8
    assert res.truth[k1, 3] < 0.0  # wrapped to [-pi, pi): -pi, not +pi
    np.testing.assert_allclose(res.truth[k2], [-2.0, -4.0, 0.5, 0.0], atol=1e-8)
    # The sightings at those instants see the same pose, exactly (no noise).
    ts = seconds(res.sighting_stamps_ns)
    s1 = int(np.argmin(np.abs(ts - math.pi)))
    np.testing.assert_allclose(res.position[s1], [-2.0, 2.0, 0.5], atol=1e-8)
    np.testing.assert_allclose(
        res.range_bearing[s1], [math.sqrt(8.25), 0.75 * math.pi, math.atan2(0.5, math.sqrt(8))],
        atol=1e-8)


def test_relative_heading_rate() -> None:
    """The relative heading advances at w_i - w_l = 1 rad/s."""
    res = simulate(VelocitySchedule.permanent(), SimConfig(**QUIET), np.random.default_rng(0))
    t = seconds(res.truth_stamps_ns)
    theta = np.unwrap(res.truth[:, 3])
    np.testing.assert_allclose(theta, t, atol=1e-9)
    assert np.all((res.truth[:, 3] >= -math.pi) & (res.truth[:, 3] < math.pi))


def test_relative_truth_obeys_eq1() -> None:
    """Central differences of the relative truth match p_dot = R_theta v_i - v_l - w_l e3 x p."""
    sched = VelocitySchedule.from_rows([
        [0.0, 0.5, 0.1, 0.05, -0.5, 0.6, -0.2, -0.1, 0.7],
        [5.0, -0.3, 0.2, 0.0, 0.9, 0.8, 0.0, 0.2, -0.8]])
    cfg = SimConfig(duration_s=10.0, odom_rate_hz=1000.0, initial_state=(1.0, -2.0, 0.3, 2.5),
                    **QUIET)
    res = simulate(sched, cfg, np.random.default_rng(0))
    t = seconds(res.truth_stamps_ns)
    x = res.truth
    dt = 1e-3
    for t0 in (1.2345, 3.0, 7.777):
        k = int(np.argmin(np.abs(t - t0)))
        p, theta = x[k, :3], x[k, 3]
        v_l, v_i = sched.at(t[k])[0], sched.at(t[k])[1]
        p_dot = geometry.rot_z(theta) @ v_i[:3] - v_l[:3] - v_l[3] * (geometry.S_E3 @ p)
        fd = (x[k + 1, :3] - x[k - 1, :3]) / (2 * dt)
        np.testing.assert_allclose(fd, p_dot, atol=1e-5)
        fd_theta = geometry.wrap_angle(x[k + 1, 3] - x[k - 1, 3]) / (2 * dt)
        assert fd_theta == pytest.approx(v_i[3] - v_l[3], abs=1e-6)


def test_integrate_twist_matches_geometry_arc() -> None:
    """The vectorized arcs agree with core.geometry.arc_increment, including w -> 0."""
    rng = np.random.default_rng(3)
    pose = np.array([0.3, -1.0, 2.0, 0.8])
    for w in (0.0, 1e-12, -1e-7, 1e-3, 0.9, -2.5):
        twist = np.array([*rng.normal(size=3), w])
        for dt in (1e-3, 0.5, 3.0):
            out = integrate_twist(pose, twist, dt)
            d, dpsi = geometry.arc_increment(twist, dt)
            np.testing.assert_allclose(out[:3], pose[:3] + geometry.rot_z(pose[3]) @ d,
                                       atol=1e-12)
            assert out[3] == pytest.approx(pose[3] + dpsi, abs=1e-15)
    # Continuity at w = 0 against the straight line.
    straight = integrate_twist(pose, np.array([1.0, 0.5, 0.2, 0.0]), 2.0)
    bent = integrate_twist(pose, np.array([1.0, 0.5, 0.2, 1e-9]), 2.0)
    np.testing.assert_allclose(bent, straight, atol=1e-8)


def test_relative_pose_and_range_bearing_helpers() -> None:
    rel = relative_pose(np.array([1.0, 1.0, 0.0, math.pi / 2]), np.array([1.0, 3.0, 1.0, 0.0]))
    np.testing.assert_allclose(rel, [2.0, 0.0, 1.0, -math.pi / 2], atol=1e-12)
    np.testing.assert_allclose(range_bearing_of(np.array([3.0, 4.0, 0.0])),
                               [5.0, math.atan2(4, 3), 0.0])
    np.testing.assert_allclose(range_bearing_of(np.array([0.0, 0.0, -2.0])),
                               [2.0, 0.0, -math.pi / 2])


def test_deterministic_by_seed() -> None:
    sched = VelocitySchedule.non_permanent()
    cfg = SimConfig(local_odom_noise=(1e-3, 0.0, 0.0, 1e-3), target_odom_offset_s=0.003)
    a = simulate(sched, cfg, np.random.default_rng(7))
    b = simulate(sched, cfg, np.random.default_rng(7))
    c = simulate(sched, cfg, np.random.default_rng(8))
    for name in ('sighting_stamps_ns', 'position', 'range_bearing', 'truth_stamps_ns', 'truth',
                 'true_target_twist'):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    np.testing.assert_array_equal(a.local_odom.twist, b.local_odom.twist)
    np.testing.assert_array_equal(a.target_odom.twist, b.target_odom.twist)
    assert not np.array_equal(a.truth, c.truth)
    assert not a.truth.flags.writeable


def test_stamps() -> None:
    cfg = SimConfig(target_odom_offset_s=0.004, start_ns=1_700_000_000 * NS)
    res = simulate(VelocitySchedule.permanent(), cfg, np.random.default_rng(0))
    start = cfg.start_ns
    for arr in (res.local_odom.stamps_ns, res.target_odom.stamps_ns, res.sighting_stamps_ns,
                res.truth_stamps_ns):
        assert arr.dtype == np.int64
    np.testing.assert_array_equal(res.local_odom.stamps_ns,
                                  start + np.arange(3001, dtype=np.int64) * 10_000_000)
    np.testing.assert_array_equal(res.target_odom.stamps_ns, res.local_odom.stamps_ns + 4_000_000)
    np.testing.assert_array_equal(res.sighting_stamps_ns,
                                  start + np.arange(1, 601, dtype=np.int64) * 50_000_000)
    expected = np.union1d(res.local_odom.stamps_ns, res.sighting_stamps_ns)
    np.testing.assert_array_equal(res.truth_stamps_ns, expected)
    assert res.truth_stamps_ns.size == 3001  # every sighting stamp is also an odometry stamp
    assert res.truth.shape == (3001, 4)
    assert res.position.shape == res.range_bearing.shape == (600, 3)
    # Sightings at a rate that does not divide the odometry rate add their own truth rows.
    res2 = simulate(VelocitySchedule.permanent(), SimConfig(sighting_rate_hz=30.0, **QUIET),
                    np.random.default_rng(0))
    assert res2.truth_stamps_ns.size == 3001 + 900 - 300
    assert np.all(np.diff(res2.truth_stamps_ns) > 0)
    k = np.searchsorted(res2.truth_stamps_ns, res2.sighting_stamps_ns)
    np.testing.assert_allclose(res2.position, res2.truth[k, :3], atol=1e-12)


def test_process_noise_statistics() -> None:
    """The target's twist perturbation has variance Q / dt; the local robot's has none."""
    q = np.array([5e-3, 1e-5, 1e-5, 2e-2])
    cfg = SimConfig(duration_s=600.0, process_noise=tuple(q))
    sched = VelocitySchedule.permanent()
    res = simulate(sched, cfg, np.random.default_rng(11))
    pert = res.true_target_twist - sched.target[0]
    n = pert.shape[0]
    assert n == 60001
    # Relative standard error of a variance estimate: sqrt(2 / n) = 0.6 %; allow 3 %.
    np.testing.assert_allclose(np.var(pert, axis=0), q / 0.01, rtol=0.03)
    assert np.all(np.abs(np.mean(pert, axis=0)) < 4 * np.sqrt(q / 0.01 / n))
    corr = np.corrcoef(pert.T)
    np.testing.assert_allclose(corr, np.eye(4), atol=0.02)
    np.testing.assert_array_equal(res.true_local_twist, np.tile(sched.local[0], (n, 1)))
    # In paper mode the odometry reports the commanded twists.
    np.testing.assert_array_equal(res.target_odom.twist, np.tile(sched.target[0], (n, 1)))
    np.testing.assert_array_equal(res.target_odom.variance, np.zeros(4))


def test_process_noise_integrated_effect() -> None:
    """Over one step, the heading error gained has variance q_w dt (checked over many runs)."""
    cfg = SimConfig(duration_s=0.01, process_noise=(0.0, 0.0, 0.0, 2e-2), **{
        k: v for k, v in QUIET.items() if k != 'process_noise'})
    sched = VelocitySchedule.permanent()
    rng = np.random.default_rng(5)
    gained = np.array([simulate(sched, cfg, rng).truth[1, 3] - 0.01 for _ in range(4000)])
    assert np.var(gained) == pytest.approx(2e-2 * 0.01, rel=0.08)


def test_odometry_noise_mode() -> None:
    """With process noise 0 the truth follows the schedule, the reports carry the noise."""
    var_l = (1e-2, 4e-3, 0.0, 2e-3)
    var_i = (3e-2, 0.0, 1e-3, 5e-3)
    cfg = SimConfig(duration_s=300.0, process_noise=(0.0,) * 4, local_odom_noise=var_l,
                    target_odom_noise=var_i)
    sched = VelocitySchedule.permanent()
    res = simulate(sched, cfg, np.random.default_rng(2))
    np.testing.assert_array_equal(res.true_target_twist[:, :], sched.target[0][None, :].repeat(
        res.true_target_twist.shape[0], axis=0))
    noise_l = res.local_odom.twist - sched.local[0]
    noise_i = res.target_odom.twist - sched.target[0]
    np.testing.assert_allclose(np.var(noise_l, axis=0), var_l, rtol=0.05)
    np.testing.assert_allclose(np.var(noise_i, axis=0), var_i, rtol=0.05)
    np.testing.assert_array_equal(res.local_odom.variance, var_l)
    np.testing.assert_array_equal(res.target_odom.variance, var_i)
    # Truth equals the noise-free run.
    clean = simulate(sched, SimConfig(duration_s=300.0, **QUIET), np.random.default_rng(9))
    np.testing.assert_allclose(res.truth, clean.truth, atol=1e-12)


def test_sighting_noise_statistics() -> None:
    cfg = SimConfig(duration_s=600.0)
    res = simulate(VelocitySchedule.permanent(), cfg, np.random.default_rng(4))
    k = np.searchsorted(res.truth_stamps_ns, res.sighting_stamps_ns)
    assert np.array_equal(res.truth_stamps_ns[k], res.sighting_stamps_ns)
    p = res.truth[k, :3]
    e_p = res.position - p
    assert e_p.shape[0] == 12000
    # Relative standard error sqrt(2 / 12000) = 1.3 %; allow 5 %.
    np.testing.assert_allclose(np.var(e_p, axis=0), cfg.position_noise, rtol=0.05)
    e_rb = res.range_bearing - range_bearing_of(p)
    e_rb[:, 1] = geometry.wrap_angles(e_rb[:, 1])
    np.testing.assert_allclose(np.var(e_rb, axis=0), cfg.range_bearing_noise, rtol=0.05)
    np.testing.assert_allclose(np.mean(e_rb, axis=0), 0.0,
                               atol=4 * math.sqrt(0.01 / 12000))


def test_sighting_azimuth_wrapped() -> None:
    """A target straight behind: noisy azimuths fall on both sides of the seam, all wrapped."""
    cfg = SimConfig(initial_state=(-3.0, 0.0, 0.0, 0.0), range_bearing_noise=(0.01, 0.04, 0.01),
                    process_noise=(0.0,) * 4)
    sched = VelocitySchedule.from_rows([[0.0] * 9])
    res = simulate(sched, cfg, np.random.default_rng(6))
    az = res.range_bearing[:, 1]
    assert np.all((az >= -math.pi) & (az < math.pi))
    assert np.any(az > 2.5) and np.any(az < -2.5)
    assert np.max(np.abs(geometry.wrap_angles(az - math.pi))) < 1.0


def test_non_permanent_schedule_switching() -> None:
    sched = VelocitySchedule.non_permanent(30.0)
    np.testing.assert_array_equal(sched.starts_s, [0.0, 7.5, 15.0, 22.5])
    expected = [(0.8, 0.8), (0.8, -0.8), (-0.8, -0.8), (-0.8, 0.8)]
    for (v, w), t in zip(expected, (0.0, 7.5, 15.0, 22.5)):
        for tt in (t, t + 7.49):
            loc, tgt = sched.at(tt)
            np.testing.assert_array_equal(tgt, [v, 0.0, 0.0, w])
            np.testing.assert_array_equal(loc, [0.5, 0.0, 0.0, -0.5])
    np.testing.assert_array_equal(sched.at(-1.0)[1], [0.8, 0.0, 0.0, 0.8])
    np.testing.assert_array_equal(sched.at(1e6)[1], [-0.8, 0.0, 0.0, 0.8])

    cfg = SimConfig(target_odom_offset_s=0.004, **QUIET)
    res = simulate(sched, cfg, np.random.default_rng(0))
    ti = seconds(res.target_odom.stamps_ns)
    w_i = res.target_odom.twist[:, 3]
    for t_switch, before, after in ((7.5, 0.8, -0.8), (15.0, -0.8, -0.8), (22.5, -0.8, 0.8)):
        # The target's stamps are at 7.494, 7.504, ...: the switch shows at 7.504.
        assert w_i[np.argmin(np.abs(ti - (t_switch - 0.006)))] == before
        assert w_i[np.argmin(np.abs(ti - (t_switch + 0.004)))] == after
    # Truth: on the grid step starting at the local stamp 7.500 the target still turns at 0.8;
    # it switches at its own stamp 7.504.
    tg = seconds(res.grid_stamps_ns)
    assert res.true_target_twist[np.argmin(np.abs(tg - 7.500)), 3] == 0.8
    assert res.true_target_twist[np.argmin(np.abs(tg - 7.504)), 3] == -0.8
    # Before the target's first stamp it holds the first row.
    assert tg[0] == 0.0 and res.true_target_twist[0, 3] == 0.8


def test_schedule_rows_round_trip() -> None:
    rows = [[0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8],
            [2.0, 1.1, 1.2, 1.3, 1.4, 1.5, 1.6, 1.7, 1.8]]
    sched = VelocitySchedule.from_rows(rows)
    assert sched.to_rows() == rows
    assert VelocitySchedule.from_flat(sum(rows, [])) == sched
    np.testing.assert_array_equal(sched.at(2.0)[1], [1.5, 1.6, 1.7, 1.8])
    assert VelocitySchedule.by_name('permanent') == VelocitySchedule.permanent()
    assert VelocitySchedule.by_name('non_permanent', 40.0) == VelocitySchedule.non_permanent(40)
    assert not sched.starts_s.flags.writeable


@pytest.mark.parametrize('kwargs, field', [
    ({'process_noise': (5e-3, -1e-5, 1e-5, 2e-2)}, 'process_noise'),
    ({'position_noise': (0.05, 0.05)}, 'position_noise'),
    ({'range_bearing_noise': (0.01, float('nan'), 0.0025)}, 'range_bearing_noise'),
    ({'local_odom_noise': (0.0, 0.0, 0.0, -1.0)}, 'local_odom_noise'),
    ({'target_odom_noise': (0.0, 0.0, 0.0)}, 'target_odom_noise'),
    ({'initial_state': (1.0, 2.0, float('inf'), 0.0)}, 'initial_state'),
    ({'initial_state': 'abcd'}, 'initial_state'),
    ({'duration_s': 0.0}, 'duration_s'),
    ({'duration_s': float('inf')}, 'duration_s'),
    ({'odom_rate_hz': 0.0}, 'odom_rate_hz'),
    ({'odom_rate_hz': -100.0}, 'odom_rate_hz'),
    ({'sighting_rate_hz': 0.0}, 'sighting_rate_hz'),
    ({'sighting_rate_hz': float('nan')}, 'sighting_rate_hz'),
    ({'target_odom_offset_s': 0.01}, 'target_odom_offset_s'),
    ({'target_odom_offset_s': -0.001}, 'target_odom_offset_s'),
    ({'start_ns': 1.5}, 'start_ns'),
])
def test_bad_config_names_the_field(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        SimConfig(**kwargs)  # type: ignore[arg-type]


def test_config_normalizes_sequences() -> None:
    cfg = SimConfig(process_noise=[1, 2, 3, 4], odom_rate_hz=50)  # type: ignore[arg-type]
    assert cfg.process_noise == (1.0, 2.0, 3.0, 4.0)
    assert isinstance(cfg.odom_rate_hz, float)
    with pytest.raises(AttributeError):
        cfg.duration_s = 3.0  # type: ignore[misc]


def test_unknown_scenario_lists_names() -> None:
    with pytest.raises(ConfigError) as info:
        VelocitySchedule.by_name('circle')
    for name in SCENARIO_NAMES:
        assert name in str(info.value)


@pytest.mark.parametrize('rows, match', [
    ([[1.0] + [0.0] * 8], 'starts_s'),
    ([[0.0] * 9, [2.0] + [0.0] * 8, [1.0] + [0.0] * 8], 'ascending'),
    ([[0.0] * 9, [0.0] * 9], 'ascending'),
    ([[0.0] * 8], 'shape'),
    ([], 'shape'),
    ([[0.0] * 8 + [float('nan')]], 'finite'),
    ([['a'] * 9], 'numbers'),
])
def test_bad_schedule(rows: list[list[object]], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        VelocitySchedule.from_rows(rows)  # type: ignore[arg-type]


def test_bad_schedule_arrays() -> None:
    with pytest.raises(ConfigError, match='target'):
        VelocitySchedule(np.zeros(2), np.zeros((2, 4)), np.zeros((2, 3)))
    with pytest.raises(ConfigError, match='multiple of 9'):
        VelocitySchedule.from_flat([0.0] * 10)
    with pytest.raises(ConfigError, match='duration_s'):
        VelocitySchedule.non_permanent(-1.0)


@pytest.mark.parametrize('cfg', [
    SimConfig(duration_s=3.0),
    SimConfig(duration_s=3.0, sighting_rate_hz=30.0, target_odom_offset_s=0.004,
              local_odom_noise=(1e-3, 0.0, 0.0, 1e-3), target_odom_noise=(1e-3, 1e-4, 0.0, 0.0)),
])
def test_simulate_runs_equals_simulate_run_by_run(cfg: SimConfig) -> None:
    """Several runs at once give exactly what each generator gives through simulate."""
    sched = VelocitySchedule.non_permanent(3.0)
    runs = simulate_runs(sched, cfg, [np.random.default_rng([4, r]) for r in range(3)])
    assert len(runs) == 3
    for r, many in enumerate(runs):
        one = simulate(sched, cfg, np.random.default_rng([4, r]))
        for name in ('sighting_stamps_ns', 'position', 'range_bearing', 'truth_stamps_ns', 'truth',
                     'truth_local_world', 'truth_target_world', 'grid_stamps_ns',
                     'true_local_twist', 'true_target_twist'):
            np.testing.assert_array_equal(getattr(many, name), getattr(one, name))
            assert not getattr(many, name).flags.writeable
        for odom in ('local_odom', 'target_odom'):
            for name in ('stamps_ns', 'twist', 'variance'):
                np.testing.assert_array_equal(getattr(getattr(many, odom), name),
                                              getattr(getattr(one, odom), name))
    assert not np.array_equal(runs[0].truth, runs[1].truth)
