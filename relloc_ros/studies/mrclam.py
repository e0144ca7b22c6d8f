"""The UTIAS MRCLAM dataset: parse it and turn an ordered robot pair into contract inputs.

Files (Leung et al., "The UTIAS multi-robot cooperative localization and mapping dataset", IJRR
2011): ``Barcodes.dat`` maps subjects to barcodes (robots are subjects 1-5);
``RobotN_Odometry.dat`` holds (t, forward velocity, yaw rate); ``RobotN_Measurement.dat`` holds
(t, barcode, range, bearing) from the robot's camera; ``RobotN_Groundtruth.dat`` (t, x, y, yaw)
from Vicon, absent in some datasets. Times are epoch seconds with ms resolution; they are
converted to int ns exactly (rounded to the ms).

For an ordered pair (observer L, target I):
    local odometry      L's (v, 0, 0, w)
    target odometry     I's (v, 0, 0, w)
    sightings           L's measurements of I's barcode, as (range, bearing, elevation 0)
    reciprocal          I's measurements of L's barcode, in I's frame
    ground truth        pose of I in L's frame from the two Vicon tracks, at L's Vicon stamps
                        inside both tracks (each track interpolated linearly, yaw along the
                        shortest arc); gaps longer than MAX_TRUTH_GAP_S are not bridged
Measurement rows whose barcode is in no Barcodes.dat (misreads) match no robot and are
counted; repeated odometry stamps are kept (each sample holds from its stamp, so a repeat
replaces its predecessor, as a live driver publishing twice would).

The whole team (:func:`team`), robots 1-5 named robot1 .. robot5, in the team contract
(dataio/teambag.py): every robot's odometry, every robot's sightings of every other robot's
barcode, the ground truth of every ordered pair, each as the pair above has it (so the team's
(L, I) sightings and truth are the pair's); rows whose barcode is a landmark's (a subject of
Barcodes.dat that is not a robot) or in no Barcodes.dat are dropped and counted per robot.
"""
from __future__ import annotations

from collections.abc import Iterator
import dataclasses
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from relloc_ros.core.errors import BagError, ConfigError
from relloc_ros.core.geometry import wrap_angles
from relloc_ros.dataio import teambag
from relloc_ros.eval import metrics

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

ROBOTS = (1, 2, 3, 4, 5)
Event = tuple[int, int, str, Any]
#: Vicon gaps (s) longer than this are not interpolated across.
MAX_TRUTH_GAP_S = 0.5


def _read_table(path: Path, columns: int) -> FloatArray:
    """Read a whitespace-separated .dat file without its '#' lines as (rows, columns)."""
    try:
        data = np.loadtxt(path, comments='#', ndmin=2)
    except (OSError, ValueError) as err:
        raise ConfigError(f'{path}: cannot read: {err}') from err
    if data.size == 0:
        return np.zeros((0, columns))
    if data.shape[1] != columns:
        raise ConfigError(f'{path}: expected {columns} columns, got {data.shape[1]}')
    return np.asarray(data, dtype=np.float64)


def _ns(seconds: FloatArray) -> IntArray:
    """Epoch seconds with ms resolution to int ns (exact: rounded to the millisecond)."""
    return np.round(np.asarray(seconds) * 1000.0).astype(np.int64) * 1_000_000


@dataclasses.dataclass(frozen=True, eq=False)
class RobotData:
    """One robot's records: odometry (t_ns, v, w), measurements (t_ns, barcode, r, b), Vicon."""

    odom_ns: IntArray
    odom: FloatArray
    meas_ns: IntArray
    meas_barcode: npt.NDArray[np.int64]
    meas: FloatArray
    truth_ns: IntArray
    truth: FloatArray


@dataclasses.dataclass(frozen=True, eq=False)
class Dataset:
    """A parsed MRCLAM dataset directory."""

    path: Path
    barcodes: dict[int, int]
    robots: dict[int, RobotData]

    @property
    def has_ground_truth(self) -> bool:
        """Whether every robot has a Vicon track."""
        return all(r.truth_ns.size > 1 for r in self.robots.values())


