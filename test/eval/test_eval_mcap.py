"""The MCAP scan reads what rosbags reads, in the same order; other bags go through rosbags."""
from __future__ import annotations

import dataclasses
from pathlib import Path
import shutil

import numpy as np
import pytest
from relloc_ros.core.config import MeasurementModel
from relloc_ros.core.errors import BagError
from relloc_ros.eval import mcap
from relloc_ros.eval.bag_eval import load_bag
from relloc_ros.eval.bags import BagReader

BAGS = Path(__file__).resolve().parents[2] / 'bags'


@pytest.mark.parametrize('bag', ['permanent', 'non_permanent'])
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
