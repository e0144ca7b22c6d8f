"""Sightings out of order and up to history_length late: nothing is lost, over real DDS.

One simulated run (sim_node is the clock, so every process shares one simulated time line)
feeds two estimators at once, both on that clock: the same odometry, straight from the sim, and
the same sightings, relayed by this client (stamps unchanged) either at once (in order) or each
held for a random delay in simulated time (out of order, up to nearly history_length late; the
margin is in tolerances.yaml). Same data, same ticks, same stamps: the two runs can be compared
estimate by estimate.

Two things are measured:
- settled: once every sighting has reached both, the out-of-order estimator holds exactly the
  state of the in-order one (the late sightings were applied at their stamps, the later inputs
  replayed): their estimates agree to rounding.
- live: an estimate is published at its tick and cannot hold a sighting still in the relay, so
  its position RMSE over the second half is above the in-order one by a margin that follows from
  the delays alone (reported, with the ratio). Each estimator's RMSE is compared with that of
  the core estimator (relloc_ros.eval.replay, the node's code path) fed the same inputs at the
  times the relay released them: the node must lose nothing beyond what the information allows.
"""
from __future__ import annotations

import heapq
from pathlib import Path
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.qos import qos_profile_sensor_data
from relloc_ros.core.config import EstimatorConfig
from relloc_ros.dataio import conversions
from relloc_ros.estimator.timeline import Robot
from relloc_ros.eval import metrics, replay
from rosgraph_msgs.msg import Clock
import sim_replica
from test_ros_end_to_end import check_estimates
import yaml

TOLERANCES = yaml.safe_load((Path(__file__).parent / 'tolerances.yaml').read_text())
OOO = TOLERANCES['out_of_order']
CASES = TOLERANCES['end_to_end']['cases']
#: The two estimators: name (also their topics' namespace) -> whether the relay delays.
ESTIMATORS = {'in_order': False, 'out_of_order': True}
#: Wall seconds allowed beyond the run for start-up, settling and shut-down.
SLACK_S = 30.0


class Relay:
    """Re-publishes the sim's relative_position sightings to each estimator, on /clock time.

    A sighting stamped t for an output with a delay d is published once /clock reaches t + d
    (d = 0 in order; uniform in [0, max_delay) out of order, one draw per sighting from a seeded
    generator): the same rule for both, so both paths have the same latency but for the delay.
    """

    def __init__(self, client: Any, max_delay_s: float, seed: int) -> None:
        """Create the subscriptions (/clock, relative_position) and one publisher per output."""
        self.pubs = {name: client.node.create_publisher(
            PointStamped, f'{name}/relative_position', 1000) for name in ESTIMATORS}
        self.clock_sub = client.subscribe(Clock, '/clock', self._on_clock)
        self.sighting_sub = client.subscribe(PointStamped, 'relative_position',
                                             self._on_sighting)
        self.max_delay_ns = int(max_delay_s * 1e9)
        self.rng = np.random.default_rng(seed)
        self.clock_ns = 0
        self.held: list[tuple[int, int, str, Any]] = []  # heap of (due, seq, output, message)
        self.seq = 0
        self.received: list[tuple[int, np.ndarray]] = []  # (stamp, position) from the sim
        #: Per output, stamp -> the /clock time at which it was published.
        self.released: dict[str, dict[int, int]] = {name: {} for name in ESTIMATORS}

    def _on_clock(self, msg: Any) -> None:
        self.clock_ns = max(self.clock_ns, conversions.stamp_to_ns(msg.clock))
        self._release()

    def _on_sighting(self, msg: Any) -> None:
        stamp, p, _ = conversions.relative_position(msg)
        self.received.append((stamp, p))
        for name, delayed in ESTIMATORS.items():
            delay = int(self.rng.integers(0, self.max_delay_ns)) if delayed else 0
            heapq.heappush(self.held, (stamp + delay, self.seq, name, msg))
            self.seq += 1
        self._release()

    def _release(self) -> None:
        while self.held and self.held[0][0] <= self.clock_ns:
            _, _, name, msg = heapq.heappop(self.held)
            self.pubs[name].publish(msg)
            self.released[name][conversions.stamp_to_ns(msg.header.stamp)] = self.clock_ns

    def last_release_ns(self) -> int:
        """Return the /clock time of the latest release to any output (0 before any)."""
        return max((max(r.values(), default=0) for r in self.released.values()), default=0)


def start_estimators(ros_process: Any, filter_name: str, model: str) -> dict[str, Any]:
    """Start one estimator per output, on sim time, reading its own relayed sightings."""
    procs = {}
    for name in ESTIMATORS:
        procs[name] = ros_process(
            'estimator_node', '-r', f'__node:=estimator_{name}',
            '-r', f'relative_position:={name}/relative_position',
            '-r', f'relative_pose:={name}/relative_pose',
            '-p', 'use_sim_time:=true', '-p', f'filter:={filter_name}',
            '-p', f'measurement_model:={model}',
            '-p', f"history_length:={float(OOO['history_length'])!r}",
            name=f'estimator_{name}')
    return procs


