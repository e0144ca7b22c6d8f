"""estimator_node: the relative pose of a target robot in the local robot's frame, live.

Subscribes (sensor-data QoS: best effort, so reliable and best-effort publishers both match)
    local/odom           nav_msgs/Odometry          local robot's body twist
    target/odom          nav_msgs/Odometry          target robot's body twist
    range_bearing        geometry_msgs/Vector3Stamped  (measurement_model = range_bearing)
    relative_position    geometry_msgs/PointStamped    (measurement_model = position)
    target/range_bearing geometry_msgs/Vector3Stamped  the target's sightings of the local
                                                       robot (use_reciprocal)
Publishes (reliable)
    relative_pose        geometry_msgs/PoseWithCovarianceStamped, frame_id = local_frame

Inputs are buffered as they arrive; a timer at ``frequency`` on the node clock (so
``use_sim_time`` works) hands them to the core estimator in stamp order and publishes the
estimate predicted to the tick's time (see relloc_ros.core.estimator for the time line).
"""
from __future__ import annotations

from collections import Counter
import sys
import time

from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from relloc_ros import conversions
from relloc_ros.core.config import MeasurementModel
from relloc_ros.core.estimator import RelativeEstimator, Robot, SightingStatus
from relloc_ros.ros.params import estimator_config
from relloc_ros.ros.run import run_node

#: Seconds between repeats of the same warning.
WARN_PERIOD_S = 5.0


class EstimatorNode(Node):
    """Thin shell around :class:`RelativeEstimator`: convert, buffer, tick, publish."""

    def __init__(self, **kwargs: object) -> None:
        """Declare parameters, validate them, create subscriptions, publisher and timer.

        Raises:
            ParameterError: a parameter is invalid (the message names it).
        """
        super().__init__('estimator_node', **kwargs)
        self.config = estimator_config(self)
        self.estimator = RelativeEstimator(self.config)
        self._model = self.config.measurement_model
        self._reported: Counter[str] = Counter()
        self._warned: dict[str, float] = {}
        self._last_tick_ns: int | None = None
        self.resets = 0
        self._last_input_ns: dict[str, int | None] = {
            'local/odom': None, 'target/odom': None, 'sighting': None}
        sensor = qos_profile_sensor_data
        self.create_subscription(Odometry, 'local/odom', self._on_local_odom, sensor)
        self.create_subscription(Odometry, 'target/odom', self._on_target_odom, sensor)
        if self._model is MeasurementModel.RANGE_BEARING:
            self.create_subscription(Vector3Stamped, 'range_bearing', self._on_range_bearing,
                                     sensor)
        else:
            self.create_subscription(PointStamped, 'relative_position', self._on_position,
                                     sensor)
        if self.config.use_reciprocal:
            self.create_subscription(Vector3Stamped, 'target/range_bearing',
                                     self._on_reciprocal, sensor)
        self._pub = self.create_publisher(
            PoseWithCovarianceStamped, 'relative_pose',
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self._timer = self.create_timer(1.0 / self.config.frequency, self._on_tick)
        self.get_logger().info(
            f'{self.config.filter.value} filter, {self._model.value} sightings, '
            f'{self.config.frequency:g} Hz, process noise {self.config.process_noise_mode.value}'
            + (f', range-bearing form {self.config.range_bearing_form.value}'
               if self._model is MeasurementModel.RANGE_BEARING else ''))

    # --- inputs: convert and buffer ---

    def _on_local_odom(self, msg: Odometry) -> None:
        self._odom(Robot.LOCAL, 'local/odom', msg)

    def _on_target_odom(self, msg: Odometry) -> None:
        self._odom(Robot.TARGET, 'target/odom', msg)

    def _odom(self, robot: Robot, topic: str, msg: Odometry) -> None:
        stamp, twist, var = conversions.odometry_twist(msg)
        self.estimator.add_odometry(robot, stamp, twist, var)
        self._last_input_ns[topic] = self.get_clock().now().nanoseconds

    def _on_range_bearing(self, msg: Vector3Stamped) -> None:
        stamp, z, _ = conversions.range_bearing(msg)
        self._sighting(stamp, z)

    def _on_position(self, msg: PointStamped) -> None:
        stamp, z, _ = conversions.relative_position(msg)
        self._sighting(stamp, z)

    def _on_reciprocal(self, msg: Vector3Stamped) -> None:
        stamp, z, _ = conversions.range_bearing(msg)
        self.estimator.add_sighting(stamp, z, MeasurementModel.RECIPROCAL)

    def _sighting(self, stamp: int, z: object) -> None:
        self.estimator.add_sighting(stamp, z, self._model)  # type: ignore[arg-type]
        self._last_input_ns['sighting'] = self.get_clock().now().nanoseconds

    # --- the tick: process in stamp order, publish ---

    def _on_tick(self) -> None:
        now = self.get_clock().now().nanoseconds
        if self._last_tick_ns is not None and now < self._last_tick_ns:
            # The clock went back (a bag loop, a restarted simulation): everything buffered
            # and estimated belongs to the old time line.
            self.get_logger().warning(
                f'clock jumped back by {(self._last_tick_ns - now) * 1e-9:.3f} s: filter and '
                'buffered inputs reset')
            self.estimator.reset()
            self._last_input_ns = dict.fromkeys(self._last_input_ns)
            self.resets += 1
        self._last_tick_ns = now
        for out in self.estimator.advance(now):
            if out.status is SightingStatus.INITIALIZED:
                self.get_logger().info('initialized from the first sighting')
            elif out.status is not SightingStatus.ACCEPTED:
                self._warn(out.status.name.lower(),
                           f'sighting stamped {out.stamp_ns * 1e-9:.3f} s rejected: '
                           f'{out.status.name.lower()}'
                           + (f' (NIS {out.result.nis:.1f})' if out.result else ''))
        self._report_counters()
        self._check_timeouts(now)
        estimate = self.estimator.estimate_at(now)
        if estimate is not None:
            self._pub.publish(conversions.pose_with_covariance(estimate,
                                                               self.config.local_frame))

    def _report_counters(self) -> None:
        for reason, count in self.estimator.counters.items():
            if reason in ('accepted_sighting', 'initialized'):
                continue
            if count > self._reported[reason]:
                self._warn(f'count:{reason}', f'{reason}: {count} so far')
                self._reported[reason] = count

    def _check_timeouts(self, now: int) -> None:
        timeout_ns = int(self.config.sensor_timeout * 1e9)
        for topic, last in self._last_input_ns.items():
            if last is not None and now - last > timeout_ns:
                self._warn(f'timeout:{topic}',
                           f'no {topic} for {(now - last) * 1e-9:.1f} s '
                           f'(sensor_timeout {self.config.sensor_timeout:g} s)')

    def _warn(self, key: str, text: str) -> None:
        # Throttled per key (rclpy's own throttle is per call site, which would let one
        # reason hide the others), on the steady clock so a paused sim clock does not mute it.
        now = time.monotonic()
        if now - self._warned.get(key, -WARN_PERIOD_S) >= WARN_PERIOD_S:
            self._warned[key] = now
            self.get_logger().warning(text)


def main(args: list[str] | None = None) -> int:
    """Run the estimator node until interrupted; exit code 1 on a bad parameter."""
    return run_node('estimator_node', EstimatorNode, args)


if __name__ == '__main__':
    sys.exit(main())
