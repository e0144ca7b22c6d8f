"""A sequential scan of uncompressed MCAP files for the serialized messages of some topics.

rosbags' reader yields one message at a time through a chain of generators, which costs more
than decoding the few fields the evaluation needs; this scan walks the records of each file
once (MCAP format v0, https://mcap.dev/spec) and hands back, per topic, the log times and the
bytes. It handles what rosbag2 and rosbags write: Schema, Channel and Message records at the top
level or inside Chunks; a Chunk whose compression is not '' makes :func:`scan` return None (the
caller then reads with rosbags, which reads compressed bags where its decompressor is
installed). Ordered by log time, ties in file order (:func:`merge_order`), the messages are
what rosbags yields, in its order (a test compares the two on every shipped bag).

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

#: What the record walk reads from: a memory-mapped file or bytes.
Buffer = Union[mmap.mmap, bytes]

MAGIC = b'\x89MCAP0\r\n'
_OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK, _OP_DATA_END = 0x04, 0x05, 0x06, 0x0F
_RECORD = struct.Struct('<BQ')
_U16 = struct.Struct('<H')
_U32 = struct.Struct('<I')
_MESSAGE = struct.Struct('<HIQ')  # channel_id, sequence, log_time
_CHUNK_HEAD = 8 + 8 + 8 + 4  # start, end, uncompressed size, crc


class McapError(ValueError):
    """The file is not an MCAP file this scan understands (the message says why)."""


@dataclasses.dataclass
class TopicMessages:
    """One topic's messages in one file: log times (ns), file order, where their bytes are.

    ``buffer`` is the whole file (memory-mapped, read-only), message k's serialized bytes are
    ``buffer[offsets[k]:offsets[k] + lengths[k]]``.
    """

    buffer: npt.NDArray[np.uint8]
    log_ns: list[int] = dataclasses.field(default_factory=list)
    order: list[int] = dataclasses.field(default_factory=list)
    offsets: list[int] = dataclasses.field(default_factory=list)
    lengths: list[int] = dataclasses.field(default_factory=list)

    @property
    def data(self) -> list[bytes]:
        """Return the messages' bytes (copies; for tests and small bags)."""
        return [self.buffer[o:o + n].tobytes() for o, n in zip(self.offsets, self.lengths)]


def _string(buf: Buffer, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise McapError('string runs past its record')
    return bytes(buf[pos + 4:end]).decode(), end


def _records(buf: Buffer, start: int, end: int, channels: dict[int, str | None],
             wanted: dict[str, TopicMessages], counter: list[int]) -> bool:
    """Walk the records in buf[start:end]; False when a chunk is compressed."""
    pos = start
    unpack_record, unpack_message = _RECORD.unpack_from, _MESSAGE.unpack_from
    while pos + 9 <= end:
        op, length = unpack_record(buf, pos)
        body = pos + 9
        pos = body + length
        if pos > end:
            raise McapError('record runs past the end of the file (truncated?)')
        if op == _OP_MESSAGE:
            channel, _, log_ns = unpack_message(buf, body)
            counter[0] += 1
            topic = channels.get(channel)
            if topic is None:
                if channel not in channels:
                    raise McapError(f'message on unknown channel {channel}')
                continue
            out = wanted[topic]
            out.log_ns.append(log_ns)
            out.order.append(counter[0])
            out.offsets.append(body + 22)
            out.lengths.append(pos - body - 22)
        elif op == _OP_CHUNK:
            compression, rec = _string(buf, body + _CHUNK_HEAD)
            if compression:
                return False
            (size,) = struct.unpack_from('<Q', buf, rec)
            if not _records(buf, rec + 8, rec + 8 + size, channels, wanted, counter):
                return False
        elif op == _OP_CHANNEL:
            (cid,) = _U16.unpack_from(buf, body)
            topic, _ = _string(buf, body + 4)
            channels[cid] = topic if topic in wanted else None
        elif op == _OP_DATA_END:
            break
    return True


def scan(files: Sequence[str | os.PathLike[str]],
         topics: Iterable[str]) -> list[dict[str, TopicMessages]] | None:
    """Find the messages of topics in the MCAP files: per file, per topic, in file order.

    The files are memory-mapped, not read: a message's bytes stay in the page cache until
    decoded. Across files and chunks the messages come in file order; :func:`merge_order`
    gives rosbags' (log time, then file order).

    Returns None when a chunk is compressed (read those bags with rosbags).

    Raises:
        McapError: not an MCAP file, or a truncated or inconsistent one.
    """
    wanted = list(topics)
    counter = [0]
    out: list[dict[str, TopicMessages]] = []
    for f in files:
        with open(f, 'rb') as handle:
            try:
                mapped = mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ)
            except ValueError as err:  # an empty file
                raise McapError(f'{f}: not an MCAP file ({err})') from err
        if mapped[:len(MAGIC)] != MAGIC:
            raise McapError(f'{f}: not an MCAP file')
        base = np.frombuffer(mapped, dtype=np.uint8)
        found = {t: TopicMessages(base) for t in wanted}
        channels: dict[int, str | None] = {}
        if not _records(mapped, len(MAGIC), len(mapped), channels, found, counter):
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
