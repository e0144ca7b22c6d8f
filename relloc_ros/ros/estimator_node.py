"""estimator_node: the relative pose of a target robot in the local robot's frame, live.

Subscribes (sensor-data QoS: best effort, so reliable and best-effort publishers both match;
a history of INPUT_DEPTH rather than its 5, so a burst or an executor stall loses nothing;
the inputs are taken serialized and read straight from their CDR bytes, see conversions)
    local/odom           nav_msgs/Odometry          local robot's body twist
    target/odom          nav_msgs/Odometry          target robot's body twist
    range_bearing        geometry_msgs/Vector3Stamped  (measurement_model = range_bearing)
    relative_position    geometry_msgs/PointStamped    (measurement_model = position)
    target/range_bearing geometry_msgs/Vector3Stamped  the target's sightings of the local
                                                       robot (use_reciprocal)
    ~/set_pose           geometry_msgs/PoseWithCovarianceStamped (reliable): restart the
                         filter at this pose and covariance (x, y, z, yaw rows of the 6x6)
Publishes (reliable)
    relative_pose        geometry_msgs/PoseWithCovarianceStamped, frame_id = local_frame
    /diagnostics         diagnostic_msgs/DiagnosticArray at 1 Hz (node clock): one status
                         '<node name>: relative localization', hardware_id = local_frame;
                         keys, levels and thresholds in relloc_ros.estimator.health
Services
    ~/reset              std_srvs/Trigger: forget the estimate; the next sighting starts it

Every subscription and publication takes rclpy's QoS overrides (relloc_ros.ros.params
``QOS_OVERRIDES``: history, depth, reliability, durability), read-only parameters named after the
resolved topic: ``qos_overrides./local/odom.subscription.reliability:=reliable``, under a
namespace ``qos_overrides./robot1/local/odom.subscription.depth:=500``. The QoS above is the
default. A tick takes from each input queue as many messages as its depth.

``~/set_pose`` is a topic, not a service: the available packages (std_srvs, geometry_msgs,
nav_msgs, diagnostic_msgs) define no service carrying a PoseWithCovarianceStamped, and a
topic of that type is what RViz's "2D Pose Estimate" and nav2's ``initialpose`` use. The pose
is applied at the filter's current time (its stamp is not used); before the filter has started
it is held and applied right after the first sighting starts it. A non-finite or not positive
definite covariance is refused, logged and counted.

Before the core's checks, each input is screened (relloc_ros.estimator.health): duplicates,
stamps more than ``future_tolerance`` ahead of the node clock, and the sightings' frame_id
(``frame_id_policy``).

Inputs are buffered as they arrive; a timer at ``frequency`` on the node clock (so
``use_sim_time`` works) hands them to the core estimator in stamp order and publishes the
estimate predicted to the tick's time (see relloc_ros.estimator.timeline for the time line).
Each input callback, and each tick before it estimates, also takes the messages still waiting
in the input queues (:func:`take_queued`): at kHz rates one pass of rclpy's executor per
message cost more than everything the node does with it, and a sighting that has arrived by the
tick is in that tick's estimate. With ``publish_on_sighting`` each local sighting accepted by
the screening is also estimated when it arrives (the inputs up to its stamp) and the estimate at
the node clock published at once, between the ticks.

The work (inputs, commands, tick, diagnostics) is a :class:`LiveEstimator` that the node owns;
the lifecycle node (relloc_ros.ros.estimator_lifecycle_node) runs the same one by transitions.
"""
from __future__ import annotations

from collections import Counter
from collections.abc import Callable
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped, Vector3Stamped
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from rclpy.service import Service
from rclpy.subscription import Subscription
from rclpy.timer import Timer
from relloc_ros.core.config import FilterKind, MeasurementModel
from relloc_ros.core.errors import ConfigError
from relloc_ros.dataio import conversions
from relloc_ros.estimator import engine, health
from relloc_ros.estimator.timeline import RelativeEstimator, Robot, SightingStatus
from relloc_ros.ros import inputs
from relloc_ros.ros.inputs import take_queued  # noqa: F401 (where users found it)
from relloc_ros.ros.params import (estimator_config, ParameterError, team_parameters,
                                   with_qos_overrides)
