"""The CDR field readers agree with rosbags' full deserialization, and refuse bad bytes."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from relloc_ros.dataio import cdr, conversions
from relloc_ros.dataio.bags import BagReader

BAGS = Path(__file__).resolve().parents[2] / 'bags'


@pytest.mark.parametrize('bag', ['permanent', 'non_permanent'])
def test_readers_match_full_deserialization(bag: str) -> None:
    seen = set()
    with BagReader(BAGS / bag) as reader:
        for _, msgtype, _, data in reader.raw():
            msg = reader.store.deserialize_cdr(data, msgtype)
            seen.add(msgtype)
            if msgtype == 'nav_msgs/msg/Odometry':
                stamp, twist, var = cdr.odometry(data)
                s2, tw2, var2 = conversions.odometry_twist(msg)
                assert stamp == s2
                np.testing.assert_array_equal(twist, tw2)
                np.testing.assert_array_equal(var, np.zeros(4) if var2 is None else var2)
            elif msgtype == 'geometry_msgs/msg/PoseStamped':
                stamp, pose = cdr.pose_stamped(data)
                s2, x = conversions.pose_from_msg(msg)
                assert stamp == s2
                np.testing.assert_array_equal(pose[:3], x[:3])
                assert conversions.quaternion_to_yaw(*pose[3:]) == pytest.approx(x[3], abs=1e-15)
            else:
                stamp, v = cdr.vector3_stamped(data)
                read = (conversions.range_bearing if 'Vector3' in msgtype
                        else conversions.relative_position)
                s2, v2, _ = read(msg)
                assert stamp == s2
                np.testing.assert_array_equal(v, v2)
    assert len(seen) == 4


def test_odometry_with_covariance_and_long_frame_ids() -> None:
    from relloc_ros.dataio.bags import typestore
    store = typestore()
    types = conversions.typestore_types(store)
    for child in ('', 'b', 'robot_with_a_long_frame_name/base_link'):
        msg = conversions.odometry(1_234_567_890_123, np.array([0.1, -0.2, 0.3, 0.4]),
                                   np.array([0.01, 0.02, 0.03, 0.04]), 'odom', child, types)
        data = bytes(store.serialize_cdr(msg, 'nav_msgs/msg/Odometry'))
        stamp, twist, var = cdr.odometry(data)
        assert stamp == 1_234_567_890_123
        np.testing.assert_array_equal(twist, [0.1, -0.2, 0.3, 0.4])
        np.testing.assert_array_equal(var, [0.01, 0.02, 0.03, 0.04])


def test_bad_bytes_are_refused() -> None:
    with pytest.raises(cdr.CdrError):
        cdr.vector3_stamped(b'\x00\x00\x00\x00' + bytes(40))  # big-endian header
    with pytest.raises(cdr.CdrError):
        cdr.vector3_stamped(b'\x00\x01\x00\x00' + bytes(8) + b'\xff\xff\x00\x00' + bytes(30))


def test_columns_equal_the_per_message_readers() -> None:
    """Batches with mixed lengths and frame ids read as each message alone; errors located."""
    from relloc_ros.dataio.bags import typestore
    store = typestore()
    types = conversions.typestore_types(store)
    rng = np.random.default_rng(5)
    datas = []
    for k in range(40):
        child = ['', 'b', 'robot_long/base_link', 'xy'][k % 4]
        frame = ['odom', 'od'][k % 3 == 0]
        msg = conversions.odometry(1_000_000_000 * k + 17, rng.normal(size=4),
                                   np.abs(rng.normal(size=4)), frame, child, types)
        datas.append(bytes(store.serialize_cdr(msg, 'nav_msgs/msg/Odometry')))
    stamps, values = cdr.columns(datas, cdr.odometry_layout)
    for i, data in enumerate(datas):
        s, tw, var = cdr.odometry(data)
        assert stamps[i] == s
        np.testing.assert_array_equal(values[i], [*tw, *var])
    bad = datas[:5] + [b'\x00\x00\x00\x00' + datas[5][4:]] + datas[6:]
    with pytest.raises(cdr.ColumnError) as err:
        cdr.columns(bad, cdr.odometry_layout)
    assert err.value.index == 5


@pytest.mark.parametrize('frame, child', [
    ('', ''), ('a', 'b'), ('robot1/odom', 'robot1/base_link'),
    ('abc', 'robot_with_a_long_frame_name/base_link')])
def test_writers_pack_the_bytes_rosbags_serializes(frame: str, child: str) -> None:
    from relloc_ros.dataio.bags import typestore
    store = typestore()
    types = conversions.typestore_types(store)
    t = 1_234_567_890_123
    twist = np.array([0.1, -0.2, 0.3, 0.4])
    for var in (np.zeros(4), np.array([0.01, 0.0, 0.03, 0.04]), np.array([0.0, -1.0, 0, 0])):
        msg = conversions.odometry(t, twist, var, frame, child, types)
        want = bytes(store.serialize_cdr(msg, 'nav_msgs/msg/Odometry'))
        assert conversions.odometry_cdr(t, twist, var, frame, child) == want
        assert conversions.odometry_cdr(t, twist.tolist(), var.tolist(), frame, child) == want
    x = np.array([1.5, -2.0, 0.25, 2.5])
    msg = conversions.pose_stamped(t, x, frame, types)
    assert conversions.pose_stamped_cdr(t, x, frame) == bytes(
        store.serialize_cdr(msg, 'geometry_msgs/msg/PoseStamped'))
    z = np.array([3.0, -0.5, float('nan')])
    msg = conversions.range_bearing_msg(t, z, frame, types)
    assert conversions.range_bearing_cdr(t, z, frame) == bytes(
        store.serialize_cdr(msg, 'geometry_msgs/msg/Vector3Stamped'))
    with pytest.raises(ValueError, match='>= 0'):
        conversions.range_bearing_cdr(-1, z, frame)
