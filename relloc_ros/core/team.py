"""Team mode's names: robots, the topic prefix, the team topics and frames (the contract's).

A robot name is one ROS name token: letters, digits and underscores, not starting with a digit
(``NAME``). A simulated team's robots are ``robot1`` .. ``robotN``. The team topics are
absolute, under ``/<prefix>`` when a prefix is given::

    /P/R/odom               R's odometry
    /P/R/sightings/S        R's sightings of S
    /P/ground_truth/L/T     T's true pose in L's frame

and the frames ``R/odom`` and ``R/base_link`` take no prefix.
"""
from __future__ import annotations

import re

from relloc_ros.core.errors import ConfigError

#: A robot name (and a token of the prefix): one ROS name token.
NAME = r'[A-Za-z_][A-Za-z0-9_]*'
_NAME = re.compile(NAME)


def is_name(name: object) -> bool:
    """Tell whether name is a robot name (one ROS name token)."""
    return isinstance(name, str) and _NAME.fullmatch(name) is not None


def robot_names(count: int) -> tuple[str, ...]:
    """Return the names of a simulated team: ``robot1`` .. ``robot<count>``.

    Args:
        count: team size, >= 1.
    """
    return tuple(f'robot{k + 1}' for k in range(count))


def normalized_prefix(prefix: str) -> str:
    """Return a topic prefix without its leading and trailing slashes ('' for none).

    Args:
        prefix: '' or tokens separated by '/', e.g. 'sim', '/sim', 'fleet/a'.

    Raises:
        ConfigError: a token is empty or not letters, digits and underscores (not starting
            with a digit).
    """
    inner = str(prefix).strip('/')
    if inner and not all(is_name(token) for token in inner.split('/')):
        raise ConfigError(f'team_prefix: {prefix!r} is not a topic namespace (names of '
                          'letters, digits and underscores, not starting with a digit, '
                          "separated by '/')")
    return inner


def topic(prefix: str, *parts: str) -> str:
    """Return the absolute name ``/<prefix>/<parts...>`` (``/<parts...>`` without a prefix).

    Raises:
        ConfigError: a bad prefix (:func:`normalized_prefix`).
    """
    inner = normalized_prefix(prefix)
    return '/' + '/'.join(((inner,) if inner else ()) + parts)


def odom_topic(robot: str, prefix: str = '') -> str:
    """Return robot R's odometry topic, ``/P/R/odom`` (``/R/odom`` without a prefix).

    Args:
        robot: R's name.
        prefix: the topic prefix P.

    Raises:
        ConfigError: a bad prefix (:func:`normalized_prefix`).
    """
    return topic(prefix, robot, 'odom')


def sighting_topic(observer: str, target: str, prefix: str = '') -> str:
    """Return the topic of R's sightings of S, ``/P/R/sightings/S``.

    Args:
        observer: R's name.
        target: S's name.
        prefix: the topic prefix P.

    Raises:
        ConfigError: a bad prefix (:func:`normalized_prefix`).
    """
    return topic(prefix, observer, 'sightings', target)


def truth_topic(local: str, target: str, prefix: str = '') -> str:
    """Return the topic of T's true pose in L's frame, ``/P/ground_truth/L/T``.

    Args:
        local: L's name.
        target: T's name.
        prefix: the topic prefix P.

    Raises:
        ConfigError: a bad prefix (:func:`normalized_prefix`).
    """
    return topic(prefix, 'ground_truth', local, target)


def odom_frame(robot: str) -> str:
    """Return the frame_id of R's odometry, ``R/odom``."""
    return f'{robot}/odom'


def base_frame(robot: str) -> str:
    """Return R's body frame, ``R/base_link`` (odometry child frame, sightings, truth)."""
    return f'{robot}/base_link'
