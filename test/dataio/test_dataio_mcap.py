"""The MCAP scan reads what rosbags reads, in the same order; other bags go through rosbags."""
from __future__ import annotations

import dataclasses
from pathlib import Path
import shutil
import struct

import numpy as np
import pytest
from relloc_ros.core.config import MeasurementModel
from relloc_ros.core.errors import BagError
from relloc_ros.dataio import mcap
from relloc_ros.dataio.bags import BagReader
from relloc_ros.eval.bag_eval import load_bag

BAGS = Path(__file__).resolve().parents[2] / 'bags'


@pytest.mark.parametrize('bag', ['permanent', 'non_permanent', 'team'])
def test_scan_yields_what_rosbags_yields_in_the_same_order(bag: str) -> None:
    with BagReader(BAGS / bag) as reader:
        topics = list(reader.info().topics)
        ref = [(topic, t, bytes(data)) for topic, _, t, data in reader.raw()]
    files = mcap.bag_files(BAGS / bag)
    assert files is not None
    scanned = mcap.scan(files, topics)
    assert scanned is not None
    rows = sorted(((t, o, topic, d) for found in scanned for topic, m in found.items()
                   for t, o, d in zip(m.log_ns, m.order, m.data)), key=lambda r: r[:2])
    assert [(topic, t, d) for t, _, topic, d in rows] == ref