from relloc_ros.ros.run import run_node
from relloc_ros.ros.team_estimator import TeamLive
from std_srvs.srv import Trigger

#: Seconds between repeats of the same warning.
WARN_PERIOD_S = 5.0
#: History depth of the input subscriptions: 1 s of 100 Hz odometry. The sensor-data
#: profile's 5 drops samples whenever a callback waits 50 ms behind a busy executor.
INPUT_DEPTH = 100
#: Most messages one input callback takes from its subscription's queue after its own: a burst
#: costs a pass of the executor per this many messages, not one per message, and a due tick
#: waits for at most this many (about 30 us each).
QUEUED_PER_CALLBACK = 20
#: Period (s) of /diagnostics.
DIAGNOSTICS_PERIOD_S = 1.0
#: QoS of the input subscriptions: the sensor-data profile with a history of INPUT_DEPTH.
INPUT_QOS = QoSProfile(depth=INPUT_DEPTH, reliability=qos_profile_sensor_data.reliability,
                       durability=qos_profile_sensor_data.durability,
                       history=qos_profile_sensor_data.history)


class LiveEstimator:
    """The estimator's work on a node: inputs, commands, the tick, diagnostics, publishing.

    One of these is what :class:`EstimatorNode` runs from start to end, and what the lifecycle
    node (relloc_ros.ros.estimator_lifecycle_node) builds on configure, starts on activate,
    stops on deactivate and destroys on cleanup. It declares the parameters on the node and
    creates the subscriptions, the ``~/reset`` service and the publishers (through
    ``create_publisher``: the node's own, or its lifecycle publishers); the timers are created
    by :meth:`start` and destroyed by :meth:`stop`. While stopped, inputs keep being screened
    and buffered (up to ``queue_limit``; beyond it the oldest are dropped and counted), and
    ``~/reset`` and ``~/set_pose`` work; the first tick after :meth:`start` processes what was
    buffered.

    Args:
        node: the node it works on (parameters, clock, logger, entities).
        create_publisher: the node's ``create_publisher`` or ``create_lifecycle_publisher``.
        destroy_publisher: the matching destroy method.

    Raises:
        ParameterError: a parameter (or a QoS override) is invalid; the message names it.
    """

    def __init__(self, node: Node, create_publisher: Callable[..., Publisher],
                 destroy_publisher: Callable[[Publisher], object]) -> None:
        """Declare and validate the parameters; create subscriptions, service and publishers."""
        self._node = node
        self._destroy_publisher = destroy_publisher
        self.config = estimator_config(node)
        try:  # (a gain table is read and checked against the parameters here)
            self.estimator = RelativeEstimator(self.config)
        except ConfigError as err:
            raise ParameterError(f'parameter {err}') from err
        self._model = self.config.measurement_model
        self._reported: Counter[str] = Counter()
        self._warned: dict[str, float] = {}
        self._last_tick_ns: int | None = None
        self._resumed = False
        self._pending_pose: tuple[np.ndarray, np.ndarray] | None = None
        self._most_pending = 0
        self._inputs = inputs.RawInputs(node, INPUT_QOS, QUEUED_PER_CALLBACK,
                                        self.config.queue_limit)
        self._timers: list[Timer] = []
        self.resets = 0
        sim_time = bool(node.get_parameter('use_sim_time').value)
        self.health = health.HealthMonitor(self.config, self._now(), sim_time)
        self._subscriptions: list[Subscription] = []
        self._publishers: list[Publisher] = []
        self._service: Service | None = None
        try:
            self._create_entities(create_publisher)
        except ParameterError:
            self.destroy()
            raise
        # The filters' compiled kernels, loaded (or compiled, on a first run after an install)
        # now that the subscriptions exist: discovery goes on meanwhile, and no input waits for
        # a kernel's first call.
        engine.warm_up(offline=False)

    def _create_entities(self, create_publisher: Callable[..., Publisher]) -> None:
        node = self._node
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        # Inputs arrive serialized (raw) and are read straight from the bytes (conversions);
        # each callback also takes what else its subscription holds (take_queued).
        self._inputs.add(Odometry, 'local/odom', self._on_local_odom)
        self._inputs.add(Odometry, 'target/odom', self._on_target_odom)
        if self._model is MeasurementModel.RANGE_BEARING:
            self._inputs.add(Vector3Stamped, 'range_bearing', self._on_range_bearing)
        else:
            self._inputs.add(PointStamped, 'relative_position', self._on_position)
        if self.config.use_reciprocal:
            self._inputs.add(Vector3Stamped, 'target/range_bearing', self._on_reciprocal)
        self._subscriptions.append(with_qos_overrides(
            node, node.create_subscription, PoseWithCovarianceStamped, '~/set_pose',
            self._on_set_pose, reliable))
        self._service = node.create_service(Trigger, '~/reset', self._on_reset)
        self._pub = with_qos_overrides(node, create_publisher, PoseWithCovarianceStamped,
                                       'relative_pose', reliable)
        self._publishers.append(self._pub)
        self._diagnostics = with_qos_overrides(node, create_publisher, DiagnosticArray,
                                               '/diagnostics', reliable)
        self._publishers.append(self._diagnostics)
        self._status_name = f'{node.get_name()}: relative localization'

    def describe(self) -> str:
        """Return the line the node logs at its start: filter, sightings, rate, noise."""
        return (f'{self.config.filter.value} filter, {self._model.value} sightings, '
                f'{self.config.frequency:g} Hz, process noise '
                f'{self.config.process_noise_mode.value}'
                + (f', range-bearing form {self.config.range_bearing_form.value}'
                   if self._model is MeasurementModel.RANGE_BEARING else ''))

    @property
    def running(self) -> bool:
        """Whether the timers run (between :meth:`start` and :meth:`stop`)."""
        return bool(self._timers)

    def start(self) -> None:
        """Create the tick and diagnostics timers (node clock); a restart resumes the estimate.

        The time spent stopped is neither a forward clock jump (max_time_jump) nor missed
        ticks: the inputs that arrived meanwhile are processed at the first tick.
        """
        if self.running:
            return
        node = self._node
        self._resumed = self._last_tick_ns is not None
        self.health.resume_ticks()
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
        for sub in self._subscriptions:
            self._node.destroy_subscription(sub)
        self._subscriptions = []
        if self._service is not None:
            self._node.destroy_service(self._service)
            self._service = None
        for pub in self._publishers:
            self._destroy_publisher(pub)
        self._publishers = []

    def _now(self) -> int:
        return int(self._node.get_clock().now().nanoseconds)

    # --- inputs: convert, screen and buffer ---

    def _on_local_odom(self, data: bytes) -> None:
        self._odom(Robot.LOCAL, 'local/odom', data)

    def _on_target_odom(self, data: bytes) -> None:
        self._odom(Robot.TARGET, 'target/odom', data)

    def _odom(self, robot: Robot, topic: str, data: bytes) -> None:
        stamp, twist, var = inputs.odometry(data)
        now = self._now()
        key = health.input_key(stamp, twist, var)
        if self.health.screen(topic, key, stamp, now) is None and \
                self.estimator.add_odometry(robot, stamp, twist, var) is None:
            self.health.arrived(topic, now)

    def _on_range_bearing(self, data: bytes) -> None:
        self._sighting('range_bearing', *inputs.vector3(data, Vector3Stamped), self._model)

    def _on_position(self, data: bytes) -> None:
        self._sighting('relative_position', *inputs.vector3(data, PointStamped), self._model)

    def _on_reciprocal(self, data: bytes) -> None:
        stamp, z, _ = inputs.vector3(data, Vector3Stamped)
        # The target's own frame: not checked against local_frame.
        self._sighting('target/range_bearing', stamp, z, None, MeasurementModel.RECIPROCAL)

    def _sighting(self, topic: str, stamp: int, z: np.ndarray, frame_id: str | None,
                  model: MeasurementModel) -> None:
        now = self._now()
        key = health.input_key(stamp, z, frame_id=frame_id or '')
        if self.health.screen(topic, key, stamp, now, frame_id) is None and \
                self.estimator.add_sighting(stamp, z, model) is None:
            self.health.arrived(health.SIGHTINGS, now)
            if self.config.publish_on_sighting and self.running and model is self._model \
                    and (self._last_tick_ns is None or now >= self._last_tick_ns):
                # (not on a clock gone back: the next tick resets) Only up to the sighting's
                # stamp: odometry stamped after it may still be on its way. (A negative
                # sighting_delay applies it after its stamp: up to there.)
                applied = stamp - int(round(self.config.sighting_delay * 1e9))
                self._estimate(min(max(stamp, applied), now), now)

    # --- commands ---

    def _on_reset(self, request: Trigger.Request,
                  response: Trigger.Response) -> Trigger.Response:
        self._reset('reset requested (~/reset)')
        response.success = True
        response.message = 'estimator reset; the next sighting starts it again'
        return response

    def _reset(self, why: str) -> None:
        self._node.get_logger().warning(f'{why}: filter and buffered inputs reset')
        self.estimator.reset()
        self.health.restart(self._now())
        self._pending_pose = None
        self.resets += 1

    def _on_set_pose(self, msg: PoseWithCovarianceStamped) -> None:
        _, x = conversions.pose_from_msg(msg)
        cov = conversions.covariance_from_msg(msg)
        refusal = health.pose_reset_refusal(x, cov)
        if refusal is not None:
            self.health.refuse(refusal)
            self._warn(refusal, f'~/set_pose refused: {refusal}')
            return
        self._pending_pose = (x, 0.5 * (cov + cov.T))
        if self.estimator.started:
            self._apply_pose()
        else:
            self._node.get_logger().info(
                '~/set_pose held until the first sighting starts the filter')

    def _apply_pose(self) -> None:
        if self._pending_pose is None:
            return
        x, cov = self._pending_pose
        self._pending_pose = None
        self.estimator.set_state(x, cov)
        self._node.get_logger().info(f'filter set to x={x[0]:.3f} y={x[1]:.3f} '
                                     f'z={x[2]:.3f} theta={x[3]:.3f} (~/set_pose)')

    # --- the tick: process in stamp order, publish ---

    def _on_tick(self) -> None:
        now = self._now()
        if now == self._last_tick_ns:
            # The clock has not moved since the last tick (sim time: the timer fired again
            # before the next /clock): there is nothing new to estimate or to publish.
            return
        if self.health.tick(time.monotonic_ns(), now):
            self._warn('missed_tick', f'tick late: {self.health.missed_ticks} missed so far')
        if self._last_tick_ns is not None and now < self._last_tick_ns:
            # The clock went back (a bag loop, a restarted simulation): everything buffered
            # and estimated belongs to the old time line.
            self._reset(f'clock jumped back by {(self._last_tick_ns - now) * 1e-9:.3f} s')
        elif self._last_tick_ns is not None and not self._resumed and \
                now - self._last_tick_ns > int(self.config.max_time_jump * 1e9):
            # A jump forward (a bag skipped ahead, a suspended process): predicting across it
            # would extrapolate the old twists for that long; start again from the next sighting.
            self._reset(f'clock jumped forward by {(now - self._last_tick_ns) * 1e-9:.3f} s '
                        f'(max_time_jump {self.config.max_time_jump:g} s)')
        self._last_tick_ns = now
        self._resumed = False
        # What has arrived but not been taken yet belongs to this tick too: a sighting
        # waiting in its queue is estimated now, not a tick later, and odometry stamped
        # before it is not taken after it (which would replay the history).
        self._inputs.drain()
        self._most_pending = max(self._most_pending, self.estimator.pending)
        self._estimate(now, now)

    def _estimate(self, until_ns: int, now: int) -> None:
        """Process the inputs stamped up to until_ns, publish the estimate at now."""
        for out in self.estimator.advance(until_ns):
            if out.result is not None:
                self.health.sighting_nis(out.result.nis, out.scale_score,
                                         out.scale_information)
            if out.status is SightingStatus.INITIALIZED:
                self._node.get_logger().info('initialized from the first sighting')
                self._apply_pose()
            elif out.status is not SightingStatus.ACCEPTED:
                self._warn(out.status.name.lower(),
                           f'sighting stamped {out.stamp_ns * 1e-9:.3f} s rejected: '
                           f'{out.status.name.lower()}'
                           + (f' (NIS {out.result.nis:.1f})' if out.result else ''))
        estimate = self.estimator.estimate_at(now)
        if estimate is not None:
            # serialized here (conversions.pose_with_covariance_cdr): a fraction of the cost
            # of rclpy converting the message
            self._pub.publish(conversions.pose_with_covariance_cdr(estimate,
                                                                   self.config.local_frame))
        self._report_counters()

    def _on_diagnostics(self) -> None:
        now = self._now()
        cov = self.estimator.kalman.covariance if self.estimator.started else None
        report = self.health.report(now, self.estimator.counters, cov, self.estimator.heading)
        if report.level is not health.Level.OK:
            self._warn(f'diagnostics:{report.level.name}',
                       f'{report.level.name}: {report.message}')
        # The most inputs buffered at a tick since the previous status (bounded by queue_limit).
        values = report.values + (('max pending inputs', str(self._most_pending)),)
        if self.config.filter is FilterKind.IEKF_SCHEDULED:
            values += self.estimator.observer_status()
        if self.config.heading_hypotheses > 1:
            values += self.estimator.bank_status()
        self._most_pending = 0
        self._diagnostics.publish(conversions.diagnostic_array(
            now, self._status_name, self.config.local_frame, report.level, report.message,
            values))

    def _report_counters(self) -> None:
        counts = self.estimator.counters + self.health.refusals
        for reason, count in counts.items():
            if reason in health.NOT_REFUSALS:
                continue
            if count > self._reported[reason]:
                self._warn(f'count:{reason}', f'{reason}: {count} so far')
                self._reported[reason] = count

    def _warn(self, key: str, text: str) -> None:
        # Throttled per key (rclpy's own throttle is per call site, which would let one
        # reason hide the others), on the steady clock so a paused sim clock does not mute it.
        now = time.monotonic()
        if now - self._warned.get(key, -WARN_PERIOD_S) >= WARN_PERIOD_S:
            self._warned[key] = now
            self._node.get_logger().warning(text)


