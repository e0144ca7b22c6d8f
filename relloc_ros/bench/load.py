"""load: estimator_node's inputs at high rates, and what comes back, for benchmarks and tests.

One process plays the robots and a consumer of the estimate:

Publishes (best effort, as sensors do; the estimator's subscriptions are best effort anyway)
    local/odom, target/odom   nav_msgs/Odometry at ``odom_rate`` each: zero twist, no
                              covariance (child frames base_link and target_base_link)
    range_bearing             geometry_msgs/Vector3Stamped at ``sighting_rate``: the constant
                              ``sighting`` (range m, azimuth rad, elevation rad), frame base_link
Observes (reliable, deep)
    relative_pose             arrival time (the middleware's reception timestamp), stamp, x
                              variance, the time its callback ran and its source timestamp
                              (sent by the node), of every estimate
    /diagnostics              every status (the estimator's, or bare_subscriber's)

With ``team_size`` N > 0 it publishes team mode's inputs instead (same QoS):

    /R/odom                   nav_msgs/Odometry at ``odom_rate``, every robot R of robot1 ..
                              robotN: zero twist (frames R/odom, R/base_link)
    /R/sightings/S            geometry_msgs/Vector3Stamped at ``sighting_rate``, every ordered
                              pair: the robots stand on a line, TEAM_SPACING_M apart, heading
                              along it, and each sights each other where it is

counted as 'odometry' and 'sightings' (every topic's messages), and the warm-up is counted from
the first /diagnostics status (a team's estimator spins, and reports, only once its filter is
compiled or loaded).

Every message is stamped with the system clock just before it is published, so a sighting's
stamp is its publication time. The publishing loop sleeps until the next message is due and
publishes what is due; how late it ran is recorded, and a slot overdue by more than CATCH_UP_S
(the process was not scheduled) is skipped and counted rather than sent in a burst.

The load starts ``settle`` seconds after every input publisher has matched ``subscribers``
subscriptions (and, with ``observe_estimate``, the estimate's publisher has matched ours). A
warm-up at the slow WARMUP_RATES follows (the node's first calls may stall it for seconds: imports,
compilation caches; at these rates its input queues hold everything meanwhile), until
``warmup`` seconds after the first estimate reflecting an update (after the start without
``observe_estimate``); then ``duration`` seconds at the set rates, the measured part; then the
observer listens ``drain`` seconds more so that the last /diagnostics count everything. The
record goes to ``output`` as JSON (read by relloc_ros.bench.nodeload, which explains how the
latency is read from it) and the process exits 0 (1 if nothing matched within
``match_timeout``).

Constant sightings and zero twists are on purpose: with zero process noise the estimate's
covariance then depends only on how many sightings it includes, so a consumer can tell from
each estimate which sightings it reflects.
"""
from __future__ import annotations

import json
import sys
import threading
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped, Vector3Stamped
from nav_msgs.msg import Odometry
import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from relloc_ros.core.config import FieldDoc
from relloc_ros.core.team import base_frame, odom_frame, odom_topic, robot_names, sighting_topic
from relloc_ros.dataio import conversions
from relloc_ros.ros.params import declare, ParameterError

