"""What a team run publishes: the team's topic names, frames, and every message in stamp order.

Names (the team-mode contract): the robots of a simulated team are ``robot1`` .. ``robotN``
(:func:`robot_names`). With a topic prefix P (empty by default) robot R's topics are

    /P/R/odom               R's odometry, frame_id ``R/odom``, child_frame_id ``R/base_link``
    /P/R/sightings/S        R's sighting of S (range, azimuth, elevation), frame ``R/base_link``,
                            for every ordered pair R != S
    /P/ground_truth/L/T     the true pose of T in L's frame, frame ``L/base_link``, for every
                            ordered pair L != T

and without a prefix ``/R/odom``, ``/R/sightings/S``, ``/ground_truth/L/T``. Frames never take
the prefix.

The plan (:func:`team_message_plan`) lists every message of a :class:`TeamSimResult` once:
every robot's odometry and the truth of every ordered pair at each grid stamp, every sighting
at its stamp; ordered by stamp, and within a stamp odometry (robot order), then sightings, then
truth (topic order: :attr:`TeamPlan.topics`).

Odometry variance (:func:`odometry_variance`): each robot's true twist is its reported one plus
white noise of density q (``process_noise``), a draw of variance ``q / dt`` per grid step of dt;
that per-sample variance is what the odometry carries (an estimator that turns a variance into
a density as ``variance * period`` gets q back).

Pure: strings and numpy, no ROS imports.
"""
from __future__ import annotations

import dataclasses
import enum
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

# (the names are core.team's; sim_node and the tests read them here too)
from relloc_ros.core.team import (base_frame, normalized_prefix, odom_frame,  # noqa: F401
                                  odom_topic, robot_names, sighting_topic, truth_topic)
from relloc_ros.sim.team import TeamSimConfig, TeamSimResult

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: One token of a topic prefix: letters, digits, underscores, not starting with a digit.


class TeamKind(enum.IntEnum):
    """What a team topic carries."""

    ODOM = 0
    SIGHTING = 1
    TRUTH = 2


class TeamTopic(NamedTuple):
    """One topic of a team run.

    Attributes:
        name: absolute topic name (prefix applied).
        kind: what it carries.
        robot: index of R (odometry), the observer (sighting) or L (truth).
        other: index of the target S or T; equal to ``robot`` for odometry.
        frame_id: header frame of its messages.
    """

    name: str
    kind: TeamKind
    robot: int
    other: int
    frame_id: str


def team_topics(robots: int, prefix: str = '') -> tuple[TeamTopic, ...]:
    """Return every topic of a team: odometry, then sightings, then truth, pairs in order.

    Args:
        robots: team size N.
        prefix: the topic prefix P.

    Returns:
        N odometry topics (robot order), N (N - 1) sighting topics and N (N - 1) truth topics
        (ordered pairs (a, b), a != b, a-major).

    Raises:
        ConfigError: a bad prefix (:func:`normalized_prefix`).
    """
    names = robot_names(robots)
    pairs = [(a, b) for a in range(robots) for b in range(robots) if a != b]
    odom = [TeamTopic(odom_topic(names[r], prefix), TeamKind.ODOM, r, r, odom_frame(names[r]))
            for r in range(robots)]
    sight = [TeamTopic(sighting_topic(names[a], names[b], prefix), TeamKind.SIGHTING, a, b,
                       base_frame(names[a])) for a, b in pairs]
    truth = [TeamTopic(truth_topic(names[a], names[b], prefix), TeamKind.TRUTH, a, b,
                       base_frame(names[a])) for a, b in pairs]
    return tuple(odom + sight + truth)


def odometry_variance(config: TeamSimConfig) -> FloatArray:
    """Return (4,) the per-sample variance of every robot's reported twist (module docstring).

    Args:
        config: the team's settings.

    Returns:
        ``process_noise * odom_rate_hz`` ((m/s)^2, (rad/s)^2), for [vx, vy, vz, wz].
    """
    return np.asarray(config.process_noise, dtype=np.float64) * float(config.odom_rate_hz)


@dataclasses.dataclass(frozen=True, eq=False)
class TeamPlan:
    """Every message of a team run, in publication order (module docstring).

    Attributes:
        topics: the run's topics (:func:`team_topics`).
        stamps_ns: (M,) each message's stamp, ns since the run's start (t = 0), ascending.
        topic: (M,) index of each message's topic in ``topics``.
        row: (M,) the grid row of an odometry or truth message, the sighting's index in the
            result of a sighting.
    """

    topics: tuple[TeamTopic, ...]
    stamps_ns: IntArray
    topic: IntArray
    row: IntArray


def team_message_plan(team: TeamSimResult, prefix: str = '') -> TeamPlan:
    """Order every message of a team run by stamp (module docstring).

    Args:
        team: the simulated run.
        prefix: the topic prefix P.

    Returns:
        The plan: N S odometry, N (N - 1) S truth and M sighting messages, S the grid stamps.

    Raises:
        ConfigError: a bad prefix (:func:`normalized_prefix`).
    """
    n = team.config.robots
    topics = team_topics(n, prefix)
    index = {(t.kind, t.robot, t.other): k for k, t in enumerate(topics)}
    grid = team.stamps_ns - team.config.start_ns
    steps = grid.size
    grid_topics = [k for k, t in enumerate(topics) if t.kind != TeamKind.SIGHTING]
    sighting_topic_of = np.array(
        [index[(TeamKind.SIGHTING, int(o), int(t))]
         for o, t in zip(team.observer.tolist(), team.target.tolist())], dtype=np.int64)
    stamps = np.concatenate([np.tile(grid, len(grid_topics)),
                             team.sighting_stamps_ns - team.config.start_ns])
    topic = np.concatenate([np.repeat(np.asarray(grid_topics, dtype=np.int64), steps),
                            sighting_topic_of])
    row = np.concatenate([np.tile(np.arange(steps, dtype=np.int64), len(grid_topics)),
                          np.arange(team.z.shape[0], dtype=np.int64)])
    # by stamp, then topic (odometry < sightings < truth), then row (sightings in sim order)
    order = np.lexsort((row, topic, stamps))
    return TeamPlan(topics, stamps[order].astype(np.int64), topic[order], row[order])


def robots_part(plan: TeamPlan, robots: tuple[int, ...]) -> TeamPlan:
    """Keep the topics of these robots (odometry, sightings as observer, truth as L) of a plan.

    The messages keep their order; topic indices are renumbered over the topics kept.
    """
    keep = [k for k, t in enumerate(plan.topics) if t.robot in robots]
    if len(keep) == len(plan.topics):
        return plan
    renumber = np.full(len(plan.topics), -1, dtype=np.int64)
    renumber[keep] = np.arange(len(keep))
    mask = renumber[plan.topic] >= 0
    return dataclasses.replace(plan, stamps_ns=plan.stamps_ns[mask],
                               topic=renumber[plan.topic[mask]], row=plan.row[mask],
                               topics=tuple(plan.topics[k] for k in keep))
