"""A team's observer for the separate-hosts test: what it receives, as JSON lines in a file.

Run in a namespace of its own (``python netns_probe.py OUT robot1 robot2 ...``) until SIGINT; it
subscribes to every ``/L/relative_pose/T``, every ``/ground_truth/L/T`` and /diagnostics, and
writes one line per message, flushed:

    {"topic": ..., "stamp": ns, "x": [x, y, z, theta], "cov": [16 values, row major]}  estimates
    {"topic": ..., "stamp": ns, "x": [x, y, z, theta]}                                  truth
    {"topic": "/diagnostics", "stamp": ns, "statuses": [[name, hardware_id, level, message,
                                                         {key: value}], ...]}
"""
from __future__ import annotations

import json
import sys
from typing import Any, TextIO

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import QoSProfile, ReliabilityPolicy
from relloc_ros.dataio import conversions


def _writer(out: TextIO, topic: str, kind: str) -> Any:
    def write(msg: Any) -> None:
        if kind == 'diagnostics':
            line: dict[str, Any] = {
                'topic': topic, 'stamp': conversions.stamp_to_ns(msg.header.stamp),
                'statuses': [[s.name, s.hardware_id, conversions.diagnostic_level(s), s.message,
                              conversions.diagnostic_values(s)] for s in msg.status]}
        else:
            stamp, x = conversions.pose_from_msg(msg)
            line = {'topic': topic, 'stamp': stamp, 'x': [float(v) for v in x]}
            if kind == 'estimate':
                line['cov'] = [float(v) for v in conversions.covariance_from_msg(msg).ravel()]
        out.write(json.dumps(line) + '\n')
        out.flush()
    return write


def main(argv: list[str]) -> int:
    """Subscribe and write until interrupted; exit 0."""
    out_path, team = argv[0], argv[1:]
    rclpy.init()
    node = rclpy.create_node('netns_probe')
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    with open(out_path, 'w') as out:
        for local in team:
            for target in team:
                if local != target:
                    for msg_type, topic, kind in (
                            (PoseWithCovarianceStamped, f'/{local}/relative_pose/{target}',
                             'estimate'),
                            (PoseStamped, f'/ground_truth/{local}/{target}', 'truth')):
                        node.create_subscription(msg_type, topic, _writer(out, topic, kind), qos)
        node.create_subscription(DiagnosticArray, '/diagnostics',
                                 _writer(out, '/diagnostics', 'diagnostics'), qos)
        try:
            rclpy.spin(node)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            node.destroy_node()
            rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