#: The load generator's parameters: name -> (default, doc).
LOAD_PARAMETERS: dict[str, tuple[Any, FieldDoc]] = {
    'odom_rate': (1000.0, FieldDoc('Odometry messages per second, per robot (Hz).',
                                   (0.1, 100_000.0), '> 0')),
    'sighting_rate': (200.0, FieldDoc('range_bearing messages per second (Hz).',
                                      (0.1, 100_000.0), '> 0')),
    'duration': (20.0, FieldDoc('Seconds of load measured (after the warm-up).',
                                (0.1, 86_400.0), '> 0')),
    'warmup': (3.0, FieldDoc('Seconds of slow load (WARMUP_RATES) before the measured part.',
                             (0.0, 600.0), '>= 0')),
    'sighting': ((2.0, 0.5, 0.0), FieldDoc('The sighting published: range (m), azimuth, '
                                           'elevation (rad).', constraints='3 values')),
    'settle': (1.0, FieldDoc('Seconds between matching and the start of the load.',
                             (0.0, 60.0), '>= 0')),
    'drain': (2.5, FieldDoc('Seconds of observing after the load (> the diagnostics period).',
                            (0.0, 60.0), '>= 0')),
    'match_timeout': (30.0, FieldDoc('Seconds to wait for the subscribers to match.',
                                     (0.1, 600.0), '> 0')),
    'subscribers': (1, FieldDoc('Subscriptions each input waits for before the load starts '
                                '(2: the node and a recorder).', (1, 100), '>= 1')),
    'observe_estimate': (True, FieldDoc('Wait for a relative_pose publisher and record the '
                                        'estimates (false for bare_subscriber).')),
    'output': ('', FieldDoc('Path of the JSON record ("": not written).')),
    'team_size': (0, FieldDoc(
        "Team mode's inputs instead: robots robot1 .. robotN, each /R/odom at odom_rate and "
        'each /R/sightings/S at sighting_rate (0: the pair topics).', (0, 64),
        '0, or 2 to 64')),
}
#: Depth of the observer's reliable subscriptions: a whole run of estimates.
OBSERVER_DEPTH = 10000
#: frame_id of the odometry, child frames of the robots, frame of the sightings.
ODOM_FRAME, LOCAL_FRAME, TARGET_FRAME = 'odom', 'base_link', 'target_base_link'
#: Seconds overdue beyond which a slot is skipped instead of sent late (see _schedule).
CATCH_UP_S = 0.005
#: Rates (Hz) of odometry (per robot) and sightings during the warm-up, and its time step (ns).
WARMUP_RATES = (10.0, 2.0)
WARMUP_SLICE_NS = 500_000_000
#: Topics published, in the order of the record's 'published' counts.
INPUT_TOPICS = ('local/odom', 'target/odom', 'range_bearing')
#: Team mode's 'published' counts: every odometry, every sighting.
TEAM_COUNTS = ('odometry', 'sightings')
#: Team mode: robot k (from 0) stands still at (TEAM_SPACING_M * k, 0, 0), heading 0, so that
#: the sightings between the robots agree with each other.
TEAM_SPACING_M = 2.0
_ZERO = np.zeros(4)


class Observer(Node):
    """Records the estimates and statuses it receives, with their arrival times (ns)."""

    def __init__(self, observe_estimate: bool, **kwargs: Any) -> None:
        """Subscribe to relative_pose (if observe_estimate) and /diagnostics."""
        super().__init__('load_observer', **kwargs)
        qos = QoSProfile(depth=OBSERVER_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
        self.estimates: list[tuple[int, int, float, int, int]] = []
        self.statuses: list[dict[str, Any]] = []
        #: When the first estimate reflecting an update (not only the start) arrived.
        self.updated_ns: int | None = None
        #: When the first /diagnostics status arrived (the node is spinning).
        self.status_ns: int | None = None
        self.estimate_sub = (self.create_subscription(
            PoseWithCovarianceStamped, 'relative_pose', self._on_estimate, qos)
            if observe_estimate else None)
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, qos)

    def _on_estimate(self, msg: PoseWithCovarianceStamped, info: dict[str, Any]) -> None:
        # Arrival: when the middleware received it (its reception timestamp, system clock),
        # not when this callback runs: that waits for the publishing thread to let go of the
        # interpreter (up to its 5 ms switch interval), a delay of this process, not the node.
        taken = time.time_ns()
        info = info if isinstance(info, dict) else {}
        received = int(info.get('received_timestamp') or 0)
        arrival = received if 0 < received <= taken else taken
        # when the node's writer sent it (its source timestamp), 0 when not given
        sent = int(info.get('source_timestamp') or 0)
        stamp, _ = conversions.pose_from_msg(msg)
        var = float(conversions.covariance_from_msg(msg)[0, 0])
        if self.updated_ns is None and self.estimates and var < 0.99 * self.estimates[0][2]:
            self.updated_ns = arrival
        self.estimates.append((arrival, stamp, var, taken, sent))

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        arrival = time.time_ns()
        if self.status_ns is None:
            self.status_ns = arrival
        for status in msg.status:
            self.statuses.append({'arrival_ns': arrival, 'name': status.name,
                                  'level': conversions.diagnostic_level(status),
                                  'message': status.message,
                                  'values': conversions.diagnostic_values(status)})