def _sqlite_copy(src: Path, dst: Path) -> None:
    """Write the bag src again with rosbags' sqlite3 storage."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    with BagReader(src) as reader:
        conns = {c.topic: c for c in reader._reader.connections}
        rows = list(reader.raw())
    writer = Writer(dst, version=9, storage_plugin=StoragePlugin.SQLITE3)
    writer.open()
    out = {t: writer.add_connection(t, c.msgtype, typestore=reader.store)
           for t, c in conns.items()}
    for topic, _, t, data in rows:
        writer.write(out[topic], t, data)
    writer.close()


def test_sqlite3_bags_are_read_through_rosbags_with_the_same_result(tmp_path: Path) -> None:
    _sqlite_copy(BAGS / 'permanent', tmp_path / 'sq')
    assert mcap.bag_files(tmp_path / 'sq') is None
    for model in (MeasurementModel.RANGE_BEARING, MeasurementModel.POSITION):
        a, b = load_bag(BAGS / 'permanent', model), load_bag(tmp_path / 'sq', model)
        for f in dataclasses.fields(a.inputs):
            if f.name != 'model':
                np.testing.assert_array_equal(getattr(a.inputs, f.name),
                                              getattr(b.inputs, f.name))
        np.testing.assert_array_equal(a.truth, b.truth)
        assert a.messages == b.messages


def test_truncated_mcap_is_a_bag_error(tmp_path: Path) -> None:
    bag = tmp_path / 'cut'
    shutil.copytree(BAGS / 'permanent', bag)
    f = bag / 'permanent.mcap'
    f.write_bytes(f.read_bytes()[:len(f.read_bytes()) // 2])
    with pytest.raises(BagError, match='cut'):
        load_bag(bag, MeasurementModel.RANGE_BEARING)


def test_not_an_mcap_file_is_refused(tmp_path: Path) -> None:
    f = tmp_path / 'x.mcap'
    f.write_bytes(b'not an mcap file at all')
    with pytest.raises(mcap.McapError, match='not an MCAP file'):
        mcap.scan([f], ['/local/odom'])


# --- hand-made MCAP files: the record walk's cases (https://mcap.dev/spec) -----------------

def _record(op: int, content: bytes) -> bytes:
    return struct.pack('<BQ', op, len(content)) + content


def _string(s: str) -> bytes:
    return struct.pack('<I', len(s)) + s.encode()


def _channel(cid: int, topic: str) -> bytes:
    # id, schema id, topic, message encoding, metadata (an empty map)
    return _record(0x04, struct.pack('<HH', cid, 0) + _string(topic) + _string('cdr')
                   + struct.pack('<I', 0))


def _message(cid: int, log_ns: int, data: bytes) -> bytes:
    # channel id, sequence, log time, publish time, data
    return _record(0x05, struct.pack('<HIQQ', cid, 0, log_ns, log_ns) + data)


def _chunk(records: bytes, compression: str = '') -> bytes:
    # start, end, uncompressed size, crc, compression, records
    return _record(0x06, struct.pack('<QQQI', 0, 0, len(records), 0) + _string(compression)
                   + struct.pack('<Q', len(records)) + records)


def _mcap(tmp_path: Path, *records: bytes) -> Path:
    f = tmp_path / 'hand.mcap'
    header = _record(0x01, _string('ros2') + _string(''))
    f.write_bytes(mcap.MAGIC + header + b''.join(records)
                  + _record(0x0F, struct.pack('<I', 0)) + mcap.MAGIC)
    return f


def _rows(found: dict[str, mcap.TopicMessages]) -> dict[str, list[tuple[int, int, bytes]]]:
    return {t: list(zip(m.log_ns.tolist(), m.order.tolist(), m.data)) for t, m in found.items()}


def test_the_walk_reads_top_level_and_chunked_records_counting_every_message(
        tmp_path: Path) -> None:
    f = _mcap(tmp_path, _channel(1, '/a'), _channel(2, '/b'), _message(1, 30, b'one'),
              _message(2, 10, b'skipped'),
              _chunk(_channel(3, '/c') + _message(3, 20, b'two') + _message(1, 40, b'three')),
              _message(3, 50, b''))
    (found,) = mcap.scan([f], ['/a', '/c', '/absent'])
    assert _rows(found) == {'/a': [(30, 1, b'one'), (40, 4, b'three')],
                            '/c': [(20, 3, b'two'), (50, 5, b'')], '/absent': []}
    for m in found.values():
        assert all(a.dtype == np.int64 for a in (m.log_ns, m.order, m.offsets, m.lengths))
    # file order continues across files
    second = tmp_path / 'second'
    second.mkdir()
    g = _mcap(second, _channel(7, '/a'), _message(7, 5, b'four'))
    assert _rows(mcap.scan([f, g], ['/a'])[1]) == {'/a': [(5, 6, b'four')]}


def test_the_walk_makes_room_as_it_goes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    messages = [_message(1 + k % 2, k, k.to_bytes(4, 'little')) for k in range(3000)]
    f = _mcap(tmp_path, _channel(1, '/a'), _channel(2, '/b'), *messages[:1000],
              _chunk(b''.join(messages[1000:])))
    expected = _rows(mcap.scan([f], ['/a', '/b'])[0])
    assert len(expected['/a']) == len(expected['/b']) == 1500
    monkeypatch.setattr(mcap, '_COLUMNS_PER_BYTE', 0.0)  # from 1024 columns, doubled twice
    assert _rows(mcap.scan([f], ['/a', '/b'])[0]) == expected


def test_a_compressed_chunk_leaves_the_bag_to_rosbags(tmp_path: Path) -> None:
    f = _mcap(tmp_path, _channel(1, '/a'), _message(1, 1, b'x'),
              _chunk(_message(1, 2, b'y'), compression='zstd'))
    assert mcap.scan([f], ['/a']) is None


@pytest.mark.parametrize('records, message', [
    ((_message(4, 1, b'x'),), 'message on unknown channel 4 at byte'),
    ((_channel(1, '/a'), _record(0x05, b'\x01\x00' + bytes(10))), 'malformed'),
    # a chunk whose records say they are longer than the chunk
    ((_record(0x06, struct.pack('<QQQI', 0, 0, 0, 0) + _string('') + struct.pack('<Q', 99)
              + _channel(1, '/a')),), 'runs past the end'),
    # a chunk inside a chunk
    ((_chunk(_chunk(_channel(1, '/a'))),), 'malformed'),
])
def test_inconsistent_records_are_errors(tmp_path: Path, records: tuple[bytes, ...],
                                         message: str) -> None:
    f = _mcap(tmp_path, *records)
    with pytest.raises(mcap.McapError, match=message):
        mcap.scan([f], ['/a'])


@pytest.mark.parametrize('chunked, cut', [(False, 3), (True, 3), (True, 60), (True, 100)])
def test_a_file_cut_through_a_record_is_an_error(tmp_path: Path, chunked: bool,
                                                 cut: int) -> None:
    """The file ends inside a message, or a chunk (in its message, or in its header)."""
    message = _message(1, 1, b'x' * 40)
    data = mcap.MAGIC + _channel(1, '/a') + (_chunk(message) if chunked else message)
    f = tmp_path / 'cut.mcap'
    f.write_bytes(data[:-cut])
    with pytest.raises(mcap.McapError, match='runs past the end of the file'):
        mcap.scan([f], ['/a'])
