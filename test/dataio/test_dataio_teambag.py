"""Team bags (relloc_ros.dataio.teambag): written, read back exactly, read by rosbags, refused.

Pure: rosbags and numpy only, no DDS.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from relloc_ros.core.errors import BagError, ConfigError
from relloc_ros.dataio import conversions
from relloc_ros.dataio.bags import BagWriter, typestore
from relloc_ros.dataio.teambag import (is_team_bag, normalize_prefix, OdomSeries,
                                       read_team_bag, SightingSeries, TeamRecording,
                                       TruthSeries, write_team_bag)

ROOT = Path(__file__).resolve().parents[2]
START_NS = 1_000_000_000_123  # not a whole second, so the nanoseconds field is exercised
NAMES = ('robot1', 'robot2', 'robot3', 'robot10')


def _recording(rng: np.random.Generator, names: tuple[str, ...] = NAMES) -> TeamRecording:
    """Return a recording with every kind of series.

    Noisy and unknown variances, an empty sightings series, non-finite sightings, truth yaws
    across the whole circle.
    """
    odometry = {}
    for k, name in enumerate(names):
        n = 40 + k
        stamps = START_NS + np.cumsum(rng.integers(1, 30_000_000, n))
        variance = np.abs(rng.normal(size=(n, 4))) * 1e-3 if k % 2 else np.zeros((n, 4))
        odometry[name] = OdomSeries(stamps, rng.normal(size=(n, 4)), variance)
    sightings = {}
    for a in names:
        for b in names:
            if a != b:
                m = int(rng.integers(0, 6))
                stamps = np.sort(START_NS + rng.integers(0, 10**9, m))
                sightings[(a, b)] = SightingSeries(stamps, rng.normal(size=(m, 3)))
    z = sightings[(names[0], names[1])].z.copy()
    sightings[(names[0], names[1])] = SightingSeries(
        START_NS + np.arange(3), np.array([[1.0, math.nan, 0.0], [math.inf, 0.1, 0.0],
                                           [2.0, 0.2, 0.0]]))
    sightings[(names[1], names[0])] = SightingSeries(np.zeros(0, dtype=np.int64), z[:0])
    truth = {}
    for a in names:
        for b in names:
            if a != b:
                stamps = START_NS + 20_000_000 * np.arange(25)
                pose = rng.normal(size=(25, 4))
                pose[:, 3] = rng.uniform(-math.pi, math.pi, 25)
                truth[(a, b)] = TruthSeries(stamps, pose)
    return TeamRecording(names, odometry, sightings, truth)


@pytest.fixture(scope='module')
def recording() -> TeamRecording:
    """Give the four-robot recording of _recording."""
    return _recording(np.random.default_rng(11))


def _assert_same(back: TeamRecording, rec: TeamRecording) -> None:
    """Assert two recordings equal, but for the truth's yaw, which may differ by 2 ulp."""
    assert back.names == rec.names
    assert back.odometry == rec.odometry
    assert back.sightings == rec.sightings
    assert list(back.truth) == list(rec.truth)
    for key, series in rec.truth.items():
        got = back.truth[key]
        np.testing.assert_array_equal(got.stamps_ns, series.stamps_ns)
        np.testing.assert_array_equal(got.pose[:, :3], series.pose[:, :3])
        assert np.all(np.abs(got.pose[:, 3] - series.pose[:, 3]) <= 2 * np.spacing(math.pi))


@pytest.mark.parametrize('prefix', ['', 'team', '/fleet/a/'])
def test_round_trip(recording, tmp_path, prefix):
    bag = tmp_path / 'team'
    n = write_team_bag(bag, recording, prefix)
    assert n == recording.message_count
    assert sorted(p.name for p in tmp_path.iterdir()) == ['team']
    assert sorted(p.name for p in bag.iterdir()) == ['metadata.yaml', 'team.mcap']
    back = read_team_bag(bag, prefix)
    _assert_same(back, recording)
    assert is_team_bag(bag, prefix)
    # under another prefix the same bag has no team topics
    other = 'elsewhere' if prefix else 'team'
    assert not is_team_bag(bag, other)
    with pytest.raises(BagError, match='not a team bag'):
        read_team_bag(bag, other)


def test_exact_yaw_round_trip_where_the_quaternion_keeps_it(tmp_path):
    # yaws whose quaternion gives them back to the bit: equal as recordings, truth included
    odo = OdomSeries(np.array([5, 6]), np.ones((2, 4)), np.zeros((2, 4)))
    truth = TruthSeries(np.array([5, 7]), np.array([[1.0, -2.0, 0.5, 0.0],
                                                    [0.25, 3.0, -0.5, 0.5]]))
    rec = TeamRecording(('a', 'b'), {'a': odo}, {}, {('a', 'b'): truth})
    write_team_bag(tmp_path / 'bag', rec)
    assert read_team_bag(tmp_path / 'bag') == rec