class LoadGenerator(Node):
    """Publishes the inputs on a schedule (module docstring): :meth:`publish_load`."""

    def __init__(self, **kwargs: Any) -> None:
        """Declare the parameters and create the publishers.

        Raises:
            ParameterError: a parameter is invalid.
        """
        super().__init__('load', **kwargs)
        self.p = {name: declare(self, name, default, doc)
                  for name, (default, doc) in LOAD_PARAMETERS.items()}
        if len(self.p['sighting']) != 3:
            raise ParameterError("parameter 'sighting': expected 3 values (range, azimuth, "
                                 'elevation)')
        if self.p['team_size'] == 1:
            raise ParameterError("parameter 'team_size': 0 (pair) or a team of 2 to 64")
        qos = QoSProfile(depth=qos_profile_sensor_data.depth,
                         reliability=qos_profile_sensor_data.reliability,
                         durability=qos_profile_sensor_data.durability,
                         history=qos_profile_sensor_data.history)
        # One message per topic, restamped before each publication; the counts by name.
        if self.p['team_size']:
            self.counted: tuple[str, ...] = TEAM_COUNTS
            self.odoms, self.sightings = self._team_inputs(int(self.p['team_size']), qos)
        else:
            self.counted = INPUT_TOPICS
            z = np.array(self.p['sighting'], dtype=np.float64)
            self.odoms = [(self.create_publisher(Odometry, 'local/odom', qos), 0,
                           conversions.odometry(0, _ZERO, _ZERO, ODOM_FRAME, LOCAL_FRAME)),
                          (self.create_publisher(Odometry, 'target/odom', qos), 1,
                           conversions.odometry(0, _ZERO, _ZERO, ODOM_FRAME, TARGET_FRAME))]
            self.sightings = [(self.create_publisher(Vector3Stamped, 'range_bearing', qos), 2,
                               conversions.range_bearing_msg(0, z, LOCAL_FRAME))]
        self.pubs = [pub for pub, _, _ in (*self.odoms, *self.sightings)]
        self._counts = [0] * len(self.counted)
        self._stamps: list[int] = []

    def _team_inputs(self, n: int, qos: QoSProfile) -> tuple[list[Any], list[Any]]:
        """Create team mode's publishers; return (odometry, sightings) as (pub, count, msg)."""
        names = robot_names(n)
        odoms = [(self.create_publisher(Odometry, odom_topic(r), qos), 0,
                  conversions.odometry(0, _ZERO, _ZERO, odom_frame(r), base_frame(r)))
                 for r in names]
        sightings = []
        for i, observer in enumerate(names):
            for j, target in enumerate(names):
                if i != j:
                    gap = TEAM_SPACING_M * (j - i)
                    z = np.array([abs(gap), 0.0 if gap > 0 else np.pi, 0.0])
                    sightings.append((self.create_publisher(
                        Vector3Stamped, sighting_topic(observer, target), qos), 1,
                        conversions.range_bearing_msg(0, z, base_frame(observer))))
        return odoms, sightings

    def matched(self, observer: Observer) -> bool:
        """Whether every input has its subscribers (and the estimate a publisher, if observed)."""
        inputs = all(p.get_subscription_count() >= self.p['subscribers'] for p in self.pubs)
        sub = observer.estimate_sub
        return inputs and (sub is None or sub.get_publisher_count() > 0)

    def publish_load(self, observer: Observer | None = None) -> dict[str, Any]:
        """Publish the warm-up then the measured load; return counts, stamps and lateness.

        The warm-up runs at WARMUP_RATES, slow enough that a node stalled for seconds (its
        first calls: imports, compilation caches) loses nothing from its input queues, for
        ``warmup`` seconds, counted (with an observer of the estimates) from the first estimate
        that reflects an update, so that the measured part at ``odom_rate`` and
        ``sighting_rate`` finds the node running.
        """
        self._counts = [0] * len(self.counted)
        self._stamps = []
        start_wall = time.time_ns()
        warmup = int(self.p['warmup'] * 1e9)
        deadline = time.monotonic_ns() + int(self.p['match_timeout'] * 1e9)
        while True:
            t = time.monotonic_ns()
            self._schedule(t, t + WARMUP_SLICE_NS, WARMUP_RATES)
            if observer is None:
                since = start_wall
            elif observer.estimate_sub is None:
                since = observer.status_ns or time.time_ns()
            else:
                since = observer.updated_ns or time.time_ns()
            done = time.time_ns() - warmup >= since
            if done or time.monotonic_ns() > deadline:
                break
        measure_wall = time.time_ns()
        measure = time.monotonic_ns()
        stats = self._schedule(measure, measure + int(self.p['duration'] * 1e9),
                               (self.p['odom_rate'], self.p['sighting_rate']))
        return {'start_ns': start_wall, 'measure_start_ns': measure_wall,
                'end_ns': time.time_ns(),
                'published': dict(zip(self.counted, self._counts)),
                'sighting_stamps_ns': self._stamps, **stats}

    def _schedule(self, start: int, end: int, rates: tuple[float, float]) -> dict[str, Any]:
        """Publish both streams from monotonic ns start to end at rates (odometry, sightings).

        Each stream keeps its own schedule. A slot more than CATCH_UP_S overdue (the process
        was not scheduled) is skipped and counted rather than sent in a burst, so that no
        subscriber sees more than CATCH_UP_S worth of one stream at once.
        """
        periods = (int(1e9 / rates[0]), int(1e9 / rates[1]))
        skipped = [0, 0]
        late_max = late_over_1ms = 0
        catch_up = int(CATCH_UP_S * 1e9)
        due = [start, start]  # next odometry slot, next sighting slot
        while True:
            now = time.monotonic_ns()
            for k in (0, 1):
                if now - due[k] > catch_up:
                    n = (now - catch_up - due[k]) // periods[k] + 1
                    due[k] += n * periods[k]
                    skipped[k] += n
            k = 0 if due[0] < due[1] else 1
            if due[k] >= end:
                break
            if due[k] > now:
                time.sleep((due[k] - now) * 1e-9)
                continue
            late = now - due[k]
            late_max = max(late_max, late)
            late_over_1ms += late > 1_000_000
            if k == 1:
                stamp = time.time_ns()
                for pub, count, msg in self.sightings:
                    pub.publish(conversions.restamp(msg, stamp))
                    self._counts[count] += 1
                self._stamps.append(stamp)
            else:
                for pub, count, msg in self.odoms:
                    pub.publish(conversions.restamp(msg, time.time_ns()))
                    self._counts[count] += 1
            due[k] += periods[k]
        return {'publisher_late_max_s': late_max * 1e-9,
                'publisher_late_over_1ms': late_over_1ms,
                'skipped': {'odometry': skipped[0], 'sightings': skipped[1]}}