def load_dataset(path: str | os.PathLike[str]) -> Dataset:
    """Parse an MRCLAM dataset directory.

    Raises:
        ConfigError: a missing directory or Barcodes.dat, a robot's odometry or measurement
            file missing, or a malformed file.
    """
    root = Path(path)
    if not (root / 'Barcodes.dat').is_file():
        raise ConfigError(f'{root}: not an MRCLAM dataset (no Barcodes.dat)')
    table = _read_table(root / 'Barcodes.dat', 2)
    barcodes = {int(s): int(b) for s, b in table}
    robots = {}
    for n in ROBOTS:
        odom = _read_table(root / f'Robot{n}_Odometry.dat', 3)
        meas = _read_table(root / f'Robot{n}_Measurement.dat', 4)
        gt_path = root / f'Robot{n}_Groundtruth.dat'
        gt = _read_table(gt_path, 4) if gt_path.is_file() else np.zeros((0, 4))
        o_order = np.argsort(odom[:, 0], kind='stable')
        m_order = np.argsort(meas[:, 0], kind='stable')
        g_order = np.argsort(gt[:, 0], kind='stable')
        odom, meas, gt = odom[o_order], meas[m_order], gt[g_order]
        robots[n] = RobotData(_ns(odom[:, 0]), odom[:, 1:3], _ns(meas[:, 0]),
                              meas[:, 1].astype(np.int64), meas[:, 2:4], _ns(gt[:, 0]),
                              gt[:, 1:4])
    return Dataset(root, barcodes, robots)


def _interpolate_track(query_ns: IntArray, t_ns: IntArray, pose: FloatArray) -> FloatArray:
    """Interpolate a (t, x, y, yaw) track at query stamps; NaN outside it or across gaps."""
    x = np.zeros((t_ns.size, 4))
    x[:, 0:2] = pose[:, 0:2]
    x[:, 3] = pose[:, 2]
    out = metrics.interpolate_truth(query_ns, t_ns, x)
    idx = np.searchsorted(t_ns, query_ns, side='right')
    inside = (idx > 0) & (idx < t_ns.size)
    gap = np.zeros(query_ns.size, dtype=bool)
    before = t_ns[idx[inside] - 1]
    # A query on a sample's own stamp bridges nothing, even where a gap follows that sample.
    gap[inside] = ((t_ns[idx[inside]] - before) > MAX_TRUTH_GAP_S * 1e9) & (
        before != query_ns[inside])
    out[gap] = np.nan
    return np.asarray(out)


@dataclasses.dataclass(frozen=True, eq=False)
class PairData:
    """One ordered pair's inputs and ground truth, in the contract's terms.

    Attributes:
        local_ns, local_twist: the observer's odometry stamps (N,) and twists (N, 4).
        target_ns, target_twist: the target's.
        sighting_ns, sightings: the observer's sightings of the target (M,), (M, 3) with
            elevation 0.
        reciprocal_ns, reciprocal: the target's sightings of the observer, in its frame.
        truth_ns, truth: relative pose of the target in the observer's frame (K,), (K, 4).
        misreads: measurement rows of either robot whose barcode is in no Barcodes.dat.
    """

    observer: int
    target: int
    local_ns: IntArray
    local_twist: FloatArray
    target_ns: IntArray
    target_twist: FloatArray
    sighting_ns: IntArray
    sightings: FloatArray
    reciprocal_ns: IntArray
    reciprocal: FloatArray
    truth_ns: IntArray
    truth: FloatArray
    misreads: int


def robot_twists(odom: FloatArray) -> FloatArray:
    """Turn a robot's (v, w) odometry rows into the contract's twists (v, 0, 0, w)."""
    out = np.zeros((odom.shape[0], 4))
    out[:, 0] = odom[:, 0]
    out[:, 3] = odom[:, 1]
    return out


