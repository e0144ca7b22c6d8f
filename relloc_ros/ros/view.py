"""``relloc view``: the estimates, their uncertainty and errors, live in Foxglove.

Subscribes (reliable, a history of QUEUE_DEPTH: every publisher of relloc's is reliable)
    relative_pose               geometry_msgs/PoseWithCovarianceStamped (estimator_node)
    ground_truth/relative_pose  geometry_msgs/PoseStamped (sim_node, the bags), if any
both relative to ``namespace``, and serves a Foxglove WebSocket server (foxglove-sdk) with, in
the local robot's frame (the messages' frame_id) and with the message stamps as log times
    /relloc/estimate          foxglove.PoseInFrame: the estimate
    /relloc/estimate_ellipse  foxglove.SceneUpdate: its 2-sigma x-y ellipse and heading fan
    /relloc/truth             foxglove.PoseInFrame: the ground truth
    /relloc/tf                foxglove.FrameTransform: local frame -> relloc_target_estimate
                              and -> relloc_target_truth
    /relloc/errors            JSON: true minus estimate at the estimate's stamp (position_m,
                              heading_rad, x_m, y_m, z_m)
    /relloc/sigmas            JSON: one-sigma x, y, z, heading and the ellipse's semi-axes
What is streamed is computed by relloc_ros.eval.view (pure); this module converts the ROS
messages (relloc_ros.dataio.conversions) and builds the Foxglove messages. No clock is needed:
everything goes by the stamps, so a bag played by ``relloc play`` works as a live system does.
"""
from __future__ import annotations

from collections.abc import Callable
import os
import time
from typing import Any

import foxglove
from foxglove.channels import FrameTransformChannel, PoseInFrameChannel, SceneUpdateChannel
from foxglove.messages import (Color, FrameTransform, LinePrimitive, LinePrimitiveLineType,
                               Point3, Pose, PoseInFrame, Quaternion, SceneEntity,
                               SceneUpdate, Timestamp, Vector3)
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
import numpy as np
import rclpy
from rclpy.exceptions import InvalidNamespaceException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from relloc_ros.core.errors import ConfigError, RellocError
from relloc_ros.dataio import conversions
from relloc_ros.eval import view
from relloc_ros.ros.transport import apply_fastdds_profile

#: History depth of the two subscriptions.
QUEUE_DEPTH = 100
#: Length (m) of the rays of the heading fan.
WEDGE_RADIUS_M = 0.5
#: Width (m) of the drawn lines.
LINE_WIDTH_M = 0.02
#: Longest wait (s) of one spin_once.
SPIN_TIMEOUT_S = 0.1
ESTIMATE_COLOR = Color(r=0.15, g=0.55, b=1.0, a=1.0)
WEDGE_COLOR = Color(r=1.0, g=0.6, b=0.1, a=1.0)
_NS = 1_000_000_000

_NUMBER = {'type': 'number'}
_TIMESTAMP = {'type': 'object', 'properties': {'sec': {'type': 'integer'},
                                               'nsec': {'type': 'integer'}}}
ERRORS_SCHEMA = {'title': 'relloc.Errors', 'type': 'object', 'properties': {
    'timestamp': _TIMESTAMP,
    **{k: _NUMBER for k in ('position_m', 'heading_rad', 'x_m', 'y_m', 'z_m')}}}
SIGMAS_SCHEMA = {'title': 'relloc.Sigmas', 'type': 'object', 'properties': {
    'timestamp': _TIMESTAMP,
    **{k: _NUMBER for k in ('x_m', 'y_m', 'z_m', 'heading_rad', 'ellipse_major_m',
                            'ellipse_minor_m', 'ellipse_angle_rad', 'heading_bound_rad')}}}


class ViewError(RellocError):
    """The live view cannot start (the message says why)."""


def _timestamp(t_ns: int) -> Timestamp:
    sec, nsec = divmod(int(t_ns), _NS)
    return Timestamp(sec, nsec)


def _json_stamp(t_ns: int) -> dict[str, int]:
    sec, nsec = divmod(int(t_ns), _NS)
    return {'sec': sec, 'nsec': nsec}


def _position(x: np.ndarray) -> Vector3:
    return Vector3(x=float(x[0]), y=float(x[1]), z=float(x[2]))


