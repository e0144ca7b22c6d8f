"""A sequential scan of uncompressed MCAP files for the serialized messages of some topics.

rosbags' reader yields one message at a time through a chain of generators, which costs more
than decoding the few fields the evaluation needs; this scan walks the records of each file
once, compiled (MCAP format v0, https://mcap.dev/spec), and hands back, per topic, the log
times and where the bytes are. It handles what rosbag2 and rosbags write: Schema, Channel and
Message records at the top level or inside Chunks; a Chunk whose compression is not '' makes
:func:`scan` return None (the caller then reads with rosbags, which reads compressed bags where
its decompressor is installed). Ordered by log time, ties in file order (:func:`merge_order`),
the messages are what rosbags yields, in its order (a test compares the two on every shipped
bag).

Record: opcode (uint8), length (uint64), content. Strings are a uint32 length and UTF-8 bytes.
Chunk content: message_start_time, message_end_time, uncompressed_size (uint64 each),
uncompressed_crc (uint32), compression (string), records (uint64 length, bytes). Channel: id
(uint16), schema_id (uint16), topic (string), message_encoding (string), metadata (map).
Message: channel_id (uint16), sequence (uint32), log_time, publish_time (uint64), data.
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence
import dataclasses
import mmap
import os
from pathlib import Path
import struct
from typing import Union

import numpy as np
import numpy.typing as npt
from relloc_ros.core.compiled import jit

#: What the record walk reads from: a memory-mapped file or bytes.
Buffer = Union[mmap.mmap, bytes]
IntArray = npt.NDArray[np.int64]

MAGIC = b'\x89MCAP0\r\n'
_OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK, _OP_DATA_END = 0x04, 0x05, 0x06, 0x0F
_U16 = struct.Struct('<H')
_U32 = struct.Struct('<I')
_CHUNK_HEAD = 8 + 8 + 8 + 4  # start, end, uncompressed size, crc


class McapError(ValueError):
    """The file is not an MCAP file this scan understands (the message says why)."""


@dataclasses.dataclass
class TopicMessages:
    """One topic's messages in one file: log times (ns), file order, where their bytes are.

    ``buffer`` is the whole file (memory-mapped, read-only), message k's serialized bytes are
    ``buffer[offsets[k]:offsets[k] + lengths[k]]``; ``order`` counts every message record of
    the scan (of all topics, across files) from 1.
    """

    buffer: npt.NDArray[np.uint8]
    log_ns: IntArray
    order: IntArray
    offsets: IntArray
    lengths: IntArray

    @property
    def data(self) -> list[bytes]:
        """Return the messages' bytes (copies; for tests and small bags)."""
        return [self.buffer[o:o + n].tobytes()
                for o, n in zip(self.offsets.tolist(), self.lengths.tolist())]


