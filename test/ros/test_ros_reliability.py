"""estimator_node under bad input, over real DDS: diagnostics, commands, screening, fuzzing.

Each test starts its own estimator_node process and talks to it from the test client (see
conftest.py). The fuzz test publishes hypothesis-generated batches of malformed and valid
messages into one running estimator; the total count is ``RELLOC_FUZZ_MESSAGES`` (default
2000) per measurement model.
"""
from __future__ import annotations

from collections import Counter
import itertools
import math
import os
import struct
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped, Vector3Stamped
from hypothesis import given, HealthCheck, Phase, settings, strategies as st
import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from relloc_ros.dataio import conversions
from relloc_ros.estimator.health import SIGHTINGS
from relloc_ros.estimator.timeline import Estimate
from std_srvs.srv import Trigger

STATUS_NAME = 'estimator_node: relative localization'
S = 1_000_000_000
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
#: Where the target sits in the simple tests (local frame, m).
P1 = np.array([2.0, 1.0, 0.3])
#: Messages published per hypothesis example, and the publishing rate (messages/s).
BATCH = 250
FUZZ_RATE = 500.0
#: Seconds of clean data after the fuzz before the error is judged (over the last 1 s).
CLEAN_AFTER_S = 6.0
FUZZ_MESSAGES = int(os.environ.get('RELLOC_FUZZ_MESSAGES', '2000'))


# --- helpers ---

class Diagnostics:
    """The estimator's statuses on /diagnostics, as received by the client."""

    def __init__(self, client: Any) -> None:
        self.client = client
        self.arrays = client.collect(DiagnosticArray, '/diagnostics')

    def latest(self) -> Any | None:
        for array in reversed(self.arrays):
            for status in array.status:
                if status.name == STATUS_NAME:
                    return status
        return None

    def wait(self, predicate: Any, timeout: float, what: str, during: Any = None) -> Any:
        """Spin (calling during() each 50 ms) until a new status satisfies predicate."""
        start = len(self.arrays)
        end = time.monotonic() + timeout
        while True:
            for array in self.arrays[start:]:
                for status in array.status:
                    if status.name == STATUS_NAME and predicate(status):
                        return status
            start = len(self.arrays)
            if time.monotonic() > end:
                last = self.latest()
                raise AssertionError(
                    f'timed out after {timeout:g} s waiting for {what}; last status: '
                    f'{None if last is None else (level(last), last.message, values(last))}')
            if during is not None:
                during()
            self.client.spin_for(0.05)


def level(status: Any) -> int:
    return conversions.diagnostic_level(status)


def values(status: Any) -> dict[str, str]:
    return conversions.diagnostic_values(status)


def check_estimates(messages: list[Any]) -> None:
    """Every estimate finite with a symmetric positive definite covariance."""
    for m in messages:
        _, x = conversions.pose_from_msg(m)
        cov = conversions.covariance_from_msg(m)
        assert np.all(np.isfinite(x)), x
        assert np.all(np.isfinite(cov)), cov
        np.testing.assert_allclose(cov, cov.T, rtol=1e-9, atol=1e-15)
        assert np.linalg.eigvalsh(cov).min() > 0.0, cov


def start_estimator(ros_process: Any, *params: str, model: str = 'position') -> Any:
    # The inputs here are exact (no noise): their NIS is about 0, which the self-check rightly
    # calls underconfident (a WARN); these tests are about other things, so its alarm is put
    # out of reach.
    args = ['-p', f'measurement_model:={model}', '-p', 'nis_alarm_windows:=1000']
    for p in params:
        args += ['-p', p]
    return ros_process('estimator_node', *args, name='estimator_node')


