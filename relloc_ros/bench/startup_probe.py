"""startup_probe: how long estimator_node takes from exec until its inputs are matched.

Run as ``python -m relloc_ros.bench.startup_probe N`` (``relloc bench --only startup`` does):
it starts rclpy itself first, with publishers of local/odom, target/odom and range_bearing
(sensor-data QoS, what the node subscribes with), then N times: takes the time, starts
``python -m relloc_ros.ros.estimator_node`` as a new process, polls its own publishers'
subscription counts (no spinning: the middleware's graph) every millisecond until all three
see the node, takes the time again, and stops the node with SIGINT. It prints one JSON object:
``{"seconds": [...], "timeouts": k}``. The environment it runs in (ROS_DOMAIN_ID,
ROS_AUTOMATIC_DISCOVERY_RANGE) is handed to the node.
"""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
import rclpy
from rclpy.qos import qos_profile_sensor_data

#: Longest wait (s) for one start.
TIMEOUT_S = 30.0
#: Longest wait (s) for the node to end after SIGINT.
STOP_S = 10.0


def main(argv: list[str] | None = None) -> int:
    """Measure N starts (argv[1], default 3); print the JSON object; return 0."""
    args = sys.argv if argv is None else argv
    runs = int(args[1]) if len(args) > 1 else 3
    rclpy.init()
    node = rclpy.create_node('startup_probe')
    pubs = [node.create_publisher(Odometry, 'local/odom', qos_profile_sensor_data),
            node.create_publisher(Odometry, 'target/odom', qos_profile_sensor_data),
            node.create_publisher(Vector3Stamped, 'range_bearing', qos_profile_sensor_data)]
    seconds: list[float] = []
    timeouts = 0
    try:
        for _ in range(runs):
            t0 = time.perf_counter()
            proc = subprocess.Popen([sys.executable, '-m', 'relloc_ros.ros.estimator_node'],
                                    stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                    stderr=subprocess.DEVNULL)
            matched = False
            while time.perf_counter() - t0 < TIMEOUT_S and proc.poll() is None:
                if all(p.get_subscription_count() > 0 for p in pubs):
                    matched = True
                    break
                time.sleep(0.001)
            if matched:
                seconds.append(time.perf_counter() - t0)
            else:
                timeouts += 1
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(STOP_S)
            except subprocess.TimeoutExpired:
                proc.terminate()
                proc.wait(STOP_S)
            # the node's endpoints leave the graph before the next start is timed
            t1 = time.perf_counter()
            while time.perf_counter() - t1 < TIMEOUT_S and \
                    any(p.get_subscription_count() > 0 for p in pubs):
                time.sleep(0.01)
    finally:
        node.destroy_node()
        rclpy.shutdown()
    print(json.dumps({'seconds': seconds, 'timeouts': timeouts}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
