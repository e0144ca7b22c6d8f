"""UTIAS MRCLAM: the parser and pair converter (``relloc mrclam``) and the report.

The converter is checked on a small dataset carved at test time from Dataset 6 into tmp_path:
the 4 header lines and the rows of the first WINDOW_S seconds of every ``RobotN_*.dat`` and the
whole ``Barcodes.dat``, with the data's quirks injected (a misread barcode, a repeated odometry
stamp, a bearing given 2 pi too large, robot CUT_ROBOT's files ending after CUT_S seconds), and
a copy of it without any ``RobotN_Groundtruth.dat``. Every expected value is computed here from
the carved text files, independently of relloc_ros.studies.mrclam.

Then one pair of Dataset 6 end to end (``relloc mrclam`` + ``relloc eval``) and the 20-pair
report (``relloc mrclam-report``), against the figures in mrclam_tolerances.yaml beside this
file. The data come from shared/data/mrclam beside the repository; the
tests skip when it is absent and never copy it into the project.
"""
from __future__ import annotations

import contextlib
import csv
from decimal import Decimal
import io
import json
import math
from pathlib import Path
import shutil
import statistics

import numpy as np
import pytest
from relloc_ros import cli
from relloc_ros.core.config import EstimatorConfig
from relloc_ros.dataio import conversions
from relloc_ros.dataio.bags import BagReader, TOPIC_TYPES
from relloc_ros.dataio.paramsfile import node_parameters, without_ros_parameters
from relloc_ros.estimator.consistency import Verdict
from relloc_ros.eval.bag_eval import run_self_check
from relloc_ros.eval.replay import replay
from relloc_ros.studies.mrclam import (load_dataset, misread_count, pair, relative_truth,
                                       RobotData)
from relloc_ros.studies.mrclam_report import (after_sighting_mask, agreement, COLUMNS,
                                              evaluate_pair, nees_verdict, pair_inputs,
                                              PairCheck, sample_times)
import yaml

ROOT = Path(__file__).resolve().parents[2]
MRCLAM = Path(__file__).resolve().parents[3] / 'shared' / 'data' / 'mrclam'
D6 = MRCLAM / 'MRCLAM_Dataset6'
PARAMS = ROOT / 'config' / 'mrclam.yaml'
TOLERANCES = yaml.safe_load(Path(__file__).with_name('mrclam_tolerances.yaml').read_text())

ROBOTS = (1, 2, 3, 4, 5)
KINDS = ('Odometry', 'Measurement', 'Groundtruth')
#: Seconds of every file kept in the carved fixture, from the earliest row of any robot file.
WINDOW_S = 60
#: The robot whose files end early, and after how many seconds.
CUT_ROBOT, CUT_S = 4, 30
#: The pair checked on the fixture: in the first minute 5 sees 3 60 times, 3 sees 5 51 times.
OBSERVER, TARGET = 5, 3
#: A barcode in no Barcodes.dat (Dataset 6's own misreads are 43, 34 and 50).
MISREAD_BARCODE = 99
#: Unused barcodes the relabelled fixture gives the observer and the target.
RELABEL = {OBSERVER: 78, TARGET: 77}
TRUTH_TOPIC = '/ground_truth/relative_pose'
INPUT_TOPICS = ('/local/odom', '/target/odom', '/range_bearing', '/target/range_bearing')
NS = 10**9

needs_d6 = pytest.mark.skipif(not (D6 / 'Barcodes.dat').is_file(),
                              reason=f'MRCLAM Dataset 6 not found at {D6}')


# --- reading the text files independently of the parser ---

def _ns(text: str) -> int:
    """Epoch seconds as written in the file (ms resolution) to int ns, exactly."""
    return int(Decimal(text) * NS)


def _wrap(angle: float) -> float:
    """Wrap to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def _split(path: Path) -> tuple[list[str], list[str]]:
    """Return a .dat file's 4 header lines and its data lines (each with its line end)."""
    lines = path.read_text().splitlines(keepends=True)
    assert all(line.startswith('#') for line in lines[:4]), path
    rows = [line for line in lines[4:] if line.strip()]
    assert not any(line.startswith('#') for line in rows), path
    return lines[:4], rows


def _fields(path: Path) -> list[list[str]]:
    """Return the data rows of a .dat file, split into their fields (text)."""
    return [row.split() for row in _split(path)[1]]


def _row(*fields: str) -> str:
    """Format a data line as the dataset does: 'space TAB space' between fields."""
    return ' \t '.join(fields) + ' \n'


def _barcodes(root: Path) -> dict[int, int]:
    """Subject -> barcode, from Barcodes.dat."""
    return {int(s): int(b) for s, b in _fields(root / 'Barcodes.dat')}


def _robot_file(root: Path, n: int, kind: str) -> list[list[str]]:
    return _fields(root / f'Robot{n}_{kind}.dat')


def _sightings(root: Path, observer: int, target: int) -> list[list[str]]:
    """Return the observer's measurement rows holding the target's barcode (Barcodes.dat)."""
    barcode = _barcodes(root)[target]
    return [f for f in _robot_file(root, observer, 'Measurement') if int(f[1]) == barcode]


def _truth_count(root: Path, observer: int, target: int) -> int:
    """Observer Vicon stamps inside the target's track (the carved tracks have no gaps)."""
    local = [_ns(f[0]) for f in _robot_file(root, observer, 'Groundtruth')]
    other = [_ns(f[0]) for f in _robot_file(root, target, 'Groundtruth')]
    for track in (local, other):
        assert max(np.diff(track)) < 0.5 * NS  # no gap the converter would refuse to bridge
    return sum(other[0] <= t <= other[-1] for t in local)


# --- the fixtures: Dataset 6 carved into tmp_path ---