def _sightings_of(robot: RobotData, barcode: int) -> tuple[IntArray, FloatArray]:
    rows = robot.meas_barcode == barcode
    z = np.zeros((int(rows.sum()), 3))
    z[:, 0] = robot.meas[rows, 0]
    z[:, 1] = wrap_angles(robot.meas[rows, 1])
    return robot.meas_ns[rows], z


def relative_truth(local: RobotData, target: RobotData) -> tuple[IntArray, FloatArray]:
    """Pose of the target in the local robot's frame at the local's Vicon stamps (both known)."""
    if local.truth_ns.size < 2 or target.truth_ns.size < 2:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 4))
    t = local.truth_ns
    lo = _interpolate_track(t, local.truth_ns, local.truth)
    ta = _interpolate_track(t, target.truth_ns, target.truth)
    ok = ~(np.isnan(lo[:, 0]) | np.isnan(ta[:, 0]))
    lo, ta, t = lo[ok], ta[ok], t[ok]
    dx, dy = ta[:, 0] - lo[:, 0], ta[:, 1] - lo[:, 1]
    c, s = np.cos(lo[:, 3]), np.sin(lo[:, 3])
    rel = np.zeros((t.size, 4))
    rel[:, 0] = c * dx + s * dy
    rel[:, 1] = -s * dx + c * dy
    rel[:, 3] = wrap_angles(ta[:, 3] - lo[:, 3])
    return t, rel


def pair(dataset: Dataset, observer: int, target: int) -> PairData:
    """Extract one ordered pair, observer and target (see the module docstring).

    Raises:
        ConfigError: unknown or equal robot numbers.
    """
    for name, n in (('observer', observer), ('target', target)):
        if n not in dataset.robots:
            raise ConfigError(f'{name}: robot {n} is not one of {sorted(dataset.robots)}')
    if observer == target:
        raise ConfigError('observer and target must be different robots')
    lo, ta = dataset.robots[observer], dataset.robots[target]
    known = set(dataset.barcodes.values())
    misreads = int(sum(np.sum(~np.isin(r.meas_barcode, list(known))) for r in (lo, ta)))
    s_ns, s = _sightings_of(lo, dataset.barcodes[target])
    r_ns, r = _sightings_of(ta, dataset.barcodes[observer])
    t_ns, truth = relative_truth(lo, ta)
    return PairData(observer, target, lo.odom_ns, robot_twists(lo.odom), ta.odom_ns,
                    robot_twists(ta.odom), s_ns, s, r_ns, r, t_ns, truth, misreads)


def write_pair_bag(path: str | os.PathLike[str], data: PairData) -> int:
    """Write one pair as a contract bag (log time = stamp); returns the message count.

    Raises:
        BagError: as BagWriter.
    """
    import heapq

    from relloc_ros.dataio import conversions
    from relloc_ros.dataio.bags import BagWriter, typestore
    store = typestore()
    types = conversions.typestore_types(store)
    zero = np.zeros(4)

    def odo(topic: str, stamps: IntArray, tw: FloatArray, child: str) -> Iterator[Event]:
        for k, t in enumerate(stamps.tolist()):
            yield t, 0, topic, conversions.odometry(t, tw[k], zero, 'odom', child, types)

    def rb(topic: str, stamps: IntArray, z: FloatArray, frame: str) -> Iterator[Event]:
        for k, t in enumerate(stamps.tolist()):
            yield t, 1, topic, conversions.range_bearing_msg(t, z[k], frame, types)

    def gt() -> Iterator[Event]:
        for k, t in enumerate(data.truth_ns.tolist()):
            yield t, 2, '/ground_truth/relative_pose', conversions.pose_stamped(
                t, data.truth[k], f'robot{data.observer}', types)

    streams = [odo('/local/odom', data.local_ns, data.local_twist, f'robot{data.observer}'),
               odo('/target/odom', data.target_ns, data.target_twist, f'robot{data.target}'),
               rb('/range_bearing', data.sighting_ns, data.sightings, f'robot{data.observer}'),
               rb('/target/range_bearing', data.reciprocal_ns, data.reciprocal,
                  f'robot{data.target}'), gt()]
    with BagWriter(path, store) as writer:
        for t, _, topic, msg in heapq.merge(*streams, key=lambda e: (e[0], e[1])):
            writer.write(topic, t, msg)
        if writer.count == 0:
            raise BagError('the pair has no data')  # inside the block: nothing is left
    return writer.count