def feed(client: Any, inputs: Any, seconds: float, position: Any = P1,
         odometry: bool = True) -> None:
    """Publish clean inputs at 20 Hz for a while: sightings of position (None: none)."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        stamp = client.now_ns()
        if odometry:
            inputs.publish(stamp, position)
        elif position is not None:
            inputs.sighting.publish(conversions.relative_position_msg(
                stamp, np.asarray(position, dtype=np.float64), 'base_link'))
        client.spin_for(0.05)


def pose_msg(stamp_ns: int, x: Any, cov4: Any) -> Any:
    cov = np.zeros((6, 6))
    cov[3, 3] = cov[4, 4] = 1e-9
    idx = np.array([0, 1, 2, 5])
    cov[np.ix_(idx, idx)] = cov4
    estimate = Estimate(stamp_ns, np.asarray(x, dtype=np.float64), np.eye(4))
    msg = conversions.pose_with_covariance(estimate, 'base_link')
    msg.pose.covariance = cov.reshape(36)
    return msg


# --- diagnostics and commands ---

@pytest.mark.ros
def test_diagnostics_ok_then_warn_without_sightings_then_error_without_odometry(
        ros_client, ros_process, estimator_inputs):
    diag = Diagnostics(ros_client)
    inputs = estimator_inputs()
    start_estimator(ros_process, 'sensor_timeout:=0.3')
    inputs.wait_matched()
    ros_client.wait_publisher(diag.arrays)

    # OK as soon as every stream arrives; the rates (over the last 5 s, or since the start)
    # then climb to the 20 Hz published.
    status = diag.wait(lambda s: level(s) == 0
                       and float(values(s)['local/odom rate (Hz)']) > 5.0, 10.0,
                       'an OK status with the odometry rate above 5 Hz',
                       during=lambda: inputs.publish(ros_client.now_ns(), P1))
    kv = values(status)
    assert status.hardware_id == 'base_link'
    for key in ('local/odom rate (Hz)', 'target/odom rate (Hz)', 'sightings rate (Hz)',
                'time since last sighting (s)', 'covariance trace', 'last NIS', 'missed ticks',
                'odometry_non_finite', 'range_non_positive', 'gated_sighting',
                'stale_sighting', 'queue_overflow', 'frame_id_mismatch', 'duplicate',
                'stamp_in_future'):
        assert key in kv, key
    assert float(kv['local/odom rate (Hz)']) > 5.0
    assert float(kv['covariance trace']) > 0.0

    # Odometry only: after 10 x sensor_timeout without a sighting, WARN.
    status = diag.wait(lambda s: level(s) == 1 and 'no sighting' in s.message, 10.0,
                       'WARN for the missing sightings',
                       during=lambda: inputs.publish(ros_client.now_ns(), None))
    assert float(values(status)['time since last sighting (s)']) > 3.0
    # Nothing at all: both odometry streams missing, ERROR.
    status = diag.wait(lambda s: level(s) == 2, 10.0, 'ERROR for the missing odometry')
    assert 'no odometry' in status.message


@pytest.mark.ros
def test_reset_service_restarts_from_the_next_sighting(ros_client, ros_process,
                                                       estimator_inputs):
    estimates = ros_client.collect(PoseWithCovarianceStamped, 'relative_pose')
    inputs = estimator_inputs()
    start_estimator(ros_process)
    inputs.wait_matched()
    feed(ros_client, inputs, 1.0)
    assert estimates, 'no estimate before the reset'

    reset = ros_client.node.create_client(Trigger, '/estimator_node/reset')
    response = ros_client.call(reset, Trigger.Request())
    assert response.success and 'reset' in response.message
    after = ros_client.now_ns()
    before = len(estimates)
    feed(ros_client, inputs, 0.5, position=None)  # odometry only: no estimate
    assert not [m for m in estimates[before:]
                if conversions.stamp_to_ns(m.header.stamp) > after], \
        'estimates published after the reset without a sighting'

    p2 = np.array([-1.0, 3.0, 0.0])
    start = len(estimates)
    inputs.publish(ros_client.now_ns(), p2)
    ros_client.spin_until(lambda: [m for m in estimates[start:]
                                   if conversions.stamp_to_ns(m.header.stamp) > after],
                          5.0, 'an estimate after the reset')
    first = [m for m in estimates[start:] if conversions.stamp_to_ns(m.header.stamp) > after][0]
    _, x = conversions.pose_from_msg(first)
    np.testing.assert_allclose(x[:3], p2, atol=1e-6)


@pytest.mark.ros
def test_set_pose_moves_the_estimate_and_bad_covariances_are_refused(
        ros_client, ros_process, estimator_inputs):
    estimates = ros_client.collect(PoseWithCovarianceStamped, 'relative_pose')
    diag = Diagnostics(ros_client)
    inputs = estimator_inputs()
    set_pose = ros_client.node.create_publisher(PoseWithCovarianceStamped,
                                                '/estimator_node/set_pose', RELIABLE)
    start_estimator(ros_process)
    inputs.wait_matched()
    ros_client.spin_until(lambda: set_pose.get_subscription_count() > 0, 15.0, 'set_pose')
    feed(ros_client, inputs, 1.0)

    target = np.array([5.0, -2.0, 1.0, 0.7])
    cov = np.diag([0.01, 0.02, 0.03, 0.04])
    set_pose.publish(pose_msg(ros_client.now_ns(), target, cov))
    sent = ros_client.now_ns()

    def moved():
        inputs.publish(ros_client.now_ns(), None)  # odometry only, zero twists
        for m in estimates[-5:]:
            _, x = conversions.pose_from_msg(m)
            if conversions.stamp_to_ns(m.header.stamp) > sent and \
                    np.allclose(x, target, atol=1e-6):
                return m
        return None
    m = ros_client.spin_until(moved, 5.0, 'the estimate at the set pose')
    got = conversions.covariance_from_msg(m)
    assert np.all(np.diag(got) >= np.diag(cov) - 1e-12)
    assert np.all(np.diag(got) < np.diag(cov) + 0.01)  # plus a little process noise

    bad_nan = np.diag([0.01, math.nan, 0.03, 0.04])
    bad_neg = np.diag([0.01, 0.02, -0.03, 0.04])
    set_pose.publish(pose_msg(ros_client.now_ns(), [9.0, 9.0, 9.0, 0.0], bad_nan))
    set_pose.publish(pose_msg(ros_client.now_ns(), [9.0, 9.0, 9.0, 0.0], bad_neg))
    status = diag.wait(lambda s: values(s)['set_pose_not_positive_definite'] == '1', 5.0,
                       'the refused set_pose counted',
                       during=lambda: inputs.publish(ros_client.now_ns(), None))
    assert values(status)['set_pose_non_finite'] == '1'
    _, x = conversions.pose_from_msg(estimates[-1])
    np.testing.assert_allclose(x, target, atol=1e-6)


@pytest.mark.ros
@pytest.mark.parametrize('policy', ['warn', 'reject'])
def test_frame_id_policy(policy, ros_client, ros_process, estimator_inputs):
    estimates = ros_client.collect(PoseWithCovarianceStamped, 'relative_pose')
    diag = Diagnostics(ros_client)
    inputs = estimator_inputs()
    start_estimator(ros_process, f'frame_id_policy:={policy}')
    inputs.wait_matched()
    ros_client.wait_publisher(diag.arrays)
    frames = itertools.cycle(['map', ''])

    def send_wrong() -> None:
        inputs.sighting.publish(conversions.relative_position_msg(
            ros_client.now_ns(), P1, next(frames)))
        inputs.publish(ros_client.now_ns(), None)

    # Sent until 15 have reached the node: the first ones, sent before its subscription has
    # matched (the client sees only its own end), are lost (best effort), 15 of 20 in one CI
    # run. Every sighting that reached it is counted.
    status = diag.wait(lambda s: int(values(s)['sightings received']) >= 15 and
                       values(s)['frame_id_mismatch'] == values(s)['sightings received'],
                       10.0, 'the frame_id mismatches counted', during=send_wrong)
    if policy == 'reject':
        assert not estimates, 'a rejected sighting started the filter'
        assert values(status)['accepted sightings'] == '0'
    else:
        assert estimates, 'the mismatched sightings were not used'
        _, x = conversions.pose_from_msg(estimates[-1])
        np.testing.assert_allclose(x[:3], P1, atol=1e-3)


@pytest.mark.ros
def test_future_stamps_are_refused(ros_client, ros_process, estimator_inputs):
    estimates = ros_client.collect(PoseWithCovarianceStamped, 'relative_pose')
    diag = Diagnostics(ros_client)
    inputs = estimator_inputs()
    start_estimator(ros_process, 'future_tolerance:=0.5')
    inputs.wait_matched()
    ros_client.wait_publisher(diag.arrays)
    for _ in range(20):  # 20 sightings and 40 odometry samples, 2 s ahead
        inputs.publish(ros_client.now_ns() + 2 * S, P1)
        ros_client.spin_for(0.02)

    def received(kv):
        return sum(int(kv[f'{t} received']) for t in TOPICS)
    status = diag.wait(lambda s: received(values(s)) >= 30 and
                       int(values(s)['stamp_in_future']) == received(values(s)), 5.0,
                       'every future stamp counted')
    assert not estimates and values(status)['accepted sightings'] == '0'
    refused = values(status)['stamp_in_future']
    inputs.publish(ros_client.now_ns() + S // 5, P1)  # within the tolerance: used
    ros_client.spin_until(lambda: estimates, 5.0, 'an estimate from the near-future sighting')
    assert values(diag.latest())['stamp_in_future'] == refused


# --- the fuzz test ---

#: The clean target: the local robot still, the target on a circle (its twist v, w).
V, W, CENTER, THETA0 = 0.5, 0.5, np.array([2.0, 0.5, 0.3]), 0.4


def truth(t_s: float) -> np.ndarray:
    """Relative pose [x, y, z, theta] at t_s seconds into the run."""
    theta = THETA0 + W * t_s
    r = V / W
    p = CENTER + np.array([r * (math.sin(theta) - math.sin(THETA0)),
                           -r * (math.cos(theta) - math.cos(THETA0)), 0.0])
    return np.array([p[0], p[1], p[2], theta])


def polar(p: np.ndarray) -> np.ndarray:
    rng = float(np.linalg.norm(p))
    return np.array([rng, math.atan2(p[1], p[0]), math.asin(p[2] / rng)])


nonfinite = st.sampled_from([math.nan, math.inf, -math.inf])
ODOM_DEFECTS = st.one_of(
    st.tuples(st.just('twist_nonfinite'), st.integers(0, 3), nonfinite),
    st.tuples(st.just('twist_huge'), st.integers(0, 2),
              st.floats(51.0, 1e300) | st.floats(-1e300, -51.0)),
    st.tuples(st.just('yaw_rate_huge'), st.just(3), st.floats(20.5, 1e300)),
    st.tuples(st.just('variance_bad'), st.sampled_from([0, 7, 14, 35]),
              nonfinite | st.floats(-1e9, -1e-9)),
    st.tuples(st.just('stamp_zero'), st.just(0), st.just(0.0)),
    st.tuples(st.just('stamp_future'), st.just(0), st.floats(0.7, 1e6)),
)
SIGHTING_DEFECTS = {
    'position': st.one_of(
        st.tuples(st.just('nonfinite'), st.integers(0, 2), nonfinite),
        st.tuples(st.just('far'), st.integers(0, 2), st.floats(1001.0, 1e300)),
        st.tuples(st.just('stamp_zero'), st.just(0), st.just(0.0)),
        st.tuples(st.just('stamp_future'), st.just(0), st.floats(0.7, 1e6)),
        st.tuples(st.just('frame'), st.sampled_from(['', 'map', 'odom', 'base_link ']),
                  st.floats(-20.0, 20.0)),
    ),
}
SIGHTING_DEFECTS['range_bearing'] = st.one_of(
    SIGHTING_DEFECTS['position'],
    st.tuples(st.just('range_non_positive'), st.just(0), st.floats(-1e6, 0.0)),
    st.tuples(st.just('azimuth'), st.just(1), st.floats(math.pi, 1e6, exclude_min=True)),
    st.tuples(st.just('elevation'), st.just(2),
              st.floats(math.pi / 2, 1e6, exclude_min=True)),
)
EXPECTED = {
    'twist_nonfinite': 'odometry_non_finite', 'twist_huge': 'odometry_too_fast',
    'yaw_rate_huge': 'odometry_too_fast', 'variance_bad': 'odometry_bad_variance',
    'stamp_zero': 'stamp_not_positive', 'stamp_future': 'stamp_in_future',
    'nonfinite': 'sighting_non_finite', 'far': 'range_too_far',
    'frame': 'frame_id_mismatch', 'range_non_positive': 'range_non_positive',
    'azimuth': 'azimuth_out_of_range', 'elevation': 'elevation_out_of_range',
}
TOPICS = ('local/odom', 'target/odom', SIGHTINGS)


def message_specs(model: str) -> Any:
    """(topic, kind, defect): kind 'valid', 'duplicate' or 'bad' (with its defect)."""
    topic = st.sampled_from(TOPICS)
    return st.one_of(
        st.tuples(topic, st.just('valid'), st.none()),
        st.tuples(topic, st.just('duplicate'), st.none()),
        st.tuples(st.sampled_from(TOPICS[:2]), st.just('bad'), ODOM_DEFECTS),
        st.tuples(st.just(SIGHTINGS), st.just('bad'), SIGHTING_DEFECTS[model]),
    )


def _identity(msg: Any) -> bytes:
    """Return what makes two messages the same input: header and values, bit for bit."""
    fields = [msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id]
    if hasattr(msg, 'twist'):
        t = msg.twist.twist
        nums = [t.linear.x, t.linear.y, t.linear.z, t.angular.z,
                *[msg.twist.covariance[i] for i in (0, 7, 14, 35)]]
    elif hasattr(msg, 'point'):
        nums = [msg.point.x, msg.point.y, msg.point.z]
    else:
        nums = [msg.vector.x, msg.vector.y, msg.vector.z]
    return repr(fields[:2]).encode() + fields[2].encode() + struct.pack(f'{len(nums)}d', *nums)


class Fuzzer:
    """Builds, publishes and accounts for the fuzz messages of one estimator."""

    def __init__(self, client: Any, model: str) -> None:
        self.client = client
        self.model = model
        node = client.node
        self.pubs = {
            'local/odom': node.create_publisher(type(conversions.odometry(
                1, np.zeros(4), np.zeros(4), 'odom', 'base_link')), 'local/odom', RELIABLE),
            'target/odom': node.create_publisher(type(conversions.odometry(
                1, np.zeros(4), np.zeros(4), 'odom', 'target_base_link')), 'target/odom',
                RELIABLE),
            SIGHTINGS: node.create_publisher(
                Vector3Stamped if model == 'range_bearing' else PointStamped,
                'range_bearing' if model == 'range_bearing' else 'relative_position',
                RELIABLE),
        }
        self.t0_ns = client.now_ns()
        self.published: Counter[str] = Counter()
        self.expected: Counter[str] = Counter()
        self.kinds: Counter[str] = Counter()
        self.last: dict[str, Any] = {}
        self.last_identity: dict[str, bytes] = {}
        self.failures: list[str] = []

    def valid(self, topic: str, stamp_ns: int) -> Any:
        x = truth((stamp_ns - self.t0_ns) * 1e-9)
        if topic == 'local/odom':
            return conversions.odometry(stamp_ns, np.zeros(4), np.zeros(4), 'odom',
                                        'base_link')
        if topic == 'target/odom':
            return conversions.odometry(stamp_ns, np.array([V, 0.0, 0.0, W]), np.zeros(4),
                                        'odom', 'target_base_link')
        if self.model == 'range_bearing':
            return conversions.range_bearing_msg(stamp_ns, polar(x[:3]), 'base_link')
        return conversions.relative_position_msg(stamp_ns, x[:3], 'base_link')

    def bad(self, topic: str, defect: tuple[str, Any, float], now_ns: int) -> Any:
        name, index, value = defect
        stamp = now_ns
        if name == 'stamp_zero':
            stamp = 0
        elif name == 'stamp_future':
            stamp = now_ns + int(value * S)
        msg = self.valid(topic, now_ns)
        msg.header.stamp = conversions.ns_to_stamp(stamp)
        if topic != SIGHTINGS:
            t = msg.twist.twist
            if name in ('twist_nonfinite', 'twist_huge', 'yaw_rate_huge'):
                target = [t.linear, t.linear, t.linear, t.angular][index]
                setattr(target, 'xyzz'[index], value)
            elif name == 'variance_bad':
                cov = np.array(msg.twist.covariance)
                cov[index] = value
                msg.twist.covariance = cov
            return msg
        vec = msg.vector if self.model == 'range_bearing' else msg.point
        if name in ('nonfinite', 'range_non_positive', 'azimuth'):
            setattr(vec, 'xyz'[index], value)
        elif name == 'elevation':
            vec.z = value if index % 2 == 0 else -value
        elif name == 'far':
            if self.model == 'range_bearing':
                vec.x = value
            else:
                setattr(vec, 'xyz'[index], value)
        elif name == 'frame':
            msg.header.frame_id = index
            if self.model == 'range_bearing':
                vec.x = 0.5 + abs(value)
            else:
                vec.x, vec.y = value, -value
        return msg

    def publish_batch(self, specs: list[tuple[str, str, Any]]) -> None:
        period = 1.0 / FUZZ_RATE
        next_at = time.monotonic()
        for topic, kind, defect in specs:
            now = self.client.now_ns()
            if kind == 'duplicate' and topic in self.last:
                msg = self.last[topic]
            elif kind == 'bad':
                msg = self.bad(topic, defect, now)
            else:
                kind = 'valid'
                msg = self.valid(topic, now)
            identity = _identity(msg)
            if self.last_identity.get(topic) == identity:
                self.expected['duplicate'] += 1
            elif kind == 'bad':
                self.expected[EXPECTED[defect[0]]] += 1
            self.kinds[kind if kind != 'bad' else defect[0]] += 1
            self.last[topic] = msg
            self.last_identity[topic] = identity
            self.pubs[topic].publish(msg)
            self.published[topic] += 1
            next_at += period
            while time.monotonic() < next_at:
                self.client.executor.spin_once(timeout_sec=0.0)
                if next_at - time.monotonic() > 0.0005:
                    time.sleep(0.0002)

    def clean(self, seconds: float, skip: tuple[str, ...] = ()) -> None:
        """Publish clean data: odometry at 50 Hz, sightings at 25 Hz (not the topics skipped)."""
        end = time.monotonic() + seconds
        k = 0
        while time.monotonic() < end:
            now = self.client.now_ns()
            topics = [t for t in (TOPICS if k % 2 == 0 else TOPICS[:2]) if t not in skip]
            for topic in sorted(topics, key=lambda t: t != SIGHTINGS):  # sighting first
                msg = self.valid(topic, now)
                self.pubs[topic].publish(msg)
                self.published[topic] += 1
                self.last[topic] = msg
                self.last_identity[topic] = _identity(msg)
            k += 1
            self.client.spin_for(0.02)


def errors_since(fuzzer: Fuzzer, estimates: list[Any], since_ns: int) -> tuple[float, float]:
    """(position RMSE m, heading RMSE rad) of the estimates stamped after since_ns."""
    pos, head = [], []
    for m in estimates:
        stamp, x = conversions.pose_from_msg(m)
        if stamp <= since_ns:
            continue
        true = truth((stamp - fuzzer.t0_ns) * 1e-9)
        pos.append(np.sum((x[:3] - true[:3]) ** 2))
        head.append(math.remainder(x[3] - true[3], 2 * math.pi) ** 2)
    assert pos, 'no estimates in the window'
    return math.sqrt(np.mean(pos)), math.sqrt(np.mean(head))


@pytest.mark.ros
@pytest.mark.parametrize('model', ['position', 'range_bearing'])
def test_fuzz_malformed_inputs(model, ros_client, ros_process):
    estimates = ros_client.collect(PoseWithCovarianceStamped, 'relative_pose')
    diag = Diagnostics(ros_client)
    # frame_id_policy reject: every malformed message is refused, none reaches the filter.
    # (With 'warn' the far wrong-frame sightings are used, as test_frame_id_policy shows; the
    # range-bearing estimate then takes ~10 s to come back within 0.08 m.)
    estimator = start_estimator(ros_process, 'frame_id_policy:=reject', model=model)
    fuzzer = Fuzzer(ros_client, model)
    ros_client.spin_until(
        lambda: all(p.get_subscription_count() > 0 for p in fuzzer.pubs.values()), 15.0,
        'the estimator subscribed')
    ros_client.wait_publisher(diag.arrays)

    fuzzer.clean(4.0)
    mark = ros_client.now_ns() - S
    clean_pos, clean_head = errors_since(fuzzer, estimates, mark)

    # Counts from here on: the first messages may have preceded the DDS match.
    base = values(diag.wait(lambda s: True, 5.0, 'a status after the clean start'))
    fuzzer.published.clear()
    examples = max(1, math.ceil(FUZZ_MESSAGES / BATCH))

    @settings(max_examples=examples, derandomize=True, deadline=None, database=None,
              phases=[Phase.generate],
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                     HealthCheck.large_base_example])
    @given(st.lists(message_specs(model), min_size=BATCH, max_size=BATCH))
    def publish_and_check(specs):
        fuzzer.publish_batch(specs)
        assert estimator.returncode is None, 'the estimator died'

        def caught_up(s):
            kv = values(s)
            return all(int(kv[f'{t} received']) - int(base[f'{t} received'])
                       == fuzzer.published[t] for t in TOPICS)
        try:
            status = diag.wait(caught_up, 10.0, 'diagnostics counting every message '
                               f'published {dict(fuzzer.published)} (from {base})')
            kv = values(status)
            counted = {r: int(kv[r]) - int(base[r]) for r in fuzzer.expected}
            assert counted == dict(fuzzer.expected)
        except AssertionError as err:
            fuzzer.failures.append(str(err))
            raise

    try:
        publish_and_check()
    except AssertionError as err:  # hypothesis re-runs the failing batch: show the first run
        raise AssertionError(f'first failure: {fuzzer.failures[:1]}') from err
    total = sum(fuzzer.kinds.values())
    assert total >= FUZZ_MESSAGES

    fuzzer.clean(CLEAN_AFTER_S)
    final_pos, final_head = errors_since(fuzzer, estimates, ros_client.now_ns() - S)
    assert estimator.returncode is None
    kv = values(diag.latest())
    print(f'\n{model}: {total} fuzz messages ({dict(sorted(fuzzer.kinds.items()))}); counted '
          f'{dict(sorted(fuzzer.expected.items()))}; also stale_sighting '
          f"{kv['stale_sighting']}, late_odometry {kv.get('late_odometry')}, "
          f"queue_overflow {kv['queue_overflow']}; {len(estimates)} estimates checked; clean "
          f'RMSE {clean_pos:.4f} m / {clean_head:.4f} rad; in the last 1 s of '
          f'{CLEAN_AFTER_S:g} s after the bad data {final_pos:.4f} m / {final_head:.4f} rad')
    check_estimates(estimates)
    assert estimator.stop() == 0
    assert 'Traceback' not in estimator.output()
    assert final_pos < max(2.0 * clean_pos, 0.05)
    assert final_head < max(2.0 * clean_head, 0.05)


# --- dropouts ---

#: Seconds each input stream is withheld, and the sensor_timeout of the dropout tests.
DROPOUT_S = 4.0
DROPOUT_TIMEOUT = 'sensor_timeout:=0.3'


@pytest.mark.ros
@pytest.mark.parametrize('lost', ['target/odom', SIGHTINGS])
def test_dropout_warns_keeps_publishing_and_recovers(lost, ros_client, ros_process):
    """One input stream stops for 4 s on the moving target, then comes back.

    During the gap: a WARN naming it, estimates at the timer rate, finite and SPD, with the
    covariance growing (heading without the target's twist, position without sightings).
    Within 2 s of its return the position error is back at the clean level and the status OK.
    """
    estimates = ros_client.collect(PoseWithCovarianceStamped, 'relative_pose')
    diag = Diagnostics(ros_client)
    start_estimator(ros_process, DROPOUT_TIMEOUT)
    fuzzer = Fuzzer(ros_client, 'position')
    ros_client.spin_until(
        lambda: all(p.get_subscription_count() > 0 for p in fuzzer.pubs.values()), 15.0,
        'the estimator subscribed')
    ros_client.wait_publisher(diag.arrays)
    fuzzer.clean(5.0)
    clean_pos, _ = errors_since(fuzzer, estimates, ros_client.now_ns() - 2 * S)
    cov_before = conversions.covariance_from_msg(estimates[-1])

    first, statuses = len(estimates), len(diag.arrays)
    gap_start = time.monotonic()
    fuzzer.clean(DROPOUT_S, skip=(lost,))
    gap_s = time.monotonic() - gap_start
    during = estimates[first:]
    check_estimates(during)
    # The 50 Hz timer goes on: no pause, and most of its ticks (this VM misses some when it
    # wakes the node late: 12 in one CI run's 4 s, which left 76% of them).
    gaps_s = np.diff([conversions.stamp_to_ns(m.header.stamp) for m in during]) / S
    assert len(during) > 0.5 * 50.0 * gap_s, len(during)
    assert gaps_s.max() < 0.5, f'no estimate for {gaps_s.max():.2f} s'
    cov_after = conversions.covariance_from_msg(during[-1])
    if lost == 'target/odom':
        assert cov_after[3, 3] > 10.0 * cov_before[3, 3]  # heading: unobservable without it
        warning = 'no target/odom'
    else:
        assert np.trace(cov_after[:3, :3]) > 3.0 * np.trace(cov_before[:3, :3])
        warning = 'no sighting'
    warned = [st_ for arr in diag.arrays[statuses:] for st_ in arr.status
              if st_.name == STATUS_NAME and level(st_) == 1 and warning in st_.message]
    assert warned, [st_.message for arr in diag.arrays[statuses:] for st_ in arr.status]

    back = ros_client.now_ns()
    fuzzer.clean(5.0)
    recovered_pos, _ = errors_since(fuzzer, estimates, back + 2 * S)
    print(f'dropout of {lost} for {gap_s:.1f} s: {len(during)} estimates, covariance '
          f'{np.diag(cov_before)} -> {np.diag(cov_after)}; position RMSE clean '
          f'{clean_pos:.4f} m, from 2 s after the return {recovered_pos:.4f} m')
    assert recovered_pos <= max(1.5 * clean_pos, clean_pos + 0.02), (clean_pos, recovered_pos)
    check_estimates(estimates[first:])
    status = diag.wait(lambda s: True, 3.0, 'a status after the return',
                       during=lambda: fuzzer.clean(0.1))
    assert level(status) == 0, status.message