def test_rosbags_reads_the_bag_as_the_contract_says(recording, tmp_path):
    from rosbags.rosbag2 import Reader
    bag = tmp_path / 'team'
    write_team_bag(bag, recording)
    store = typestore()
    seen: dict[str, list[tuple[int, object]]] = {}
    with Reader(bag) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        last = -1
        for conn, t, data in reader.messages():
            assert t >= last  # log-time order
            last = t
            seen.setdefault(conn.topic, []).append(
                (t, store.deserialize_cdr(data, conn.msgtype)))
    names = recording.names
    expected = {f'/{r}/odom': 'nav_msgs/msg/Odometry' for r in names}
    expected.update({f'/{a}/sightings/{b}': 'geometry_msgs/msg/Vector3Stamped'
                     for a in names for b in names if a != b})
    expected.update({f'/ground_truth/{a}/{b}': 'geometry_msgs/msg/PoseStamped'
                     for a in names for b in names if a != b})
    assert types == expected
    for name, series in recording.odometry.items():
        rows = seen[f'/{name}/odom']
        assert [t for t, _ in rows] == series.stamps_ns.tolist()
        for (t, msg), twist, var in zip(rows, series.twist, series.variance):
            assert conversions.stamp_to_ns(msg.header.stamp) == t
            assert (msg.header.frame_id, msg.child_frame_id) == (f'{name}/odom',
                                                                 f'{name}/base_link')
            _, tw, v = conversions.odometry_twist(msg)
            np.testing.assert_array_equal(tw, twist)
            np.testing.assert_array_equal(np.zeros(4) if v is None else v, var)
    for (a, b), series in recording.sightings.items():
        rows = seen.get(f'/{a}/sightings/{b}', [])
        assert len(rows) == len(series)
        for (t, msg), stamp, z in zip(rows, series.stamps_ns, series.z):
            s, v, frame = conversions.range_bearing(msg)
            assert (s, t, frame) == (stamp, stamp, f'{a}/base_link')
            np.testing.assert_array_equal(v, z)
    for (a, b), series in recording.truth.items():
        rows = seen[f'/ground_truth/{a}/{b}']
        for (t, msg), stamp, x in zip(rows, series.stamps_ns, series.pose):
            s, pose = conversions.pose_from_msg(msg)
            assert (s, msg.header.frame_id) == (stamp, f'{a}/base_link')
            np.testing.assert_array_equal(pose[:3], x[:3])
            assert pose[3] == pytest.approx(x[3], abs=1e-15)


def test_series_are_written_in_stamp_order(tmp_path):
    odo = OdomSeries(np.array([30, 10, 20, 10]), np.arange(16.0).reshape(4, 4), np.zeros((4, 4)))
    truth = TruthSeries(np.array([9, 3]), np.array([[1.0, 0, 0, 0], [2.0, 0, 0, 0]]))
    rec = TeamRecording(('a', 'b'), {'a': odo}, {}, {('a', 'b'): truth})
    write_team_bag(tmp_path / 'bag', rec)
    back = read_team_bag(tmp_path / 'bag')
    np.testing.assert_array_equal(back.odometry['a'].stamps_ns, [10, 10, 20, 30])
    np.testing.assert_array_equal(back.odometry['a'].twist[:, 0], [4.0, 12.0, 8.0, 0.0])
    np.testing.assert_array_equal(back.truth[('a', 'b')].pose[:, 0], [2.0, 1.0])


