"""``relloc record``: QoS matched to the publishers, late publishers, and no loss under load.

- The QoS adaptation (bagtools.adapt_qos, as rosbag2's): reliable and transient local only when
  every publisher offers them; what matches what.
- A topic with no publisher yet is subscribed when one appears, with its QoS (reliable,
  transient local: what it published before is recorded too); a later best-effort publisher
  makes the recorder take over with a best-effort subscription, and every message of both
  publishers is in the bag once, also those published during the take-over.
- Under load (record.yaml): estimator_node runs with its load process
  (relloc_ros.bench.load) sending 2 x 1 kHz odometry and 200 Hz sightings (10x the default
  rates); ``relloc record`` records the estimate and the three inputs, and every estimate the
  node published is in the bag.

The load run is ordered by events, not by time:

1. the estimator starts, then the recorder; the test waits for the recorder's line saying it
   has matched the estimator's /relative_pose publisher (reliable, as the publisher offers);
2. the load starts; it waits until each of its input publishers has matched two subscriptions
   (``subscribers``: the estimator's and the recorder's), and until its own reliable observer
   has matched the estimator's publisher, before it publishes anything;
3. the load publishes, its observer keeps every estimate it receives (reliable, depth 10000),
   and it exits; the recorder is stopped with SIGINT and writes what waits in its queues.

The estimates the observer received are all the node published up to the last of them (the
observer was matched before the first); the bag's estimates up to that stamp must be exactly
those, by stamp (no loss, no duplicate). The inputs are best effort (as sensors publish):
their counts, published against recorded, are reported, not asserted.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from relloc_ros.bench import nodeload
from relloc_ros.core.errors import BagError
from relloc_ros.dataio import conversions
from relloc_ros.dataio.bags import BagReader
from relloc_ros.ros.bagtools import adapt_qos, Offer, RECORD_DEPTH, RecordQos
import yaml

EXPECTED = yaml.safe_load((Path(__file__).parent / 'record.yaml').read_text())
#: The load's topics (relative names, at the root) and the estimate, as recorded.
INPUTS = ('/local/odom', '/target/odom', '/range_bearing')
ESTIMATE = '/relative_pose'
#: Wall seconds to wait for the recorder to match the estimator's publisher.
MATCH_TIMEOUT_S = 30.0
#: Wall seconds the load may take beyond its warm-up and measured part (start, match, drain).
LOAD_SLACK_S = 60.0


def stamp_ns(msg: Any) -> int:
    """Return a message's header stamp in ns."""
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def matched_line(topic: str) -> str:
    """Return the recorder's line when it has matched the one publisher of a topic."""
    return f'record: {topic}: 1 of 1 publisher(s) matched'


RELIABLE, BEST_EFFORT = Offer(True, False), Offer(False, False)
LATCHED, LATCHED_BEST_EFFORT = Offer(True, True), Offer(False, True)


def test_qos_asks_what_every_publisher_offers():
    assert adapt_qos([RELIABLE]) == RecordQos(True, False, RECORD_DEPTH)
    assert adapt_qos([LATCHED, LATCHED]) == RecordQos(True, True, RECORD_DEPTH)
    assert adapt_qos([RELIABLE, BEST_EFFORT]) == RecordQos(False, False, RECORD_DEPTH)
    assert adapt_qos([LATCHED, RELIABLE]) == RecordQos(True, False, RECORD_DEPTH)
    assert adapt_qos([LATCHED, LATCHED_BEST_EFFORT]) == RecordQos(False, True, RECORD_DEPTH)
    assert adapt_qos([BEST_EFFORT], depth=7).depth == 7
    with pytest.raises(BagError, match='no publisher'):
        adapt_qos([])


def test_adapted_qos_matches_every_offer_and_only_a_weaker_one_matches_more():
    offers = [RELIABLE, BEST_EFFORT, LATCHED, LATCHED_BEST_EFFORT]
    for k in range(1, 1 << len(offers)):
        some = [o for i, o in enumerate(offers) if k >> i & 1]
        qos = adapt_qos(some)
        assert all(qos.matches(o) for o in some), (some, qos)
        # asking more (reliable, or transient local) than it does would leave one out
        for stronger in (RecordQos(True, qos.transient_local), RecordQos(qos.reliable, True)):
            if stronger != RecordQos(qos.reliable, qos.transient_local):
                assert not all(stronger.matches(o) for o in some), (some, stronger)
    assert not RecordQos(True, False).matches(BEST_EFFORT)
    assert not RecordQos(False, True).matches(RELIABLE)
    assert RecordQos(False, False).describe() == (
        f'best effort, volatile, keep last {RECORD_DEPTH}')


#: Messages published before the recorder subscribes, kept by a transient-local publisher.
HISTORY = 5


def _positions(bag: Path) -> list[float]:
    with BagReader(bag) as reader:
        return [msg.point.x for _, _, msg in reader.messages(['/relative_position'])]


