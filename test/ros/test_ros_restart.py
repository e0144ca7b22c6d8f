"""Crash and restart: estimator_node stopped mid-run comes back, converges, leaves nothing behind.

sim_node runs on wall time as in test_ros_end_to_end; mid-run the estimator is killed with
SIGKILL (a crash: the one test that sends it on purpose) or stopped with SIGINT, then started
again with the same parameters while the run goes on. The new process must be matched on every
topic of the estimator (new endpoints in the graph), converge again within a bounded time, and
after a crash a following run (test_ros_end_to_end's) must be as accurate as ever.

Fast DDS files: a participant holds an flock on the lock file of its segment (and of each
shared-memory port it listens on) in /dev/shm while it lives, and removes them when it exits
cleanly. Killed, it leaves them unlocked: zombies. The nodes listen on UDP only
(relloc_ros.ros.transport: a peer could otherwise go on writing into the dead process's port,
unheard by the restarted node, which is what failed here once), so the estimator holds the
lock of its segment only. The test finds the process's files from its locks before the kill
(ros_processes.fastdds_lock_files), follows what becomes of them (the segment is removed by
Fast DDS in the live peers, within about 2 s or when the dead participant's lease ran out,
20 s; with no peer alive it stays), and removes whatever is still a zombie at the end,
whatever the outcome (as ``fastdds shm clean`` would, but only this process's files).
"""
from __future__ import annotations

import os
from pathlib import Path
import signal
import time
from typing import Any

from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from rclpy.qos import qos_profile_sensor_data
from relloc_ros.dataio import conversions
from relloc_ros.eval import metrics
from ros_processes import (fastdds_files_of, fastdds_lock_files, fastdds_lock_holders,
                           remove_zombie_fastdds_files)
from test_ros_end_to_end import check_estimates, run_case, stack
import yaml

TOLERANCES = yaml.safe_load((Path(__file__).parent / 'tolerances.yaml').read_text())
RESTART = TOLERANCES['restart']
TOLERANCE = TOLERANCES['end_to_end']['cases'][RESTART['case']]
#: The estimator's endpoints: topic -> publisher (True) or subscription (False).
ENDPOINTS = {'/relative_pose': True, '/local/odom': False, '/target/odom': False,
             '/range_bearing': False}
#: Wall seconds allowed beyond the run for start-up and shut-down.
SLACK_S = 30.0


def estimator_endpoints(node: Any) -> set[tuple[str, tuple[int, ...]]]:
    """Return (topic, endpoint gid) of every estimator_node endpoint in the graph."""
    found = set()
    for topic, publisher in ENDPOINTS.items():
        infos = (node.get_publishers_info_by_topic(topic) if publisher
                 else node.get_subscriptions_info_by_topic(topic))
        found |= {(topic, tuple(i.endpoint_gid)) for i in infos
                  if i.node_name == 'estimator_node'}
    return found


def endpoints_on_every_topic(node: Any, besides: set[Any] = frozenset()) -> set[Any] | None:
    """Return the estimator's endpoints not in besides when every topic has one, else None."""
    found = estimator_endpoints(node) - besides
    return found if {topic for topic, _ in found} == set(ENDPOINTS) else None


def squared_errors(estimates: list[Any], truth: list[Any]) -> tuple[np.ndarray, np.ndarray]:
    """Return estimate stamps and squared (position, heading) errors against the truth (N, 2)."""
    est_ns, est_x = stack(estimates)
    truth_ns, truth_x = stack(truth)
    expected = metrics.interpolate_truth(est_ns, truth_ns, truth_x)
    ok = np.isfinite(expected[:, 0])
    errors = metrics.state_errors(expected[ok], est_x[ok])
    return est_ns[ok], np.stack([np.sum(errors[:, :3] ** 2, axis=1), errors[:, 3] ** 2], axis=1)


def first_converged(stamps_ns: np.ndarray, sq: np.ndarray) -> int | None:
    """Return the first stamp at which the RMSE over the window before it meets the tolerances.

    The window must hold at least half the estimates 50 Hz would give it.
    """
    window_ns = int(RESTART['window'] * 1e9)
    cumulative = np.vstack([np.zeros(2), np.cumsum(sq, axis=0)])
    for i, t in enumerate(stamps_ns.tolist()):
        if t - stamps_ns[0] < window_ns:
            continue
        j = int(np.searchsorted(stamps_ns, t - window_ns, side='right'))
        n = i + 1 - j
        if n < 25 * RESTART['window']:
            continue
        position, heading = np.sqrt((cumulative[i + 1] - cumulative[j]) / n)
        if position < TOLERANCE['position_rmse'] and heading < TOLERANCE['heading_rmse']:
            return t
    return None