def _orientation(x: np.ndarray) -> Quaternion:
    qx, qy, qz, qw = conversions.yaw_to_quaternion(float(x[3]))
    return Quaternion(x=qx, y=qy, z=qz, w=qw)


def _pose(x: np.ndarray) -> Pose:
    return Pose(position=_position(x), orientation=_orientation(x))


def _line(points: np.ndarray, z: float, color: Color) -> LinePrimitive:
    return LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=LINE_WIDTH_M,
                         points=[Point3(x=float(px), y=float(py), z=z) for px, py in points],
                         color=color, pose=_pose(np.zeros(4)))


class Streams:
    """The view's Foxglove channels: what each estimate and truth sample becomes.

    Args:
        frame: frame of messages that carry an empty frame_id.
    """

    def __init__(self, frame: str) -> None:
        """Create the channels (on the SDK's default context, which the server serves)."""
        self._frame = frame
        self.estimate_channel = PoseInFrameChannel(view.ESTIMATE_CHANNEL)
        self.ellipse_channel = SceneUpdateChannel(view.ELLIPSE_CHANNEL)
        self.truth_channel = PoseInFrameChannel(view.TRUTH_CHANNEL)
        self.tf_channel = FrameTransformChannel(view.TF_CHANNEL)
        self.errors_channel = foxglove.Channel(view.ERRORS_CHANNEL, schema=ERRORS_SCHEMA)
        self.sigmas_channel = foxglove.Channel(view.SIGMAS_CHANNEL, schema=SIGMAS_SCHEMA)
        self.counters = {name: view.RateCounter() for name in view.CHANNELS}
        self.matcher = view.TruthMatcher()
        self.skipped = 0

    def _log(self, channel: Any, message: Any, t_ns: int) -> None:
        channel.log(message, log_time=int(t_ns))
        self.counters[channel.topic()].tick(time.monotonic())

    def estimate(self, t_ns: int, x: np.ndarray, cov: np.ndarray, frame_id: str) -> None:
        """Stream an estimate: pose, transform, ellipse and fan, sigmas, and any new errors."""
        frame = frame_id or self._frame
        try:
            ellipse = view.ellipse_points(x[:2], cov)
            sig = view.sigmas(cov)
            wedge = view.heading_wedge(x, sig['heading_rad'], WEDGE_RADIUS_M)
            errors = self.matcher.add_estimate(t_ns, x)
        except ConfigError:  # a non-finite estimate: nothing to draw
            self.skipped += 1
            return
        stamp = self._log_pose(self.estimate_channel, view.ESTIMATE_FRAME, t_ns, frame, x)
        z = float(x[2])
        entity = SceneEntity(timestamp=stamp, frame_id=frame, id='estimate',
                             lines=[_line(ellipse, z, ESTIMATE_COLOR),
                                    _line(wedge, z, WEDGE_COLOR)])
        self._log(self.ellipse_channel, SceneUpdate(entities=[entity]), t_ns)
        self._log(self.sigmas_channel, {'timestamp': _json_stamp(t_ns), **sig}, t_ns)
        self._errors(errors)

    def truth(self, t_ns: int, x: np.ndarray, frame_id: str) -> None:
        """Stream a truth sample: pose, transform, and the errors it lets be scored."""
        frame = frame_id or self._frame
        try:
            errors = self.matcher.add_truth(t_ns, x)
        except ConfigError:
            self.skipped += 1
            return
        self._log_pose(self.truth_channel, view.TRUTH_FRAME, t_ns, frame, x)
        self._errors(errors)

    def _log_pose(self, channel: Any, child_frame: str, t_ns: int, frame: str,
                  x: np.ndarray) -> Timestamp:
        """Stream a pose on its channel and as the transform to child_frame; give its stamp."""
        stamp = _timestamp(t_ns)
        self._log(channel, PoseInFrame(timestamp=stamp, frame_id=frame, pose=_pose(x)), t_ns)
        self._log(self.tf_channel, self._transform(stamp, frame, child_frame, x), t_ns)
        return stamp

    def _errors(self, errors: list[view.StateError]) -> None:
        for e in errors:
            self._log(self.errors_channel,
                      {'timestamp': _json_stamp(e.stamp_ns), **e.as_dict()}, e.stamp_ns)

    @staticmethod
    def _transform(stamp: Timestamp, parent: str, child: str, x: np.ndarray) -> FrameTransform:
        return FrameTransform(timestamp=stamp, parent_frame_id=parent, child_frame_id=child,
                              translation=_position(x), rotation=_orientation(x))

    def summary(self) -> dict[str, Any]:
        """Return the messages and mean rate (Hz) of each channel, and the matcher's counts."""
        return {'channels': {name: {'messages': c.count, 'rate_hz': round(c.rate, 2)}
                             for name, c in self.counters.items()},
                'unmatched_estimates': self.matcher.unmatched,
                'time_restarts': self.matcher.restarts, 'skipped': self.skipped}


