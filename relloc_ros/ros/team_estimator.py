"""Team mode of estimator_node: this robot tracks every teammate in one joint filter.

Selected by a non-empty ``team`` parameter (every robot's name) with ``robot_name`` (this
robot's); the topics are absolute, under ``team_prefix`` when it is set (``/<prefix>/...``):

Subscribes (sensor-data QoS, history INPUT_DEPTH, raw, as the single-target node)
    /R/odom            nav_msgs/Odometry            robot R's body twist, every R of the team
    /R/sightings/S     geometry_msgs/Vector3Stamped R's range-bearing sighting of S, in R's
                                                    frame, every ordered pair of the team
Publishes (reliable)
    relative_pose/T    geometry_msgs/PoseWithCovarianceStamped  teammate T in this robot's
                       frame (frame_id local_frame), for every T other than robot_name, once
                       T has been seen
    /diagnostics       diagnostic_msgs/DiagnosticArray at 1 Hz: one status per teammate
                       '<node>: <T>' (hardware_id T: tracked, lost, not seen; its sightings'
                       outcomes; estimator.health.TeamHealth) and one for the node
                       '<node>: team' (inputs received, refused, pending; sightings of
                       robots outside the team)
Services
    ~/reset            std_srvs/Trigger: forget every estimate

Sightings on ``/X/sightings/Y`` topics that name a robot outside the team are found in the
graph once a second, counted (``sightings outside the team``) and not used.

The work is estimator.team.TeamEstimator (the joint filter on the time line shared with the
single pair): a timer at ``frequency`` takes the buffered inputs up to the tick's time in stamp
order and publishes every started teammate's estimate predicted to that time.
"""
from __future__ import annotations

from collections import Counter
from collections.abc import Callable
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.service import Service
from rclpy.subscription import Subscription
from rclpy.timer import Timer
from relloc_ros.core.config import EstimatorConfig
from relloc_ros.core.errors import ConfigError
from relloc_ros.core.team import odom_topic, sighting_topic, topic as team_topic
from relloc_ros.dataio import conversions
from relloc_ros.estimator import health, team, team_engine
from relloc_ros.estimator.team import STARTS, TeamEstimator
from relloc_ros.ros import inputs
from relloc_ros.ros.params import ParameterError, with_qos_overrides
from std_srvs.srv import Trigger

#: Seconds between repeats of the same warning.
WARN_PERIOD_S = 5.0
#: Period (s) of /diagnostics and of the look for sightings outside the team.
DIAGNOSTICS_PERIOD_S = 1.0


