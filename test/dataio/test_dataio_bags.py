"""Bags written from the simulator read back exactly; writes are atomic; params files parse.

Pure: rosbags and numpy only, no DDS (relloc_ros.dataio.bags, relloc_ros.dataio.paramsfile).
"""
from __future__ import annotations

from pathlib import Path
import textwrap

import numpy as np
import pytest
from relloc_ros.core.config import EstimatorConfig
from relloc_ros.core.errors import BagError, ConfigError
from relloc_ros.core.geometry import wrap_angles
from relloc_ros.dataio import conversions
from relloc_ros.dataio.bags import BagReader, BagWriter, SIM_TOPICS, TOPIC_TYPES, write_sim_bag
from relloc_ros.dataio.paramsfile import node_parameters, without_ros_parameters
from relloc_ros.sim import SimConfig, simulate, VelocitySchedule

ROOT = Path(__file__).resolve().parents[2]
START_NS = 1_000_000_000_123  # not a whole second, so the nanoseconds field is exercised


@pytest.fixture(scope='module')
def sim():
    """Give a short simulated run with noisy odometry (so the variances are written too)."""
    cfg = SimConfig(duration_s=2.0, odom_rate_hz=50.0, sighting_rate_hz=10.0, start_ns=START_NS,
                    local_odom_noise=(1e-4, 2e-4, 3e-4, 4e-4),
                    target_odom_noise=(5e-4, 6e-4, 7e-4, 8e-4), target_odom_offset_s=0.007)
    return simulate(VelocitySchedule.by_name('non_permanent', 2.0), cfg,
                    np.random.default_rng(7))


def _leftovers(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir())


def test_sim_bag_round_trip(sim, tmp_path):
    bag = tmp_path / 'run'
    n = write_sim_bag(bag, sim)
    assert _leftovers(tmp_path) == ['run'], 'a temporary directory was left behind'
    by_topic: dict[str, list] = {t: [] for t in SIM_TOPICS}
    with BagReader(bag) as reader:
        info = reader.info()
        for topic, t, msg in reader.messages():
            by_topic[topic].append((t, msg))
    assert info.message_count == n
    assert {t: v[0] for t, v in info.topics.items()} == {t: TOPIC_TYPES[t] for t in SIM_TOPICS}
    assert info.start_ns == START_NS
    for topic, rows in by_topic.items():
        # Log time is the stamp for a simulated bag; both are exact integers of ns.
        assert all(t == conversions.stamp_to_ns(m.header.stamp) for t, m in rows), topic
        assert info.topics[topic][1] == len(rows)

    for topic, series, child in (('/local/odom', sim.local_odom, 'base_link'),
                                 ('/target/odom', sim.target_odom, 'target_base_link')):
        rows = [conversions.odometry_twist(m) for _, m in by_topic[topic]]
        np.testing.assert_array_equal([s for s, _, _ in rows], series.stamps_ns)
        np.testing.assert_array_equal(np.array([tw for _, tw, _ in rows]), series.twist)
        for _, _, var in rows:
            np.testing.assert_array_equal(var, series.variance)
        assert all(m.header.frame_id == 'odom' and m.child_frame_id == child
                   for _, m in by_topic[topic])

    rb = [conversions.range_bearing(m) for _, m in by_topic['/range_bearing']]
    np.testing.assert_array_equal([s for s, _, _ in rb], sim.sighting_stamps_ns)
    np.testing.assert_array_equal(np.array([z for _, z, _ in rb]), sim.range_bearing)
    pos = [conversions.relative_position(m) for _, m in by_topic['/relative_position']]
    np.testing.assert_array_equal([s for s, _, _ in pos], sim.sighting_stamps_ns)
    np.testing.assert_array_equal(np.array([p for _, p, _ in pos]), sim.position)
    assert {f for _, _, f in rb + pos} == {'base_link'}

    truth = [conversions.pose_from_msg(m) for _, m in by_topic['/ground_truth/relative_pose']]
    np.testing.assert_array_equal([s for s, _ in truth], sim.truth_stamps_ns)
    poses = np.array([x for _, x in truth])
    np.testing.assert_array_equal(poses[:, :3], sim.truth[:, :3])
    # The heading goes through a quaternion: equal to rounding, compared on the circle.
    np.testing.assert_allclose(wrap_angles(poses[:, 3] - sim.truth[:, 3]), 0.0, atol=1e-12)


