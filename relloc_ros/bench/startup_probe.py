"""startup_probe: how long estimator_node takes from exec until its inputs are matched.

Run as ``python -m relloc_ros.bench.startup_probe N [--pause S] [--announce S]`` (``relloc
bench --only startup`` does): it starts rclpy itself first, with publishers of local/odom,
target/odom and range_bearing (sensor-data QoS, what the node subscribes with), then N times:
waits a random pause (uniform in [0, S], seeded; default none), takes the time, starts
``python -m relloc_ros.ros.estimator_node`` as a new process, polls its own publishers'
subscription counts (no spinning: the middleware's graph) every millisecond until all three
see the node, takes the time again, and stops the node with SIGINT. It prints one JSON object:
``{"seconds": [...], "timeouts": k}``. The environment it runs in (ROS_DOMAIN_ID,
ROS_AUTOMATIC_DISCOVERY_RANGE) is handed to the node.

A node started beside a running peer learns of the peer from the peer's periodic participant
announcement (Fast DDS: every 3 s by default), not from its own: measured here, the start then
took 1.0 s plus a wait uniform over that period. With ``--announce S`` the probe announces
itself every S seconds (a Fast DDS profile of its own, not handed to the node), which bounds
that wait; the pause gives each start a random phase against the announcements.
"""
from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time

from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
import rclpy
from rclpy.qos import qos_profile_sensor_data

#: Longest wait (s) for one start.
TIMEOUT_S = 30.0
#: Longest wait (s) for the node to end after SIGINT.
STOP_S = 10.0


PROFILE = """<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"><profiles>
<participant profile_name="startup_probe" is_default_profile="true"><rtps><builtin>
<discovery_config><leaseAnnouncement><sec>{sec}</sec><nanosec>{nanosec}</nanosec>
</leaseAnnouncement></discovery_config></builtin></rtps></participant></profiles></dds>
"""
#: The variable naming a Fast DDS profiles file (Fast DDS 2.x, ROS 2 Jazzy).
PROFILE_VARIABLE = 'FASTRTPS_DEFAULT_PROFILES_FILE'


def main(argv: list[str] | None = None) -> int:
    """Measure N starts (module docstring); print the JSON object; return 0."""
    args = list(sys.argv if argv is None else argv)[1:]
    pause = announce = 0.0
    for flag in ('--pause', '--announce'):
        if flag in args:
            k = args.index(flag)
            value = float(args[k + 1])
            del args[k:k + 2]
            if flag == '--pause':
                pause = value
            else:
                announce = value
    runs = int(args[0]) if args else 3
    child_env = dict(os.environ)
    if announce > 0.0:
        profile = tempfile.NamedTemporaryFile('w', suffix='.xml', delete=False)
        sec = int(announce)
        profile.write(PROFILE.format(sec=sec, nanosec=int(round((announce - sec) * 1e9))))
        profile.close()
        os.environ[PROFILE_VARIABLE] = profile.name  # this process only, before rclpy.init
    rng = random.Random(0)
    rclpy.init()
    node = rclpy.create_node('startup_probe')
    pubs = [node.create_publisher(Odometry, 'local/odom', qos_profile_sensor_data),
            node.create_publisher(Odometry, 'target/odom', qos_profile_sensor_data),
            node.create_publisher(Vector3Stamped, 'range_bearing', qos_profile_sensor_data)]
    seconds: list[float] = []
    timeouts = 0
    try:
        for _ in range(runs):
            if pause > 0.0:
                time.sleep(rng.uniform(0.0, pause))
            t0 = time.perf_counter()
            proc = subprocess.Popen([sys.executable, '-m', 'relloc_ros.ros.estimator_node'],
                                    env=child_env, stdin=subprocess.DEVNULL,
                                    stdout=subprocess.DEVNULL,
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
        if announce > 0.0:
            os.unlink(os.environ.pop(PROFILE_VARIABLE))
    print(json.dumps({'seconds': seconds, 'timeouts': timeouts}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