class TeamLive:
    """Team mode's work on a node: inputs, the tick, diagnostics, publishing (module docs).

    Args:
        node: the node (clock, logger, entities).
        config: the estimator's parameters.
        robot_name: this robot.
        team: every robot of the team.
        prefix: the team topics' namespace ('' for none).
        create_publisher: the node's ``create_publisher`` (or a lifecycle node's).
        destroy_publisher: the matching destroy method.
        input_qos: the QoS of the input subscriptions.
        queued: most messages one callback takes after its own (the single-target node's).

    Raises:
        ParameterError: a bad team, robot name or filter for team mode.
    """

    def __init__(self, node: Node, config: EstimatorConfig, robot_name: str,
                 team: tuple[str, ...], prefix: str,
                 create_publisher: Callable[..., Publisher],
                 destroy_publisher: Callable[[Publisher], object], input_qos: QoSProfile,
                 queued: int) -> None:
        """Build the estimator and create subscriptions, publishers and the reset service."""
        self._node = node
        self.config = config
        try:
            self.estimator = TeamEstimator(config, team, robot_name)
        except ConfigError as err:
            raise ParameterError(f'parameter {err}') from err
        self._prefix = prefix
        self._destroy_publisher = destroy_publisher
        self._input_qos = input_qos
        self._timers: list[Timer] = []
        self._inputs = inputs.RawInputs(node, input_qos, queued, config.queue_limit)
        self._outside: dict[str, Subscription] = {}
        self.outside_count: Counter[str] = Counter()
        self._warned: dict[str, float] = {}
        self._last_tick_ns: int | None = None
        self.health = health.TeamHealth(config, self.estimator.names, self._now())
        self._service: Service | None = None
        self._pubs: dict[str, Publisher] = {}
        try:
            self._create_entities(create_publisher)
        except ParameterError:
            self.destroy()
            raise
        team_engine.warm_up()

    def _create_entities(self, create_publisher: Callable[..., Publisher]) -> None:
        node = self._node
        est = self.estimator
        for robot in est.names:
            topic = odom_topic(robot, self._prefix)
            self._inputs.add(Odometry, topic,
                             lambda data, r=robot, t=topic: self._on_odometry(r, t, data))
            for other in est.names:
                if other != robot:
                    topic = sighting_topic(robot, other, self._prefix)
                    self._inputs.add(Vector3Stamped, topic,
                                     lambda data, r=robot, o=other, t=topic:
                                     self._on_sighting(r, o, t, data))
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        for target in est.targets:
            self._pubs[target] = with_qos_overrides(node, create_publisher,
                                                    PoseWithCovarianceStamped,
                                                    f'relative_pose/{target}', reliable)
        self._diagnostics = with_qos_overrides(node, create_publisher, DiagnosticArray,
                                               '/diagnostics', reliable)
        self._service = node.create_service(Trigger, '~/reset', self._on_reset)

    def describe(self) -> str:
        """Return the line the node logs at its start."""
        est = self.estimator
        ignored = team.ignored_settings(self.config)
        return (f'team mode: {est.local} tracks {", ".join(est.targets)} with one '
                f'{self.config.filter.value} filter, {self.config.frequency:g} Hz, topics '
                f'{team_topic(self._prefix, "<robot>", "odom")} and '
                f'{team_topic(self._prefix, "<robot>", "sightings", "<robot>")}'
                + (f'; ignored in team mode (pairwise only): {", ".join(ignored)}'
                   if ignored else ''))

    @property
    def running(self) -> bool:
        """Whether the timers run."""
        return bool(self._timers)

    def start(self) -> None:
        """Create the tick and diagnostics timers (node clock)."""
        if self.running:
            return
        node = self._node
        self._timers = [node.create_timer(1.0 / self.config.frequency, self._on_tick),
                        node.create_timer(DIAGNOSTICS_PERIOD_S, self._on_diagnostics)]

    def stop(self) -> None:
        """Destroy the timers; the estimate and the buffered inputs are kept."""
        for timer in self._timers:
            self._node.destroy_timer(timer)
        self._timers = []

    def destroy(self) -> None:
        """Destroy the timers, subscriptions, service and publishers."""
        self.stop()
        self._inputs.destroy()
        for sub in self._outside.values():
            self._node.destroy_subscription(sub)
        self._outside = {}
        if self._service is not None:
            self._node.destroy_service(self._service)
            self._service = None
        for pub in [*self._pubs.values(), getattr(self, '_diagnostics', None)]:
            if pub is not None:
                self._destroy_publisher(pub)
        self._pubs = {}

    def _now(self) -> int:
        return int(self._node.get_clock().now().nanoseconds)

    def _on_odometry(self, robot: str, topic: str, data: bytes) -> None:
        stamp, twist, var = inputs.odometry(data)
        now = self._now()
        key = health.input_key(stamp, twist, var)
        if self.health.screen(topic, key, stamp, now) is None and \
                self.estimator.add_odometry(robot, stamp, twist, var) is None:
            self.health.odometry_arrived(robot, now)

    def _on_sighting(self, observer: str, target: str, topic: str, data: bytes) -> None:
        stamp, z, frame = inputs.vector3(data, Vector3Stamped)
        now = self._now()
        key = health.input_key(stamp, z, frame_id=frame)
        if self.health.screen(topic, key, stamp, now) is None:
            self.estimator.add_sighting(observer, target, stamp, z)

    def _on_reset(self, request: Trigger.Request,
                  response: Trigger.Response) -> Trigger.Response:
        self._reset('reset requested (~/reset)')
        response.success = True
        response.message = 'every teammate reset; each starts again at its next sighting'
        return response

    def _reset(self, why: str) -> None:
        self._node.get_logger().warning(f'{why}: filter and buffered inputs reset')
        self.estimator.reset()
        self.health.restart(self._now())

    def _on_tick(self) -> None:
        now = self._now()
        if now == self._last_tick_ns:
            return
        if self._last_tick_ns is not None and now < self._last_tick_ns:
            self._reset(f'clock jumped back by {(self._last_tick_ns - now) * 1e-9:.3f} s')
        elif self._last_tick_ns is not None and \
                now - self._last_tick_ns > int(self.config.max_time_jump * 1e9):
            self._reset(f'clock jumped forward by {(now - self._last_tick_ns) * 1e-9:.3f} s '
                        f'(max_time_jump {self.config.max_time_jump:g} s)')
        self._last_tick_ns = now
        self._inputs.drain()
        for out in self.estimator.advance(now):
            if out.outcome in STARTS:
                what = {team_engine.INITIALIZED: 'started',
                        team_engine.RESTARTED: 'restarted (it was lost)',
                        team_engine.REINITIALIZED: 'restarted after gated sightings'}
                self._node.get_logger().info(
                    f'{out.target if out.target != self.estimator.local else out.observer} '
                    f"{what[out.outcome]} from {out.observer}'s sighting of {out.target}")
        estimate = self.estimator.estimate_at(now)
        if estimate is None:
            return
        for j, target in enumerate(self.estimator.targets):
            one = estimate.of(j)
            if one is not None:
                self._pubs[target].publish(conversions.pose_with_covariance_cdr(
                    one, self.config.local_frame))

    def _on_diagnostics(self) -> None:
        now = self._now()
        self._look_outside()
        est = self.estimator
        estimate = est.estimate_at(now)
        statuses = []
        node_name = self._node.get_name()
        for j, target in enumerate(est.targets):
            one = None if estimate is None else estimate.of(j)
            mate = health.TeammateView(target, est.started(target), est.lost(target),
                                       est.last_fix_ns(target),
                                       None if one is None else one.covariance,
                                       est.per_target[target])
            report = self.health.teammate_report(
                now, None if estimate is None else estimate.stamp_ns, mate)
            if report.level is not health.Level.OK and mate.started:
                self._warn(f'{target}:{report.level.name}',
                           f'{target}: {report.level.name}: {report.message}')
            statuses.append((f'{node_name}: {target}', target, report))
        counters = est.counters + self.health.refusals
        values = [('robot', est.local), ('team', ' '.join(est.names)),
                  ('sightings outside the team', str(sum(self.outside_count.values())))]
        values += [(k, str(v)) for k, v in sorted(counters.items())]
        odometry = {odom_topic(robot, self._prefix) for robot in est.names}
        received = self.health.received
        values += [('odometry received', str(sum(n for t, n in received.items()
                                                 if t in odometry))),
                   ('sightings received', str(sum(n for t, n in received.items()
                                                  if t not in odometry))),
                   ('pending inputs', str(est.pending))]
        level = health.Level.WARN if self.outside_count else health.Level.OK
        message = 'OK' if not self.outside_count else \
            f'sightings of robots outside the team ignored: {sorted(self.outside_count)}'
        statuses.append((f'{node_name}: team', est.local,
                         health.HealthReport(level, message, tuple(values))))
        self._diagnostics.publish(conversions.diagnostic_statuses(
            now, [(name, hw, int(r.level), r.message, r.values) for name, hw, r in statuses]))

    def _look_outside(self) -> None:
        """Count the sightings on team-style topics that name a robot outside the team."""
        names = set(self.estimator.names)
        head = team_topic(self._prefix, '')
        for topic, types in self._node.get_topic_names_and_types():
            if topic in self._outside or not topic.startswith(head) or \
                    'geometry_msgs/msg/Vector3Stamped' not in types:
                continue
            parts = topic[len(head):].split('/')
            if len(parts) != 3 or parts[1] != 'sightings' or \
                    (parts[0] in names and parts[2] in names):
                continue

            def count(_: bytes, topic: str = topic) -> None:
                self.outside_count[topic] += 1
            self._outside[topic] = self._node.create_subscription(
                Vector3Stamped, topic, count, self._input_qos, raw=True)

    def _warn(self, key: str, text: str) -> None:
        now = time.monotonic()
        if now - self._warned.get(key, -WARN_PERIOD_S) >= WARN_PERIOD_S:
            self._warned[key] = now
            self._node.get_logger().warning(text)