def test_a_recorded_bag_keeps_the_arrival_order_and_sorts_the_truth(tmp_path):
    # live-recorded: log times are arrivals, stamps out of order (as the pair reader keeps them)
    bag = tmp_path / 'live'
    with BagWriter(bag) as writer:
        for log, stamp, vx in ((100, 50, 1.0), (110, 40, 2.0), (120, 60, 3.0)):
            writer.write_raw('/r1/odom', 'nav_msgs/msg/Odometry', log, conversions.odometry_cdr(
                stamp, [vx, 0.0, 0.0, 0.0], [0.0] * 4, 'r1/odom', 'r1/base_link'))
        for log, stamp, x in ((105, 70, 1.0), (115, 65, 2.0)):
            writer.write_raw('/ground_truth/r1/r2', 'geometry_msgs/msg/PoseStamped', log,
                             conversions.pose_stamped_cdr(stamp, [x, 0.0, 0.0, 0.0],
                                                          'r1/base_link'))
        writer.write_raw('/r1/sightings/r2', 'geometry_msgs/msg/Vector3Stamped', 130,
                         conversions.range_bearing_cdr(125, [1.0, math.nan, 0.0],
                                                       'r1/base_link'))
        writer.write_raw('/range_bearing', 'geometry_msgs/msg/Vector3Stamped', 130,
                         conversions.range_bearing_cdr(125, [1.0, 0.0, 0.0], 'base_link'))
    rec = read_team_bag(bag)
    assert rec.names == ('r1', 'r2')  # r2 has no odometry, but is seen and has a truth
    assert list(rec.odometry) == ['r1']
    np.testing.assert_array_equal(rec.odometry['r1'].stamps_ns, [50, 40, 60])
    np.testing.assert_array_equal(rec.odometry['r1'].twist[:, 0], [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(rec.truth[('r1', 'r2')].stamps_ns, [65, 70])
    np.testing.assert_array_equal(rec.truth[('r1', 'r2')].pose[:, 0], [2.0, 1.0])
    assert math.isnan(rec.sightings[('r1', 'r2')].z[0, 1])  # kept as it is


def test_sightings_of_a_robot_without_odometry_are_kept(tmp_path):
    odo = OdomSeries(np.array([1, 2]), np.zeros((2, 4)), np.zeros((2, 4)))
    seen = SightingSeries(np.array([2]), np.array([[3.0, 0.1, 0.0]]))
    rec = TeamRecording(('alpha', 'beta', 'gamma'), {'alpha': odo},
                        {('alpha', 'beta'): seen, ('gamma', 'alpha'): seen}, {})
    write_team_bag(tmp_path / 'bag', rec)
    back = read_team_bag(tmp_path / 'bag')
    assert back == rec
    assert back.names == ('alpha', 'beta', 'gamma')


def test_a_pair_bag_is_not_a_team_bag():
    pair = ROOT / 'bags' / 'permanent'
    assert not is_team_bag(pair)
    with pytest.raises(BagError, match=r'not a team bag.*/local/odom'):
        read_team_bag(pair)


def test_missing_and_corrupt_bags(recording, tmp_path):
    assert not is_team_bag(tmp_path / 'nothing')
    with pytest.raises(BagError, match='no such bag'):
        read_team_bag(tmp_path / 'nothing')
    bag = tmp_path / 'team'
    write_team_bag(bag, recording)
    mcap_file = bag / 'team.mcap'
    data = mcap_file.read_bytes()
    mcap_file.write_bytes(data[:len(data) // 2])
    with pytest.raises(BagError, match=str(bag)):
        read_team_bag(bag)


@pytest.mark.parametrize('topic, msgtype, match', [
    ('/r1/odom', 'geometry_msgs/msg/Vector3Stamped', 'expected nav_msgs/msg/Odometry'),
    ('/r1/sightings/r2', 'geometry_msgs/msg/PointStamped', 'expected geometry_msgs/msg/Vec'),
    ('/ground_truth/r1/r2', 'nav_msgs/msg/Odometry', 'expected geometry_msgs/msg/PoseSt'),
    ('/r1/sightings/r1', 'geometry_msgs/msg/Vector3Stamped', 'not a pair of two robots'),
])
def test_team_topics_of_the_wrong_kind_are_refused(tmp_path, topic, msgtype, match):
    bag = tmp_path / 'bad'
    store = typestore()
    with BagWriter(bag, store) as writer:
        writer.write_raw('/r2/sightings/r1', 'geometry_msgs/msg/Vector3Stamped', 5,
                         conversions.range_bearing_cdr(5, [1.0, 0.0, 0.0], 'r2/base_link'))
        writer.add_topic(topic, msgtype)
    with pytest.raises(BagError, match=match):
        read_team_bag(bag)
    assert not is_team_bag(bag)


def test_write_refusals(recording, tmp_path):
    (tmp_path / 'there').mkdir()
    with pytest.raises(BagError, match='exists already'):
        write_team_bag(tmp_path / 'there', recording)
    odo_only = TeamRecording(('a', 'b'), {'a': recording.odometry['robot1']}, {}, {})
    with pytest.raises(BagError, match='at least one sightings or truth'):
        write_team_bag(tmp_path / 'odo', odo_only)
    empty = TeamRecording(('a', 'b'), {}, {('a', 'b'): SightingSeries(
        np.zeros(0, dtype=np.int64), np.zeros((0, 3)))}, {})
    with pytest.raises(BagError, match='no messages'):
        write_team_bag(tmp_path / 'empty', empty)
    with pytest.raises(ConfigError, match='not a topic namespace'):
        write_team_bag(tmp_path / 'prefix', recording, 'bad prefix')
    assert sorted(p.name for p in tmp_path.iterdir()) == ['there']


def test_prefixes_normalize():
    assert normalize_prefix('') == normalize_prefix('/') == ''
    assert normalize_prefix('a/b') == normalize_prefix('/a/b/') == '/a/b'
    with pytest.raises(ConfigError):
        normalize_prefix('a/9b')


def test_the_recording_checks_its_parts():
    odo = OdomSeries(np.array([1]), np.zeros((1, 4)), np.zeros((1, 4)))
    seen = SightingSeries(np.array([1]), np.zeros((1, 3)))
    with pytest.raises(ConfigError, match='robot name'):
        TeamRecording(('robot 1', 'b'), {}, {}, {})
    with pytest.raises(ConfigError, match='robot name'):
        TeamRecording(('ground_truth', 'b'), {}, {}, {})
    with pytest.raises(ConfigError, match='repeat'):
        TeamRecording(('a', 'a'), {}, {}, {})
    with pytest.raises(ConfigError, match='not in names'):
        TeamRecording(('a', 'b'), {'c': odo}, {}, {})
    with pytest.raises(ConfigError, match='pair of names'):
        TeamRecording(('a', 'b'), {}, {('a', 'c'): seen}, {})
    with pytest.raises(ConfigError, match='itself'):
        TeamRecording(('a', 'b'), {}, {('a', 'a'): seen}, {})
    with pytest.raises(ConfigError, match='TruthSeries'):
        TeamRecording(('a', 'b'), {}, {}, {('a', 'b'): seen})  # type: ignore[dict-item]
    rec = TeamRecording(('b10', 'b2', 'a'), {'b2': odo}, {('b10', 'a'): seen, ('a', 'b2'): seen},
                        {})
    assert rec.names == ('a', 'b2', 'b10')
    assert list(rec.sightings) == [('a', 'b2'), ('b10', 'a')]


def test_the_series_check_their_arrays():
    with pytest.raises(ConfigError, match=r'shape \(2, 4\)'):
        OdomSeries(np.array([1, 2]), np.zeros((2, 3)), np.zeros((2, 4)))
    with pytest.raises(ConfigError, match='integers'):
        SightingSeries(np.array([1.5]), np.zeros((1, 3)))
    with pytest.raises(ConfigError, match='must lie in'):
        TruthSeries(np.array([-1]), np.zeros((1, 4)))
    with pytest.raises(ConfigError, match='numbers'):
        SightingSeries(np.array([1]), [['a', 'b', 'c']])
    series = SightingSeries([3, 4], [[1.0, 2.0, 3.0], [4.0, 5.0, math.nan]])
    assert series.stamps_ns.dtype == np.int64 and not series.z.flags.writeable
    assert series == SightingSeries(np.array([3, 4]), series.z)
    assert series != SightingSeries(np.array([3, 5]), series.z)


def test_a_simulated_team_becomes_a_recording():
    from relloc_ros.dataio.teambag import sim_recording
    from relloc_ros.sim.team import simulate_team, TeamSimConfig
    sim = simulate_team(TeamSimConfig(robots=3, duration_s=2.0), np.random.default_rng(4))
    rec = sim_recording(sim, truth_every=5)
    assert rec.names == ('robot1', 'robot2', 'robot3')
    assert sum(len(s) for s in rec.sightings.values()) == sim.z.shape[0]
    assert len(rec.truth) == 6
    for (a, b), truth in rec.truth.items():
        np.testing.assert_array_equal(truth.stamps_ns, sim.stamps_ns[::5])
        back = rec.truth[(b, a)].pose
        # the pose of b in a's frame and of a in b's frame are inverses: yaws opposite
        np.testing.assert_allclose(np.cos(truth.pose[:, 3] + back[:, 3]), 1.0, atol=1e-12)
        dist = np.hypot(truth.pose[:, 0], truth.pose[:, 1])
        np.testing.assert_allclose(dist, np.hypot(back[:, 0], back[:, 1]), atol=1e-12)
    with pytest.raises(ConfigError, match='truth_every'):
        sim_recording(sim, 0)


def test_a_sqlite3_copy_reads_the_same_through_rosbags(recording, tmp_path):
    # not plain MCAP: the messages come from rosbags instead of the package's own scan
    from rosbags.rosbag2 import StoragePlugin, Writer
    from relloc_ros.dataio.bags import BagReader
    write_team_bag(tmp_path / 'mcap', recording)
    with BagReader(tmp_path / 'mcap') as reader:
        conns = [(c.topic, c.msgtype) for c in reader._reader.connections]
        rows = list(reader.raw())
        writer = Writer(tmp_path / 'sq', version=9, storage_plugin=StoragePlugin.SQLITE3)
        writer.open()
        out = {t: writer.add_connection(t, m, typestore=reader.store) for t, m in conns}
        for topic, _, t, data in rows:
            writer.write(out[topic], t, data)
        writer.close()
    assert read_team_bag(tmp_path / 'sq') == read_team_bag(tmp_path / 'mcap')
    _assert_same(read_team_bag(tmp_path / 'sq'), recording)
