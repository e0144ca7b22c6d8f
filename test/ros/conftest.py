"""Fixtures of the ROS tests: node processes and an in-process client, over real DDS.

Every test gets its own ROS_DOMAIN_ID (:func:`ros_domain`), shared by the processes it starts
(:class:`RosProcess`) and its rclpy client (:class:`RosClient`, in its own Context), so tests
never hear each other. Discovery stays on localhost (ROS_AUTOMATIC_DISCOVERY_RANGE). Processes
are stopped with SIGINT, then SIGTERM: SIGKILL would leave Fast DDS files in /dev/shm.
"""
from __future__ import annotations

from collections.abc import Callable, Iterator
import itertools
import os
from pathlib import Path
import time
from typing import Any, IO

from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Odometry
import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from relloc_ros.bench import nodeload
from relloc_ros.dataio import conversions
from ros_processes import (  # noqa: F401 (re-exported)
    RellocProcess, ros_env, RosProcess, STOP_TIMEOUT_S)

#: Largest ROS_DOMAIN_ID that keeps the DDS ports valid on Linux.
MAX_DOMAIN_ID = 232
#: Domain ids for this pytest process: distinct per test, offset by the pid so that two suites
#: running at once are unlikely to collide.
_DOMAINS = itertools.count(100 + (os.getpid() % 50) * 2)
#: Ids never handed out here: the range kept for ad-hoc experiments, where the tests that start
#: nodes without these fixtures also have fixed ids (test_config_files.py 181, 182 and 184,
#: test_colcon_build.py 183), which a test sharing them would hear.
UNRESERVED_DOMAIN_IDS = range(171, 191)
#: QoS of the client's subscriptions: reliable, deep enough to keep a whole run.
RELIABLE_DEEP = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)


def next_domain_id() -> int:
    """Return a ROS_DOMAIN_ID not used before by this pytest process."""
    return next(_DOMAINS) % (MAX_DOMAIN_ID + 1)


def reserve_domain_id() -> tuple[int, IO[bytes]]:
    """Return a fresh domain id and the open lock file that reserves it until it is closed.

    The lock (an flock on a file per id in the temporary directory, shared with the node
    benchmark: relloc_ros.bench.nodeload) keeps two test suites running at once, e.g. by two
    developers' sessions, out of each other's domains.
    """
    candidates = [d for d in (next_domain_id() for _ in range(MAX_DOMAIN_ID + 1))
                  if d not in UNRESERVED_DOMAIN_IDS]
    try:
        return nodeload.reserve_domain_id(candidates)
    except nodeload.LoadRunError as err:
        raise RuntimeError('every ROS domain id is in use by other test runs') from err


class Received(list):  # type: ignore[type-arg]
    """Messages received on one subscription, in arrival order (``subscription``: its handle)."""

    subscription: Any = None


