"""estimator_lifecycle_node over DDS, driven through its lifecycle_msgs services.

The client feeds noiseless position sightings of a target driving straight ahead at 0.5 m/s
(its odometry says so; the local robot stands still), so the heading becomes observable and its
variance falls from the start's init_heading_variance (pi^2/3): a published yaw variance near
that value marks an estimate (re)started from a sighting, a small one an estimate that went on.
Each test drives one node process through several transitions; every wait is bounded.
"""
from __future__ import annotations

import math
from pathlib import Path

from geometry_msgs.msg import PoseWithCovarianceStamped
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState
import numpy as np
import pytest
from relloc_ros.dataio import conversions
import yaml

FED = yaml.safe_load((Path(__file__).parent / 'tolerances.yaml').read_text())['fed']
START = np.array([1.0, 0.5, 0.2])
SPEED = 0.5
#: Yaw variance (rad^2) of an estimate started from a sighting: init_heading_variance.
START_YAW_VARIANCE = math.pi ** 2 / 3
#: Seconds over which a silent node is watched (50 ticks at its 50 Hz).
QUIET_S = 1.0
#: Seconds a process gets to exit after SIGINT.
EXIT_TIMEOUT_S = 10.0


class Lifecycle:
    """Clients of a lifecycle node's services (``node`` its full name)."""

    def __init__(self, client, node):
        """Create the three service clients."""
        self.client = client
        self.change_state = client.node.create_client(ChangeState, f'{node}/change_state')
        self.get_state = client.node.create_client(GetState, f'{node}/get_state')
        self.get_transitions = client.node.create_client(
            GetAvailableTransitions, f'{node}/get_available_transitions')

    def change(self, transition_id):
        """Request a transition; return whether it succeeded."""
        request = ChangeState.Request(transition=Transition(id=transition_id))
        return self.client.call(self.change_state, request, timeout=30.0).success

    def state(self):
        """Return the current state's id."""
        return self.client.call(self.get_state, GetState.Request()).current_state.id

    def transitions(self):
        """Return the labels of the transitions available now."""
        response = self.client.call(self.get_transitions, GetAvailableTransitions.Request())
        return {t.transition.label for t in response.available_transitions}


def yaw_variance(msg):
    """Return the yaw variance of a published estimate (row-major 6x6, yaw last)."""
    return msg.pose.covariance[35]


class Feed:
    """The moving target, published at FED['rate'] from the client's timer."""

    def __init__(self, client, inputs):
        """Start publishing once the node's subscriptions exist."""
        self.client = client
        self.inputs = inputs
        self.t0 = client.now_ns()
        self.timer = None

    def where(self, stamp_ns):
        """Return the target's position at a stamp."""
        return START + np.array([SPEED * (stamp_ns - self.t0) * 1e-9, 0.0, 0.0])

    def start(self):
        """Wait for the node's subscriptions, then publish at the fed rate."""
        self.inputs.wait_matched()
        self.timer = self.client.node.create_timer(1.0 / FED['rate'], self._tick)

    def _tick(self):
        stamp = self.client.now_ns()
        self.inputs.publish(stamp, self.where(stamp), target_twist=(SPEED, 0.0, 0.0, 0.0))


def after(messages, stamp_ns):
    """Return the estimates stamped after stamp_ns."""
    return [m for m in messages if conversions.pose_from_msg(m)[0] > stamp_ns]