class ViewNode(Node):
    """Subscribes to the estimate and the truth; hands them, converted, to :class:`Streams`."""

    def __init__(self, streams: Streams, namespace: str = '') -> None:
        """Create the two subscriptions (relative names, under ``namespace``)."""
        super().__init__('relloc_view', namespace=namespace)
        self._streams = streams
        self.estimates = 0
        self.truths = 0
        qos = QoSProfile(depth=QUEUE_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
        self.estimate_sub = self.create_subscription(
            PoseWithCovarianceStamped, 'relative_pose', self._on_estimate, qos)
        self.truth_sub = self.create_subscription(
            PoseStamped, 'ground_truth/relative_pose', self._on_truth, qos)

    def _on_estimate(self, msg: PoseWithCovarianceStamped) -> None:
        stamp, x = conversions.pose_from_msg(msg)
        self._streams.estimate(stamp, x, conversions.covariance_from_msg(msg),
                               msg.header.frame_id)
        self.estimates += 1

    def _on_truth(self, msg: PoseStamped) -> None:
        stamp, x = conversions.pose_from_msg(msg)
        self._streams.truth(stamp, x, msg.header.frame_id)
        self.truths += 1


def run_view(host: str, port: int, namespace: str, frame: str, duration: float | None,
             on_ready: Callable[[str, str, str], None] | None = None) -> dict[str, Any]:
    """Serve the view until Ctrl-C or SIGTERM (or ``duration`` s); return a summary.

    Args:
        host, port: where the WebSocket server listens.
        namespace: of the subscribed topics ('' for the root).
        frame: frame of messages without a frame_id.
        duration: stop after this many seconds (None: until interrupted).
        on_ready: called with (url, estimate topic, truth topic) once serving.

    Raises:
        ViewError: the server cannot listen there (port in use, bad host) or the namespace is
            invalid.
    """
    try:
        server = foxglove.start_server(name='relloc view', host=host, port=port)
    except RuntimeError as err:
        raise ViewError(f'cannot serve on {host}:{port}: {err}') from err
    url = f'ws://{host}:{server.port}'
    streams = Streams(frame)
    apply_fastdds_profile()
    rclpy.init(args=[])
    node = None
    executor = SingleThreadedExecutor()
    start = time.monotonic()
    try:
        try:
            node = ViewNode(streams, namespace)
        except InvalidNamespaceException as err:
            raise ViewError(f'invalid namespace {namespace!r}: {err}') from err
        executor.add_node(node)
        if on_ready is not None:
            on_ready(url, node.estimate_sub.topic_name, node.truth_sub.topic_name)
        while rclpy.ok() and (duration is None or time.monotonic() - start < duration):
            executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        server.stop()
    return {'url': url, 'domain_id': int(os.environ.get('ROS_DOMAIN_ID', '0') or 0),
            'seconds': round(time.monotonic() - start, 3),
            'estimates': node.estimates if node else 0, 'truth': node.truths if node else 0,
            **streams.summary()}


def format_summary(summary: dict[str, Any]) -> str:
    """Return the summary of a run as lines of text: one per channel."""
    lines = [f'relloc view: {summary["estimates"]} estimates, {summary["truth"]} truth samples '
             f'in {summary["seconds"]:.1f} s']
    for name, c in summary['channels'].items():
        lines.append(f'  {name:26s} {c["messages"]:7d} messages  {c["rate_hz"]:7.2f} Hz')
    return '\n'.join(lines)
