"""Soak: a long run (an hour of simulated time) on a fast /clock; the estimator stays sound.

sim_node is the clock (``clock_speed``): it publishes /clock and its run many times faster than
real time, and the estimator runs on that clock (use_sim_time). The test checks every estimate it
receives as it arrives (finite, covariance symmetric positive definite, stamps increasing),
samples the estimator's VmRSS from /proc, and compares the estimates with the ground truth of the
run, simulated again here from the same parameters (sim_replica) rather than sent over DDS at
tens of times real time. Missed ticks are counted from the estimate stamps: on sim time
/diagnostics does not count them (estimator.health: the wall rate is no measure of the sim rate).

CI runs ``soak.duration`` simulated seconds (tolerances.yaml); the environment variable
``RELLOC_SOAK_S`` sets another length, e.g. ``RELLOC_SOAK_S=3600`` for the full hour.
"""
from __future__ import annotations

import os
from pathlib import Path
import re
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped
import numpy as np
import pytest
from relloc_ros.dataio import conversions
from relloc_ros.eval import metrics
import sim_replica
import yaml

TOLERANCES = yaml.safe_load((Path(__file__).parent / 'tolerances.yaml').read_text())
SOAK = TOLERANCES['soak']
CASES = TOLERANCES['end_to_end']['cases']
DURATION_S = float(os.environ.get('RELLOC_SOAK_S', SOAK['duration']))
CLOCK_SPEED = float(os.environ.get('RELLOC_SOAK_SPEED', SOAK['clock_speed']))
STATUS_NAME = 'estimator_node: relative localization'
#: The estimator's timer rate (its default frequency, Hz).
FREQUENCY_HZ = 50.0
#: Wall seconds allowed beyond the run for start-up and shut-down.
SLACK_S = 60.0


class EstimateChecker:
    """Subscription callback: checks each estimate, keeps only its stamp, state and arrival."""

    def __init__(self) -> None:
        """Start with nothing received."""
        self.stamps: list[int] = []
        self.states: list[np.ndarray] = []
        self.failures = 0
        self.examples: list[str] = []
        self.first_wall: float | None = None
        self.last_wall: float | None = None

    def __call__(self, msg: Any) -> None:
        """Check one estimate: finite, covariance symmetric positive definite."""
        stamp, x = conversions.pose_from_msg(msg)
        cov = conversions.covariance_from_msg(msg)
        problem = None
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(cov))):
            problem = 'not finite'
        elif np.max(np.abs(cov - cov.T)) > 1e-9 * np.max(np.abs(cov)) + 1e-15:
            problem = 'covariance not symmetric'
        elif np.linalg.eigvalsh(cov).min() <= 0.0:
            problem = 'covariance not positive definite'
        if problem is not None:
            self.failures += 1
            if len(self.examples) < 5:
                self.examples.append(f'{problem} at {stamp * 1e-9:.3f} s: x={x}, P={cov}')
        self.stamps.append(stamp)
        self.states.append(x)
        now = time.monotonic()
        self.first_wall = self.first_wall or now
        self.last_wall = now

    @property
    def last_stamp(self) -> int | None:
        """Stamp of the newest estimate, None before the first."""
        return self.stamps[-1] if self.stamps else None


def vm_rss_kb(pid: int) -> int:
    """Return a process's resident set size (kB) from /proc/PID/status."""
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1])
    raise AssertionError(f'no VmRSS for pid {pid}')


