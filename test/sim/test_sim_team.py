"""The team simulator (sim.team): visibility, the sightings against the truth, misses, seeds."""
from __future__ import annotations

import math

import numpy as np
import pytest
from relloc_ros.core.errors import ConfigError
from relloc_ros.sim.simulate import range_bearing_of
from relloc_ros.sim.team import simulate_team, TeamSimConfig
from scipy import stats


def _team(seed: int = 0, **changes: object):
    return simulate_team(TeamSimConfig(duration_s=20.0, **changes), np.random.default_rng(seed))


def test_noise_free_sightings_are_the_truth_and_only_the_visible_ones():
    sim = _team(range_bearing_noise=(0.0, 0.0, 0.0), miss_probability=0.0)
    assert sim.z.shape[0] > 0
    for stamp, o, t, z in zip(sim.sighting_stamps_ns.tolist(), sim.observer.tolist(),
                              sim.target.tolist(), sim.z):
        k = sim.index(stamp)
        np.testing.assert_allclose(z, range_bearing_of(sim.relative(o, t)[k, :3]), atol=1e-12)
        assert z[0] <= 6.0 and abs(z[1]) <= math.pi / 3.0 + 1e-12
    # and every visible pair at a sighting stamp is sighted (no misses)
    every = 10  # 50 Hz odometry, 5 Hz sightings
    seen = set(zip(sim.sighting_stamps_ns.tolist(), sim.observer.tolist(), sim.target.tolist()))
    for k in range(every, sim.stamps_ns.size, every):
        for o in range(4):
            for t in range(4):
                if o == t:
                    continue
                h = range_bearing_of(sim.relative(o, t)[k, :3])
                visible = h[0] <= 6.0 and abs(h[1]) <= math.pi / 3.0
                assert ((int(sim.stamps_ns[k]), o, t) in seen) == visible


def test_misses_follow_their_probability():
    full = _team(1, miss_probability=0.0, field_of_view=2 * math.pi, max_range=100.0)
    assert full.z.shape[0] == 100 * 12  # every ordered pair, 100 looks
    half = _team(1, miss_probability=0.5, field_of_view=2 * math.pi, max_range=100.0)
    lo, hi = stats.binom.ppf([0.0005, 0.9995], 1200, 0.5)
    assert lo <= half.z.shape[0] <= hi


def test_the_robots_follow_their_reported_twists_up_to_the_process_noise():
    quiet = _team(2, process_noise=(0.0,) * 4)
    dt = 1.0 / 50.0
    for r in range(4):
        v, w = quiet.odometry[r, 0, 0], quiet.odometry[r, 0, 3]
        step = np.diff(quiet.world[r, :, :2], axis=0)
        np.testing.assert_allclose(np.linalg.norm(step, axis=1), 2 * v / w * math.sin(w * dt / 2),
                                   rtol=1e-9)
        np.testing.assert_allclose(np.diff(quiet.world[r, :, 3]), w * dt, rtol=1e-12)


def test_the_same_seed_gives_the_same_team():
    a, b = _team(3), _team(3)
    np.testing.assert_array_equal(a.world, b.world)
    np.testing.assert_array_equal(a.z, b.z)
    assert not np.array_equal(a.world, _team(4).world)


@pytest.mark.parametrize('change, message', [
    ({'robots': 1}, 'robots'), ({'sighting_rate_hz': 7.0}, 'must divide'),
    ({'miss_probability': 1.0}, 'miss_probability'), ({'field_of_view': 7.0}, 'field_of_view'),
    ({'process_noise': (1.0, 2.0)}, 'process_noise'), ({'max_range': -1.0}, 'max_range')])
def test_bad_settings_are_refused(change, message):
    with pytest.raises(ConfigError, match=message):
        TeamSimConfig(**change)