def make_live(node: Node, create_publisher: Callable[..., Publisher],
              destroy_publisher: Callable[[Publisher], object]) -> LiveEstimator | TeamLive:
    """Return the node's work: team mode (relloc_ros.ros.team_estimator) when ``team`` is set.

    Raises:
        ParameterError: a parameter is invalid (the message names it).
    """
    robot_name, team, prefix = team_parameters(node)
    if not team:
        return LiveEstimator(node, create_publisher, destroy_publisher)
    return TeamLive(node, estimator_config(node), robot_name, team, prefix, create_publisher,
                    destroy_publisher, INPUT_QOS, QUEUED_PER_CALLBACK)


class EstimatorNode(Node):
    """Thin shell around :class:`LiveEstimator`, running from its start to its end."""

    def __init__(self, **kwargs: object) -> None:
        """Declare parameters, validate them, create subscriptions, publishers and timers.

        Raises:
            ParameterError: a parameter is invalid (the message names it).
        """
        super().__init__('estimator_node', **kwargs)
        self.live: LiveEstimator | TeamLive = make_live(self, self.create_publisher,
                                                        self.destroy_publisher)
        self.live.start()
        self.get_logger().info(self.live.describe())


def main(args: list[str] | None = None) -> int:
    """Run the estimator node until interrupted; exit code 1 on a bad parameter."""
    return run_node('estimator_node', EstimatorNode, args)


if __name__ == '__main__':
    sys.exit(main())