def cpu_seconds(pid: int) -> float:
    """Return the CPU time (user + system, s) a process has used, from /proc/PID/stat."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def missed_ticks(stamps_ns: np.ndarray) -> tuple[int, float, float]:
    """Count the timer periods skipped between consecutive estimates.

    Returns:
        (missed ticks, largest gap (s), its start (s after the first estimate)).
    """
    period_ns = 1e9 / FREQUENCY_HZ
    gaps = np.diff(stamps_ns)
    late = gaps > SOAK['missed_tick_factor'] * period_ns
    if not gaps.size:
        return 0, 0.0, 0.0
    k = int(np.argmax(gaps))
    return (int(np.sum(np.rint(gaps[late] / period_ns) - 1)), float(gaps[k] * 1e-9),
            float((stamps_ns[k] - stamps_ns[0]) * 1e-9))


def latest_status(arrays: list[Any]) -> Any:
    """Return the newest status of the estimator on /diagnostics, None if none came."""
    for array in reversed(arrays):
        for status in array.status:
            if status.name == STATUS_NAME:
                return status
    return None


@pytest.mark.ros
def test_soak_on_a_fast_clock(ros_client, ros_process):
    filter_name, model = SOAK['case'].split('-')
    tolerance = CASES[SOAK['case']]
    params = sim_replica.sim_parameters(
        duration=DURATION_S, clock_speed=CLOCK_SPEED,
        odom_rate=float(SOAK['odom_rate']), seed=int(SOAK['seed']), wait_for_subscribers=1)
    checker = EstimateChecker()
    estimates = ros_client.subscribe(PoseWithCovarianceStamped, 'relative_pose', checker)
    diagnostics = ros_client.collect(DiagnosticArray, '/diagnostics')
    estimator = ros_process('estimator_node', '-p', 'use_sim_time:=true',
                            '-p', f'filter:={filter_name}', '-p', f'measurement_model:={model}',
                            name='estimator_node')
    ros_client.spin_until(lambda: estimates.get_publisher_count() > 0, 15.0, 'relative_pose')
    ros_client.wait_publisher(diagnostics)
    # The sim starts its run (and its clock) once the estimator subscribes to local/odom.
    sim = ros_process('sim_node', *sim_replica.ros_args(params), name='sim_node')

    start_ns = sim_replica.clock_start_ns(params)
    warm_ns = start_ns + int(SOAK['warm_up'] * 1e9)
    rss: list[tuple[int | None, int]] = []  # (newest estimate stamp, VmRSS kB)
    deadline = time.monotonic() + DURATION_S / SOAK['min_speed'] + SLACK_S
    while sim.returncode is None:
        assert time.monotonic() < deadline, \
            f'the run is slower than {SOAK["min_speed"]:g}x: at {checker.last_stamp}'
        ros_client.spin_for(SOAK['rss_period'])
        rss.append((checker.last_stamp, vm_rss_kb(estimator.pid)))
    assert sim.returncode == 0
    ros_client.spin_for(0.5)  # estimates still in flight
    rss.append((checker.last_stamp, vm_rss_kb(estimator.pid)))
    cpu_s = cpu_seconds(estimator.pid)
    assert estimator.stop() == 0, 'estimator_node did not exit cleanly on SIGINT'
    assert 'Traceback' not in estimator.output() + sim.output()

    # Every estimate: finite, SPD, stamps strictly increasing, covering the run.
    stamps = np.array(checker.stamps, dtype=np.int64)
    states = np.array(checker.states, dtype=np.float64).reshape(-1, 4)
    assert stamps.size > 0, 'no estimate received'
    assert checker.failures == 0, f'{checker.failures} bad estimates: {checker.examples}'
    assert np.all(np.diff(stamps) > 0), 'estimate stamps are not strictly increasing'
    covered_s = (stamps[-1] - start_ns) * 1e-9
    assert covered_s >= 0.99 * DURATION_S, f'estimates cover {covered_s:.1f} s of the run'
    missed, largest_gap, gap_at = missed_ticks(stamps)
    ticks = int(covered_s * FREQUENCY_HZ)

    # Memory: flat after the warm-up.
    after = [kb for stamp, kb in rss if stamp is not None and stamp >= warm_ns]
    assert len(after) >= 3, f'only {len(after)} VmRSS samples after the warm-up'
    reference, peak, final = after[0], max(after), after[-1]

    # Errors against the truth; the final window against the end-to-end tolerance.
    sim_run = sim_replica.replica(params)
    truth_ns = sim_replica.ros_ns(sim_run, sim_run.truth_stamps_ns, start_ns)
    expected = metrics.interpolate_truth(stamps, truth_ns, sim_run.truth)
    matched = np.isfinite(expected[:, 0])
    errors = metrics.state_errors(expected[matched], states[matched])
    window = stamps[matched] >= stamps[-1] - int(SOAK['final_window'] * 1e9)
    final_position = metrics.position_rmse(errors[window])
    final_heading = metrics.heading_rmse(errors[window])
    tenths = [metrics.position_rmse(part) for part in np.array_split(errors, 10)]

    status = latest_status(diagnostics)
    assert status is not None, 'no diagnostics from the estimator'
    kv = conversions.diagnostic_values(status)
    unhealthy = sum(1 for array in diagnostics for s in array.status
                    if s.name == STATUS_NAME and 'covariance' in s.message)
    wall_s = (checker.last_wall or 0.0) - (checker.first_wall or 0.0)
    speed = re.search(r'speed ([0-9.]+)x', sim.output())
    print(f'\nsoak {DURATION_S:g} s simulated ({SOAK["case"]}) in {wall_s:.1f} s wall: sim_node '
          f'speed {speed.group(1) if speed else "?"}x (target {CLOCK_SPEED:g}x); '
          f'estimator CPU {cpu_s:.1f} s; {stamps.size} estimates checked (of {ticks} ticks; '
          f'{missed} missed, largest gap {largest_gap:.3f} s at {gap_at:.1f} s); VmRSS at the '
          f'warm-up {reference} kB, peak {peak} kB, final {final} kB ({len(after)} samples '
          f'after {SOAK["warm_up"]:g} s, first sample {rss[0][1]} kB); final '
          f'{SOAK["final_window"]:g} s RMSE {final_position:.4f} m / {final_heading:.4f} rad; '
          f'position RMSE by tenth '
          f'{[round(t, 3) for t in tenths]}; diagnostics: received local/odom '
          f"{kv['local/odom received']}, sightings {kv['sightings received']}, accepted "
          f"{kv['accepted sightings']}, stale {kv['stale_sighting']}, late odometry "
          f"{kv['late_odometry']}, queue_overflow {kv['queue_overflow']}, replayed "
          f"{kv.get('replayed', '0')}, missed ticks {kv['missed ticks']}")
    assert unhealthy == 0, f'{unhealthy} diagnostics reported a bad covariance'
    assert peak <= reference * (1.0 + SOAK['rss_growth']), \
        f'VmRSS grew from {reference} kB to {peak} kB after the warm-up'
    assert final_position < tolerance['position_rmse']
    assert final_heading < tolerance['heading_rmse']