def _carve(out: Path) -> Path:
    """Write the first WINDOW_S s of Dataset 6 with injected quirks into out (module doc)."""
    out.mkdir(parents=True)
    shutil.copyfile(D6 / 'Barcodes.dat', out / 'Barcodes.dat')
    files = {(n, kind): _split(D6 / f'Robot{n}_{kind}.dat') for n in ROBOTS for kind in KINDS}
    t0 = min(Decimal(rows[0].split()[0]) for _, rows in files.values())
    target_barcode = _barcodes(D6)[TARGET]
    for (n, kind), (header, rows) in files.items():
        end = t0 + (CUT_S if n == CUT_ROBOT else WINDOW_S)
        keep = [row for row in rows if Decimal(row.split()[0]) < end]
        if (n, kind) == (OBSERVER, 'Odometry'):
            # A second sample at the 101st row's stamp, with other values.
            keep.insert(101, _row(keep[100].split()[0], '0.123', '-0.456'))
        if (n, kind) == (OBSERVER, 'Measurement'):
            keep.insert(11, _row(keep[10].split()[0], f'{MISREAD_BARCODE:3d}', '2.500',
                                 '0.100'))
            # The second sighting of the target, its bearing 2 pi too large.
            k = [i for i, row in enumerate(keep) if int(row.split()[1]) == target_barcode][1]
            t, barcode, r, b = keep[k].split()
            keep[k] = _row(t, barcode, r, f'{float(b) + 2.0 * math.pi:.3f}')
        (out / f'Robot{n}_{kind}.dat').write_text(''.join(header + keep))
    return out


