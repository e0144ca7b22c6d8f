"""rosbag2 bags (mcap storage, as Jazzy records by default) read and written with rosbags.

Topics are the contract's, absolute (docs/design.md, the interface contract)::

    /local/odom                   nav_msgs/msg/Odometry
    /target/odom                  nav_msgs/msg/Odometry
    /range_bearing                geometry_msgs/msg/Vector3Stamped
    /target/range_bearing         geometry_msgs/msg/Vector3Stamped (the target's sightings of
                                  the local robot, in the target's frame)
    /relative_position            geometry_msgs/msg/PointStamped
    /ground_truth/relative_pose   geometry_msgs/msg/PoseStamped
    /relative_pose                geometry_msgs/msg/PoseWithCovarianceStamped (an estimator's)

Each message is stored with its log time (when it was received or, for bags written from the
simulator, its stamp); header stamps carry the measurement time. Writers write into a
temporary directory beside the target and rename it into place only when the bag is complete,
so an interrupted or failed write leaves nothing behind.
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator
import dataclasses
import os
from pathlib import Path
import shutil
import tempfile
from typing import Any

from relloc_ros.core.errors import BagError
from relloc_ros.dataio import conversions
from relloc_ros.sim import SimResult

#: The contract's topics and their types.
TOPIC_TYPES: dict[str, str] = {
    '/local/odom': 'nav_msgs/msg/Odometry',
    '/target/odom': 'nav_msgs/msg/Odometry',
    '/range_bearing': 'geometry_msgs/msg/Vector3Stamped',
    '/target/range_bearing': 'geometry_msgs/msg/Vector3Stamped',
    '/relative_position': 'geometry_msgs/msg/PointStamped',
    '/ground_truth/relative_pose': 'geometry_msgs/msg/PoseStamped',
    '/relative_pose': 'geometry_msgs/msg/PoseWithCovarianceStamped',
    '/clock': 'rosgraph_msgs/msg/Clock',
}
#: Topics a simulated bag holds (the estimator's inputs and the ground truth).
SIM_TOPICS = ('/local/odom', '/target/odom', '/range_bearing', '/relative_position',
              '/ground_truth/relative_pose')


@dataclasses.dataclass(frozen=True)
class Frames:
    """frame_ids written into simulated messages."""

    local: str = 'base_link'
    target: str = 'target_base_link'
    odom: str = 'odom'


def typestore() -> Any:
    """Return the rosbags type store of ROS 2 Jazzy."""
    from rosbags.typesys import get_typestore, Stores
    return get_typestore(Stores.ROS2_JAZZY)


def sim_messages(sim: SimResult, types: conversions.MessageTypes,
                 frames: Frames = Frames()) -> Iterator[tuple[int, str, Any]]:
    """Yield every message of a simulated run in stamp order as (stamp_ns, topic, message).

    Ties keep the order local odometry, target odometry, range-bearing, position, truth.
    """
    import heapq

    def stream(order: int, topic: str, stamps: Any, build: Any) -> Iterator[Any]:
        for row, t in enumerate(stamps.tolist()):
            yield t, order, row, topic, build

    lo, to = sim.local_odom, sim.target_odom
    streams = [
        stream(0, '/local/odom', lo.stamps_ns, lambda t, r: conversions.odometry(
            t, lo.twist[r], lo.variance, frames.odom, frames.local, types)),
        stream(1, '/target/odom', to.stamps_ns, lambda t, r: conversions.odometry(
            t, to.twist[r], to.variance, frames.odom, frames.target, types)),
        stream(2, '/range_bearing', sim.sighting_stamps_ns,
               lambda t, r: conversions.range_bearing_msg(t, sim.range_bearing[r],
                                                          frames.local, types)),
        stream(3, '/relative_position', sim.sighting_stamps_ns,
               lambda t, r: conversions.relative_position_msg(t, sim.position[r],
                                                              frames.local, types)),
        stream(4, '/ground_truth/relative_pose', sim.truth_stamps_ns,
               lambda t, r: conversions.pose_stamped(t, sim.truth[r], frames.local, types)),
    ]
    for t, _, row, topic, build in heapq.merge(*streams):
        yield t, topic, build(t, row)


class BagWriter:
    """A new mcap bag, written atomically; use as a context manager.

    Messages go into a temporary directory beside ``path``; leaving the context normally
    renames it into place, leaving it by an exception (or :meth:`abort`) removes it, so a
    failed or interrupted write leaves nothing behind.

    Raises:
        BagError: the path exists, its directory does not, or writing fails.
    """

    def __init__(self, path: str | os.PathLike[str], store: Any = None) -> None:
        """Prepare to write a bag at path (which must not exist)."""
        from rosbags.rosbag2 import StoragePlugin, Writer
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f'{self.path} exists already; refusing to overwrite it')
        parent = self.path.parent
        if not parent.is_dir():
            raise BagError(f'{parent} is not a directory')
        self.store = store or typestore()
        self._tmp = Path(tempfile.mkdtemp(prefix=f'.{self.path.name}.', dir=parent))
        self._writer = Writer(self._tmp / self.path.name, version=9,
                              storage_plugin=StoragePlugin.MCAP)
        self._conns: dict[str, Any] = {}
        self.count = 0
        try:
            self._writer.open()
        except Exception as err:
            shutil.rmtree(self._tmp, ignore_errors=True)
            raise BagError(f'cannot create {self.path}: {err}') from err

    def __enter__(self) -> BagWriter:
        """Enter the context."""
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        """Finish the bag, or remove it if the block raised."""
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def add_topic(self, topic: str, msgtype: str) -> Any:
        """Add a topic (once; a topic without messages is still listed); return its connection.

        Raises:
            BagError: the writer refuses it (e.g. an unknown message type).
        """
        conn = self._conns.get(topic)
        if conn is None:
            try:
                conn = self._writer.add_connection(topic, msgtype, typestore=self.store)
            except Exception as err:
                raise BagError(f'cannot add {topic} ({msgtype}): {err}') from err
            self._conns[topic] = conn
        return conn

    def write_raw(self, topic: str, msgtype: str, t_ns: int, data: bytes | memoryview) -> None:
        """Write one serialized (CDR) message with log time t_ns."""
        conn = self._conns.get(topic)
        if conn is None:
            conn = self.add_topic(topic, msgtype)
        self._writer.write(conn, int(t_ns), data)
        self.count += 1

    def write(self, topic: str, t_ns: int, msg: Any) -> None:
        """Serialize and write one message of a contract topic (TOPIC_TYPES)."""
        msgtype = TOPIC_TYPES.get(topic)
        if msgtype is None:
            raise BagError(f'unknown topic {topic}; known: {", ".join(TOPIC_TYPES)}')
        self.write_raw(topic, msgtype, t_ns, self.store.serialize_cdr(msg, msgtype))

    def close(self) -> None:
        """Finish the bag and move it into place."""
        try:
            self._writer.close()
            (self._tmp / self.path.name).rename(self.path)
        except Exception as err:
            raise BagError(f'cannot finish {self.path}: {err}') from err
        finally:
            shutil.rmtree(self._tmp, ignore_errors=True)

    def abort(self) -> None:
        """Drop everything written so far."""
        try:
            self._writer.close()
        except Exception:  # the bag is being thrown away
            pass
        shutil.rmtree(self._tmp, ignore_errors=True)


def write_bag(path: str | os.PathLike[str], messages: Iterable[tuple[int, str, Any]],
              store: Any = None) -> int:
    """Write (log_time_ns, topic, message) tuples into a new mcap bag at path, atomically.

    Returns:
        The number of messages written.

    Raises:
        BagError: the path exists, a topic is unknown, or writing fails (nothing is left).
    """
    with BagWriter(path, store) as writer:
        for t, topic, msg in messages:
            writer.write(topic, t, msg)
    return writer.count


def write_sim_bag(path: str | os.PathLike[str], sim: SimResult,
                  frames: Frames = Frames()) -> int:
    """Write a simulated run as a bag (log time = stamp); returns the message count."""
    store = typestore()
    types = conversions.typestore_types(store)
    return write_bag(path, sim_messages(sim, types, frames), store)


@dataclasses.dataclass(frozen=True)
class BagInfo:
    """What a bag holds: topic -> (type, message count), its time span (ns)."""

    topics: dict[str, tuple[str, int]]
    start_ns: int
    end_ns: int
    message_count: int


class BagReader:
    """Read a rosbag2 bag (mcap or sqlite3) with rosbags; a context manager.

    Raises BagError, naming the path, where the bag is missing, corrupt or truncated.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        """Open the bag at path (a bag directory)."""
        from rosbags.rosbag2 import Reader
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f'{self.path}: no such bag')
        try:
            self._reader = Reader(self.path)
            self._reader.open()
        except Exception as err:  # rosbags raises its own ReaderError and others
            raise BagError(f'{self.path}: cannot read bag: {err}') from err
        self._store: Any = None

    @property
    def store(self) -> Any:
        """Return the rosbags type store, built at first use (it takes most of a second)."""
        if self._store is None:
            self._store = typestore()
        return self._store

    def __enter__(self) -> BagReader:
        """Enter the context."""
        return self

    def __exit__(self, *exc: object) -> None:
        """Close the bag."""
        self.close()

    def close(self) -> None:
        """Close the bag."""
        self._reader.close()

    def info(self) -> BagInfo:
        """Return the bag's topics, types, counts and time span."""
        topics = {c.topic: (c.msgtype, c.msgcount) for c in self._reader.connections}
        return BagInfo(topics, self._reader.start_time, self._reader.end_time,
                       self._reader.message_count)

    def raw(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, str, int, bytes]]:
        """Yield (topic, msgtype, log_time_ns, serialized bytes) in log-time order."""
        wanted = None if topics is None else set(topics)
        conns = [c for c in self._reader.connections if wanted is None or c.topic in wanted]
        try:
            for conn, t, data in self._reader.messages(connections=conns):
                yield conn.topic, conn.msgtype, t, data
        except Exception as err:
            raise BagError(f'{self.path}: bag is corrupt or truncated: {err}') from err

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, Any]]:
        """Yield (topic, log_time_ns, deserialized message) in log-time order."""
        for topic, msgtype, t, data in self.raw(topics):
            try:
                msg = self.store.deserialize_cdr(data, msgtype)
            except Exception as err:
                raise BagError(f'{self.path}: cannot decode a {msgtype} message on {topic} '
                               f'at {t} ns: {err}') from err
            yield topic, t, msg
