"""Read a ROS 2 parameters YAML file for one node, as ``--params-file`` would apply it.

Accepted forms (those rcl's YAML parser accepts)::

    estimator_node:              # the node by name (optionally with a namespace:
      ros__parameters: {...}     # /robot1/estimator_node, or nested robot1: estimator_node:)
    /**:                         # every node
      ros__parameters: {...}
    /**/estimator_node:          # the node in any namespace
      ros__parameters: {...}

Wildcard entries apply first, then entries naming the node, later entries overriding
earlier ones, as in ROS 2.

Every rclpy node also takes the parameters in :data:`ROS_NODE_PARAMETERS` (``use_sim_time``,
typical in a ``/**`` entry for bag playback); offline tools drop them with
:func:`without_ros_parameters` rather than treat them as the estimator's.

An integer where a double is meant is taken as that double, as the nodes take it
(relloc_ros.ros.params): offline, :class:`EstimatorConfig` converts it; for rcl, which refuses a
list mixing integers and doubles before any node sees it, :func:`widen_mixed_arrays` rewrites
such a list (``[0.005, 0, 0, 0.02]``) as doubles in the text of a params file or ``-p`` value.
"""
from __future__ import annotations

import os
import re
from typing import Any

from relloc_ros.core.errors import ConfigError

#: Parameters rclpy declares on every node (``qos_overrides`` is the root of the nested
#: ``qos_overrides./topic.publisher.*`` form): not the estimator's.
ROS_NODE_PARAMETERS = frozenset({'use_sim_time', 'start_type_description_service',
                                 'qos_overrides'})


#: A plain YAML scalar rcl reads as an integer, and one it reads as a double (decimal forms).
_INTEGER = re.compile(r'[+-]?[0-9]+')
_DOUBLE = re.compile(r'[+-]?([0-9]+\.[0-9]*|\.[0-9]+|[0-9]+)([eE][+-]?[0-9]+)?')


def widen_mixed_arrays(text: str) -> str:
    """Return YAML text with the integers of lists mixing integers and doubles made doubles.

    rcl takes a YAML list for an array parameter only when its items share one type, so
    ``[0.005, 0, 0, 0.02]`` stops a node before it starts. Such a list can only mean a double
    array: each integer item gets a ``.0`` (``0`` -> ``0.0``), in place, leaving every other
    character of the text as it was. Text that is not valid YAML is returned unchanged (rcl
    reports it).
    """
    import yaml
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return text
    ends: list[int] = []
    stack = [root] if root is not None else []
    while stack:
        node = stack.pop()
        if isinstance(node, yaml.MappingNode):
            stack.extend(value for _, value in node.value)
        elif isinstance(node, yaml.SequenceNode):
            items = node.value
            if items and all(isinstance(i, yaml.ScalarNode) and i.style is None
                             and _DOUBLE.fullmatch(i.value) for i in items):
                integers = [i for i in items if _INTEGER.fullmatch(i.value)]
                if 0 < len(integers) < len(items):
                    ends.extend(i.end_mark.index for i in integers)
            else:
                stack.extend(items)
    for end in sorted(ends, reverse=True):
        text = text[:end] + '.0' + text[end:]
    return text


def _entries(tree: Any, prefix: str) -> list[tuple[str, dict[str, Any]]]:
    out: list[tuple[str, dict[str, Any]]] = []
    if not isinstance(tree, dict):
        return out
    for key, value in tree.items():
        if not isinstance(value, dict):
            continue
        name = f'{prefix}/{str(key).strip("/")}' if prefix else '/' + str(key).strip('/')
        if 'ros__parameters' in value:
            params = value['ros__parameters']
            if not isinstance(params, dict):
                raise ConfigError(f'{name}: ros__parameters must be a mapping')
            out.append((name, params))
        out.extend(_entries({k: v for k, v in value.items() if k != 'ros__parameters'}, name))
    return out


def node_parameters(path: str | os.PathLike[str], node: str = 'estimator_node') -> dict[str, Any]:
    """Return the parameters a params file gives the node (root namespace or any).

    Raises:
        ConfigError: unreadable YAML, no entry for the node, or a malformed entry.
    """
    import yaml
    try:
        with open(path, encoding='utf-8') as f:
            tree = yaml.safe_load(f)
    except (OSError, yaml.YAMLError) as err:
        raise ConfigError(f'{path}: cannot read parameters file: {err}') from err
    entries = _entries(tree, '')
    if not entries:
        raise ConfigError(f'{path}: no "<node>: ros__parameters:" entry found')
    # An entry applies when its node name (the last path component) is the node or a
    # wildcard; the namespace part is not checked (offline there is none to check against).
    wildcard = [p for name, p in entries if name.rsplit('/', 1)[-1] in ('*', '**')]
    named = [p for name, p in entries if name.rsplit('/', 1)[-1] == node]
    if not wildcard and not named:
        raise ConfigError(f'{path}: no parameters for {node} (entries: '
                          f'{", ".join(name for name, _ in entries)})')
    merged: dict[str, Any] = {}
    for params in wildcard + named:
        merged.update(params)
    return merged


def without_ros_parameters(params: dict[str, Any]) -> dict[str, Any]:
    """Return params without the parameters every rclpy node has (ROS_NODE_PARAMETERS)."""
    return {k: v for k, v in params.items()
            if k not in ROS_NODE_PARAMETERS and not k.startswith('qos_overrides.')}