def by_stamp(messages: list[Any]) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Return stamp -> (state (4,), covariance (4, 4)) of estimate messages."""
    out = {}
    for m in messages:
        stamp, x = conversions.pose_from_msg(m)
        out[stamp] = (x, conversions.covariance_from_msg(m))
    return out


def core_estimates(sim: Any, start_ns: int, released: dict[int, int], config: EstimatorConfig,
                   sample_ns: np.ndarray) -> replay.Trace:
    """Estimates of the core fed the run's inputs as the node got them, at sample_ns.

    Odometry arrives at its stamp (the sim publishes each step's messages before its /clock);
    a sighting just after the /clock time the relay published it at (the relay publishes on
    /clock, which the estimator's tick also follows), so it is handed over at the next tick.
    Sightings the relay never got are left out.
    """
    lo, to = sim.local_odom, sim.target_odom
    nan4 = np.full((1, 4), np.nan)
    stamps = sim_replica.ros_ns(sim, sim.sighting_stamps_ns, start_ns)
    got = np.array([s in released for s in stamps.tolist()], dtype=bool)
    arrival = np.array([released[s] + 1 for s in stamps[got].tolist()], dtype=np.int64)
    parts = [(sim_replica.ros_ns(sim, odom.stamps_ns, start_ns), replay.ODOMETRY, int(robot),
              sim_replica.ros_ns(sim, odom.stamps_ns, start_ns), odom.twist,
              np.repeat(nan4, odom.stamps_ns.size, 0))
             for odom, robot in ((lo, Robot.LOCAL), (to, Robot.TARGET))]
    parts.append((arrival, replay.SIGHTING, -1, stamps[got], sim.position[got],
                  np.repeat(nan4, int(got.sum()), 0)))
    events = replay.merge_inputs(parts, config.measurement_model)
    return replay.replay_stepwise(events, config, sample_ns)


def latest_values(arrays: list[Any], name: str) -> dict[str, str]:
    """Return the key-values of the newest status named name on /diagnostics."""
    for array in reversed(arrays):
        for status in array.status:
            if status.name == name:
                return conversions.diagnostic_values(status)
    raise AssertionError(f'no diagnostics from {name}')


@pytest.mark.ros
def test_late_sightings_are_applied_at_their_stamps(ros_client, ros_process):
    filter_name, model = OOO['case'].split('-')
    assert model == 'position', 'the relay handles relative_position sightings only'
    duration = float(OOO['duration'])
    params = sim_replica.sim_parameters(
        duration=duration, clock_speed=float(OOO['clock_speed']),
        odom_rate=float(OOO['odom_rate']), seed=int(OOO['seed']), on_end='hold',
        wait_for_subscribers=len(ESTIMATORS) + 1)
    start_ns = sim_replica.clock_start_ns(params)
    relay = Relay(ros_client, OOO['history_length'] - OOO['delay_margin'], OOO['delay_seed'])
    estimates = {name: ros_client.collect(PoseWithCovarianceStamped, f'{name}/relative_pose')
                 for name in ESTIMATORS}
    diagnostics = ros_client.collect(DiagnosticArray, '/diagnostics')
    # The sim starts once local/odom has both estimators and this client as subscribers (the
    # client's other subscriptions are discovered with it); dropped once the clock moves.
    odometry = ros_client.collect(Odometry, 'local/odom', qos_profile_sensor_data)

    procs = start_estimators(ros_process, filter_name, model)
    ros_client.spin_until(
        lambda: all(p.get_subscription_count() > 0 for p in relay.pubs.values()), 15.0,
        'the estimators subscribed to the relay')
    for received in estimates.values():
        ros_client.wait_publisher(received)
    sim = ros_process('sim_node', *sim_replica.ros_args(params), name='sim_node')
    ros_client.spin_until(lambda: relay.clock_ns > start_ns, 30.0, 'the start of the run')
    ros_client.node.destroy_subscription(odometry.subscription)

    # Run, then release everything held, then let both estimators settle with the same inputs.
    end_ns = start_ns + int(duration * 1e9)
    settle_ns = int(OOO['settle'] * 1e9)
    window_ns = int(OOO['settled_window'] * 1e9)
    wall_budget = (duration + OOO['history_length'] + OOO['settle'] + OOO['settled_window']) \
        / OOO['clock_speed'] + SLACK_S

    def settled() -> bool:
        if relay.clock_ns < end_ns or relay.held:
            return False
        last = max(relay.last_release_ns(), end_ns)
        newest = [conversions.stamp_to_ns(r[-1].header.stamp) if r else 0
                  for r in estimates.values()]
        return min(newest) >= last + settle_ns + window_ns
    started = time.monotonic()
    ros_client.spin_until(settled, wall_budget, 'the run, the held sightings and the settling')
    wall_s = time.monotonic() - started
    assert sim.returncode is None, 'sim_node exited (on_end hold keeps it and the clock up)'
    assert sim.stop() == 0
    for proc in procs.values():
        assert proc.stop() == 0, f'{proc.name} did not exit cleanly on SIGINT'
        assert 'Traceback' not in proc.output()
    assert 'Traceback' not in sim.output()

    # The same data: what the relay got from the sim is the replica's sightings.
    sim_run = sim_replica.replica(params)
    sighting_ns = sim_replica.ros_ns(sim_run, sim_run.sighting_stamps_ns, start_ns)
    index = {s: k for k, s in enumerate(sighting_ns.tolist())}
    assert len(relay.received) >= 0.95 * sighting_ns.size, 'sightings lost before the relay'
    for stamp, p in relay.received:
        np.testing.assert_allclose(p, sim_run.position[index[stamp]], rtol=0, atol=1e-12)
    assert set(relay.released['in_order']) == set(relay.released['out_of_order'])
    lateness = [(relay.released['out_of_order'][s] - s) * 1e-9
                for s in relay.released['out_of_order']]

    for received in estimates.values():
        check_estimates(received)
    est = {name: by_stamp(received) for name, received in estimates.items()}
    common = np.array(sorted(set(est['in_order']) & set(est['out_of_order'])), dtype=np.int64)

    # Settled: after the last release, the same state to rounding.
    last = max(relay.last_release_ns(), end_ns)
    after = common[(common >= last + settle_ns) & (common <= last + settle_ns + window_ns)]
    assert after.size >= 0.5 * OOO['settled_window'] * 50, f'{after.size} settled estimates'
    state_diff = max(float(np.max(np.abs(metrics.state_errors(
        est['in_order'][s][0][None], est['out_of_order'][s][0][None])))) for s in after)
    cov_diff = max(float(np.max(np.abs(est['in_order'][s][1] - est['out_of_order'][s][1])))
                   for s in after)

    # Live: RMSE over the second half, on the stamps both published, against the truth and
    # against the core fed the same inputs at the same times.
    truth_ns = sim_replica.ros_ns(sim_run, sim_run.truth_stamps_ns, start_ns)
    half = common[(common >= start_ns + int(duration * 0.5e9)) & (common <= end_ns)]
    assert half.size >= TOLERANCES['end_to_end']['min_estimates']
    expected = metrics.interpolate_truth(half, truth_ns, sim_run.truth)
    config = EstimatorConfig(filter=filter_name, measurement_model=model,
                             history_length=float(OOO['history_length']))
    live, core, agree = {}, {}, {}
    for name in ESTIMATORS:
        x = np.array([est[name][s][0] for s in half.tolist()])
        live[name] = metrics.position_rmse(metrics.state_errors(expected, x))
        trace = core_estimates(sim_run, start_ns, relay.released[name], config, half)
        assert np.array_equal(trace.stamps_ns, half)
        core[name] = metrics.position_rmse(metrics.state_errors(expected, trace.estimate))
        agree[name] = float(np.mean(np.all(
            np.abs(metrics.state_errors(trace.estimate, x)) < 1e-9, axis=1)))
    ratio = live['out_of_order'] / live['in_order']

    kv = {name: latest_values(diagnostics, f'estimator_{name}: relative localization')
          for name in ESTIMATORS}
    print(f"\n{OOO['case']}: {duration:g} s at {OOO['clock_speed']:g}x ({wall_s:.1f} s wall), "
          f'{len(relay.received)} sightings, out-of-order lateness up to {max(lateness):.3f} s '
          f'(mean {np.mean(lateness):.3f} s); second-half position RMSE over {half.size} '
          f"common stamps: in order {live['in_order']:.4f} m (core {core['in_order']:.4f}), "
          f"out of order {live['out_of_order']:.4f} m (core {core['out_of_order']:.4f}), ratio "
          f"{ratio:.3f} (core {core['out_of_order'] / core['in_order']:.3f}); estimates equal "
          f"to the core's (1e-9): in order {agree['in_order']:.1%}, out of order "
          f"{agree['out_of_order']:.1%}; settled over {after.size} estimates: largest "
          f'difference state {state_diff:.2e}, covariance {cov_diff:.2e}; diagnostics '
          + '; '.join(f"{n}: replayed {v.get('replayed', '0')}, stale {v['stale_sighting']}, "
                      f"late odometry {v['late_odometry']}, sightings {v['sightings received']}, "
                      f"local/odom {v['local/odom received']}" for n, v in kv.items()))
    assert kv['in_order']['local/odom received'] == kv['out_of_order']['local/odom received']
    assert kv['in_order']['sightings received'] == kv['out_of_order']['sightings received']
    for name in ESTIMATORS:
        assert kv[name]['stale_sighting'] == '0', f'{name}: stale sightings'
    assert int(kv['out_of_order'].get('replayed', '0')) > 0, 'no late sighting was replayed'
    assert state_diff < OOO['settled_tolerance']
    assert cov_diff < OOO['settled_tolerance']
    for name in ESTIMATORS:
        assert abs(live[name] / core[name] - 1.0) < OOO['model_tolerance'], name
    assert live['in_order'] < CASES[OOO['case']]['position_rmse']
