"""estimator_lifecycle_node: estimator_node as a managed (lifecycle) node.

The same estimator (:class:`relloc_ros.ros.estimator_node.LiveEstimator`), with the same
parameters, topics, services and QoS overrides, and the same node name (``estimator_node``, so
config/estimator.yaml applies), driven through the lifecycle_msgs services ``~/change_state``,
``~/get_state``, ``~/get_available_transitions`` (rclpy.lifecycle):

    configure   declare and validate the parameters (a bad one: the transition fails with
                the estimator_node message logged, the node stays unconfigured, the process
                runs on), create the subscriptions, ``~/reset`` and the lifecycle publishers
    activate    start the tick and /diagnostics timers; relative_pose and /diagnostics publish
    deactivate  stop the timers and publishing; the estimate is kept. Inputs go on arriving and
                are screened and buffered (up to queue_limit, the oldest then dropped and
                counted); on activate again the first tick processes them in stamp order, so
                the estimate continues, without a re-initialization
    cleanup     forget the estimate: destroy subscriptions, service, publishers and timers
    shutdown    from unconfigured, inactive or active: destroy everything; the node is
                finalized and the process stays up (as a managed node does) until interrupted

The parameters are read-only, as on estimator_node: once declared by a configure they keep
their values, so a configure that failed on a bad value fails again with the same message;
start the process again with the value fixed.
"""
from __future__ import annotations

import sys
from typing import Any

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from relloc_ros.ros.estimator_node import LiveEstimator, make_live
from relloc_ros.ros.params import ParameterError
from relloc_ros.ros.run import run_node
from relloc_ros.ros.team_estimator import TeamLive


class EstimatorLifecycleNode(LifecycleNode):
    """The estimator, built on configure, running while active, forgotten on cleanup."""

    def __init__(self, **kwargs: Any) -> None:
        """Create the node, unconfigured: no parameters, topics or timers yet."""
        super().__init__('estimator_node', **kwargs)
        self.live: LiveEstimator | TeamLive | None = None
        self.get_logger().info('unconfigured: configure, then activate (~/change_state)')

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Validate the parameters and create the subscriptions, ~/reset and publishers."""
        try:
            self.live = make_live(self, self.create_lifecycle_publisher,
                                  self.destroy_lifecycle_publisher)
        except ParameterError as err:
            self.get_logger().error(f'configure failed: {err}')
            return TransitionCallbackReturn.FAILURE
        self.get_logger().info(f'configured: {self.live.describe()}')
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Enable the publishers and start the timers."""
        result = super().on_activate(state)  # (enables the lifecycle publishers)
        if self.live is not None and result == TransitionCallbackReturn.SUCCESS:
            self.live.start()
            self.get_logger().info('activated')
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop the timers and disable the publishers; keep the estimate."""
        if self.live is not None:
            self.live.stop()
        self.get_logger().info('deactivated: estimate kept, inputs buffered')
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Forget the estimate: destroy everything configure created."""
        self._forget()
        self.get_logger().info('cleaned up: estimate forgotten')
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Destroy everything, from whichever state the node was in."""
        self._forget()
        self.get_logger().info(f'shut down from {state.label}')
        return super().on_shutdown(state)

    def _forget(self) -> None:
        if self.live is not None:
            self.live.destroy()
            self.live = None


def main(args: list[str] | None = None) -> int:
    """Run the lifecycle estimator node until interrupted (it starts unconfigured)."""
    return run_node('estimator_lifecycle_node', EstimatorLifecycleNode, args)


if __name__ == '__main__':
    sys.exit(main())
