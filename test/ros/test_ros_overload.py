"""Overload: 10x the default input rates into a running estimator_node over DDS.

A separate load process (relloc_ros.bench.load, the node benchmark's load generator) publishes
2 x 1 kHz odometry and 200 Hz range-bearing sightings into one estimator_node for
``duration`` seconds (overload.yaml; ``RELLOC_OVERLOAD_S`` sets another length, e.g. 60) and
records every estimate and status it receives; this test samples the node's /proc entries.
Whatever the node cannot keep up with, it must stay bounded:

- resident memory flat: VmRSS from ``rss_warmup`` seconds into the load to its end changes by
  at most ``rss_growth``;
- bounded queues: the estimator's buffer ('max pending inputs' on /diagnostics, the most inputs
  waiting at one tick) stays below ``max_pending`` and never overflows queue_limit
  ('queue_overflow' 0); the DDS queues are KEEP_LAST (INPUT_QOS) by construction;
- missed ticks counted: every tick that came more than 1.5 periods after the previous one (seen
  in the estimate stamps, the ticks' times) is in 'missed ticks', give or take
  ``missed_tick_slack``, and estimates keep coming (no gap over ``max_estimate_gap``);
- no falling behind without limit: the estimates' content lags the newest published sighting
  by at most ``max_lag`` (read from the covariance, see relloc_ros.bench.nodeload) and reach
  the test at most ``max_publication_delay`` after their stamp.

Messages lost (published minus received) are reported, not asserted: the inputs are best effort.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from relloc_ros.bench import nodeload
import yaml

EXPECTED = yaml.safe_load((Path(__file__).parent / 'overload.yaml').read_text())
DURATION_S = float(os.environ.get('RELLOC_OVERLOAD_S', EXPECTED['duration']))
#: estimator_node's timer period (default frequency 50 Hz), s.
PERIOD_S = 0.02
#: Wall seconds allowed beyond the load for start-up, warm-up and drain.
SLACK_S = 90.0
_NS = 1_000_000_000


def measured(record: dict[str, Any], status_name: str) -> list[dict[str, str]]:
    """Values of the statuses that arrived from the start of the measured load on."""
    start = int(record['measure_start_ns'])
    return [s['values'] for s in nodeload.statuses(record, status_name)
            if int(s['arrival_ns']) >= start]


@pytest.mark.ros
def test_overload_memory_queues_ticks_and_lag_stay_bounded(ros_process, tmp_path, capsys):
    params = dict(nodeload.LATENCY_PARAMETERS)
    node = ros_process('estimator_node', *nodeload.ros_args(params), name='estimator_node')
    sampler = nodeload.ProcSampler(node.popen.pid)
    out = tmp_path / 'load.json'
    load = ros_process('load', *nodeload.ros_args(nodeload.load_parameters(
        EXPECTED['odom_rate'], EXPECTED['sighting_rate'], DURATION_S, out)), name='load')
    try:
        assert load.wait(timeout=DURATION_S + SLACK_S) == 0, load.output()
    finally:
        samples = sampler.stop()
    assert node.returncode is None, node.output()
    record = json.loads(out.read_text())
    start, end = int(record['measure_start_ns']), int(record['end_ns'])

    # Resident memory: flat from rss_warmup seconds into the load to its end.
    warm = start + int(EXPECTED['rss_warmup'] * _NS)
    rss = [s.rss_kib for s in nodeload.window(samples, warm, end)]
    assert len(rss) >= 10, f'{len(rss)} /proc samples'
    growth = (rss[-1] - rss[0]) / rss[0]
    spread = (max(rss) - rss[0]) / rss[0]
    assert abs(growth) <= EXPECTED['rss_growth'], (rss[0], rss[-1])
    assert spread <= EXPECTED['rss_growth'], (rss[0], max(rss))

    # Bounded queues.
    values = measured(record, nodeload.ESTIMATOR_STATUS)
    assert len(values) >= DURATION_S / 2, f'{len(values)} statuses during the load'
    pending = max(int(v['max pending inputs']) for v in values)
    assert pending <= EXPECTED['max_pending']
    assert int(values[-1]['queue_overflow']) == 0

    # Missed ticks counted (between the last status before the load and the last one), and
    # estimates keep coming.
    config = nodeload.node_config(params)
    estimates = nodeload.sightings_included(record, config)
    assert estimates.unmatched == 0
    during = (estimates.stamp_ns >= start) & (estimates.stamp_ns <= end)
    stamps = estimates.stamp_ns[during]
    gaps = np.diff(stamps) * 1e-9
    assert stamps.size >= 2 and gaps.max() <= EXPECTED['max_estimate_gap'], gaps.max()
    every = nodeload.statuses(record, nodeload.ESTIMATOR_STATUS)
    before = [s for s in every if int(s['arrival_ns']) < start][-1]
    counted = int(every[-1]['values']['missed ticks']) - int(before['values']['missed ticks'])
    ticks = estimates.stamp_ns[(estimates.stamp_ns > int(before['arrival_ns']))
                               & (estimates.stamp_ns < int(every[-1]['arrival_ns']))]
    late = int(np.sum(np.diff(ticks) > 1.5 * PERIOD_S * _NS))
    slack = EXPECTED['missed_tick_slack'] + EXPECTED['missed_tick_share'] * late
    assert abs(late - counted) <= slack, (late, counted)

    # Not falling behind: content lag and publication delay bounded.
    lag = nodeload.content_lag(record, estimates)
    delay = (estimates.arrival_ns[during] - stamps) * 1e-9
    assert lag.size > 0 and lag.max() <= EXPECTED['max_lag'], lag.max()
    assert delay.max() <= EXPECTED['max_publication_delay'], delay.max()

    counts = nodeload.received_counts(record, nodeload.ESTIMATOR_STATUS)
    assert all(r <= p for p, r in counts.values()), counts
    cpu = nodeload.cpu_share(samples, start, end)
    with capsys.disabled():
        print(f'\noverload {DURATION_S:g} s: VmRSS {rss[0]} -> {rss[-1]} KiB (max {max(rss)}, '
              f'{growth:+.1%}); max pending {pending}; missed ticks {counted} (late stamps '
              f'{late}) of {stamps.size} estimates; lag p99 {np.percentile(lag, 99) * 1e3:.1f} '
              f'max {lag.max() * 1e3:.1f} ms; publication delay max {delay.max() * 1e3:.1f} ms;'
              f' CPU {cpu:.2f} cores; received/published {counts}; publisher skipped '
              f"{record['skipped']}")