def seconds(value: float | None) -> str:
    """Format a duration for the report ('not yet' for None)."""
    return 'not yet' if value is None else f'{value:.2f} s'


def rmse(sq: np.ndarray) -> tuple[float, float]:
    """(position, heading) RMSE of squared errors (N, 2)."""
    position, heading = np.sqrt(np.mean(sq, axis=0))
    return float(position), float(heading)


class Watch:
    """Polled while the client spins: when the old endpoints left, what became of the zombies.

    Args:
        node: the client's node (its graph).
        old: the first estimator's endpoints.
        names: pid -> process label, for the report.
    """

    def __init__(self, node: Any, old: set[Any], names: dict[int, str]) -> None:
        """Start the watch's clock now (just after the stop)."""
        self.node = node
        self.old = old
        self.names = names
        self.start = time.monotonic()
        self.graph_s: float | None = None
        self.fate: dict[Path, str | None] = {}

    def track(self, zombies: set[Path]) -> None:
        """Follow these lock files (and their files) that no process holds any more."""
        self.fate.update(dict.fromkeys(sorted(zombies)))

    def poll(self) -> None:
        """Record what has changed since the last poll."""
        now = time.monotonic() - self.start
        if self.graph_s is None and not estimator_endpoints(self.node) & self.old:
            self.graph_s = now
        for lock, fate in self.fate.items():
            if fate is not None:
                continue
            holders = fastdds_lock_holders(lock)
            if not lock.exists():
                self.fate[lock] = f'removed after {now:.1f} s'
            elif holders:
                who = ', '.join(self.names.get(pid, f'pid {pid}') for pid in sorted(holders))
                self.fate[lock] = f'taken over by {who} after {now:.1f} s'

    def spin_until(self, client: Any, predicate: Any, timeout: float, what: str) -> Any:
        """client.spin_until, polling on the way."""
        return client.spin_until(lambda: (self.poll(), predicate())[1], timeout, what)

    def report(self) -> dict[str, str]:
        """Lock file name -> what became of it (and its files) after the stop."""
        return {lock.name: fate or 'still there' for lock, fate in self.fate.items()}


