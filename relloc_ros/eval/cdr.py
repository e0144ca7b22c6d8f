"""Read the fields the evaluation needs straight from serialized CDR bytes.

Full deserialization (rosbags builds every nested message object) costs more than the filter;
the contract's messages have a fixed layout after their strings, so the few numbers needed are
read with ``struct`` at computed offsets. Layout (ROS 2 CDR, little endian, XCDR1): a 4-byte
encapsulation header, then the fields, each aligned to its size counted from the end of that
header; a string is a uint32 length (including the NUL) and its bytes.

``test/eval/test_eval_cdr.py`` checks every reader against rosbags' deserialization.
"""
from __future__ import annotations

import struct

_HEADER = struct.Struct('<iI')
_U32 = struct.Struct('<I')
_D3 = struct.Struct('<3d')
_D7 = struct.Struct('<7d')
_D36 = struct.Struct('<36d')
_LITTLE = (b'\x00\x01', b'\x00\x03')  # CDR_LE, PL_CDR_LE


class CdrError(ValueError):
    """The bytes are not a little-endian CDR message of the expected layout."""


def _align(offset: int, size: int) -> int:
    """Offset (counted from the byte after the encapsulation) rounded up to ``size``."""
    rel = offset - 4
    return offset + (-rel % size)


def _string_end(data: bytes | memoryview, offset: int) -> int:
    offset = _align(offset, 4)
    (length,) = _U32.unpack_from(data, offset)
    end = offset + 4 + int(length)
    if end > len(data):
        raise CdrError('string runs past the end of the message')
    return end


def _header(data: bytes | memoryview) -> tuple[int, int]:
    """(stamp ns, offset after the header) of a std_msgs/Header at the start."""
    if len(data) < 16 or bytes(data[0:2]) not in _LITTLE:
        raise CdrError('not little-endian CDR')
    sec, nanosec = _HEADER.unpack_from(data, 4)
    return int(sec) * 1_000_000_000 + int(nanosec), _string_end(data, 12)


def odometry(data: bytes | memoryview) -> tuple[int, tuple[float, ...], tuple[float, ...]]:
    """nav_msgs/Odometry: (stamp ns, twist (vx, vy, vz, wz), twist variances (same order))."""
    stamp, off = _header(data)
    off = _string_end(data, off)  # child_frame_id
    off = _align(off, 8) + 7 * 8 + 36 * 8  # pose, pose covariance
    lin = _D3.unpack_from(data, off)
    ang = _D3.unpack_from(data, off + 24)
    cov = _D36.unpack_from(data, off + 48)
    return stamp, (lin[0], lin[1], lin[2], ang[2]), (cov[0], cov[7], cov[14], cov[35])


def vector3_stamped(data: bytes | memoryview) -> tuple[int, tuple[float, ...]]:
    """geometry_msgs/Vector3Stamped (or PointStamped, same layout): (stamp ns, (x, y, z))."""
    stamp, off = _header(data)
    return stamp, _D3.unpack_from(data, _align(off, 8))


def pose_stamped(data: bytes | memoryview) -> tuple[int, tuple[float, ...]]:
    """geometry_msgs/PoseStamped: (stamp ns, (px, py, pz, qx, qy, qz, qw))."""
    stamp, off = _header(data)
    return stamp, _D7.unpack_from(data, _align(off, 8))