def run_load(generator: LoadGenerator, observer: Observer) -> dict[str, Any]:
    """Wait for the match, publish the load, drain; return the whole record.

    Raises:
        TimeoutError: nothing matched within ``match_timeout``.
    """
    p = generator.p
    executor = SingleThreadedExecutor(context=observer.context)
    executor.add_node(observer)
    spinner = threading.Thread(target=_spin, args=(executor,), daemon=True)
    spinner.start()
    try:
        deadline = time.monotonic() + p['match_timeout']
        while not generator.matched(observer):
            if time.monotonic() > deadline:
                topics = ', '.join(pub.topic_name for pub in generator.pubs)
                raise TimeoutError(f'no subscribers of {topics} (or no relative_pose '
                                   f"publisher) within {p['match_timeout']:g} s")
            time.sleep(0.05)
        time.sleep(p['settle'])
        generator.get_logger().info(
            f"load: {len(generator.odoms)} x {p['odom_rate']:g} Hz odometry + "
            f"{len(generator.sightings)} x {p['sighting_rate']:g} Hz sightings for "
            f"{p['warmup']:g} + {p['duration']:g} s")
        record = generator.publish_load(observer if observer.estimate_sub is not None
                                        else None)
        time.sleep(p['drain'])
    finally:
        executor.shutdown(timeout_sec=1.0)
        spinner.join(timeout=5.0)
    record.update(
        parameters={k: (list(v) if isinstance(v, (list, tuple)) else v) for k, v in p.items()},
        estimates=[list(e) for e in observer.estimates], statuses=list(observer.statuses))
    return record


def _spin(executor: SingleThreadedExecutor) -> None:
    try:
        executor.spin()
    except ExternalShutdownException:
        pass


def main(args: list[str] | None = None) -> int:
    """Run one load (module docstring); exit 0 when done, 1 on a bad parameter or no match."""
    rclpy.init(args=args)
    generator: LoadGenerator | None = None
    observer: Observer | None = None
    code = 0
    try:
        generator = LoadGenerator()
        observer = Observer(bool(generator.p['observe_estimate']))
        record = run_load(generator, observer)
        if generator.p['output']:
            with open(generator.p['output'], 'w', encoding='utf-8') as f:
                json.dump(record, f)
        generator.get_logger().info(f"load done: published {record['published']}")
    except (ParameterError, TimeoutError) as err:
        print(f'load: {err}', file=sys.stderr)
        code = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for node in (generator, observer):
            if node is not None:
                node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
