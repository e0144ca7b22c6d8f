"""Read the fields the evaluation needs straight from serialized CDR bytes.

Full deserialization (rosbags builds every nested message object) costs more than the filter;
the contract's messages have a fixed layout after their strings, so the few numbers needed are
read with ``struct`` at computed offsets. Layout (ROS 2 CDR, little endian, XCDR1): a 4-byte
encapsulation header, then the fields, each aligned to its size counted from the end of that
header; a string is a uint32 length (including the NUL) and its bytes.

``test/eval/test_eval_cdr.py`` checks every reader against rosbags' deserialization.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
import struct

import numpy as np
import numpy.typing as npt

_HEADER = struct.Struct('<iI')
_U32 = struct.Struct('<I')
_F64 = struct.Struct('<d')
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


#: A layout: (offsets of the uint32 string lengths, offsets of the doubles read, in order).
Layout = tuple[tuple[int, ...], tuple[int, ...]]


def odometry_layout(data: bytes | memoryview) -> Layout:
    """nav_msgs/Odometry: the doubles are the twist (vx, vy, vz, wz), then its variances."""
    _, off = _header(data)
    child = _align(off, 4)
    off = _string_end(data, off)  # child_frame_id
    twist = _align(off, 8) + 7 * 8 + 36 * 8  # after the pose and its covariance
    cov = twist + 48
    return ((12, child), (twist, twist + 8, twist + 16, twist + 40,
                          cov, cov + 7 * 8, cov + 14 * 8, cov + 35 * 8))


def vector3_stamped_layout(data: bytes | memoryview) -> Layout:
    """geometry_msgs/Vector3Stamped (or PointStamped, same layout): the doubles x, y, z."""
    _, off = _header(data)
    v = _align(off, 8)
    return (12,), (v, v + 8, v + 16)


def pose_stamped_layout(data: bytes | memoryview) -> Layout:
    """geometry_msgs/PoseStamped: the doubles px, py, pz, qx, qy, qz, qw."""
    _, off = _header(data)
    v = _align(off, 8)
    return (12,), tuple(v + 8 * k for k in range(7))


def _read(data: bytes | memoryview, layout: Layout) -> tuple[int, tuple[float, ...]]:
    stamp, _ = _header(data)
    offsets = layout[1]
    if offsets and offsets[-1] + 8 > len(data):
        raise CdrError('message shorter than its layout')
    return stamp, tuple(_F64.unpack_from(data, o)[0] for o in offsets)


def odometry(data: bytes | memoryview) -> tuple[int, tuple[float, ...], tuple[float, ...]]:
    """nav_msgs/Odometry: (stamp ns, twist (vx, vy, vz, wz), twist variances (same order))."""
    stamp, v = _read(data, odometry_layout(data))
    return stamp, v[:4], v[4:]


def vector3_stamped(data: bytes | memoryview) -> tuple[int, tuple[float, ...]]:
    """geometry_msgs/Vector3Stamped (or PointStamped, same layout): (stamp ns, (x, y, z))."""
    return _read(data, vector3_stamped_layout(data))


def pose_stamped(data: bytes | memoryview) -> tuple[int, tuple[float, ...]]:
    """geometry_msgs/PoseStamped: (stamp ns, (px, py, pz, qx, qy, qz, qw))."""
    return _read(data, pose_stamped_layout(data))


class ColumnError(CdrError):
    """A message of a batch does not decode; ``index`` is its position in the batch."""

    def __init__(self, index: int, err: CdrError | struct.error) -> None:
        """Wrap the error of message ``index``."""
        super().__init__(str(err))
        self.index = index


def columns(datas: Sequence[bytes], layout_of: Callable[[bytes | memoryview], Layout]
            ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
    """Read many messages of one type at once: (stamps ns (N,), doubles (N, m)).

    Messages of equal length whose string lengths agree share one layout (that of the first
    of them), so their fields are read for all of them at once from a (count, length) byte
    array; a group whose strings differ is read message by message. Equal to reading each
    message with its reader (a test checks it).

    Raises:
        ColumnError: a message does not decode (its index in datas is given).
    """
    n = len(datas)
    lengths = np.fromiter((len(d) for d in datas), dtype=np.int64, count=n)
    stamps = np.empty(n, dtype=np.int64)
    values: npt.NDArray[np.float64] | None = None
    for size in np.unique(lengths):
        idx = np.flatnonzero(lengths == size)
        try:
            layout = layout_of(datas[int(idx[0])])
        except (CdrError, struct.error) as err:
            raise ColumnError(int(idx[0]), err) from err
        if values is None:
            values = np.empty((n, len(layout[1])))
        buf = np.frombuffer(b''.join([datas[int(i)] for i in idx]), dtype=np.uint8)
        buf = buf.reshape(idx.size, int(size))
        checked = [slice(0, 2)] + [slice(o, o + 4) for o in layout[0]]
        if all(np.array_equal(buf[:, c], np.broadcast_to(buf[0, c], buf[:, c].shape))
               for c in checked) and (not layout[1] or layout[1][-1] + 8 <= size):
            sec = np.ascontiguousarray(buf[:, 4:8]).view('<i4').ravel()
            nsec = np.ascontiguousarray(buf[:, 8:12]).view('<u4').ravel()
            stamps[idx] = sec.astype(np.int64) * 1_000_000_000 + nsec.astype(np.int64)
            for k, o in enumerate(layout[1]):
                values[idx, k] = np.ascontiguousarray(buf[:, o:o + 8]).view('<f8').ravel()
            continue
        for i in map(int, idx):  # strings of different lengths: one by one
            try:
                s, v = _read(datas[i], layout_of(datas[i]))
            except (CdrError, struct.error) as err:
                raise ColumnError(i, err) from err
            stamps[i] = s
            values[i] = v
    return stamps, np.zeros((0, 0)) if values is None else values
