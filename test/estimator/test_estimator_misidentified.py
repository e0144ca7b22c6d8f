"""A run of gated sightings that was not the target: the restart it caused is undone."""
from __future__ import annotations

import numpy as np
import pytest
from relloc_ros.core import models
from relloc_ros.core.config import EstimatorConfig
from relloc_ros.estimator.timeline import RelativeEstimator, Robot, SightingStatus

NS = 1_000_000_000
TARGET = np.array([3.0, 1.0, 0.0, 0.4])
LANDMARK = np.array([-2.0, 2.5, 0.0])


def _run(cfg: EstimatorConfig, sightings: list[tuple[int, np.ndarray]],
         until: int) -> tuple[RelativeEstimator, list[SightingStatus]]:
    """Both robots still (odometry at 50 Hz), the given range-bearing sightings."""
    est = RelativeEstimator(cfg)
    events = [(t, 'o', None) for t in range(NS, until, NS // 50)]
    events += [(t, 's', z) for t, z in sightings]
    statuses = []
    for t, kind, z in sorted(events, key=lambda e: (e[0], e[1])):
        if kind == 'o':
            for robot in (Robot.LOCAL, Robot.TARGET):
                est.add_odometry(robot, t, np.zeros(4))
        else:
            est.add_sighting(t, z)
        statuses += [o.status for o in est.advance(t)]
    return est, statuses


def _sightings(where: list[np.ndarray], seed: int = 0) -> list[tuple[int, np.ndarray]]:
    rng = np.random.default_rng(seed)
    out = []
    for i, p in enumerate(where):
        z = np.array(models.range_bearing(p)) + rng.normal(0.0, [0.02, 0.005, 0.005])
        out.append((NS + 1 + i * NS // 5, z))
    return out


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
def test_a_misread_burst_is_undone_by_the_next_sighting_of_the_target(name: str) -> None:
    """Undo the restart of three sightings of a landmark read as the target.

    The next true sighting is the rival's: back to it, as if the three had never come
    (counted).
    """
    cfg = EstimatorConfig(filter=name, gate_threshold=16.27, reinit_after_gated=3,
                          misidentification_check=True,
                          measurement_noise=(4e-4, 2.5e-5, 2.5e-5))
    where = [TARGET[:3]] * 20 + [LANDMARK] * 3 + [TARGET[:3]] * 10
    sightings = _sightings(where)
    est, statuses = _run(cfg, sightings, 8 * NS)
    assert statuses[20:24] == [SightingStatus.GATED, SightingStatus.GATED,
                               SightingStatus.INITIALIZED, SightingStatus.ACCEPTED]
    assert est.counters['reinitialized'] == 1 and est.counters['misidentified'] == 1
    clean, _ = _run(cfg, sightings[:20] + sightings[23:], 8 * NS)
    np.testing.assert_allclose(est.estimate().state, clean.estimate().state, atol=1e-12)
    np.testing.assert_allclose(est.estimate().covariance, clean.estimate().covariance,
                               atol=1e-12)


@pytest.mark.parametrize('name', ['iekf', 'ekf'])
def test_a_target_that_is_really_elsewhere_stays_restarted(name: str) -> None:
    """The target jumps 5 m and stays there: the restart holds, the rival is dropped."""
    cfg = EstimatorConfig(filter=name, gate_threshold=16.27, reinit_after_gated=3,
                          misidentification_check=True,
                          measurement_noise=(4e-4, 2.5e-5, 2.5e-5))
    where = [TARGET[:3]] * 20 + [LANDMARK] * 15
    est, statuses = _run(cfg, _sightings(where), 8 * NS)
    assert est.counters['reinitialized'] == 1 and est.counters.get('misidentified', 0) == 0
    assert statuses[23:] == [SightingStatus.ACCEPTED] * 12
    assert np.linalg.norm(est.estimate().state[:3] - LANDMARK) < 0.1
