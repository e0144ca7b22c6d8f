"""Team bags: every robot's odometry, every sighting between teammates, every relative truth.

Topics of the team contract (docs/design.md, 5.7), absolute, or under ``/P`` with a prefix P::

    /R/odom             nav_msgs/msg/Odometry             R's body twist, frame_id R/odom,
                                                          child_frame_id R/base_link
    /R/sightings/S      geometry_msgs/msg/Vector3Stamped  R's sighting of S in R's body frame:
                                                          (range, azimuth, elevation), frame_id
                                                          R/base_link; R != S
    /ground_truth/L/T   geometry_msgs/msg/PoseStamped     true pose of T in L's frame
                                                          (position, yaw), frame_id L/base_link

A robot name is one ROS name token (letters, digits, underscores, not starting with a digit).
Written as the pair bags are (:class:`relloc_ros.dataio.bags.BagWriter`: rosbag2, mcap
storage, atomic), each message's log time its stamp, the messages in stamp order (ties:
odometry, sightings, truth, each by robot name).

Read as the pair bags are read for the evaluation (``eval/bag_eval.py``): uncompressed MCAP
with the package's own scan and column decoder (``dataio/mcap.py``, ``dataio/cdr.py``), other
storage with rosbags; odometry and sightings in the bag's order (log time, ties in file order:
the order they arrived in), the truth sorted by stamp (stable); values are kept as they are,
non-finite ones included (the estimator's validation refuses those, as for a pair bag). A
twist covariance of zeros reads as variances of zeros (unknown).

Round trip: :func:`read_team_bag` of :func:`write_team_bag` gives the recording back exactly
when each series' stamps are ascending (a series is written in stamp order), but for the
truth's yaw, which comes back from its quaternion: wrapped to [-pi, pi] and within an ulp or
two.
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
import dataclasses
import heapq
import os
import re
from typing import Any, TYPE_CHECKING

import numpy as np
import numpy.typing as npt
from relloc_ros.core.errors import BagError, ConfigError
from relloc_ros.core.team import (NAME, normalized_prefix, odom_topic, robot_names,
                                  sighting_topic, truth_topic)
from relloc_ros.dataio import cdr, conversions, mcap
from relloc_ros.dataio.bags import BagReader, BagWriter

if TYPE_CHECKING:
    from relloc_ros.sim.team import TeamSimResult

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

ODOMETRY_TYPE = 'nav_msgs/msg/Odometry'
SIGHTING_TYPE = 'geometry_msgs/msg/Vector3Stamped'
TRUTH_TYPE = 'geometry_msgs/msg/PoseStamped'
#: A robot name: one ROS name token. 'ground_truth' is the truth's namespace, not a robot.
_NAME = re.compile(NAME)
RESERVED_NAMES = ('ground_truth',)
#: The largest stamp a message header holds (int32 seconds).
_MAX_STAMP_NS = (2**31 - 1) * 1_000_000_000 + 999_999_999


def _natural_key(name: str) -> tuple[Any, ...]:
    """Sort key putting robot2 before robot10."""
    return tuple(int(p) if p.isdigit() else p for p in re.split(r'(\d+)', name))


def sorted_names(names: Iterable[str]) -> tuple[str, ...]:
    """Return the distinct names in natural order (robot2 before robot10)."""
    return tuple(sorted(set(names), key=_natural_key))


def _frozen(a: npt.NDArray[Any]) -> npt.NDArray[Any]:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


def _stamps(name: str, value: object) -> IntArray:
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as err:
        raise ConfigError(f'{name}: stamps must be integers (ns), got {value!r}') from err
    if arr.ndim != 1 or (arr.size and arr.dtype.kind not in 'iu'):
        raise ConfigError(f'{name}: stamps must be a 1-D array of integers (ns), got '
                          f'{arr.dtype} of shape {arr.shape}')
    stamps = arr.astype(np.int64)
    if stamps.size and (stamps.min() < 0 or stamps.max() > _MAX_STAMP_NS):
        raise ConfigError(f'{name}: stamps must lie in 0 .. {_MAX_STAMP_NS} ns')
    return _frozen(stamps)


def _values(name: str, value: object, rows: int, columns: int) -> FloatArray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ConfigError(f'{name}: must be numbers, got {value!r}') from err
    if arr.size == 0 and rows == 0:
        arr = arr.reshape(0, columns)
    if arr.shape != (rows, columns):
        raise ConfigError(f'{name}: expected shape ({rows}, {columns}), got {arr.shape}')
    return _frozen(arr)


def _equal(a: npt.NDArray[Any], b: npt.NDArray[Any]) -> bool:
    return bool(a.shape == b.shape and np.array_equal(a, b, equal_nan=a.dtype.kind == 'f'))


@dataclasses.dataclass(frozen=True, eq=False)
class OdomSeries:
    """One robot's odometry (unlike sim.OdomSeries, a variance per sample).

    Arrays are copied and read-only; equal series have equal arrays (NaN equal to NaN).

    Attributes:
        stamps_ns: (N,) int64 header stamps (ns).
        twist: (N, 4) body twist [vx, vy, vz, wz] (m/s, rad/s) in the robot's body frame.
        variance: (N, 4) its variances ((m/s)^2, (rad/s)^2); a row of zeros: unknown.

    Raises:
        ConfigError: wrong shapes, non-integer or out-of-range stamps.
    """

    stamps_ns: IntArray
    twist: FloatArray
    variance: FloatArray

    def __post_init__(self) -> None:
        """Check the shapes; copy the arrays read-only."""
        stamps = _stamps('odometry', self.stamps_ns)
        object.__setattr__(self, 'stamps_ns', stamps)
        object.__setattr__(self, 'twist', _values('odometry twist', self.twist, stamps.size, 4))
        object.__setattr__(self, 'variance',
                           _values('odometry variance', self.variance, stamps.size, 4))

    def __eq__(self, other: object) -> bool:
        """Whether the arrays are equal (NaN equal to NaN)."""
        if not isinstance(other, OdomSeries):
            return NotImplemented
        return (_equal(self.stamps_ns, other.stamps_ns) and _equal(self.twist, other.twist)
                and _equal(self.variance, other.variance))

    def __len__(self) -> int:
        """Return the number of samples."""
        return int(self.stamps_ns.size)


@dataclasses.dataclass(frozen=True, eq=False)
class SightingSeries:
    """One observer's sightings of one target.

    Attributes:
        stamps_ns: (M,) int64 header stamps (ns).
        z: (M, 3) range (m), azimuth (rad, CCW from x), elevation (rad) in the observer's
            body frame.

    Raises:
        ConfigError: wrong shapes, non-integer or out-of-range stamps.
    """

    stamps_ns: IntArray
    z: FloatArray

    def __post_init__(self) -> None:
        """Check the shapes; copy the arrays read-only."""
        stamps = _stamps('sightings', self.stamps_ns)
        object.__setattr__(self, 'stamps_ns', stamps)
        object.__setattr__(self, 'z', _values('sightings z', self.z, stamps.size, 3))

    def __eq__(self, other: object) -> bool:
        """Whether the arrays are equal (NaN equal to NaN)."""
        if not isinstance(other, SightingSeries):
            return NotImplemented
        return _equal(self.stamps_ns, other.stamps_ns) and _equal(self.z, other.z)

    def __len__(self) -> int:
        """Return the number of sightings."""
        return int(self.stamps_ns.size)


@dataclasses.dataclass(frozen=True, eq=False)
class TruthSeries:
    """The true pose of one robot (target) in another's (local) frame.

    Attributes:
        stamps_ns: (K,) int64 stamps (ns).
        pose: (K, 4) [x, y, z, yaw] (m, rad) of the target in the local robot's frame.

    Raises:
        ConfigError: wrong shapes, non-integer or out-of-range stamps.
    """

    stamps_ns: IntArray
    pose: FloatArray

    def __post_init__(self) -> None:
        """Check the shapes; copy the arrays read-only."""
        stamps = _stamps('truth', self.stamps_ns)
        object.__setattr__(self, 'stamps_ns', stamps)
        object.__setattr__(self, 'pose', _values('truth pose', self.pose, stamps.size, 4))

    def __eq__(self, other: object) -> bool:
        """Whether the arrays are equal (NaN equal to NaN)."""
        if not isinstance(other, TruthSeries):
            return NotImplemented
        return _equal(self.stamps_ns, other.stamps_ns) and _equal(self.pose, other.pose)

    def __len__(self) -> int:
        """Return the number of poses."""
        return int(self.stamps_ns.size)


@dataclasses.dataclass(frozen=True, eq=False)
class TeamRecording:
    """A team's inputs and ground truth, by robot name.

    Attributes:
        names: every robot's name, distinct, in natural order (robot2 before robot10; given in
            any order, they are sorted).
        odometry: robot name -> its odometry (robots without odometry have no entry).
        sightings: (observer, target) -> the observer's sightings of the target.
        truth: (local, target) -> the target's true pose in the local robot's frame.

    Raises:
        ConfigError: a name that is not one ROS name token (or is reserved), repeated names,
            a key naming a robot not in names, a pair of a robot with itself, a value of the
            wrong class.
    """

    names: tuple[str, ...]
    odometry: dict[str, OdomSeries]
    sightings: dict[tuple[str, str], SightingSeries]
    truth: dict[tuple[str, str], TruthSeries]

    def __post_init__(self) -> None:
        """Check the names and keys; sort the names and the maps by them."""
        names = tuple(self.names)
        for name in names:
            if not isinstance(name, str) or not _NAME.fullmatch(name) or \
                    name in RESERVED_NAMES:
                raise ConfigError(f'robot name {name!r}: must be one ROS name token (letters, '
                                  'digits, underscores, not starting with a digit), not '
                                  + ', '.join(RESERVED_NAMES))
        if len(set(names)) != len(names):
            raise ConfigError(f'robot names repeat: {names}')
        names = sorted_names(names)
        object.__setattr__(self, 'names', names)
        rank = {n: k for k, n in enumerate(names)}
        for name, series in self.odometry.items():
            if name not in rank:
                raise ConfigError(f'odometry of {name!r}, which is not in names {names}')
            if not isinstance(series, OdomSeries):
                raise ConfigError(f'odometry of {name!r}: an OdomSeries, got {type(series)}')
        checks: tuple[tuple[str, Mapping[Any, Any], type], ...] = (
            ('sightings', self.sightings, SightingSeries), ('truth', self.truth, TruthSeries))
        for label, pairs, kind in checks:
            for key, value in pairs.items():
                if not (isinstance(key, tuple) and len(key) == 2 and all(k in rank for k in key)):
                    raise ConfigError(f'{label} {key!r}: a pair of names in {names}')
                if key[0] == key[1]:
                    raise ConfigError(f'{label} {key!r}: a robot paired with itself')
                if not isinstance(value, kind):
                    raise ConfigError(f'{label} {key!r}: a {kind.__name__}, got {type(value)}')
        object.__setattr__(self, 'odometry', dict(sorted(self.odometry.items(),
                                                         key=lambda kv: rank[kv[0]])))
        for field in ('sightings', 'truth'):
            pairs = getattr(self, field)
            object.__setattr__(self, field, dict(sorted(
                pairs.items(), key=lambda kv: (rank[kv[0][0]], rank[kv[0][1]]))))

    def __eq__(self, other: object) -> bool:
        """Whether names, keys and every series are equal."""
        if not isinstance(other, TeamRecording):
            return NotImplemented
        return (self.names == other.names and self.odometry == other.odometry
                and self.sightings == other.sightings and self.truth == other.truth)

    @property
    def message_count(self) -> int:
        """Return the number of messages the recording makes in a bag."""
        return (sum(len(s) for s in self.odometry.values())
                + sum(len(s) for s in self.sightings.values())
                + sum(len(s) for s in self.truth.values()))


# --- topic names ---

def normalize_prefix(prefix: str) -> str:
    """Return a topic prefix as '' or '/a/b' (from 'a/b', '/a/b/', ...).

    Raises:
        ConfigError: a part that is not a ROS name token (core.team.normalized_prefix).
    """
    inner = normalized_prefix(prefix)
    return f'/{inner}' if inner else ''


#: The team topics' names (core.team).
odometry_topic = odom_topic


@dataclasses.dataclass(frozen=True)
class TeamTopics:
    """The team topics found in a bag, by kind, each mapped to its robot or pair."""

    odometry: dict[str, str]
    sightings: dict[str, tuple[str, str]]
    truth: dict[str, tuple[str, str]]

    @property
    def names(self) -> tuple[str, ...]:
        """Return every robot named by a topic, in natural order."""
        found = list(self.odometry.values())
        for pairs in (self.sightings, self.truth):
            for a, b in pairs.values():
                found += [a, b]
        return sorted_names(found)


def team_topics(topics: Mapping[str, str], prefix: str = '') -> TeamTopics:
    """Sort a bag's topics (topic -> type) into the team contract's; ignore the others.

    Raises:
        BagError: a team topic of the wrong type, or a sighting or truth of a robot and itself.
        ConfigError: a bad prefix.
    """
    p = re.escape(normalize_prefix(prefix))
    forms = ((re.compile(rf'{p}/(?!ground_truth/)({NAME})/odom'), ODOMETRY_TYPE),
             (re.compile(rf'{p}/({NAME})/sightings/({NAME})'), SIGHTING_TYPE),
             (re.compile(rf'{p}/ground_truth/({NAME})/({NAME})'), TRUTH_TYPE))
    found: tuple[dict[str, Any], dict[str, Any], dict[str, Any]] = ({}, {}, {})
    for topic, msgtype in topics.items():
        for k, (form, want) in enumerate(forms):
            match = form.fullmatch(topic)
            if match is None or (k == 0 and match.group(1) in RESERVED_NAMES):
                continue
            if msgtype != want:
                raise BagError(f'{topic} has type {msgtype}, expected {want}')
            if k == 0:
                found[0][topic] = match.group(1)
            else:
                if match.group(1) == match.group(2) or any(
                        g in RESERVED_NAMES for g in match.groups()):
                    raise BagError(f'{topic}: not a pair of two robots')
                found[k][topic] = (match.group(1), match.group(2))
            break
    return TeamTopics(*found)


# --- writing ---

def _series_messages(recording: TeamRecording,
                     prefix: str) -> list[tuple[str, str, IntArray, Any]]:
    """Return per series (topic, type, stamps, build(row) -> CDR bytes), in tie order."""
    out: list[tuple[str, str, IntArray, Any]] = []
    for name, odo in recording.odometry.items():
        twist, var, frame, child = odo.twist.tolist(), odo.variance.tolist(), \
            f'{name}/odom', f'{name}/base_link'
        out.append((odometry_topic(name, prefix), ODOMETRY_TYPE, odo.stamps_ns,
                    lambda t, k, tw=twist, v=var, f=frame, c=child:
                    conversions.odometry_cdr(t, tw[k], v[k], f, c)))
    for (obs, tgt), s in recording.sightings.items():
        z, frame = s.z.tolist(), f'{obs}/base_link'
        out.append((sighting_topic(obs, tgt, prefix), SIGHTING_TYPE, s.stamps_ns,
                    lambda t, k, z=z, f=frame: conversions.range_bearing_cdr(t, z[k], f)))
    for (local, tgt), g in recording.truth.items():
        pose, frame = g.pose.tolist(), f'{local}/base_link'
        out.append((truth_topic(local, tgt, prefix), TRUTH_TYPE, g.stamps_ns,
                    lambda t, k, x=pose, f=frame: conversions.pose_stamped_cdr(t, x[k], f)))
    return out


def write_team_bag(path: str | os.PathLike[str], recording: TeamRecording,
                   prefix: str = '') -> int:
    """Write a team recording as a new mcap bag at path, atomically (module docstring).

    Every series is a topic, listed even when it has no message; each message's log time is
    its stamp.

    Args:
        path: the bag directory to create (it must not exist).
        recording: what to write.
        prefix: topic prefix ('' for the absolute topics).

    Returns:
        The number of messages written.

    Raises:
        BagError: the path exists or cannot be written (nothing is left), or the recording
            has no sighting and no truth series (it would not read back as a team bag) or no
            message at all.
        ConfigError: a bad prefix.
    """
    normalize_prefix(prefix)
    if not recording.sightings and not recording.truth:
        raise BagError('a team bag needs at least one sightings or truth series')
    if recording.message_count == 0:
        raise BagError('the team recording has no messages')
    series = _series_messages(recording, prefix)

    def stream(index: int) -> Iterator[tuple[int, int, int]]:
        stamps = series[index][2]
        values = stamps.tolist()
        for row in np.argsort(stamps, kind='stable').tolist():
            yield values[row], index, row

    with BagWriter(path) as writer:
        for topic, msgtype, _, _ in series:
            writer.add_topic(topic, msgtype)
        for t, index, row in heapq.merge(*(stream(k) for k in range(len(series)))):
            topic, msgtype, _, build = series[index]
            writer.write_raw(topic, msgtype, t, build(t, row))
    return writer.count


# --- reading ---

_LAYOUTS = {ODOMETRY_TYPE: cdr.odometry_layout, SIGHTING_TYPE: cdr.vector3_stamped_layout,
            TRUTH_TYPE: cdr.pose_stamped_layout}
#: How many doubles each layout reads (twist and variances; x, y, z; position, quaternion).
_WIDTHS = {ODOMETRY_TYPE: 8, SIGHTING_TYPE: 3, TRUTH_TYPE: 7}


def _read_columns(path: str | os.PathLike[str], reader: BagReader,
                  wanted: Mapping[str, str]) -> dict[str, tuple[IntArray, FloatArray]]:
    """Decode the wanted topics (topic -> type): per topic (stamps, doubles) in the bag's order.

    The bag's order is by log time, ties in file order, as rosbags reads (mcap.merge_order).
    """
    files = mcap.bag_files(path)
    try:
        scanned = None if files is None else mcap.scan(files, wanted)
    except (OSError, mcap.McapError) as err:
        raise BagError(f'{path}: bag is corrupt or truncated: {err}') from err
    # per topic, its messages: (buffer, offsets, lengths, log times, file order) per segment
    segments: dict[str, list[tuple[Any, IntArray, IntArray, IntArray, IntArray]]] = {
        t: [] for t in wanted}
    if scanned is None:  # compressed or sqlite3: rosbags reads it
        read: dict[str, tuple[list[bytes], list[int], list[int]]] = {
            t: ([], [], []) for t in wanted}
        for count, (topic, _, t, data) in enumerate(reader.raw(wanted)):
            read[topic][0].append(bytes(data))
            read[topic][1].append(t)
            read[topic][2].append(count)
        for topic, (datas, log_list, seqs) in read.items():
            segments[topic].append((*cdr.packed(datas), np.array(log_list, dtype=np.int64),
                                    np.array(seqs, dtype=np.int64)))
    else:
        for found in scanned:
            for topic, msgs in found.items():
                segments[topic].append((msgs.buffer, msgs.offsets, msgs.lengths, msgs.log_ns,
                                        msgs.order))
    out = {}
    for topic, msgtype in wanted.items():
        stamps: list[IntArray] = []
        values: list[FloatArray] = []
        logs: list[IntArray] = []
        order: list[IntArray] = []
        for base, offsets, lengths, log_ns, seq in segments[topic]:
            if offsets.size == 0:
                continue
            try:
                s, v = cdr.columns_at(base, offsets, lengths, _LAYOUTS[msgtype])
            except cdr.ColumnError as err:
                raise BagError(f'{path}: cannot decode a message on {topic} at '
                               f'{log_ns[err.index]} ns: {err}') from err
            stamps.append(s)
            values.append(v)
            logs.append(log_ns)
            order.append(seq)
        if not stamps:
            out[topic] = (np.zeros(0, dtype=np.int64), np.zeros((0, _WIDTHS[msgtype])))
            continue
        by_log = mcap.merge_order(np.concatenate(logs), np.concatenate(order))
        out[topic] = (np.concatenate(stamps)[by_log], np.concatenate(values)[by_log])
    return out


def _yaw(q: FloatArray) -> FloatArray:
    """Yaw of (K, 4) quaternions (x, y, z, w), row by row as conversions.quaternion_to_yaw."""
    return np.array([conversions.quaternion_to_yaw(*row) for row in q.tolist()],
                    dtype=np.float64).reshape(-1)


def read_team_bag(path: str | os.PathLike[str], prefix: str = '') -> TeamRecording:
    """Read a team bag (module docstring).

    The names are every robot with an odometry topic and every robot a sighting or truth
    topic names (a sighting of a robot without odometry is kept). Other topics are ignored.

    Args:
        path: the bag directory.
        prefix: topic prefix ('' for the absolute topics).

    Returns:
        The recording.

    Raises:
        BagError: a missing, unreadable or corrupt bag; a team topic of the wrong type; a bag
            without any team sightings or truth topic (not a team bag), naming what it has.
        ConfigError: a bad prefix.
    """
    with BagReader(path) as reader:
        info = reader.info()
        types = {topic: msgtype for topic, (msgtype, _) in info.topics.items()}
        try:
            found = team_topics(types, prefix)
        except BagError as err:
            raise BagError(f'{path}: {err}') from err
        if not found.sightings and not found.truth:
            where = normalize_prefix(prefix) or 'the root'
            raise BagError(f'{path}: not a team bag: no /R/sightings/S or /ground_truth/L/T '
                           f'topics under {where}; topics: {", ".join(sorted(types)) or "none"}')
        wanted = {t: types[t] for t in (*found.odometry, *found.sightings, *found.truth)}
        columns = _read_columns(path, reader, wanted)
    odometry = {}
    for topic, name in found.odometry.items():
        stamps, v = columns[topic]
        odometry[name] = OdomSeries(stamps, v[:, :4], v[:, 4:8])
    sightings = {pair: SightingSeries(*columns[topic])
                 for topic, pair in found.sightings.items()}
    truth = {}
    for topic, pair in found.truth.items():
        stamps, v = columns[topic]
        by_stamp = np.argsort(stamps, kind='stable')
        pose = np.column_stack([v[:, :3], _yaw(v[:, 3:7])])
        truth[pair] = TruthSeries(stamps[by_stamp], pose[by_stamp])
    return TeamRecording(found.names, odometry, sightings, truth)


def is_team_bag(path: str | os.PathLike[str], prefix: str = '') -> bool:
    """Return whether path is a readable bag with team sightings or truth topics.

    Reads only the bag's metadata; never raises for a missing or unreadable bag (False).

    Args:
        path: the bag directory.
        prefix: topic prefix ('' for the absolute topics).
    """
    try:
        with BagReader(path) as reader:
            types = {topic: msgtype for topic, (msgtype, _) in reader.info().topics.items()}
        found = team_topics(types, prefix)
    except (BagError, ConfigError):
        return False
    return bool(found.sightings or found.truth)


# --- a simulated team ---

#: The names of a simulated team: robot1 .. robotN (core.team.robot_names).
sim_names = robot_names


def sim_recording(sim: TeamSimResult, truth_every: int = 1) -> TeamRecording:
    """Turn a simulated team (sim.team.simulate_team) into a recording.

    Robot k of the simulation is ``robot{k + 1}``. Odometry: every robot's reported twist at
    every grid stamp, with the variances of how far the true twist strays from it per sample
    (``process_noise * odom_rate_hz``, as sim_node publishes them: an estimator turning a
    variance into a density by its period gets the simulator's density back). Sightings:
    every one, per (observer, target), every ordered pair listed (empty where never seen).
    Truth: every ordered pair at every ``truth_every``-th grid stamp from the first.

    Args:
        sim: the simulated team.
        truth_every: keep every so many grid stamps for the truth, >= 1.

    Returns:
        The recording.

    Raises:
        ConfigError: truth_every below 1.
    """
    if isinstance(truth_every, bool) or not isinstance(truth_every, int) or truth_every < 1:
        raise ConfigError(f'truth_every: an integer >= 1, got {truth_every!r}')
    n = sim.odometry.shape[0]
    names = sim_names(n)
    per_sample = np.asarray(sim.config.process_noise, dtype=np.float64) * sim.config.odom_rate_hz
    variance = np.repeat(per_sample[None, :], sim.stamps_ns.size, axis=0)
    odometry = {names[r]: OdomSeries(sim.stamps_ns, sim.odometry[r], variance)
                for r in range(n)}
    sightings = {}
    truth = {}
    rows = np.arange(0, sim.stamps_ns.size, truth_every)
    for o in range(n):
        for t in range(n):
            if o == t:
                continue
            seen = (sim.observer == o) & (sim.target == t)
            sightings[(names[o], names[t])] = SightingSeries(sim.sighting_stamps_ns[seen],
                                                             sim.z[seen])
            truth[(names[o], names[t])] = TruthSeries(sim.stamps_ns[rows],
                                                      sim.relative(o, t)[rows])
    return TeamRecording(names, odometry, sightings, truth)