@pytest.mark.ros
@pytest.mark.parametrize('how', ['crash', 'interrupt'])
def test_estimator_comes_back_after_a_stop_mid_run(how, ros_client, ros_process):
    filter_name, model = RESTART['case'].split('-')
    args = ('-p', f'filter:={filter_name}', '-p', f'measurement_model:={model}')
    duration = float(RESTART['duration'])
    estimates = ros_client.collect(PoseWithCovarianceStamped, 'relative_pose')
    truth = ros_client.collect(PoseStamped, 'ground_truth/relative_pose')
    # The sim starts once local/odom has the estimator and this client as subscribers.
    odom = ros_client.collect(Odometry, 'local/odom', qos_profile_sensor_data)
    first = ros_process('estimator_node', *args, name='estimator_first')
    sim = ros_process('sim_node', '-p', f'duration:={duration}', '-p', 'wait_for_subscribers:=2',
                      name='sim_node')
    node = ros_client.node

    def run_time_s() -> float:
        return (conversions.stamp_to_ns(truth[-1].header.stamp)
                - conversions.stamp_to_ns(truth[0].header.stamp)) * 1e-9 if truth else 0.0
    ros_client.spin_until(lambda: run_time_s() >= RESTART['kill_after'],
                          RESTART['kill_after'] + SLACK_S, 'the run before the stop')
    old = ros_client.spin_until(lambda: endpoints_on_every_topic(node), 5.0,
                                "the first estimator's endpoints")
    stamps, sq = squared_errors(estimates, truth)
    converged_before = first_converged(stamps, sq)
    locks = fastdds_lock_files(first.pid)
    try:
        stopped_ns = ros_client.now_ns()
        if how == 'crash':
            assert first.crash() == -signal.SIGKILL
        else:
            assert first.stop() == 0, 'estimator_node did not exit cleanly on SIGINT'
        names = {sim.pid: 'sim_node', os.getpid(): 'the test client'}
        watch = Watch(node, old, names)
        count_at_stop = len(estimates)
        watch.spin_until(ros_client, lambda: time.monotonic() - watch.start > RESTART['down'],
                         RESTART['down'] + 1.0, 'the end of the pause')
        assert all(conversions.stamp_to_ns(m.header.stamp) <= stopped_ns
                   for m in estimates[count_at_stop:]), 'estimates after the stop'
        # Zombies: lock files left that no process holds (a port the stopped process had may
        # have been taken by another participant already).
        zombies = {lock for lock in locks if lock.exists() and not fastdds_lock_holders(lock)}
        left = sorted(path.name for lock in zombies for path in fastdds_files_of(lock)
                      if path.exists())
        watch.track(zombies)

        # Restart: new endpoints on every topic, estimates from the new process.
        second = ros_process('estimator_node', *args, name='estimator_second')
        names[second.pid] = 'the restarted estimator'
        restarted_ns = ros_client.now_ns()
        restarted = time.monotonic()
        new = watch.spin_until(ros_client, lambda: endpoints_on_every_topic(node, old),
                               RESTART['back_within'], 'new endpoints on every topic')
        matched_s = time.monotonic() - restarted
        watch.spin_until(ros_client, lambda: any(conversions.stamp_to_ns(m.header.stamp)
                                                 > restarted_ns for m in estimates),
                         RESTART['back_within'], 'an estimate of the restarted estimator')
        first_estimate_s = time.monotonic() - restarted
        watch.spin_until(ros_client, lambda: sim.returncode is not None, duration + SLACK_S,
                         'the end of the run')
        assert sim.returncode == 0
        ros_client.spin_for(0.2)
        assert second.stop() == 0, 'the restarted estimator_node did not exit cleanly'
        for proc in (first, second, sim):
            assert 'Traceback' not in proc.output(), proc.name

        check_estimates(estimates)
        stamps, sq = squared_errors(estimates, truth)
        back = stamps > restarted_ns
        since_ns = int(stamps[back][0])
        converged_after = first_converged(stamps[back], sq[back])
        converged_s = None if converged_after is None else (converged_after - since_ns) * 1e-9
        settled = stamps >= since_ns + int(RESTART['converge_within'] * 1e9)
        settled_position, settled_heading = rmse(sq[settled])
        before_s = None if converged_before is None else (converged_before - stamps[0]) * 1e-9
        print(f'\n{how}: converged {seconds(before_s)} into the run, stopped at '
              f'{RESTART["kill_after"]:g} s holding {len(locks)} Fast DDS locks; zombie files '
              f'{RESTART["down"]:g} s after the stop: {left}; restarted: {len(new)} new endpoints '
              f'after {matched_s:.2f} s, first estimate after {first_estimate_s:.2f} s, '
              f'converged {seconds(converged_s)} after that; RMSE from '
              f'{RESTART["converge_within"]:g} s after the restart to the end '
              f'{settled_position:.4f} m / {settled_heading:.4f} rad ({settled.sum()} '
              f'estimates); the old endpoints left the graph {seconds(watch.graph_s)} after '
              'the stop')
        assert converged_before is not None, 'not converged before the stop'
        assert converged_s is not None and converged_s <= RESTART['converge_within']
        assert settled.sum() > 0
        assert settled_position < TOLERANCE['position_rmse']
        assert settled_heading < TOLERANCE['heading_rmse']
        if how == 'interrupt':
            # A clean exit leaves no zombie (a port's segment may stay, without its lock file,
            # while peers have it open: the next owner of that port number takes it).
            assert not zombies, f'zombie files after a clean exit: {left}'
            return

        # A following run, once the dead participant has left the graph, is unaffected.
        for received in (estimates, truth, odom):
            node.destroy_subscription(received.subscription)
        watch.spin_until(ros_client, lambda: watch.graph_s is not None,
                         max(0.0, RESTART['ghost_timeout'] - (time.monotonic() - watch.start)),
                         'the killed estimator to leave the graph')
        print(f'the old endpoints left the graph {watch.graph_s:.1f} s after the kill')
        position, heading, count = run_case(RESTART['case'], ros_client, ros_process,
                                            label='_following')
        watch.poll()
        print(f'following run: position RMSE {position:.4f} m, heading RMSE {heading:.4f} rad '
              f'over {count} estimates; the zombies of the killed process: {watch.report()}')
        assert position < TOLERANCE['position_rmse']
        assert heading < TOLERANCE['heading_rmse']
        # Nothing of the killed process is left: each lock file gone or held by a live one.
        removed = remove_zombie_fastdds_files(locks)
        print(f'removed by the test: {sorted(path.name for path in removed)}')
        assert not [lock for lock in locks if lock.exists() and not fastdds_lock_holders(lock)]
    finally:
        remove_zombie_fastdds_files(locks)  # after a failure too
