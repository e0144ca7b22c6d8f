"""Read the fields the evaluation needs straight from serialized CDR bytes.

Full deserialization (rosbags builds every nested message object) costs more than the filter;
the contract's messages have a fixed layout after their strings, so the few numbers needed are
read with ``struct`` at computed offsets. Layout (ROS 2 CDR, little endian, XCDR1): a 4-byte
encapsulation header, then the fields, each aligned to its size counted from the end of that
header; a string is a uint32 length (including the NUL) and its bytes.

``test/dataio/test_dataio_cdr.py`` checks every reader against rosbags' deserialization.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
import struct

import numpy as np
import numpy.typing as npt
from relloc_ros.core.compiled import jit

_HEADER = struct.Struct('<iI')
_U32 = struct.Struct('<I')
_F64 = struct.Struct('<d')
_LITTLE = (b'\x00\x01', b'\x00\x03')  # CDR_LE, PL_CDR_LE


class CdrError(ValueError):
    """The bytes are not a little-endian CDR message of the expected layout."""


def align(offset: int, size: int) -> int:
    """Offset (counted from the byte after the encapsulation) rounded up to ``size``."""
    rel = offset - 4
    return offset + (-rel % size)


def _string_end(data: bytes | memoryview, offset: int) -> int:
    offset = align(offset, 4)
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
    child = align(off, 4)
    off = _string_end(data, off)  # child_frame_id
    twist = align(off, 8) + 7 * 8 + 36 * 8  # after the pose and its covariance
    cov = twist + 48
    return ((12, child), (twist, twist + 8, twist + 16, twist + 40,
                          cov, cov + 7 * 8, cov + 14 * 8, cov + 35 * 8))


def vector3_stamped_layout(data: bytes | memoryview) -> Layout:
    """geometry_msgs/Vector3Stamped (or PointStamped, same layout): the doubles x, y, z."""
    _, off = _header(data)
    v = align(off, 8)
    return (12,), (v, v + 8, v + 16)


def pose_stamped_layout(data: bytes | memoryview) -> Layout:
    """geometry_msgs/PoseStamped: the doubles px, py, pz, qx, qy, qz, qw."""
    _, off = _header(data)
    v = align(off, 8)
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

    The messages are laid end to end (:func:`packed`) and read with :func:`columns_at`.

    Raises:
        ColumnError: a message does not decode (its index in datas is given).
    """
    return columns_at(*packed(datas), layout_of)


Packed = tuple[npt.NDArray[np.uint8], npt.NDArray[np.int64], npt.NDArray[np.int64]]


def packed(datas: Sequence[bytes]) -> Packed:
    """Lay messages end to end: (buffer, offsets (N,), lengths (N,)) for :func:`columns_at`."""
    lengths = np.fromiter((len(d) for d in datas), dtype=np.int64, count=len(datas))
    offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    return np.frombuffer(b''.join(datas), dtype=np.uint8), offsets, lengths


def columns_at(base: npt.NDArray[np.uint8], offsets: npt.NDArray[np.int64],
               lengths: npt.NDArray[np.int64],
               layout_of: Callable[[bytes | memoryview], Layout]
               ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
    """Read N messages of one type lying in a buffer: (stamps ns (N,), doubles (N, m)).

    Message k is ``base[offsets[k]:offsets[k] + lengths[k]]``. Messages of equal length whose
    encapsulation and string lengths agree share one layout (that of the first of them), so
    only their stamps and the doubles are read, for all of them at once (:func:`_gather`,
    compiled: no copy of the messages); a group whose strings differ is read message by
    message. Equal to reading each message with its reader (a test checks it).

    Raises:
        ColumnError: a message does not decode (its index is given).
    """
    n = int(offsets.size)
    stamps = np.empty(n, dtype=np.int64)
    values: npt.NDArray[np.float64] | None = None
    for size in np.unique(lengths):
        idx = np.flatnonzero(lengths == size)
        first = int(idx[0])
        try:
            layout = layout_of(base[offsets[first]:offsets[first] + size].tobytes())
        except (CdrError, struct.error) as err:
            raise ColumnError(first, err) from err
        if values is None:
            values = np.empty((n, len(layout[1])))
        every = idx.size == n  # one group (the usual case): read straight into the outputs
        at = np.ascontiguousarray(offsets if every else offsets[idx], dtype=np.int64)
        # the 2 encapsulation bytes and the string lengths (4 bytes each) as in the first
        checks = np.array([0, *layout[0]], dtype=np.int64)
        fits = not layout[1] or layout[1][-1] + 8 <= size
        if fits and _same_words(base, at, checks):
            fields = np.array(layout[1], dtype=np.int64)
            if every:
                _gather(base, at, fields, values)
                stamps = _stamps(base, at)
                continue
            doubles = np.empty((idx.size, len(layout[1])))
            _gather(base, at, fields, doubles)
            stamps[idx] = _stamps(base, at)
            values[idx] = doubles
            continue
        for i in map(int, idx):  # strings of different lengths: one by one
            data = base[offsets[i]:offsets[i] + lengths[i]].tobytes()
            try:
                s, v = _read(data, layout_of(data))
            except (CdrError, struct.error) as err:
                raise ColumnError(i, err) from err
            stamps[i] = s
            values[i] = v
    return stamps, np.zeros((0, 0)) if values is None else values


@jit
def _gather(base: npt.NDArray[np.uint8], at: npt.NDArray[np.int64],
            fields: npt.NDArray[np.int64], out: npt.NDArray[np.float64]) -> None:
    """Set out[k, j] to the little-endian double at base[at[k] + fields[j]]."""
    word = np.empty(1, dtype=np.float64)
    raw = word.view(np.uint8)
    for k in range(at.shape[0]):
        for j in range(fields.shape[0]):
            o = at[k] + fields[j]
            for b in range(8):
                raw[b] = base[o + b]
            out[k, j] = word[0]


@jit
def _stamps(base: npt.NDArray[np.uint8], at: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    """Return the header stamps (int32 sec, uint32 nanosec at bytes 4..12) in ns."""
    out = np.empty(at.shape[0], dtype=np.int64)
    for k in range(at.shape[0]):
        o = at[k]
        sec = np.int64(base[o + 4]) | (np.int64(base[o + 5]) << 8) | \
            (np.int64(base[o + 6]) << 16) | (np.int64(base[o + 7]) << 24)
        if sec >= 2 ** 31:
            sec -= 2 ** 32
        nsec = np.int64(base[o + 8]) | (np.int64(base[o + 9]) << 8) | \
            (np.int64(base[o + 10]) << 16) | (np.int64(base[o + 11]) << 24)
        out[k] = sec * 1_000_000_000 + nsec
    return out


@jit
def _same_words(base: npt.NDArray[np.uint8], at: npt.NDArray[np.int64],
                checks: npt.NDArray[np.int64]) -> bool:
    """Tell whether every message has the first one's bytes at checks (2 at 0, else 4).

    Message by message (all its checks, then the next): one pass over the messages' memory.
    """
    for k in range(1, at.shape[0]):
        for c in range(checks.shape[0]):
            width = 2 if c == 0 else 4
            for b in range(width):
                if base[at[k] + checks[c] + b] != base[at[0] + checks[c] + b]:
                    return False
    return True
