"""The node benchmark's readings (relloc_ros.bench.nodeload) on records whose answers are known.

A synthetic load record: sightings every 5 ms, ticks every 20 ms that include every sighting
stamped up to 2 ms before them, estimates whose x variance is the reference for that count.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from relloc_ros.bench import nodeload

MS = 1_000_000
T0 = 1_700_000_000 * 1_000_000_000
Z = [2.0, 0.5, 0.0]


def record(sightings: int = 400, delivery_ms: float = 2.0, drop: tuple[int, ...] = (),
           skew: float = 0.0) -> dict[str, Any]:
    """Return a record of sightings every 5 ms, ticks every 20 ms (+1 ms) (module docstring)."""
    stamps = [T0 + j * 5 * MS for j in range(sightings)]
    ref = nodeload.reference_variances(nodeload.node_config(nodeload.LATENCY_PARAMETERS), Z,
                                       sightings)
    received = [s for j, s in enumerate(stamps) if j not in drop]
    estimates = []
    for k in range(sightings // 4 + 2):
        tick = T0 + k * 20 * MS + MS
        n = sum(1 for s in received if s <= tick - int(delivery_ms * MS))
        if n:
            estimates.append([tick + MS // 2, tick, float(ref[n - 1]) * (1.0 + skew),
                              tick + MS // 2 + 2 * MS, tick + MS // 4])
    return {'sighting_stamps_ns': stamps, 'estimates': estimates, 'statuses': [],
            'parameters': {'sighting': Z}, 'start_ns': T0, 'measure_start_ns': T0,
            'end_ns': stamps[-1] + 5 * MS,
            'published': {'local/odom': 1, 'target/odom': 1, 'range_bearing': sightings}}


def test_latency_is_the_wait_for_the_next_tick_that_includes_the_sighting() -> None:
    rec = record()
    est = nodeload.sightings_included(rec, nodeload.node_config(nodeload.LATENCY_PARAMETERS))
    assert est.unmatched == 0 and est.mismatch <= nodeload.MATCH_TOLERANCE
    lat = nodeload.latencies(rec, est)
    stamps = np.array(rec['sighting_stamps_ns'], dtype=np.int64)
    # sighting j is in the first tick at or after its stamp + 2 ms; ticks at 20 k + 1 ms
    first_tick = T0 + MS - 20 * MS * ((T0 + MS - 2 * MS - stamps) // (20 * MS))
    np.testing.assert_allclose(lat.to_stamp_s, (first_tick - stamps) * 1e-9, atol=1e-12)
    np.testing.assert_allclose(lat.to_arrival_s, lat.to_stamp_s + 0.5e-3, atol=1e-12)
    np.testing.assert_allclose(lat.to_taken_s, lat.to_arrival_s + 2e-3, atol=1e-12)
    np.testing.assert_allclose(lat.to_sent_s, lat.to_stamp_s + 0.25e-3, atol=1e-12)
    # a record without callback and source times (three columns) reads them as the arrivals
    old = dict(rec, estimates=[e[:3] for e in rec['estimates']])
    old_lat = nodeload.latencies(old, nodeload.sightings_included(
        old, nodeload.node_config(nodeload.LATENCY_PARAMETERS)))
    np.testing.assert_array_equal(old_lat.to_taken_s, lat.to_arrival_s)
    np.testing.assert_array_equal(old_lat.to_sent_s, lat.to_arrival_s)
    assert lat.never == 0 and lat.to_stamp_s.min() >= 2e-3 and lat.to_stamp_s.max() <= 22e-3
    lag = nodeload.content_lag(rec, est)
    assert lag.min() >= 0.0 and lag.max() <= 5e-3


def test_a_variance_that_matches_no_count_is_not_read() -> None:
    rec = record(skew=1e-3)
    est = nodeload.sightings_included(rec, nodeload.node_config(nodeload.LATENCY_PARAMETERS))
    assert est.unmatched == len(rec['estimates'])


def test_lost_sightings_make_the_latency_longer_never_shorter() -> None:
    config = nodeload.node_config(nodeload.LATENCY_PARAMETERS)
    clean = nodeload.latencies(rec := record(), nodeload.sightings_included(rec, config))
    lossy_rec = record(drop=(10, 11, 12, 200))
    lossy = nodeload.latencies(lossy_rec, nodeload.sightings_included(lossy_rec, config))
    n = lossy.to_stamp_s.size
    assert np.all(lossy.to_stamp_s >= clean.to_stamp_s[:n] - 1e-12)
    assert lossy.never == 4  # the last four published are never reached


def test_cpu_share_is_cpu_time_over_wall_time_inside_the_window() -> None:
    samples = [nodeload.ProcSample(T0 + k * 100 * MS, 0.05 * k, 1000) for k in range(21)]
    assert nodeload.cpu_share(samples, T0 + 50 * MS, T0 + 1950 * MS) == pytest.approx(0.5)
    with pytest.raises(nodeload.LoadRunError):
        nodeload.cpu_share(samples, T0 + 10 * MS, T0 + 20 * MS)


def test_parameters_are_formatted_for_ros_args() -> None:
    assert nodeload.ros_args({'duration': 20.0, 'observe_estimate': False, 'n': 3,
                              'process_noise': [0.0, 1e-05], 'output': '/tmp/x.json'}) == [
        '-p', 'duration:=20.0', '-p', 'observe_estimate:=false', '-p', 'n:=3',
        '-p', 'process_noise:=[0.0,1e-05]', '-p', 'output:=/tmp/x.json']