def misread_count(dataset: Dataset) -> dict[int, int]:
    """Per robot, how many measurement rows carry a barcode in no Barcodes.dat."""
    known = list(dataset.barcodes.values())
    return {n: int(np.sum(~np.isin(r.meas_barcode, known))) for n, r in dataset.robots.items()}


def time_span_s(data: PairData) -> float:
    """Length (s) of the pair's odometry overlap."""
    start = max(int(data.local_ns[0]), int(data.target_ns[0]))
    end = min(int(data.local_ns[-1]), int(data.target_ns[-1]))
    return max(0.0, (end - start) * 1e-9) if math.isfinite(start) else 0.0


def robot_name(n: int) -> str:
    """Return the team name of MRCLAM robot n: robot1 .. robot5."""
    return f'robot{n}'


@dataclasses.dataclass(frozen=True)
class TeamCounts:
    """One robot's measurement rows: the sightings kept and the rows dropped, by reason.

    Attributes:
        sightings: rows of another robot's barcode (kept).
        landmarks: rows of a landmark's barcode (a subject of Barcodes.dat not a robot).
        unknown: rows of a barcode in no Barcodes.dat (misreads).
        own: rows of the robot's own barcode (none in the published datasets).
    """

    sightings: int
    landmarks: int
    unknown: int
    own: int


@dataclasses.dataclass(frozen=True, eq=False)
class TeamData:
    """The whole team of a dataset in the team contract, and what was dropped per robot."""

    recording: teambag.TeamRecording
    counts: dict[int, TeamCounts]


def team(dataset: Dataset) -> TeamData:
    """Convert every robot of a dataset into a team recording (see the module docstring).

    Every robot's odometry (v, 0, 0, w) without variances; per ordered pair (L, I) with L != I
    L's sightings of I's barcode (range, bearing wrapped, elevation 0) and the truth of I in
    L's frame as :func:`relative_truth` gives it (every pair listed, empty where never seen or
    without Vicon tracks).

    Args:
        dataset: a parsed dataset.

    Returns:
        The recording and the per-robot counts of kept and dropped measurement rows.
    """
    numbers = sorted(dataset.robots)
    names = tuple(robot_name(n) for n in numbers)
    robot_barcodes = {dataset.barcodes[n]: n for n in numbers if n in dataset.barcodes}
    known = np.array(sorted(set(dataset.barcodes.values())), dtype=np.int64)
    odometry = {}
    sightings = {}
    truth = {}
    counts = {}
    for n in numbers:
        robot = dataset.robots[n]
        odometry[robot_name(n)] = teambag.OdomSeries(robot.odom_ns, robot_twists(robot.odom),
                                                     np.zeros((robot.odom_ns.size, 4)))
        barcode = robot.meas_barcode
        is_known = np.isin(barcode, known)
        is_robot = np.isin(barcode, np.array(sorted(robot_barcodes), dtype=np.int64))
        own = int(np.sum(barcode == dataset.barcodes.get(n, -1)))
        counts[n] = TeamCounts(int(np.sum(is_robot)) - own, int(np.sum(is_known & ~is_robot)),
                               int(np.sum(~is_known)), own)
        for m in numbers:
            if m == n:
                continue
            key = (robot_name(n), robot_name(m))
            stamps, z = (_sightings_of(robot, dataset.barcodes[m]) if m in dataset.barcodes
                         else (np.zeros(0, dtype=np.int64), np.zeros((0, 3))))
            sightings[key] = teambag.SightingSeries(stamps, z)
            truth[key] = teambag.TruthSeries(*relative_truth(robot, dataset.robots[m]))
    return TeamData(teambag.TeamRecording(names, odometry, sightings, truth), counts)
