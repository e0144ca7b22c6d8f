"""bare_subscriber: the baseline of the node benchmark, estimator_node's inputs and nothing else.

Subscribes to local/odom, target/odom (nav_msgs/Odometry) and range_bearing
(geometry_msgs/Vector3Stamped) with estimator_node's own input QoS
(:data:`relloc_ros.ros.estimator_node.INPUT_QOS`) and the same executor (relloc_ros.ros.run),
and only counts what arrives. Publishes the counts on /diagnostics at 1 Hz, with the keys
estimator_node uses ('local/odom received', 'target/odom received', 'sightings received'), in
one status named 'bare_subscriber: received'. What the estimator spends beyond this process's
CPU is its own work: conversions, screening, the filter, the timer, publishing.

With ``team_size`` N > 0 it subscribes to team mode's inputs instead (every /R/odom and every
/R/sightings/S of robot1 .. robotN, the same QoS) and counts them as estimator_node's team
status does ('odometry received', 'sightings received').
"""
from __future__ import annotations

from collections import Counter
import sys
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from relloc_ros.core.config import FieldDoc
from relloc_ros.core.team import odom_topic, robot_names, sighting_topic
from relloc_ros.dataio import conversions
from relloc_ros.ros.estimator_node import DIAGNOSTICS_PERIOD_S, INPUT_QOS
from relloc_ros.ros.params import declare, ParameterError
from relloc_ros.ros.run import run_node

#: The status name on /diagnostics.
STATUS_NAME = 'bare_subscriber: received'
TEAM_SIZE_DOC = FieldDoc("Team mode's inputs instead, of robot1 .. robotN (0: the pair's).",
                         (0, 64), '0, or 2 to 64')


class BareSubscriber(Node):
    """Counts the messages of each input topic; reports the counts on /diagnostics."""

    def __init__(self, **kwargs: Any) -> None:
        """Create the three subscriptions, the /diagnostics publisher and its timer."""
        super().__init__('bare_subscriber', **kwargs)
        self.received: Counter[str] = Counter()
        team_size = int(declare(self, 'team_size', 0, TEAM_SIZE_DOC))
        if team_size == 1:
            raise ParameterError("parameter 'team_size': 0 (pair) or a team of 2 to 64")
        if team_size:
            self._counted: tuple[str, ...] = ('odometry', 'sightings')
            names = robot_names(team_size)
            for robot in names:
                self.create_subscription(Odometry, odom_topic(robot), self._on_odometry,
                                         INPUT_QOS)
                for other in names:
                    if other != robot:
                        self.create_subscription(Vector3Stamped, sighting_topic(robot, other),
                                                 self._on_sighting, INPUT_QOS)
        else:
            self._counted = ('local/odom', 'target/odom', 'sightings')
            self.create_subscription(Odometry, 'local/odom', self._on_local, INPUT_QOS)
            self.create_subscription(Odometry, 'target/odom', self._on_target, INPUT_QOS)
            self.create_subscription(Vector3Stamped, 'range_bearing', self._on_sighting,
                                     INPUT_QOS)
        self._diagnostics = self.create_publisher(
            DiagnosticArray, '/diagnostics',
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self.create_timer(DIAGNOSTICS_PERIOD_S, self._on_diagnostics)

    def _on_local(self, msg: Odometry) -> None:
        self.received['local/odom'] += 1

    def _on_target(self, msg: Odometry) -> None:
        self.received['target/odom'] += 1

    def _on_odometry(self, msg: Odometry) -> None:
        self.received['odometry'] += 1

    def _on_sighting(self, msg: Vector3Stamped) -> None:
        self.received['sightings'] += 1

    def _on_diagnostics(self) -> None:
        values = [(f'{topic} received', str(self.received[topic]))
                  for topic in self._counted]
        self._diagnostics.publish(conversions.diagnostic_array(
            self.get_clock().now().nanoseconds, STATUS_NAME, '', 0, 'OK', values))


def main(args: list[str] | None = None) -> int:
    """Run the bare subscriber until interrupted."""
    return run_node('bare_subscriber', BareSubscriber, args)


if __name__ == '__main__':
    sys.exit(main())