def _string(buf: Buffer, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise McapError('string runs past its record')
    return bytes(buf[pos + 4:end]).decode(), end


# What _walk stops for (its first result).
_DONE, _CHANNEL, _COMPRESSED, _FULL, _TRUNCATED, _UNKNOWN_CHANNEL, _MALFORMED = range(7)
# _walk's topic_of[channel id]: a channel not seen yet, one of a topic not wanted (else the
# topic's index in the wanted list).
_UNSEEN, _UNWANTED = -2, -1
# Rows of _walk's output: log time, file order, offset of the data, its length, topic index.
_LOG, _ORDER, _OFFSET, _LENGTH, _TOPIC = range(5)


@jit
def _uint(buf: npt.NDArray[np.uint8], pos: int, width: int) -> int:
    """Return the little-endian unsigned integer of width bytes at buf[pos] (as an int64)."""
    value = np.int64(0)
    for b in range(width):
        value |= np.int64(buf[pos + b]) << np.int64(8 * b)
    return int(value)


@jit
def _walk(buf: npt.NDArray[np.uint8], pos: int, chunk_end: int, after_chunk: int,
          topic_of: IntArray, counter: int, out: IntArray,
          n: int) -> tuple[int, int, int, int, int, int]:
    """Walk the records from buf[pos] to the file's end, or to what Python must handle.

    A chunk's records are walked in place (``chunk_end``: where they end, -1 outside a chunk;
    ``after_chunk``: where the records go on after it). A message of a wanted topic fills
    column n of ``out`` (rows _LOG.._TOPIC); ``counter`` counts every message record.

    Returns:
        (status, pos, chunk_end, after_chunk, counter, n): the walk stops at the end of the
        data (_DONE, at a Data End record or the end of the file), at a Channel record
        (_CHANNEL, pos at it: read it, set topic_of, go on after it), with ``out`` full
        (_FULL, pos at the message not taken), or at a compressed chunk, a record running
        past its end, a message on a channel never defined or a record too short for its
        fields (pos at the record).
    """
    capacity = out.shape[1]
    size = buf.shape[0]
    while True:
        limit = chunk_end if chunk_end >= 0 else size
        if pos + 9 > limit:
            if chunk_end < 0:
                return _DONE, pos, chunk_end, after_chunk, counter, n
            pos, chunk_end = after_chunk, -1  # the chunk's records are done
            continue
        op = buf[pos]
        length = _uint(buf, pos + 1, 8)
        body = pos + 9
        if length < 0 or length > limit - body:
            return _TRUNCATED, pos, chunk_end, after_chunk, counter, n
        after = body + length
        if op == _OP_MESSAGE:
            if length < 22:  # channel_id, sequence, log_time, publish_time
                return _MALFORMED, pos, chunk_end, after_chunk, counter, n
            topic = topic_of[_uint(buf, body, 2)]
            if topic == _UNSEEN:
                return _UNKNOWN_CHANNEL, pos, chunk_end, after_chunk, counter, n
            if topic >= 0 and n == capacity:
                return _FULL, pos, chunk_end, after_chunk, counter, n
            counter += 1
            if topic >= 0:
                out[_LOG, n] = _uint(buf, body + 6, 8)
                out[_ORDER, n] = counter
                out[_OFFSET, n] = body + 22
                out[_LENGTH, n] = length - 22
                out[_TOPIC, n] = topic
                n += 1
        elif op == _OP_CHUNK:
            # start, end, uncompressed size, crc, compression (string), records (uint64, ...)
            if chunk_end >= 0 or length < _CHUNK_HEAD + 4:
                return _MALFORMED, pos, chunk_end, after_chunk, counter, n
            if _uint(buf, body + _CHUNK_HEAD, 4) != 0:
                return _COMPRESSED, pos, chunk_end, after_chunk, counter, n
            records = body + _CHUNK_HEAD + 4
            if length < _CHUNK_HEAD + 12:
                return _MALFORMED, pos, chunk_end, after_chunk, counter, n
            records_size = _uint(buf, records, 8)
            if records_size < 0 or records_size > after - records - 8:
                return _TRUNCATED, pos, chunk_end, after_chunk, counter, n
            pos, chunk_end, after_chunk = records + 8, records + 8 + records_size, after
            continue
        elif op == _OP_CHANNEL:
            return _CHANNEL, pos, chunk_end, after_chunk, counter, n
        elif op == _OP_DATA_END:
            if chunk_end < 0:
                return _DONE, pos, chunk_end, after_chunk, counter, n
            pos, chunk_end = after_chunk, -1  # (not in a chunk: ends the chunk's records)
            continue
        pos = after


#: _walk's output columns to start with, per byte of the file (a message record with the
#: contract's smallest message, a Vector3Stamped, takes about 120 bytes); doubled when full.
_COLUMNS_PER_BYTE = 1 / 64


def _scan_file(name: str, mapped: mmap.mmap, wanted: list[str],
               counter: int) -> tuple[dict[str, TopicMessages] | None, int]:
    """Scan one mapped file with _walk: (its messages per topic or None if compressed, counter).

    What _walk returns for, a Channel record or an error, is read here from ``mapped``.
    """
    buf = np.frombuffer(mapped, dtype=np.uint8)
    topic_of = np.full(1 << 16, _UNSEEN, dtype=np.int64)
    out = np.empty((5, max(1024, int(buf.size * _COLUMNS_PER_BYTE))), dtype=np.int64)
    pos, chunk_end, after_chunk, n = len(MAGIC), -1, -1, 0
    while True:
        status, pos, chunk_end, after_chunk, counter, n = _walk(
            buf, pos, chunk_end, after_chunk, topic_of, counter, out, n)
        if status == _DONE:
            break
        if status == _CHANNEL:  # id (uint16), schema id (uint16), topic (string), ...
            (length,) = struct.unpack_from('<Q', mapped, pos + 1)
            (cid,) = _U16.unpack_from(mapped, pos + 9)
            topic, _ = _string(mapped, pos + 13)
            topic_of[cid] = wanted.index(topic) if topic in wanted else _UNWANTED
            pos += 9 + length
        elif status == _FULL:
            out = np.concatenate([out, np.empty_like(out)], axis=1)
        elif status == _COMPRESSED:
            return None, counter
        elif status == _UNKNOWN_CHANNEL:
            raise McapError(f'{name}: message on unknown channel '
                            f'{_U16.unpack_from(mapped, pos + 9)[0]} at byte {pos}')
        elif status == _TRUNCATED:
            raise McapError(f'{name}: record at byte {pos} runs past the end of the file '
                            '(truncated?)')
        else:
            raise McapError(f'{name}: record at byte {pos} is malformed (too short for its '
                            'fields, or a chunk inside a chunk)')
    taken = out[:, :n]
    found = {}
    for k, topic in enumerate(wanted):
        rows = taken[:, taken[_TOPIC] == k]
        found[topic] = TopicMessages(buf, rows[_LOG].copy(), rows[_ORDER].copy(),
                                     rows[_OFFSET].copy(), rows[_LENGTH].copy())
    return found, counter


def scan(files: Sequence[str | os.PathLike[str]],
         topics: Iterable[str]) -> list[dict[str, TopicMessages]] | None:
    """Find the messages of topics in the MCAP files: per file, per topic, in file order.

    The files are memory-mapped, not read: a message's bytes stay in the page cache until
    decoded. The records are walked by compiled code (:func:`_walk`), which returns here for
    what needs Python (a channel's topic, more room). Across files and chunks the messages
    come in file order; :func:`merge_order` gives rosbags' (log time, then file order).

    Returns None when a chunk is compressed (read those bags with rosbags).

    Raises:
        McapError: not an MCAP file, or a truncated or inconsistent one.
    """
    wanted = list(dict.fromkeys(topics))
    counter = 0
    out: list[dict[str, TopicMessages]] = []
    for f in files:
        with open(f, 'rb') as handle:
            try:
                mapped = mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ)
            except ValueError as err:  # an empty file
                raise McapError(f'{f}: not an MCAP file ({err})') from err
        if mapped[:len(MAGIC)] != MAGIC:
            raise McapError(f'{f}: not an MCAP file')
        found, counter = _scan_file(str(f), mapped, wanted, counter)
        if found is None:
            return None
        out.append(found)
    return out


def merge_order(log_ns: npt.NDArray[np.int64],
                order: npt.NDArray[np.int64]) -> npt.NDArray[np.intp]:
    """Return the permutation into log-time order, ties in file order (as rosbags reads)."""
    return np.lexsort((order, log_ns))


def bag_files(path: str | os.PathLike[str]) -> list[Path] | None:
    """Return a rosbag2 bag's MCAP files from its metadata.yaml; None if not plain MCAP.

    None for sqlite3 storage, file-level compression or a missing or unreadable metadata file.
    """
    import yaml
    meta = Path(path) / 'metadata.yaml'
    try:
        info = yaml.safe_load(meta.read_text())['rosbag2_bagfile_information']
        if info.get('storage_identifier') != 'mcap' or info.get('compression_format'):
            return None
        return [Path(path) / f for f in info['relative_file_paths']]
    except (OSError, KeyError, TypeError, yaml.YAMLError):
        return None