@pytest.mark.ros
def test_late_publishers_are_matched_and_a_take_over_loses_and_repeats_nothing(
        tmp_path, ros_client, relloc_process):
    topic = '/relative_position'  # a contract topic: its type is known without a publisher
    bag = tmp_path / 'bag'
    recorder = relloc_process('record', bag, '--topics', topic, '--quiet', name='record')
    ros_client.spin_until(lambda: f'record: {topic}: no publisher yet' in recorder.output(),
                          MATCH_TIMEOUT_S, "the recorder's start")
    sent = 0

    def publish(pub: Any, count: int) -> None:
        nonlocal sent
        for _ in range(count):
            pub.publish(conversions.relative_position_msg(
                ros_client.now_ns(), np.array([float(sent), 0.0, 0.0]), 'base_link'))
            sent += 1

    latched = ros_client.node.create_publisher(
        type(conversions.relative_position_msg(0, np.zeros(3), 'base_link')), topic,
        QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.TRANSIENT_LOCAL))
    publish(latched, HISTORY)  # before the recorder has subscribed: kept (transient local)
    ros_client.spin_until(
        lambda: (f'{matched_line(topic)} (reliable, transient local' in recorder.output()
                 and latched.get_subscription_count() == 1),
        MATCH_TIMEOUT_S, "the recorder's reliable, transient-local subscription")
    publish(latched, 5)

    best_effort = ros_client.node.create_publisher(
        type(conversions.relative_position_msg(0, np.zeros(3), 'base_link')), topic,
        QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    done = f'record: {topic}: 2 of 2 publisher(s) matched (best effort, volatile'

    def taken_over() -> bool:
        publish(latched, 1)  # published on, through the take-over
        return done in recorder.output()
    ros_client.spin_until(taken_over, MATCH_TIMEOUT_S, 'the take-over')
    ros_client.spin_until(lambda: best_effort.get_subscription_count() == 1, MATCH_TIMEOUT_S,
                          'the best-effort publisher matched')
    assert 'taking over with best effort, volatile' in recorder.output(), recorder.output()
    for _ in range(5):
        publish(latched, 1)
        publish(best_effort, 1)
        ros_client.spin_for(0.01)
    # (the taken-over reliable subscription lives TAKEOVER_GRACE_S on: every reliable message
    # has reached the recorder once this returns, also where the first sends were lost)
    assert latched.wait_for_all_acked()
    ros_client.spin_for(0.5)  # the best-effort ones, which nothing acknowledges
    assert recorder.stop() == 0, recorder.report()
    recorded = sorted(_positions(bag))
    assert len(set(recorded)) == len(recorded), f'recorded twice: {recorded}'
    # Every message published once the recorder had matched the publisher, through the
    # take-over and after it.
    assert recorded[-(sent - HISTORY):] == [float(k) for k in range(HISTORY, sent)], recorded
    # The history published before the recorder subscribed, through transient local (the
    # subscription's QoS is the matched line above). Fast DDS now and then does not deliver the
    # first samples of a writer's history to a reader that joins late, and never repairs them
    # (docs/design.md, 5.6: alone the first one or two of five in 5 of 20 runs; once in CI,
    # under load, all five): what comes of it is its end, in order.
    before = recorded[:len(recorded) - (sent - HISTORY)]
    assert before == [float(k) for k in range(HISTORY - len(before), HISTORY)], recorded


@pytest.mark.ros
def test_record_under_load_keeps_every_estimate(tmp_path, ros_client, ros_process,
                                                relloc_process, capsys):
    ros_process('estimator_node', name='estimator_node')
    bag = tmp_path / 'bag'
    recorder = relloc_process('record', bag, '--topics', ESTIMATE, *INPUTS, '--quiet',
                              name='record')
    ros_client.spin_until(lambda: matched_line(ESTIMATE) in recorder.output(),
                          MATCH_TIMEOUT_S, "the recorder's match of the estimator's publisher")
    assert 'reliable, volatile' in recorder.output(), recorder.output()

    out = tmp_path / 'load.json'
    params = nodeload.load_parameters(EXPECTED['odom_rate'], EXPECTED['sighting_rate'],
                                      EXPECTED['duration'], out, warmup=EXPECTED['warmup'])
    params.update(subscribers=2, settle=0.0, drain=1.0)
    load = ros_process('load', *nodeload.ros_args(params), name='load')
    assert load.wait(timeout=EXPECTED['warmup'] + EXPECTED['duration'] + LOAD_SLACK_S) == 0, \
        load.output()
    # The load started only once the recorder had matched its publishers.
    log = recorder.output()
    assert all(f'{matched_line(t)} (best effort' in log for t in INPUTS), log
    assert recorder.stop() == 0, recorder.report()
    record = json.loads(out.read_text())

    with BagReader(bag) as reader:
        counts = {t: n for t, (_, n) in reader.info().topics.items()}
        recorded = np.array(sorted(stamp_ns(msg) for _, _, msg in reader.messages([ESTIMATE])),
                            dtype=np.int64)
    observed = np.array(sorted(int(e[1]) for e in record['estimates']), dtype=np.int64)
    assert observed.size >= EXPECTED['min_estimates'], observed.size
    assert np.unique(observed).size == observed.size, 'the observer got an estimate twice'
    up_to = recorded[recorded <= observed[-1]]
    missing = np.setdiff1d(observed, up_to)
    extra = up_to.size - observed.size + missing.size
    assert missing.size == 0 and extra == 0, (
        f'{missing.size} estimate(s) published but not recorded, {extra} recorded and not '
        f'published (or twice), of {observed.size}')
    np.testing.assert_array_equal(up_to, observed)

    published = {f'/{t}': n for t, n in record['published'].items()}
    with capsys.disabled():
        print(f'\nrecord under load ({EXPECTED["duration"]:g} s at 10x): published/recorded '
              + ', '.join(f'{t} {published[t]}/{counts.get(t, 0)}' for t in INPUTS)
              + f', {ESTIMATE} {observed.size}/{up_to.size} (bag {counts.get(ESTIMATE, 0)} '
              f'with the estimates after the load); load skipped {record["skipped"]}')
    assert all(counts.get(t, 0) <= published[t] for t in INPUTS), (counts, published)
