"""The live demo: sim_node and estimator_node as separate processes, scored by a client.

``relloc demo`` starts both nodes (the paper's permanent scenario; range-bearing sightings and
the IEKF unless told otherwise) on a DDS domain of its own, restricted to this machine
(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST), records ``relative_pose`` and
``ground_truth/relative_pose`` while the simulation runs, then prints the errors against the
ground truth and the estimator's CPU use (from /proc) and writes a PNG.
"""
from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Any

import numpy as np

#: Seconds to wait, beyond the run's duration, before giving up on the simulator.
GRACE_S = 30.0


def _cpu_seconds(pid: int) -> float:
    """User plus system CPU time (s) of a process, from /proc/PID/stat."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _stop(proc: subprocess.Popen[bytes], timeout: float = 10.0) -> int:
    """End a node with SIGINT (SIGTERM if it lingers); return its exit code."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            return proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.terminate()
    return proc.wait(timeout)


def run_demo(filter_name: str, model: str, duration: float, plot: str | None,
             domain_id: int, log_dir: Path) -> dict[str, Any]:
    """Run the live demo once and return its figures (also printed by the caller)."""
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ['ROS_DOMAIN_ID'] = str(domain_id)
    import rclpy
    from rclpy.qos import QoSProfile
    from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
    from nav_msgs.msg import Odometry
    from relloc_ros.dataio import conversions
    from relloc_ros.dataio.paths import share_file
    from relloc_ros.eval import metrics

    def params_file(name: str) -> list[str]:
        try:
            return ['--params-file', str(share_file(f'config/{name}'))]
        except FileNotFoundError:
            return []

    log_dir.mkdir(parents=True, exist_ok=True)
    est_log = open(log_dir / 'estimator_node.log', 'wb')
    sim_log = open(log_dir / 'sim_node.log', 'wb')
    py = sys.executable
    estimator = subprocess.Popen(
        [py, '-m', 'relloc_ros.ros.estimator_node', '--ros-args',
         *params_file('estimator.yaml'), '-p', f'filter:={filter_name}',
         '-p', f'measurement_model:={model}'], stdout=est_log, stderr=subprocess.STDOUT)
    rclpy.init()
    node = rclpy.create_node('relloc_demo')
    estimates: list[PoseWithCovarianceStamped] = []
    truths: list[PoseStamped] = []
    qos = QoSProfile(depth=1000)
    node.create_subscription(PoseWithCovarianceStamped, 'relative_pose', estimates.append, qos)
    node.create_subscription(PoseStamped, 'ground_truth/relative_pose', truths.append, qos)
    # Subscribing to local/odom too lets the simulator wait for this client (two matches).
    node.create_subscription(Odometry, 'local/odom', lambda _msg: None, qos)
    sim = subprocess.Popen(
        [py, '-m', 'relloc_ros.ros.sim_node', '--ros-args', *params_file('sim.yaml'),
         '-p', 'scenario:=permanent', '-p', f'duration:={float(duration)}',
         '-p', 'wait_for_subscribers:=2'], stdout=sim_log, stderr=subprocess.STDOUT)
    cpu0: float | None = None
    t_first = 0.0
    deadline = time.monotonic() + duration + GRACE_S
    try:
        while sim.poll() is None and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
            if cpu0 is None and truths:
                cpu0, t_first = _cpu_seconds(estimator.pid), time.monotonic()
        for _ in range(20):  # the last estimates in flight
            rclpy.spin_once(node, timeout_sec=0.05)
        cpu = (_cpu_seconds(estimator.pid) - cpu0) / (time.monotonic() - t_first) \
            if cpu0 is not None and estimator.poll() is None else float('nan')
    finally:
        sim_rc = _stop(sim)
        est_rc = _stop(estimator)
        node.destroy_node()
        rclpy.shutdown()
        est_log.close()
        sim_log.close()
    if not estimates or not truths:
        raise RuntimeError(f'no data received (estimates {len(estimates)}, truth {len(truths)}, '
                           f'sim exit {sim_rc}, estimator exit {est_rc}); logs in {log_dir}')
    truth_ns = np.array([conversions.pose_from_msg(m)[0] for m in truths], dtype=np.int64)
    truth = np.array([conversions.pose_from_msg(m)[1] for m in truths])
    est_ns = np.array([conversions.pose_from_msg(m)[0] for m in estimates], dtype=np.int64)
    est = np.array([conversions.pose_from_msg(m)[1] for m in estimates])
    cov = np.array([conversions.covariance_from_msg(m) for m in estimates])
    ref = metrics.interpolate_truth(est_ns, truth_ns, truth)
    ok = ~np.isnan(ref[:, 0])
    err = metrics.state_errors(ref[ok], est[ok])
    nees = metrics.nees(err, cov[ok])
    half = (est_ns[ok] - est_ns[ok][0]) >= (est_ns[ok][-1] - est_ns[ok][0]) // 2
    result = {
        'filter': filter_name, 'model': model, 'estimates': int(est_ns.size),
        'truth_messages': int(truth_ns.size),
        'position_rmse_m': metrics.position_rmse(err[half]),
        'heading_rmse_deg': float(np.degrees(metrics.heading_rmse(err[half]))),
        'final_position_error_m': float(np.linalg.norm(err[-1, :3])),
        'nees_mean': float(np.mean(nees[half])),
        'nees_in_95': metrics.fraction_inside(nees[half], 4, 0.95),
        'estimator_cpu': cpu, 'estimator_exit': est_rc, 'sim_exit': sim_rc,
    }
    if plot:
        from relloc_ros.eval.plots import plot_live_run
        plot_live_run(truth_ns, truth, est_ns, est, cov, plot,
                      f'live demo: {filter_name}, {model} sightings, permanent scenario')
        result['plot'] = plot
    return result


def format_result(r: dict[str, Any]) -> str:
    """Format the demo's figures as a small table."""
    rows = [
        ('filter / sightings', f"{r['filter']} / {r['model']}"),
        ('estimates received', f"{r['estimates']} (truth messages {r['truth_messages']})"),
        ('position RMSE, 2nd half', f"{r['position_rmse_m']:.3f} m"),
        ('heading RMSE, 2nd half', f"{r['heading_rmse_deg']:.2f} deg"),
        ('final position error', f"{r['final_position_error_m']:.3f} m"),
        ('mean NEES (dof 4), 2nd half',
         f"{r['nees_mean']:.2f} ({100 * r['nees_in_95']:.0f}% inside 95% bound)"),
        ('estimator CPU', f"{100 * r['estimator_cpu']:.1f}% of one core"),
    ]
    width = max(len(k) for k, _ in rows)
    return '\n'.join(f'{k:<{width}}  {v}' for k, v in rows)
