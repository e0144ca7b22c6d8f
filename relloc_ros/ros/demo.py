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
        try:
            return proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()  # (the last resort: it ignored SIGINT and SIGTERM)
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


def run_team_demo(filter_name: str, robots: int, duration: float, domain_id: int,
                  log_dir: Path) -> dict[str, Any]:
    """Run a team live: sim_node in team mode and one estimator_node per robot, namespaced.

    Each robot's estimator (namespace /robotN, config/team.yaml, robot_name robotN) publishes
    /robotN/relative_pose/<teammate>; this client scores each against /ground_truth/L/T over
    the second half of the run.

    Returns:
        ``{"filter", "robots", "pairs": {"L->T": {position_rmse_m, heading_rmse_deg,
        nees_mean, estimates}}, "median position RMSE m", "estimator cpu": [...], ...}``.
    """
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ['ROS_DOMAIN_ID'] = str(domain_id)
    import rclpy
    from rclpy.qos import QoSProfile
    from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
    from relloc_ros.dataio import conversions
    from relloc_ros.dataio.paths import share_file
    from relloc_ros.eval import metrics

    names = [f'robot{k + 1}' for k in range(robots)]
    team = '[' + ', '.join(names) + ']'
    try:
        team_file = ['--params-file', str(share_file('config/team.yaml'))]
    except FileNotFoundError:
        team_file = ['-p', 'gate_threshold:=16.27', '-p', 'reinit_after_gated:=3']
    log_dir.mkdir(parents=True, exist_ok=True)
    py = sys.executable
    logs = []
    estimators = []
    for name in names:
        log = open(log_dir / f'estimator_{name}.log', 'wb')
        logs.append(log)
        estimators.append(subprocess.Popen(
            [py, '-m', 'relloc_ros.ros.estimator_node', '--ros-args', '-r', f'__ns:=/{name}',
             *team_file, '-p', f'robot_name:={name}', '-p', f'team:={team}',
             '-p', f'filter:={filter_name}'], stdout=log, stderr=subprocess.STDOUT))
    rclpy.init()
    node = rclpy.create_node('relloc_team_demo')
    qos = QoSProfile(depth=1000)
    pairs = [(a, b) for a in names for b in names if a != b]
    estimates: dict[tuple[str, str], list[Any]] = {p: [] for p in pairs}
    truths: dict[tuple[str, str], list[Any]] = {p: [] for p in pairs}
    for p in pairs:
        node.create_subscription(PoseWithCovarianceStamped, f'/{p[0]}/relative_pose/{p[1]}',
                                 estimates[p].append, qos)
        node.create_subscription(PoseStamped, f'/ground_truth/{p[0]}/{p[1]}', truths[p].append,
                                 qos)
    sim_log = open(log_dir / 'sim_node.log', 'wb')
    logs.append(sim_log)
    sim = subprocess.Popen(
        [py, '-m', 'relloc_ros.ros.sim_node', '--ros-args', '-p', 'mode:=team',
         '-p', f'team_size:={robots}', '-p', f'duration:={float(duration)}',
         '-p', 'odom_rate:=50.0', '-p', 'sighting_rate:=10.0',
         '-p', 'process_noise:=[0.001, 0.00001, 0.00001, 0.002]',
         '-p', f'wait_for_subscribers:={robots}'], stdout=sim_log, stderr=subprocess.STDOUT)
    cpu0: list[float] | None = None
    t_first = 0.0
    deadline = time.monotonic() + duration + 2 * GRACE_S
    try:
        while sim.poll() is None and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
            if cpu0 is None and any(truths.values()):
                cpu0 = [_cpu_seconds(e.pid) for e in estimators]
                t_first = time.monotonic()
        for _ in range(20):
            rclpy.spin_once(node, timeout_sec=0.05)
        span = time.monotonic() - t_first
        cpu = [(_cpu_seconds(e.pid) - c) / span if e.poll() is None else float('nan')
               for e, c in zip(estimators, cpu0)] if cpu0 is not None else []
    finally:
        sim_rc = _stop(sim)
        est_rc = [_stop(e) for e in estimators]
        node.destroy_node()
        rclpy.shutdown()
        for log in logs:
            log.close()
    scores: dict[str, Any] = {}
    for p in pairs:
        if not estimates[p] or not truths[p]:
            scores[f'{p[0]}->{p[1]}'] = {
                'position_rmse_m': None, 'heading_rmse_deg': None, 'nees_mean': None,
                'estimates': len(estimates[p])}
            continue
        truth_ns = np.array([conversions.pose_from_msg(m)[0] for m in truths[p]],
                            dtype=np.int64)
        truth = np.array([conversions.pose_from_msg(m)[1] for m in truths[p]])
        est_ns = np.array([conversions.pose_from_msg(m)[0] for m in estimates[p]],
                          dtype=np.int64)
        est = np.array([conversions.pose_from_msg(m)[1] for m in estimates[p]])
        cov = np.array([conversions.covariance_from_msg(m) for m in estimates[p]])
        ref = metrics.interpolate_truth(est_ns, truth_ns, truth)
        middle = truth_ns[0] + (truth_ns[-1] - truth_ns[0]) // 2
        ok = ~np.isnan(ref[:, 0]) & (est_ns >= middle)
        err = metrics.state_errors(ref[ok], est[ok])
        scores[f'{p[0]}->{p[1]}'] = {
            'position_rmse_m': metrics.position_rmse(err) if ok.any() else None,
            'heading_rmse_deg': float(np.degrees(metrics.heading_rmse(err))) if ok.any()
            else None,
            'nees_mean': float(np.mean(metrics.nees(err, cov[ok]))) if ok.any() else None,
            'estimates': int(est_ns.size)}
    if not any(s['estimates'] for s in scores.values()):
        raise RuntimeError(f'no estimate received (sim exit {sim_rc}, estimators {est_rc}); '
                           f'logs in {log_dir}')
    rmse = [s['position_rmse_m'] for s in scores.values() if s['position_rmse_m'] is not None]
    return {'filter': filter_name, 'robots': names, 'pairs': scores,
            'median position RMSE m': float(np.median(rmse)) if rmse else None,
            'estimator_cpu': cpu, 'estimator_exit': est_rc, 'sim_exit': sim_rc}


def format_team_result(r: dict[str, Any]) -> str:
    """Format the team demo's figures: a row per (robot, teammate)."""
    lines = [f"team of {len(r['robots'])}, {r['filter']}: each robot's estimate of each "
             'teammate, second half of the run']
    for pair, s in r['pairs'].items():
        if s['position_rmse_m'] is None:
            lines.append(f'  {pair:<16}  no estimate scored ({s["estimates"]} received)')
            continue
        lines.append(f"  {pair:<16}  position RMSE {s['position_rmse_m']:.3f} m, heading RMSE "
                     f"{s['heading_rmse_deg']:.2f} deg, NEES {s['nees_mean']:.2f}, "
                     f"{s['estimates']} estimates")
    if r['median position RMSE m'] is not None:
        lines.append(f"median position RMSE {r['median position RMSE m']:.3f} m")
    if r['estimator_cpu']:
        lines.append('estimator CPU: ' + ', '.join(f'{100 * c:.1f}%' for c in r['estimator_cpu'])
                     + ' of one core')
    return '\n'.join(lines)