class RosClient:
    """The test's own rclpy node, in a fresh Context on the test's domain.

    Attributes:
        node: the rclpy node ('test_client').
        executor: a single-threaded executor spinning only this node.
    """

    def __init__(self, domain_id: int, name: str = 'test_client') -> None:
        """Initialize a Context on the domain and create the node."""
        self.domain_id = domain_id
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_for(self, seconds: float) -> None:
        """Process callbacks for a while."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.05, max(0.0, end - time.monotonic())))

    def spin_until(self, predicate: Callable[[], Any], timeout: float,
                   what: str = 'condition') -> Any:
        """Process callbacks until predicate() is truthy; return its value.

        Raises:
            AssertionError: when timeout seconds pass first.
        """
        end = time.monotonic() + timeout
        while True:
            value = predicate()
            if value:
                return value
            if time.monotonic() > end:
                raise AssertionError(f'timed out after {timeout:g} s waiting for {what}')
            self.executor.spin_once(timeout_sec=0.05)

    def subscribe(self, msg_type: Any, topic: str, callback: Callable[[Any], None],
                  qos: QoSProfile | None = None) -> Any:
        """Subscribe a callback to a topic (reliable, deep queue by default); return the handle."""
        return self.node.create_subscription(msg_type, topic, callback, qos or RELIABLE_DEEP)

    def collect(self, msg_type: Any, topic: str, qos: QoSProfile | None = None) -> Received:
        """Subscribe to a topic (reliable, deep queue by default); return the growing list."""
        received = Received()
        received.subscription = self.subscribe(msg_type, topic, received.append, qos)
        return received

    def wait_publisher(self, received: Received, timeout: float = 15.0) -> None:
        """Spin until the subscription behind ``received`` has a matched publisher."""
        sub = received.subscription
        self.spin_until(lambda: sub.get_publisher_count() > 0, timeout,
                        f'a publisher of {sub.topic_name}')

    def now_ns(self) -> int:
        """Return the client's clock (system time) in ns."""
        return self.node.get_clock().now().nanoseconds

    def call(self, client: Any, request: Any, timeout: float = 10.0) -> Any:
        """Call a service once it is available and return the response."""
        self.spin_until(client.service_is_ready, timeout, f'service {client.srv_name}')
        future = client.call_async(request)
        self.spin_until(future.done, timeout, f'response of {client.srv_name}')
        return future.result()

    def close(self) -> None:
        """Destroy the node and shut the Context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        if self.context.ok():
            rclpy.shutdown(context=self.context)


class EstimatorInputs:
    """Publishers of an estimator's inputs on the client: both odometries, position sightings.

    Args:
        client: the test's client.
        namespace: prefix of the topics ('' for the root, '/robot1', ...).
        odom_reliability: reliability of the two odometry publishers.
        sighting_reliability: reliability of the relative_position publisher.
    """

    def __init__(self, client: RosClient, namespace: str = '',
                 odom_reliability: ReliabilityPolicy = ReliabilityPolicy.RELIABLE,
                 sighting_reliability: ReliabilityPolicy = ReliabilityPolicy.RELIABLE) -> None:
        """Create the three publishers."""
        node = client.node
        self.client = client
        odom_qos = QoSProfile(depth=10, reliability=odom_reliability)
        self.local = node.create_publisher(Odometry, f'{namespace}/local/odom', odom_qos)
        self.target = node.create_publisher(Odometry, f'{namespace}/target/odom', odom_qos)
        self.sighting = node.create_publisher(
            PointStamped, f'{namespace}/relative_position',
            QoSProfile(depth=10, reliability=sighting_reliability))

    def wait_matched(self, timeout: float = 15.0) -> None:
        """Spin until every publisher has a matched subscription (the estimator's)."""
        pubs = (self.local, self.target, self.sighting)
        self.client.spin_until(lambda: all(p.get_subscription_count() > 0 for p in pubs),
                               timeout, f'subscribers of {[p.topic_name for p in pubs]}')

    def publish(self, stamp_ns: int, position: Any | None,
                target_twist: Any = (0.0, 0.0, 0.0, 0.0),
                local_twist: Any = (0.0, 0.0, 0.0, 0.0)) -> None:
        """Publish a sighting (unless position is None), then both odometries, all at stamp_ns.

        Twists are [vx, vy, vz, wz] in each robot's body frame, without covariance.
        """
        if position is not None:
            self.sighting.publish(conversions.relative_position_msg(
                stamp_ns, np.asarray(position, dtype=np.float64), 'base_link'))
        zero = np.zeros(4)
        self.local.publish(conversions.odometry(
            stamp_ns, np.asarray(local_twist, dtype=np.float64), zero, 'odom', 'base_link'))
        self.target.publish(conversions.odometry(
            stamp_ns, np.asarray(target_twist, dtype=np.float64), zero, 'odom',
            'target_base_link'))


@pytest.fixture
def ros_domain() -> Iterator[int]:
    """Give the ROS_DOMAIN_ID of this test, reserved for it alone."""
    domain_id, lock = reserve_domain_id()
    with lock:
        yield domain_id


@pytest.fixture(scope='module')
def ros_module_domain() -> Iterator[int]:
    """Give a ROS_DOMAIN_ID reserved for a whole test module (for nodes its tests share)."""
    domain_id, lock = reserve_domain_id()
    with lock:
        yield domain_id


@pytest.fixture(scope='module')
def ros_module_client(ros_module_domain: int) -> Iterator[RosClient]:
    """Give an rclpy client node on the module's domain, closed after the module."""
    client = RosClient(ros_module_domain)
    yield client
    client.close()


@pytest.fixture
def ros_client(ros_domain: int) -> Iterator[RosClient]:
    """Give an rclpy client node on the test's domain, closed after the test."""
    client = RosClient(ros_domain)
    yield client
    client.close()


@pytest.fixture
def ros_process(request: pytest.FixtureRequest, ros_domain: int,
                tmp_path: Path) -> Iterator[Callable[..., RosProcess]]:
    """Give a factory ``start(executable, *ros_args, name=None)`` of node processes.

    Every process started is stopped after the test (SIGINT first); when the test fails, the
    output of each is attached to the report.
    """
    started: list[RosProcess] = []
    request.node.ros_processes = started

    def start(executable: str, *ros_args: str, name: str | None = None) -> RosProcess:
        label = name or f'{executable}-{len(started)}'
        proc = RosProcess(executable, ros_domain, tmp_path, list(ros_args), label)
        started.append(proc)
        return proc

    yield start
    for proc in started:
        proc.stop()


@pytest.fixture
def relloc_process(request: pytest.FixtureRequest, ros_domain: int, tmp_path: Path,
                   ros_process: Callable[..., object]) -> Iterator[Callable[..., RellocProcess]]:
    """Give a factory ``start(*args, name=...)`` of ``relloc`` processes on the test's domain.

    Each is stopped after the test; their output joins the node processes' in the report of a
    failed test (the ``ros_processes`` list of :func:`ros_process`).
    """
    started: list[RellocProcess] = []
    shown = request.node.ros_processes

    def start(*args: str | Path, name: str) -> RellocProcess:
        proc = RellocProcess([str(a) for a in args], ros_domain, tmp_path, name)
        started.append(proc)
        shown.append(proc)
        return proc

    yield start
    for proc in started:
        proc.stop()
        shown.remove(proc)  # stopped here, without the fixture's last resort


@pytest.fixture
def estimator_inputs(ros_client: RosClient) -> Callable[..., EstimatorInputs]:
    """Give a factory of :class:`EstimatorInputs` on the test's client."""
    return lambda **kwargs: EstimatorInputs(ros_client, **kwargs)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Iterator[None]:
    """Attach the output of the test's node processes to a failed test's report."""
    outcome = yield
    report = outcome.get_result()
    if report.failed:
        for proc in getattr(item, 'ros_processes', []):
            report.sections.append((f'ROS process {proc.name}', proc.report()))
