"""publish_on_sighting: an estimate follows each sighting at once, not at the next tick.

The timer runs at 0.5 Hz, so in the 1.5 s of sightings at 10 Hz it ticks at most once: the
estimates that come are the ones published on the sightings, each stamped at or after its
sighting and reflecting it (the covariance shrinks with every one).

Before the measured sightings, sightings are sent until a first estimate comes back: a
subscription that has not yet matched the client's publisher (matching is seen at each end
on its own, and the client sees only its own end) receives the first samples late, all at
once, when it does (about 0.3 s late, seen in CI and here).
"""
from __future__ import annotations

from geometry_msgs.msg import PoseWithCovarianceStamped
import numpy as np
import pytest
from relloc_ros.core.config import EstimatorConfig, MeasurementModel
from relloc_ros.dataio import conversions
from relloc_ros.estimator.timeline import RelativeEstimator, Robot

POSITION = np.array([1.5, -0.5, 0.0])
#: Measured sightings, sent every PERIOD_S.
COUNT, PERIOD_S = 15, 0.1
#: How long after its sighting the estimate of it may be stamped: a quarter of the 2 s timer
#: period, so that a tick can stand in for one of them at most, and above the worst stalls of
#: this VM (0.08 s).
WITHIN_NS = 500_000_000
#: The node's parameters, also given to the estimator the test replays the sightings in.
PARAMETERS = {'measurement_model': 'position', 'frequency': 0.5, 'publish_on_sighting': True}


def own_estimates(sent: list[int], stamps: list[int]) -> list[int | None]:
    """Match each sighting to a distinct estimate stamped within WITHIN_NS after it.

    Both lists are in increasing order; the earliest free estimate is taken (greedy, which
    matches as many as any assignment can for windows of equal length). Returns the index in
    ``stamps`` of each sighting's estimate, None for a sighting without one.
    """
    matched: list[int | None] = []
    k = 0
    for t in sent:
        while k < len(stamps) and stamps[k] < t:
            k += 1
        if k < len(stamps) and stamps[k] < t + WITHIN_NS:
            matched.append(k)
            k += 1
        else:
            matched.append(None)
    return matched


def filter_variances(stamps: list[int]) -> list[float]:
    """Return the x variance the estimator gives after each of these sightings of POSITION.

    The node's own filter, run here on the same stamps, each sighting with both odometries
    (standing still) at its stamp, as the test sends them.
    """
    cfg = EstimatorConfig.from_mapping(PARAMETERS)
    est = RelativeEstimator(cfg)
    variances: list[float] = []
    for t in stamps:
        est.add_sighting(t, POSITION, MeasurementModel.POSITION)
        for robot in Robot:
            est.add_odometry(robot, t, np.zeros(4))
        est.advance(t)
        estimate = est.estimate()
        assert estimate is not None
        variances.append(float(estimate.covariance[0, 0]))
    return variances


def test_the_variance_shrinks_less_the_more_sightings_came_before():
    stamps = [1_000_000_000 + j * 100_000_000 for j in range(40)]
    v = filter_variances(stamps)
    assert all(b < a for a, b in zip(v, v[1:]))
    assert v[15] / v[1] < v[25] / v[11] < v[35] / v[21] < 1.0


def test_own_estimates_are_distinct_and_within_the_window():
    ms = 1_000_000
    # the second sighting's estimate is late: the third's may not stand in for it
    assert own_estimates([0, 100 * ms, 200 * ms], [1 * ms, 201 * ms]) == [0, 1, None]
    assert own_estimates([0, 100 * ms], [1 * ms, 700 * ms]) == [0, None]
    assert own_estimates([10 * ms], [5 * ms, 12 * ms]) == [1]


@pytest.mark.ros
def test_each_sighting_is_published_when_it_arrives(ros_client, ros_process, estimator_inputs):
    ros_process('estimator_node', *(a for k, v in PARAMETERS.items()
                                    for a in ('-p', f'{k}:={str(v).lower()}')))
    feed = estimator_inputs()
    output = ros_client.collect(PoseWithCovarianceStamped, 'relative_pose')
    feed.wait_matched()
    ros_client.wait_publisher(output)
    sent: list[int] = []

    def send() -> None:
        stamp = ros_client.now_ns()
        feed.publish(stamp, POSITION)
        sent.append(stamp)

    # The link both ways: sightings until one comes back as an estimate.
    timer = ros_client.node.create_timer(PERIOD_S, send)
    ros_client.spin_until(lambda: output, 15.0, 'a first estimate')
    ros_client.node.destroy_timer(timer)
    ros_client.spin_for(0.3)
    output.clear()
    before = sent.copy()
    sent.clear()

    def send_measured() -> None:
        if len(sent) < COUNT:
            send()

    timer = ros_client.node.create_timer(PERIOD_S, send_measured)
    ros_client.spin_until(lambda: len(sent) == COUNT, 10.0, 'the sightings to be sent')
    ros_client.node.destroy_timer(timer)
    ros_client.spin_for(0.3)
    stamps = [conversions.pose_from_msg(m)[0] for m in output]
    variances = [conversions.covariance_from_msg(m)[0, 0] for m in output]
    matched = own_estimates(sent, stamps)
    late = [(j, round((sent[j] - sent[0]) * 1e-9, 3)) for j, k in enumerate(matched) if k is None]
    relative = [round((s - sent[0]) * 1e-9, 3) for s in stamps]
    assert not late, f'sightings without an estimate within {WITHIN_NS * 1e-9:g} s (index, ' \
                     f'sent at s): {late}; estimates stamped at {relative} s'
    # at most one tick besides the sightings' estimates
    assert len(output) <= COUNT + 1, relative
    # Each reflects its sighting: the variance shrinks with every one. Except once at most: a
    # tick between a sighting's send and its arrival is stamped after the sighting, so it
    # stands in for it, without it (seen in CI).
    own = [variances[k] for k in matched if k is not None]
    rises = [j for j in range(1, len(own)) if own[j] >= own[j - 1]]
    assert len(rises) <= 1, (rises, own)
    # And by as much as the filter shrinks it over these sightings after those sent before
    # (fewer before, if the node missed some: more shrinking), one of them stood in for at most.
    # A fixed ratio would not do: the first estimate took 8 sightings to come back once in CI,
    # and from there 15 sightings shrink the variance by 0.69, not 0.5.
    expected = filter_variances(before + sent)[len(before):]
    assert own[-1] / own[0] <= expected[-2] / expected[0] * (1 + 1e-6), (own, expected)