@pytest.mark.ros
def test_transitions_decide_what_is_published(ros_client, ros_process, estimator_inputs):
    proc = ros_process('estimator_lifecycle_node', '-p', 'measurement_model:=position')
    node = Lifecycle(ros_client, '/estimator_node')
    output = ros_client.collect(PoseWithCovarianceStamped, 'relative_pose')
    feed = Feed(ros_client, estimator_inputs())

    # unconfigured: no parameters read, no topics
    assert node.state() == State.PRIMARY_STATE_UNCONFIGURED, proc.report()
    assert node.transitions() == {'configure', 'shutdown'}
    assert output.subscription.get_publisher_count() == 0

    # configure: subscriptions and (disabled) publishers exist; inputs flow, nothing published
    assert node.change(Transition.TRANSITION_CONFIGURE), proc.report()
    assert node.state() == State.PRIMARY_STATE_INACTIVE
    feed.start()
    ros_client.wait_publisher(output)
    ros_client.spin_for(QUIET_S)
    assert output == [], 'published while inactive'

    # activate: the first tick processes what was buffered while inactive (started from its
    # first sighting); estimates follow the target, its heading becomes known
    assert node.change(Transition.TRANSITION_ACTIVATE)
    assert node.state() == State.PRIMARY_STATE_ACTIVE
    ros_client.spin_until(lambda: output and yaw_variance(output[-1]) < 0.1 * START_YAW_VARIANCE,
                          FED['timeout'], 'the heading to be observed')
    initialized = 'initialized from the first sighting'
    assert proc.output().count(initialized) == 1

    # deactivate: nothing stamped after the transition, while the inputs keep coming
    assert node.change(Transition.TRANSITION_DEACTIVATE)
    deactivated = ros_client.now_ns()
    assert node.state() == State.PRIMARY_STATE_INACTIVE
    ros_client.spin_for(QUIET_S)
    assert after(output, deactivated) == [], 'published after deactivate'

    # activate again: the kept estimate goes on (heading still known, at the target)
    assert node.change(Transition.TRANSITION_ACTIVATE)
    reactivated = ros_client.now_ns()
    resumed = ros_client.spin_until(lambda: after(output, reactivated), FED['timeout'],
                                    'an estimate after reactivation')
    assert yaw_variance(resumed[0]) < 0.1 * START_YAW_VARIANCE, 'reinitialized on activate'
    assert proc.output().count(initialized) == 1
    stamp, x = conversions.pose_from_msg(resumed[0])
    assert np.linalg.norm(x[:3] - feed.where(stamp)) < 10 * FED['position_tolerance']

    # deactivate, cleanup: the estimate is forgotten, the publishers go
    assert node.change(Transition.TRANSITION_DEACTIVATE)
    assert node.change(Transition.TRANSITION_CLEANUP)
    assert node.state() == State.PRIMARY_STATE_UNCONFIGURED
    ros_client.spin_until(lambda: output.subscription.get_publisher_count() == 0, 10.0,
                          'relative_pose publisher to go')

    # configure, activate: it starts again from the next sighting
    assert node.change(Transition.TRANSITION_CONFIGURE)
    assert node.change(Transition.TRANSITION_ACTIVATE)
    restarted = ros_client.now_ns()
    again = ros_client.spin_until(lambda: after(output, restarted), FED['timeout'],
                                  'an estimate after cleanup and configure')
    # (only the few inputs between configure and activate were buffered)
    assert yaw_variance(again[0]) > 0.5 * START_YAW_VARIANCE, 'not restarted from a sighting'
    assert proc.output().count(initialized) == 2

    # shutdown from active: finalized, nothing published any more, the process still answers
    assert node.change(Transition.TRANSITION_ACTIVE_SHUTDOWN)
    finalized = ros_client.now_ns()
    assert node.state() == State.PRIMARY_STATE_FINALIZED
    ros_client.spin_for(QUIET_S)
    assert after(output, finalized) == []
    ros_client.node.destroy_timer(feed.timer)
    assert proc.stop() == 0, proc.report()
    assert 'Traceback' not in proc.output()


@pytest.mark.ros
def test_bad_parameters_fail_configure_then_shutdown_from_unconfigured(ros_client, ros_process):
    cases = {  # namespace -> (override, fragments of the logged message)
        '/range': ('frequency:=-5.0', ["parameter 'frequency'", '0.1', '1000']),
        '/choice': ('filter:=ukf', ['parameter filter', "'ukf' is not one of"]),
    }
    procs = {ns: ros_process('estimator_lifecycle_node', '-r', f'__ns:={ns}', '-p', override,
                             name=f'lifecycle{ns.replace("/", "_")}')
             for ns, (override, _) in cases.items()}
    for ns, (_, fragments) in cases.items():
        node = Lifecycle(ros_client, f'{ns}/estimator_node')
        assert not node.change(Transition.TRANSITION_CONFIGURE), procs[ns].report()
        assert node.state() == State.PRIMARY_STATE_UNCONFIGURED
        assert node.transitions() == {'configure', 'shutdown'}
        (line,) = [x for x in procs[ns].output().splitlines() if 'configure failed' in x]
        for fragment in fragments:
            assert fragment in line, line
        # the parameters are read-only: configure again fails the same way
        assert not node.change(Transition.TRANSITION_CONFIGURE)
        assert procs[ns].returncode is None  # the process runs on
        assert node.change(Transition.TRANSITION_UNCONFIGURED_SHUTDOWN)
        assert node.state() == State.PRIMARY_STATE_FINALIZED
    for ns, proc in procs.items():
        assert proc.stop() == 0, proc.report()
        assert 'Traceback' not in proc.output()


@pytest.mark.ros
def test_shutdown_from_inactive(ros_client, ros_process):
    proc = ros_process('estimator_lifecycle_node')
    node = Lifecycle(ros_client, '/estimator_node')
    output = ros_client.collect(PoseWithCovarianceStamped, 'relative_pose')
    assert node.change(Transition.TRANSITION_CONFIGURE), proc.report()
    ros_client.wait_publisher(output)
    assert node.change(Transition.TRANSITION_INACTIVE_SHUTDOWN)
    assert node.state() == State.PRIMARY_STATE_FINALIZED
    ros_client.spin_until(lambda: output.subscription.get_publisher_count() == 0, 10.0,
                          'relative_pose publisher to go')
    assert output == []
    assert proc.stop() == 0, proc.report()
    assert 'shut down from inactive' in proc.output()