def test_messages_come_back_in_log_time_order(sim, tmp_path):
    write_sim_bag(tmp_path / 'run', sim)
    with BagReader(tmp_path / 'run') as reader:
        times = [t for _, _, t, _ in reader.raw()]
        only = {topic for topic, _, _, _ in reader.raw(['/range_bearing'])}
    assert times == sorted(times)
    assert only == {'/range_bearing'}


def test_exception_inside_the_writer_leaves_nothing(sim, tmp_path):
    with pytest.raises(RuntimeError, match='midway'):
        with BagWriter(tmp_path / 'bag') as writer:
            types = conversions.typestore_types(writer.store)
            for k in range(100):
                writer.write('/clock', k, conversions.clock_msg(k, types))
            assert writer.count == 100
            raise RuntimeError('midway')
    assert _leftovers(tmp_path) == []


def test_keyboard_interrupt_inside_the_writer_leaves_nothing(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        with BagWriter(tmp_path / 'bag'):
            raise KeyboardInterrupt
    assert _leftovers(tmp_path) == []


def test_existing_path_is_refused_and_untouched(tmp_path):
    target = tmp_path / 'bag'
    target.mkdir()
    (target / 'keep.txt').write_text('mine')
    with pytest.raises(BagError, match='exists'):
        BagWriter(target)
    assert _leftovers(tmp_path) == ['bag']
    assert _leftovers(target) == ['keep.txt']
    assert (target / 'keep.txt').read_text() == 'mine'


def test_missing_parent_directory_is_refused(tmp_path):
    with pytest.raises(BagError, match='not a directory'):
        BagWriter(tmp_path / 'no' / 'bag')
    assert _leftovers(tmp_path) == []


def test_unknown_topic_raises_and_leaves_nothing(sim, tmp_path):
    with pytest.raises(BagError, match='unknown topic /foo'):
        with BagWriter(tmp_path / 'bag') as writer:
            writer.write('/clock', 0, conversions.clock_msg(
                0, conversions.typestore_types(writer.store)))
            writer.write('/foo', 1, object())
    assert _leftovers(tmp_path) == []


def test_write_raw_accepts_other_types(tmp_path):
    with BagWriter(tmp_path / 'bag') as writer:
        cls = writer.store.types['std_msgs/msg/String']
        writer.write_raw('/foo', 'std_msgs/msg/String', 42,
                         writer.store.serialize_cdr(cls(data='hello'), 'std_msgs/msg/String'))
    with BagReader(tmp_path / 'bag') as reader:
        [(topic, t, msg)] = list(reader.messages())
    assert (topic, t, msg.data) == ('/foo', 42, 'hello')
    assert _leftovers(tmp_path) == ['bag']


def test_reader_names_a_missing_bag(tmp_path):
    with pytest.raises(BagError, match='no such bag'):
        BagReader(tmp_path / 'nothing')


# --- parameters files ---

def _params(tmp_path: Path, text: str) -> Path:
    path = tmp_path / 'params.yaml'
    path.write_text(textwrap.dedent(text))
    return path


@pytest.mark.parametrize('text', [
    """
    estimator_node:
      ros__parameters: {filter: ekf, frequency: 20.0}
    """,
    """
    /**:
      ros__parameters: {filter: ekf, frequency: 20.0}
    """,
    """
    /**/estimator_node:
      ros__parameters: {filter: ekf, frequency: 20.0}
    """,
    """
    /robot1/estimator_node:
      ros__parameters: {filter: ekf, frequency: 20.0}
    """,
    """
    robot1:
      estimator_node:
        ros__parameters: {filter: ekf, frequency: 20.0}
    """,
    """
    /robot1:
      estimator_node:
        ros__parameters: {filter: ekf, frequency: 20.0}
    """,
], ids=['name', 'wildcard', 'any-namespace', 'namespaced', 'nested', 'nested-slash'])
def test_accepted_forms(tmp_path, text):
    assert node_parameters(_params(tmp_path, text)) == {'filter': 'ekf', 'frequency': 20.0}


def test_named_entry_overrides_the_wildcard_whatever_the_order(tmp_path):
    path = _params(tmp_path, """
    estimator_node:
      ros__parameters: {filter: ekf}
    /**:
      ros__parameters: {filter: iekf, frequency: 20.0, gate_threshold: 16.27}
    /**/estimator_node:
      ros__parameters: {gate_threshold: 9.0}
    """)
    assert node_parameters(path) == {'filter': 'ekf', 'frequency': 20.0, 'gate_threshold': 9.0}


def test_later_entries_override_earlier_ones(tmp_path):
    path = _params(tmp_path, """
    /**:
      ros__parameters: {frequency: 10.0}
    /**/*:
      ros__parameters: {frequency: 30.0, filter: ekf}
    """)
    assert node_parameters(path) == {'frequency': 30.0, 'filter': 'ekf'}


def test_other_nodes_entries_are_ignored(tmp_path):
    path = _params(tmp_path, """
    sim_node:
      ros__parameters: {duration: 5.0}
    estimator_node:
      ros__parameters: {filter: ekf}
    """)
    assert node_parameters(path) == {'filter': 'ekf'}
    assert node_parameters(path, 'sim_node') == {'duration': 5.0}


def test_missing_node_names_the_entries(tmp_path):
    path = _params(tmp_path, """
    sim_node:
      ros__parameters: {duration: 5.0}
    /robot1/other_node:
      ros__parameters: {x: 1}
    """)
    with pytest.raises(ConfigError, match='estimator_node') as info:
        node_parameters(path)
    assert '/sim_node' in str(info.value) and '/robot1/other_node' in str(info.value)


@pytest.mark.parametrize('text', [
    'estimator_node: {ros__parameters: [1, 2\n',  # unterminated flow sequence
    'estimator_node:\n  ros__parameters:\n    filter: ekf\n   bad: indentation\n',
    'key: "unterminated\n',
])
def test_malformed_yaml_is_a_config_error(tmp_path, text):
    path = tmp_path / 'params.yaml'
    path.write_text(text)
    with pytest.raises(ConfigError, match='cannot read parameters file'):
        node_parameters(path)


@pytest.mark.parametrize('text,match', [
    ('', 'no "<node>: ros__parameters:" entry'),
    ('[1, 2, 3]\n', 'no "<node>: ros__parameters:" entry'),
    ('estimator_node:\n  ros__parameters: [1, 2]\n', 'ros__parameters must be a mapping'),
])
def test_files_without_usable_entries(tmp_path, text, match):
    path = tmp_path / 'params.yaml'
    path.write_text(text)
    with pytest.raises(ConfigError, match=match):
        node_parameters(path)


def test_missing_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match='cannot read parameters file'):
        node_parameters(tmp_path / 'absent.yaml')


def test_rclpy_node_parameters_are_dropped_for_offline_use(tmp_path):
    path = _params(tmp_path, """
    /**:
      ros__parameters:
        use_sim_time: true
        qos_overrides:
          /relative_pose:
            publisher: {reliability: best_effort}
    estimator_node:
      ros__parameters: {filter: ekf, start_type_description_service: false}
    """)
    params = node_parameters(path)
    assert set(params) == {'use_sim_time', 'qos_overrides', 'filter',
                           'start_type_description_service'}
    assert without_ros_parameters(params) == {'filter': 'ekf'}
    assert without_ros_parameters({'qos_overrides./clock.subscription.depth': 1,
                                   'frequency': 5.0}) == {'frequency': 5.0}


def test_shipped_estimator_yaml_holds_the_defaults():
    params = node_parameters(ROOT / 'config' / 'estimator.yaml')
    assert set(params) == set(EstimatorConfig.field_names())
    assert EstimatorConfig.from_mapping(params) == EstimatorConfig()