@pytest.fixture(scope='module')
def carved(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Give the carved Dataset 6 fixture (module doc)."""
    if not (D6 / 'Barcodes.dat').is_file():
        pytest.skip(f'MRCLAM Dataset 6 not found at {D6}')
    return _carve(tmp_path_factory.mktemp('mrclam') / 'MRCLAM_carved')


@pytest.fixture(scope='module')
def no_truth(carved: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Give the carved fixture without any RobotN_Groundtruth.dat."""
    out = tmp_path_factory.mktemp('mrclam') / 'MRCLAM_no_truth'
    shutil.copytree(carved, out)
    for path in out.glob('Robot*_Groundtruth.dat'):
        path.unlink()
    return out


@pytest.fixture(scope='module')
def relabelled(carved: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Give the carved fixture with the observer and target under new barcodes (RELABEL)."""
    out = tmp_path_factory.mktemp('mrclam') / 'MRCLAM_relabelled'
    shutil.copytree(carved, out)
    old = _barcodes(carved)
    assert not set(RELABEL.values()) & set(old.values())
    change = {old[n]: new for n, new in RELABEL.items()}
    header, rows = _split(out / 'Barcodes.dat')
    rows = [_row(f'{int(s):3d}', f'{change.get(int(b), int(b)):3d}')
            for s, b in (row.split() for row in rows)]
    (out / 'Barcodes.dat').write_text(''.join(header + rows))
    for n in ROBOTS:
        path = out / f'Robot{n}_Measurement.dat'
        header, rows = _split(path)
        rows = [_row(t, f'{change.get(int(b), int(b)):3d}', r, a)
                for t, b, r, a in (row.split() for row in rows)]
        path.write_text(''.join(header + rows))
    return out


@pytest.fixture(scope='module')
def tolerances() -> dict:
    """Give the expected figures of the Dataset 6 tests (mrclam_tolerances.yaml)."""
    return TOLERANCES


def _main(*args: object) -> tuple[int, str, str]:
    """Run ``relloc ARGS`` in this process; return (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main([str(a) for a in args])
    return code, out.getvalue(), err.getvalue()


def _within(name: str, value: float, bounds: dict) -> None:
    assert value is not None and math.isfinite(value), (name, value)
    assert bounds.get('min', -math.inf) <= value <= bounds.get('max', math.inf), \
        f'{name} = {value} outside {bounds}'


# --- 1. the parser and the converter on the carved fixture ---

def test_load_dataset_parses_every_row(carved):
    ds = load_dataset(carved)
    assert ds.barcodes == _barcodes(carved)
    assert sorted(ds.robots) == list(ROBOTS)
    assert ds.has_ground_truth
    for n in ROBOTS:
        r = ds.robots[n]
        odom = _robot_file(carved, n, 'Odometry')
        meas = _robot_file(carved, n, 'Measurement')
        gt = _robot_file(carved, n, 'Groundtruth')
        assert r.odom_ns.tolist() == [_ns(f[0]) for f in odom]
        np.testing.assert_array_equal(r.odom, [[float(x) for x in f[1:]] for f in odom])
        assert r.meas_ns.tolist() == [_ns(f[0]) for f in meas]
        assert r.meas_barcode.tolist() == [int(f[1]) for f in meas]
        np.testing.assert_array_equal(r.meas, [[float(x) for x in f[2:]] for f in meas])
        assert r.truth_ns.tolist() == [_ns(f[0]) for f in gt]
        np.testing.assert_array_equal(r.truth, [[float(x) for x in f[1:]] for f in gt])
        # Repeated odometry stamps are kept (the injected one and Dataset 6's own).
        repeats = sum(a[0] == b[0] for a, b in zip(odom, odom[1:]))
        assert int(np.sum(np.diff(r.odom_ns) == 0)) == repeats
        if n == OBSERVER:
            assert repeats >= 1
    # Robot CUT_ROBOT's files end early; the others run on.
    ends = {n: max(int(ds.robots[n].odom_ns[-1]), int(ds.robots[n].meas_ns[-1]),
                   int(ds.robots[n].truth_ns[-1])) for n in ROBOTS}
    starts = min(int(ds.robots[n].truth_ns[0]) for n in ROBOTS)
    assert ends[CUT_ROBOT] - starts < CUT_S * NS
    assert all(ends[n] - starts > (WINDOW_S - 5) * NS for n in ROBOTS if n != CUT_ROBOT)


def test_misread_count(carved):
    known = set(_barcodes(carved).values())
    expected = {n: sum(int(f[1]) not in known for f in _robot_file(carved, n, 'Measurement'))
                for n in ROBOTS}
    assert expected[OBSERVER] >= 1  # the injected row
    ds = load_dataset(carved)
    assert misread_count(ds) == expected
    assert pair(ds, OBSERVER, TARGET).misreads == expected[OBSERVER] + expected[TARGET]


@pytest.mark.parametrize('fixture', ['carved', 'relabelled'])
def test_pair_takes_sightings_by_barcodes_dat(fixture, request):
    root = request.getfixturevalue(fixture)
    p = pair(load_dataset(root), OBSERVER, TARGET)
    assert (p.observer, p.target) == (OBSERVER, TARGET)
    for stamps, z, rows in ((p.sighting_ns, p.sightings, _sightings(root, OBSERVER, TARGET)),
                            (p.reciprocal_ns, p.reciprocal,
                             _sightings(root, TARGET, OBSERVER))):
        assert len(rows) > 10
        assert stamps.tolist() == [_ns(f[0]) for f in rows]
        assert z.shape == (len(rows), 3)
        np.testing.assert_array_equal(z[:, 0], [float(f[2]) for f in rows])
        np.testing.assert_allclose(z[:, 1], [_wrap(float(f[3])) for f in rows], rtol=0,
                                   atol=1e-12)
        assert np.all((-math.pi <= z[:, 1]) & (z[:, 1] < math.pi))
        np.testing.assert_array_equal(z[:, 2], 0.0)
    # The injected bearing, 2 pi too large, comes out as the original (3 decimals written).
    raw = [float(f[3]) for f in _sightings(root, OBSERVER, TARGET)]
    k = int(np.argmax(raw))
    assert raw[k] > math.pi
    assert abs(p.sightings[k, 1] - (raw[k] - 2.0 * math.pi)) < 1e-12
    for stamps, twist, n in ((p.local_ns, p.local_twist, OBSERVER),
                             (p.target_ns, p.target_twist, TARGET)):
        rows = _robot_file(root, n, 'Odometry')
        assert stamps.tolist() == [_ns(f[0]) for f in rows]
        np.testing.assert_array_equal(
            twist, [[float(f[1]), 0.0, 0.0, float(f[2])] for f in rows])


def _pose(row: list[str]) -> tuple[int, float, float, float]:
    return _ns(row[0]), float(row[1]), float(row[2]), float(row[3])


def _relative(local: tuple[float, float, float], target: tuple[float, float, float]) -> list:
    """Pose of the target in the local frame: R(-yaw_L) (p_I - p_L), wrap(yaw_I - yaw_L)."""
    (xl, yl, al), (xi, yi, ai) = local, target
    c, s = math.cos(al), math.sin(al)
    dx, dy = xi - xl, yi - yl
    return [c * dx + s * dy, -s * dx + c * dy, 0.0, _wrap(ai - al)]


def test_relative_truth_by_hand(carved):
    ds = load_dataset(carved)
    p = pair(ds, OBSERVER, TARGET)
    assert p.truth_ns.size == _truth_count(carved, OBSERVER, TARGET)
    truth = dict(zip(p.truth_ns.tolist(), p.truth))
    local = {t: (x, y, a) for t, x, y, a in map(_pose, _robot_file(carved, OBSERVER,
                                                                   'Groundtruth'))}
    other = [_pose(f) for f in _robot_file(carved, TARGET, 'Groundtruth')]
    other_at = {t: (x, y, a) for t, x, y, a in other}
    # A stamp both tracks hold: no interpolation.
    common = sorted(set(local) & set(other_at))
    assert common
    t = common[len(common) // 2]
    np.testing.assert_allclose(truth[t], _relative(local[t], other_at[t]), rtol=0, atol=1e-12)
    # Stamps of the observer's between two of the target's: the target's pose interpolated
    # linearly, its yaw along the shortest arc.
    checked = 0
    for (ta, xa, ya, aa), (tb, xb, yb, ab) in zip(other[100::300], other[101::300]):
        for t in (t for t in local if ta < t < tb):
            f = (t - ta) / (tb - ta)
            pose = (xa + f * (xb - xa), ya + f * (yb - ya), aa + f * _wrap(ab - aa))
            np.testing.assert_allclose(truth[t], _relative(local[t], pose), rtol=0, atol=1e-9)
            checked += 1
    assert checked >= 3
    # The robot whose files end early: its relative pose ends with its track.
    cut = pair(ds, OBSERVER, CUT_ROBOT)
    assert 0 < cut.truth_ns.size == _truth_count(carved, OBSERVER, CUT_ROBOT)
    assert cut.truth_ns[-1] <= ds.robots[CUT_ROBOT].truth_ns[-1]


def _track(stamps: list[int], poses: list[tuple[float, float, float]]) -> RobotData:
    empty = np.zeros(0, dtype=np.int64)
    return RobotData(empty, np.zeros((0, 2)), empty, empty, np.zeros((0, 2)),
                     np.array(stamps, dtype=np.int64), np.array(poses, dtype=np.float64))


def test_relative_truth_across_the_seam_and_gaps():
    # The observer stands at (1, 0) facing +y; the target moves from (0, 0) to (2, 2) in 0.1 s
    # while its yaw turns from 3.1 to -3.1 rad, the short way (through pi), then waits 0.9 s.
    local = _track([0, NS // 20, NS // 10, NS // 2], [(1.0, 0.0, math.pi / 2)] * 4)
    target = _track([0, NS // 10, NS], [(0.0, 0.0, 3.1), (2.0, 2.0, -3.1), (2.0, 2.0, -3.1)])
    stamps, rel = relative_truth(local, target)
    # At 0.5 s the target's track has a 0.9 s gap (> MAX_TRUTH_GAP_S): not bridged.
    assert stamps.tolist() == [0, NS // 20, NS // 10]
    np.testing.assert_allclose(rel[0], _relative((1.0, 0.0, math.pi / 2), (0.0, 0.0, 3.1)),
                               atol=1e-12)
    # Midway: at (1, 1), yaw pi, i.e. 1 m ahead of the observer, turned by pi / 2.
    np.testing.assert_allclose(rel[1], [1.0, 0.0, 0.0, math.pi / 2], atol=1e-12)
    assert relative_truth(local, _track([0], [(0.0, 0.0, 0.0)]))[0].size == 0


def test_cli_mrclam_writes_the_contract_bag(carved, tmp_path):
    out = tmp_path / 'bag'
    code, stdout, stderr = _main('mrclam', carved, out, '--observer', OBSERVER,
                                 '--target', TARGET)
    assert code == 0, stderr
    known = set(_barcodes(carved).values())
    misreads = sum(int(f[1]) not in known for n in (OBSERVER, TARGET)
                   for f in _robot_file(carved, n, 'Measurement'))
    assert 'with ground truth' in stdout and f'{misreads} misread' in stdout, stdout
    odom = {'/local/odom': _robot_file(carved, OBSERVER, 'Odometry'),
            '/target/odom': _robot_file(carved, TARGET, 'Odometry')}
    rb = {'/range_bearing': _sightings(carved, OBSERVER, TARGET),
          '/target/range_bearing': _sightings(carved, TARGET, OBSERVER)}
    counts = {topic: len(rows) for topic, rows in {**odom, **rb}.items()}
    counts[TRUTH_TOPIC] = _truth_count(carved, OBSERVER, TARGET)
    with BagReader(out) as reader:
        info = reader.info()
        messages = list(reader.messages())
    assert info.topics == {topic: (TOPIC_TYPES[topic], n) for topic, n in counts.items()}
    assert info.message_count == len(messages) == sum(counts.values())
    by_topic: dict[str, list] = {topic: [] for topic in counts}
    for topic, log_ns, msg in messages:
        stamp = conversions.stamp_to_ns(msg.header.stamp)
        assert stamp == log_ns and stamp % 1_000_000 == 0, (topic, log_ns, stamp)
        by_topic[topic].append(msg)
    assert [t for _, t, _ in messages] == sorted(t for _, t, _ in messages)
    for topic, rows in odom.items():
        msgs = by_topic[topic]
        assert [conversions.stamp_to_ns(m.header.stamp) for m in msgs] == \
            [_ns(f[0]) for f in rows]
        # Twists (v, 0, 0, w), in file order (so both samples at a repeated stamp).
        got = [conversions.odometry_twist(m) for m in msgs]
        np.testing.assert_array_equal([tw for _, tw, _ in got],
                                      [[float(f[1]), 0.0, 0.0, float(f[2])] for f in rows])
        assert all(var is None for _, _, var in got)  # MRCLAM gives no covariance
    local_stamps = [conversions.stamp_to_ns(m.header.stamp) for m in by_topic['/local/odom']]
    assert len(set(local_stamps)) < len(local_stamps)  # the repeated stamps are all there
    for topic, rows in rb.items():
        got = [conversions.range_bearing(m) for m in by_topic[topic]]
        assert [s for s, _, _ in got] == [_ns(f[0]) for f in rows]
        np.testing.assert_allclose([z for _, z, _ in got],
                                   [[float(f[2]), _wrap(float(f[3])), 0.0] for f in rows],
                                   rtol=0, atol=1e-12)
        frame = f'robot{OBSERVER if topic == "/range_bearing" else TARGET}'
        assert {f for _, _, f in got} == {frame}
    p = pair(load_dataset(carved), OBSERVER, TARGET)
    poses = [conversions.pose_from_msg(m) for m in by_topic[TRUTH_TOPIC]]
    assert [s for s, _ in poses] == p.truth_ns.tolist()
    np.testing.assert_allclose([x for _, x in poses], p.truth, rtol=0, atol=1e-9)


def test_no_ground_truth(no_truth, tmp_path):
    assert not load_dataset(no_truth).has_ground_truth
    out = tmp_path / 'bag'
    code, stdout, stderr = _main('mrclam', no_truth, out, '--observer', OBSERVER,
                                 '--target', TARGET)
    assert code == 0, stderr
    assert 'without ground truth' in stdout, stdout
    with BagReader(out) as reader:
        topics = reader.info().topics
    assert set(topics) == set(INPUT_TOPICS)
    code, stdout, stderr = _main('eval', out, '--params-file', PARAMS, '--filter', 'configured')
    assert code == 0, stderr
    assert 'no /ground_truth/relative_pose in the bag: nothing to score against' in stdout
    code, stdout, stderr = _main('eval', out, '--params-file', PARAMS, '--filter', 'configured',
                                 '--json')
    assert code == 0, stderr
    result = json.loads(stdout)
    assert result['has_ground_truth'] is False
    (figures,) = [r for r in result.values() if isinstance(r, dict)]
    assert figures['position_rmse_m'] is None and figures['nees_mean'] is None
    assert figures['updates'] > 0


def _check_error(args: list[object], out: Path, command: str, *words: str) -> None:
    code, stdout, stderr = _main(*args)
    assert code == 2, (code, stdout, stderr)
    assert stderr.startswith(f'relloc {command}: error: '), stderr
    assert 'Traceback' not in stderr and stderr.count('\n') == 1, stderr
    for word in words:
        assert word in stderr, stderr
    assert not out.exists()


@pytest.mark.parametrize('observer, target, words', [
    (6, 1, ('observer', 'robot 6')),
    (OBSERVER, 0, ('target', 'robot 0')),
    (TARGET, TARGET, ('different',)),
])
def test_mrclam_bad_robots(carved, tmp_path, observer, target, words):
    out = tmp_path / 'bag'
    _check_error(['mrclam', carved, out, '--observer', observer, '--target', target], out,
                 'mrclam', *words)


def test_mrclam_not_a_dataset(carved, tmp_path):
    out = tmp_path / 'bag'
    (tmp_path / 'empty').mkdir()
    for path in (tmp_path / 'empty', tmp_path / 'missing'):
        _check_error(['mrclam', path, out, '--observer', 1, '--target', 2], out, 'mrclam',
                     str(path), 'not an MRCLAM dataset')
    partial = tmp_path / 'partial'
    shutil.copytree(carved, partial)
    (partial / 'Robot3_Odometry.dat').unlink()
    _check_error(['mrclam', partial, out, '--observer', 1, '--target', 2], out, 'mrclam',
                 'Robot3_Odometry.dat')


# --- 1b. the whole team on the carved fixture (relloc mrclam --team) ---

def _pair_bag(path: Path) -> dict[str, tuple[list[int], np.ndarray]]:
    """Read a pair bag's topics as (stamps, values): twists, sightings, truth poses."""
    out: dict[str, tuple[list[int], list]] = {}
    with BagReader(path) as reader:
        for topic, _, msg in reader.messages():
            if topic.endswith('odom'):
                stamp, value, _ = conversions.odometry_twist(msg)
            elif topic == TRUTH_TOPIC:
                stamp, value = conversions.pose_from_msg(msg)
            else:
                stamp, value, _ = conversions.range_bearing(msg)
            out.setdefault(topic, ([], []))
            out[topic][0].append(stamp)
            out[topic][1].append(value)
    return {t: (s, np.array(v)) for t, (s, v) in out.items()}


def test_cli_mrclam_team_is_every_pair_as_the_pair_converter_has_it(carved, tmp_path):
    from relloc_ros.dataio.teambag import read_team_bag
    out = tmp_path / 'team'
    code, stdout, stderr = _main('mrclam', carved, out, '--team')
    assert code == 0, stderr
    rec = read_team_bag(out)
    names = tuple(f'robot{n}' for n in ROBOTS)
    assert rec.names == names
    pairs = [(a, b) for a in names for b in names if a != b]
    assert list(rec.sightings) == list(rec.truth) == pairs
    # what each robot's measurement rows are, from the text files: robots, landmarks, misreads
    barcodes = _barcodes(carved)
    robot_codes = {barcodes[n] for n in ROBOTS}
    kept = 0
    for n in ROBOTS:
        rows = [int(f[1]) for f in _robot_file(carved, n, 'Measurement')]
        robots = sum(b in robot_codes for b in rows)
        landmarks = sum(b in set(barcodes.values()) - robot_codes for b in rows)
        unknown = sum(b not in barcodes.values() for b in rows)
        assert robots + landmarks + unknown == len(rows)
        assert (f'  robot{n}: {robots} sightings of robots; dropped {landmarks} of landmarks, '
                f'{unknown} misread barcodes\n') in stdout, stdout
        assert sum(len(rec.sightings[(f'robot{n}', b)]) for b in names
                   if b != f'robot{n}') == robots
        kept += robots
        if n == OBSERVER:
            assert unknown >= 1 and landmarks > 0  # the injected misread; the landmarks seen
        odo = rec.odometry[f'robot{n}']
        assert odo.stamps_ns.tolist() == [_ns(f[0]) for f in _robot_file(carved, n, 'Odometry')]
        assert not odo.variance.any()
    assert f'{rec.message_count} messages ({kept} sightings' in stdout
    # the pairs (OBSERVER, TARGET) and (1, 2): the team bag holds what the pair bags hold
    seen = 0
    for observer, target in ((OBSERVER, TARGET), (1, 2)):
        bag = tmp_path / f'pair_{observer}_{target}'
        assert _main('mrclam', carved, bag, '--observer', observer, '--target', target)[0] == 0
        got = _pair_bag(bag)
        lo, ta = f'robot{observer}', f'robot{target}'
        for topic, series in (('/range_bearing', rec.sightings[(lo, ta)]),
                              ('/target/range_bearing', rec.sightings[(ta, lo)])):
            # (a pair bag has no topic of sightings never made)
            stamps, z = got.get(topic, ([], np.zeros((0, 3))))
            assert series.stamps_ns.tolist() == stamps
            np.testing.assert_array_equal(series.z, z)
            seen += len(stamps)
        stamps, poses = got[TRUTH_TOPIC]
        truth = rec.truth[(lo, ta)]
        assert truth.stamps_ns.tolist() == stamps and len(stamps) > 100
        np.testing.assert_array_equal(truth.pose, poses)
        for topic, name in (('/local/odom', lo), ('/target/odom', ta)):
            assert rec.odometry[name].stamps_ns.tolist() == got[topic][0]
            np.testing.assert_array_equal(rec.odometry[name].twist, got[topic][1])
    assert seen > 100
    # the robot whose files end early: its truth with everyone ends with its track
    cut = load_dataset(carved).robots[CUT_ROBOT].truth_ns[-1]
    for (a, b), series in rec.truth.items():
        assert len(series) > 0
        if f'robot{CUT_ROBOT}' in (a, b):
            assert series.stamps_ns[-1] <= cut


def test_cli_mrclam_team_without_ground_truth(no_truth, tmp_path):
    from relloc_ros.dataio.teambag import read_team_bag
    out = tmp_path / 'team'
    code, stdout, stderr = _main('mrclam', no_truth, out, '--team')
    assert code == 0, stderr
    assert 'without ground truth' in stdout, stdout
    rec = read_team_bag(out)
    assert len(rec.truth) == 20 and all(len(s) == 0 for s in rec.truth.values())
    assert sum(len(s) for s in rec.sightings.values()) > 0


@pytest.mark.parametrize('args, words', [
    (['--team', '--observer', '1'], ('--observer and --target: not with --team',)),
    ([], ('--observer and --target are required',)),
])
def test_mrclam_team_or_pair_options(carved, tmp_path, args, words):
    out = tmp_path / 'bag'
    _check_error(['mrclam', carved, out, *args], out, 'mrclam', *words)


# --- 2. one pair of Dataset 6 end to end ---

@needs_d6
def test_d6_pair_end_to_end(tmp_path, tolerances):
    expected = tolerances['pair_5_1']
    out = tmp_path / 'd6_5_1'
    code, stdout, stderr = _main('mrclam', D6, out, '--observer', 5, '--target', 1)
    assert code == 0, stderr
    code, stdout, stderr = _main('eval', out, '--params-file', PARAMS, '--filter', 'configured',
                                 '--json')
    assert code == 0, stderr
    result = json.loads(stdout)
    assert result['has_ground_truth'] is True
    (figures,) = [r for r in result.values() if isinstance(r, dict)]
    for name, bounds in expected.items():
        _within(name, figures[name], bounds)
    # The in-memory pair through the report's path: the same replay, the same local updates.
    config = EstimatorConfig.from_mapping(without_ros_parameters(node_parameters(PARAMS)))
    report_figures, _ = evaluate_pair(pair(load_dataset(D6), 5, 1), config)
    assert report_figures['used'] == figures['updates']


# --- 3. the 20-pair report on Dataset 6 ---

def _printed_medians(stdout: str) -> list[str]:
    """Return the cells of the printed medians row of the default configuration."""
    rows = [line for line in stdout.splitlines() if line.startswith('| default (mrclam.yaml)')]
    assert len(rows) == 1, stdout
    return [cell.strip() for cell in rows[0].strip('|').split('|')][1:]


@needs_d6
def test_d6_report(tmp_path, tolerances):
    out = tmp_path / 'report'
    code, stdout, stderr = _main('mrclam-report', D6, '--out', out)
    assert code == 0, stderr
    assert sorted(p.name for p in out.iterdir() if p.suffix != '.png') == \
        ['report.csv', 'report.md', 'self_check.csv', 'self_check.md']
    for which in ('best', 'worst'):
        (png,) = out.glob(f'{which}_pair_*.png')
        assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n', png
    text = (out / 'report.md').read_text()
    assert 'Medians' in text
    # Where the heading error right after a sighting comes from: within 5 s of a reciprocal
    # sighting the heading is known to a few degrees (measured 2.8 degrees, 1% of the mean
    # square, on 22% of the samples); the 5% of samples whose heading sigma is 30 degrees or
    # more carry 45% of it.
    (budget,) = [line for line in text.splitlines()
                 if line.startswith('| default (mrclam.yaml) |') and line.count('%') == 6]
    cells = [c.strip() for c in budget.strip('|').split('|')][1:]
    assert len(cells) == 9
    assert float(cells[5]) < 5.0 and float(cells[4].rstrip('%')) <= 5
    assert float(cells[1].rstrip('%')) >= 30 and float(cells[0].rstrip('%')) <= 10
    assert sum(float(cells[k].rstrip('%')) for k in (1, 4, 7)) == pytest.approx(100, abs=2)
    with open(out / 'report.csv', newline='') as f:
        table = list(csv.reader(f))
    assert table[0] == ['configuration', 'observer', 'target', *COLUMNS]
    assert len(COLUMNS) == 13
    rows = table[1:]
    assert len(rows) == 20
    assert {(int(r[1]), int(r[2])) for r in rows} == \
        {(a, b) for a in ROBOTS for b in ROBOTS if a != b}
    values = {c: [float(r[3 + k]) for r in rows] for k, c in enumerate(COLUMNS)}
    assert all(math.isfinite(v) for c in COLUMNS for v in values[c])
    medians = {c: statistics.median(values[c]) for c in COLUMNS}
    for name, bounds in tolerances['report_medians'].items():
        _within(name, medians[name], bounds)
    # The printed medians are those of the CSV (as formatted: 3, 3, 1, 3, 3, 1, 1, 2 decimals,
    # %, ints).
    cells = _printed_medians(stdout)
    assert len(cells) == len(COLUMNS)
    for c, cell, scale in zip(COLUMNS, cells, (1, 1, 1, 1, 1, 1, 1, 1, 100, 1, 1, 1, 1)):
        printed = float(cell.rstrip('%'))
        decimals = len(cell.rstrip('%').partition('.')[2])
        assert abs(printed - scale * medians[c]) <= 0.5 * 10.0 ** -decimals + 1e-9, (c, cell)
    # The self-check beside the NEES: per pair, the NEES verdict is the report's NEES after a
    # sighting against the band, and the printed agreement counts the pairs where they match.
    with open(out / 'self_check.csv', newline='') as f:
        checks = list(csv.DictReader(f))
    assert len(checks) == 20
    by_pair = {(int(r[1]), int(r[2])): float(r[3 + COLUMNS.index('nees_after')]) for r in rows}
    verdicts = {v.value for v in Verdict}
    for c in checks:
        nees = float(c['nees_after'])
        assert nees == pytest.approx(by_pair[(int(c['observer']), int(c['target']))], rel=1e-12)
        assert c['nees_verdict'] == ('overconfident' if nees > 4.5 else
                                     'underconfident' if nees < 1.5 else 'consistent')
        assert c['verdict'] in verdicts and c['nis_verdict'] in verdicts
        assert int(c['sightings']) > 0 and math.isfinite(float(c['nis_mean']))
        assert c['agrees'] == str(c['verdict'] == c['nees_verdict'])
    agree = sum(c['agrees'] == 'True' for c in checks)
    assert (f'self-check beside the NEES, default (mrclam.yaml): the same verdict on {agree} of '
            '20 pairs') in stdout
    assert f'on {agree} of 20 pairs' in (out / 'self_check.md').read_text()


def test_report_without_ground_truth_is_the_self_check(no_truth, tmp_path):
    out = tmp_path / 'report'
    code, stdout, stderr = _main('mrclam-report', no_truth, '--out', out)
    assert code == 0, stderr
    assert 'no ground truth' in stdout and 'self-check from its innovations alone' in stdout
    assert sorted(p.name for p in out.iterdir()) == ['self_check.csv', 'self_check.md']
    with open(out / 'self_check.csv', newline='') as f:
        checks = list(csv.DictReader(f))
    assert {(int(c['observer']), int(c['target'])) for c in checks} == \
        {(a, b) for a in ROBOTS for b in ROBOTS if a != b}
    # no truth, so no NEES and no agreement; the self-check of each pair as relloc eval has it
    assert all(c['nees_after'] == c['nees_verdict'] == c['agrees'] == '' for c in checks)
    config = EstimatorConfig.from_mapping(without_ros_parameters(node_parameters(PARAMS)))
    data = pair(load_dataset(no_truth), OBSERVER, TARGET)
    check = run_self_check(replay(pair_inputs(data), config, sample_times(data)), config)
    (row,) = [c for c in checks if (int(c['observer']), int(c['target'])) == (OBSERVER, TARGET)]
    assert int(row['sightings']) == check.sightings > 0
    assert float(row['nis_mean']) == pytest.approx(check.mean, rel=1e-12)
    assert row['verdict'] == check.verdict.value
    assert f'| {OBSERVER}->{TARGET} | {check.sightings} |' in stdout
    assert 'NEES' not in (out / 'self_check.md').read_text()
    # the team mode has nothing to score against
    out = tmp_path / 'team'
    _check_error(['mrclam-report', no_truth, '--team', '--out', out], out, 'mrclam-report',
                 'no ground truth', '--team')


def test_nees_verdict_and_agreement():
    assert nees_verdict(1.5) is nees_verdict(4.5) is Verdict.CONSISTENT
    assert nees_verdict(1.49) is Verdict.UNDERCONFIDENT
    assert nees_verdict(4.51) is Verdict.OVERCONFIDENT
    assert nees_verdict(math.nan) is Verdict.TOO_FEW
    over, cons, few = Verdict.OVERCONFIDENT, Verdict.CONSISTENT, Verdict.TOO_FEW

    def check(verdict: Verdict, nees: float | None) -> PairCheck:
        return PairCheck(10, 3.0, verdict, 0.0, verdict, verdict,
                         math.nan if nees is None else nees,
                         None if nees is None else nees_verdict(nees))
    checks = {(1, 2): check(over, 9.0), (1, 3): check(over, 3.0), (1, 4): check(few, 3.0),
              (1, 5): check(cons, None), (2, 1): check(cons, math.nan)}
    assert [c.agrees for c in checks.values()] == [True, False, None, None, None]
    assert agreement(checks) == (1, 2)


# --- 4. the after-sighting window, and the figures of one pair ---

def test_score_errors_by_hand():
    """RMS and mean over all samples, RMS and NEES over those within 1 s after a sighting."""
    from relloc_ros.studies.mrclam_report import score_errors
    stamps = np.array([0, 500, 1_500, 2_000], dtype=np.int64) * 1_000_000
    err = np.array([[3.0, 4.0, 9.0, 0.1], [0.0, 0.0, 0.0, -0.3], [1.0, 0.0, 0.0, 0.0],
                    [0.0, 2.0, 0.0, 0.2]])
    cov = np.tile(np.eye(4), (4, 1, 1))
    f = score_errors(stamps, err, cov, np.array([0, 1_900], dtype=np.int64) * 1_000_000)
    pos, head = np.array([5.0, 0.0, 1.0, 2.0]), np.array([0.1, 0.3, 0.0, 0.2])
    assert f['pos_all_m'] == pytest.approx(math.sqrt(30.0 / 4))
    assert f['pos_all_mean_m'] == pytest.approx(2.0)
    assert f['head_all_deg'] == pytest.approx(math.degrees(math.sqrt(np.mean(head ** 2))))
    assert f['head_all_mean_deg'] == pytest.approx(math.degrees(0.15))
    # samples 0, 1 (within 1 s of the sighting at 0) and 3 (0.1 s after the one at 1.9 s)
    after = [0, 1, 3]
    assert f['samples_after'] == 3
    assert f['pos_after_m'] == pytest.approx(math.sqrt(np.mean(pos[after] ** 2)))
    assert f['pos_after_median_m'] == pytest.approx(2.0)  # of 5, 0 and 2
    assert f['head_after_deg'] == pytest.approx(math.degrees(math.sqrt(np.mean(head[after] ** 2))))
    # NEES of (x, y, heading) with unit covariance: the z error is not scored
    nees = pos ** 2 + head ** 2
    assert f['nees_after'] == pytest.approx(np.mean(nees[after]))
    assert f['in95_after'] == pytest.approx(2 / 3)  # 25.01 is outside chi2(3) 95% = 7.81


def test_heading_budget_by_hand():
    """The phases by the heading sigma and the last reciprocal sighting; parts add to the RMS."""
    from relloc_ros.studies.mrclam_report import (budget_summary, heading_budget,
                                                  heading_phases, PHASES, score_errors)
    s = 1_000_000_000
    stamps = np.array([0, 1, 2, 3, 4, 10, 11], dtype=np.int64) * s
    sigma = np.radians([40.0, 30.5, 29.5, 5.0, 5.0, 5.0, 5.0])
    cov = np.tile(np.eye(4), (7, 1, 1))
    cov[:, 3, 3] = sigma ** 2
    reciprocal = np.array([2 * s + 1, 4 * s], dtype=np.int64)
    # 30 degrees or more: unknown, whatever else; within 5 s after a reciprocal sighting (the
    # one 1 ns after sample 2 is not before it): reciprocal; else own
    assert [PHASES[k] for k in heading_phases(stamps, cov, reciprocal)] == [
        'unknown', 'unknown', 'own', 'reciprocal', 'reciprocal', 'own', 'own']
    assert heading_phases(stamps, cov, np.zeros(0, dtype=np.int64)).tolist() == [0, 0, 2, 2, 2,
                                                                                 2, 2]
    err = np.zeros((7, 4))
    err[:, 3] = np.radians([10.0, 20.0, 3.0, 1.0, 2.0, 50.0, 4.0])
    sightings = np.array([0, 2 * s, 3 * s, 11 * s], dtype=np.int64)  # samples 5 is not after
    b = heading_budget(stamps, err, cov, sightings, reciprocal)
    # after: samples 0, 1, 2, 3, 4 (1 s after the one at 3 s) and 6
    assert b['unknown_fraction'] == pytest.approx(2 / 6)
    assert b['reciprocal_fraction'] == pytest.approx(2 / 6)
    assert b['own_fraction'] == pytest.approx(2 / 6)
    assert b['unknown_ms_deg2'] == pytest.approx((100 + 400) / 6)
    assert b['reciprocal_ms_deg2'] == pytest.approx((1 + 4) / 6)
    assert b['own_ms_deg2'] == pytest.approx((9 + 16) / 6)
    head_after = score_errors(stamps, err, cov, sightings)['head_after_deg']
    assert sum(b[f'{p}_ms_deg2'] for p in PHASES) == pytest.approx(head_after ** 2)
    # pooled with a pair that is all own, error 10: each pair weighs the same
    other = {'unknown_fraction': 0.0, 'unknown_ms_deg2': 0.0, 'reciprocal_fraction': 0.0,
             'reciprocal_ms_deg2': 0.0, 'own_fraction': 1.0, 'own_ms_deg2': 100.0}
    out = budget_summary([b, other, {k: math.nan for k in other}])
    total = (500 + 5 + 25) / 6 + 100
    assert out['unknown']['share'] == pytest.approx(500 / 6 / total)
    assert out['own']['fraction'] == pytest.approx((1 / 3 + 1) / 2)
    assert out['own']['rms_deg'] == pytest.approx(math.sqrt((25 / 6 + 100) / (1 / 3 + 1)))
    assert out['reciprocal']['rms_deg'] == pytest.approx(math.sqrt(2.5))
    assert sum(out[p]['share'] for p in PHASES) == pytest.approx(1.0)


def test_pairs_are_scored_from_the_first_own_sighting():
    """A filter started earlier (from the target's sightings) is scored on the same samples."""
    from relloc_ros.eval.replay import RunTrace
    from relloc_ros.studies.mrclam_report import from_first_sighting
    stamps = np.arange(6, dtype=np.int64) * 1_000_000_000
    est = np.arange(24, dtype=float).reshape(6, 4)
    tr = RunTrace(stamps, est, np.tile(np.eye(4), (6, 1, 1)), est + 1.0,
                  np.zeros(0, dtype=np.int64), np.zeros((0, 4, 3)), np.zeros(0), 0)
    kept = from_first_sighting(tr, np.array([4_000_000_000, 2_500_000_000], dtype=np.int64))
    assert kept.stamps_ns.tolist() == [3_000_000_000, 4_000_000_000, 5_000_000_000]
    np.testing.assert_array_equal(kept.estimate, est[3:])
    np.testing.assert_array_equal(kept.truth, est[3:] + 1.0)
    assert kept.covariance.shape == (3, 4, 4)
    assert from_first_sighting(tr, np.zeros(0, dtype=np.int64)) is tr


def test_after_sighting_mask():
    ms = 1_000_000
    sightings = np.array([10_000, 10_500, 20_000], dtype=np.int64) * ms
    stamps = np.array([5_000, 9_999, 10_000, 10_700, 11_500, 11_501, 19_999, 20_000, 21_000,
                       21_001, 30_000], dtype=np.int64) * ms
    # From a sighting's stamp (inclusive) to window_s after it (inclusive); the latest sighting
    # at or before the sample counts (10.5 s keeps 11.5 s inside).
    expected = [False, False, True, True, True, False, False, True, True, False, False]
    assert after_sighting_mask(stamps, sightings).tolist() == expected
    assert after_sighting_mask(stamps, sightings, 0.5).tolist() == \
        [False, False, True, True, False, False, False, True, False, False, False]
    # A zero window keeps the sighting stamps themselves only.
    assert after_sighting_mask(sightings, sightings, 0.0).tolist() == [True] * 3
    assert after_sighting_mask(sightings + 1, sightings, 0.0).tolist() == [False] * 3
    assert after_sighting_mask(stamps, np.zeros(0, dtype=np.int64)).tolist() == \
        [False] * stamps.size


# --- team mode on the carved fixture ---

@needs_d6
def test_team_report_scores_every_pair_of_the_joint_filter(carved):
    """Every robot as observer of all its teammates in one filter, scored like the pairs."""
    from relloc_ros.core.config import EstimatorConfig
    from relloc_ros.dataio.paramsfile import node_parameters, without_ros_parameters
    from relloc_ros.eval import metrics
    from relloc_ros.eval.team_eval import replay_team
    from relloc_ros.studies.mrclam import team
    from relloc_ros.studies.mrclam_report import run_team_report, SAMPLE_HZ, score_errors
    config = EstimatorConfig.from_mapping(without_ros_parameters(node_parameters(PARAMS)))
    dataset = load_dataset(carved)
    report = run_team_report(dataset, config)
    assert sorted(report['rows']) == [(a, b) for a in ROBOTS for b in ROBOTS if a != b]
    # the pair the fixture is carved for, scored again by hand from the replay
    recording = team(dataset).recording
    out = replay_team(recording, config, f'robot{OBSERVER}', tick_hz=SAMPLE_HZ)
    stamps, x, p = out[f'robot{TARGET}']
    assert stamps.size > 100
    truth = recording.truth[(f'robot{OBSERVER}', f'robot{TARGET}')]
    ref = metrics.interpolate_truth(stamps, truth.stamps_ns, truth.pose)
    ok = np.isfinite(ref[:, 0])
    again = score_errors(stamps[ok], metrics.state_errors(ref[ok], x[ok]), p[ok],
                         recording.sightings[(f'robot{OBSERVER}', f'robot{TARGET}')].stamps_ns)
    assert again == report['rows'][(OBSERVER, TARGET)]
    figures = report['rows'][(OBSERVER, TARGET)]
    # 5 sees 3 sixty times in this minute: right after a sighting it is close
    assert figures['pos_after_m'] < 0.5 and figures['samples_after'] > 20
    assert all(math.isfinite(v) for v in report['medians'].values())


@needs_d6
def test_cli_mrclam_report_team(carved, tmp_path):
    out = tmp_path / 'report'
    code, stdout, _ = _main('mrclam-report', carved, '--team', '--out', out)
    assert code == 0
    assert '| pairwise (default (mrclam.yaml)) |' in stdout
    # the configured filter (iekf, converted), the iekf direct and the ekf, each with 20 pairs
    for run in ('', ', direct range-bearing', ', ekf'):
        assert f'| team (default (mrclam.yaml){run}) |' in stdout
    text = (out / 'team_report.md').read_text()
    assert text.count('->') == 60 and text.count('## Team (') == 3
