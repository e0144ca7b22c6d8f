"""ROS parameters of the nodes: declared once with descriptors, read into the core's config.

The estimator's parameters are the fields of :class:`EstimatorConfig`, with their meaning from
``FIELD_DOCS``; the declared type follows the field's default (string, double, double array,
bool, integer). :func:`estimator_config` declares them all on a node and returns the validated
config, or raises :class:`ParameterError` with a message naming the parameter and what it
accepts.

An integer given for a double (``frequency:=50``, ``initial_state: [1, 0, 0, 0]``) is taken as
that double: :func:`declare` reads the override first (declared for a moment with dynamic
typing, then undeclared) and declares the typed parameter with the converted value, so its
descriptor (range, read_only) checks it as it checks a double. Everything else is refused as
before: a string, a bool or a double for an integer.
"""
from __future__ import annotations

from collections.abc import Callable
import dataclasses
from enum import Enum
import math
from typing import Any, TypeVar

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterException, ParameterUninitializedException)
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSPolicyKind, QoSProfile
from rclpy.qos_overriding_options import InvalidQosOverridesError, QoSOverridingOptions
from relloc_ros.core.config import EstimatorConfig, FIELD_DOCS, FieldDoc
from relloc_ros.core.errors import ConfigError, RellocError
from relloc_ros.core.team import normalized_prefix

_TYPE_NAMES = {
    ParameterType.PARAMETER_STRING: 'string',
    ParameterType.PARAMETER_DOUBLE: 'double',
    ParameterType.PARAMETER_DOUBLE_ARRAY: 'double array',
    ParameterType.PARAMETER_BOOL: 'bool',
    ParameterType.PARAMETER_INTEGER: 'integer',
    ParameterType.PARAMETER_INTEGER_ARRAY: 'integer array',
    ParameterType.PARAMETER_STRING_ARRAY: 'string array',
}


class ParameterError(RellocError):
    """A node parameter has a wrong type or value; the message names it."""


E = TypeVar('E')


def _valid_depth(qos: QoSProfile) -> SetParametersResult:
    """Refuse a negative history depth (rcl's own error names no parameter)."""
    if qos.depth < 0:
        return SetParametersResult(successful=False, reason=f'depth {qos.depth} is negative')
    return SetParametersResult(successful=True)


#: The QoS policies the parameters ``qos_overrides.<topic>.<publisher|subscription>.<policy>``
#: may set on every publication and subscription of the nodes: rclpy's default set (history,
#: depth, reliability) and durability.
QOS_OVERRIDES = QoSOverridingOptions(policy_kinds=(
    *QoSOverridingOptions.with_default_policies().policy_kinds, QoSPolicyKind.DURABILITY),
    callback=_valid_depth)


def with_qos_overrides(node: Node, create: Callable[..., E], msg_type: Any, topic: str,
                       *args: Any, **kwargs: Any) -> E:
    """Create a publisher or subscription open to QoS overrides: ``create(msg_type, topic, ...)``.

    The overrides are read-only parameters named after the resolved topic name (namespace and
    remapping applied), e.g. ``qos_overrides./robot1/local/odom.subscription.depth``; the QoS
    given is the default, and is not changed (rclpy applies the overrides to the profile it is
    given: a copy here, so a profile shared by several topics keeps its values).

    Raises:
        ParameterError: an override of the wrong type or value (naming the topic).
    """
    args = tuple(QoSProfile(**{k.lstrip('_'): getattr(a, k) for k in QoSProfile.__slots__})
                 if isinstance(a, QoSProfile) else a for a in args)
    try:
        return create(msg_type, topic, *args, qos_overriding_options=QOS_OVERRIDES, **kwargs)
    except (InvalidParameterTypeException, InvalidParameterValueException, ParameterException,
            InvalidQosOverridesError, RuntimeError, ValueError, AssertionError) as err:
        raise ParameterError(f"qos_overrides of '{node.resolve_topic_name(topic)}': {err}") \
            from err


def ros_default(value: Any) -> tuple[Any, int]:
    """Return (ROS value, ParameterType) for a config default."""
    if isinstance(value, Enum):
        return value.value, ParameterType.PARAMETER_STRING
    if isinstance(value, bool):
        return value, ParameterType.PARAMETER_BOOL
    if isinstance(value, int):
        return value, ParameterType.PARAMETER_INTEGER
    if isinstance(value, float):
        return value, ParameterType.PARAMETER_DOUBLE
    if isinstance(value, str):
        return value, ParameterType.PARAMETER_STRING
    if isinstance(value, tuple) and all(isinstance(v, float) for v in value):
        return list(value), ParameterType.PARAMETER_DOUBLE_ARRAY
    if isinstance(value, tuple) and all(isinstance(v, int) for v in value):
        return list(value), ParameterType.PARAMETER_INTEGER_ARRAY
    raise TypeError(f'no ROS parameter type for {value!r}')


def descriptor(name: str, doc: FieldDoc, ptype: int) -> ParameterDescriptor:
    """Build the ParameterDescriptor of one parameter (description, constraints, range)."""
    d = ParameterDescriptor(name=name, type=ptype, description=doc.description,
                            additional_constraints=doc.constraints, read_only=True)
    if doc.bounds is not None and ptype == ParameterType.PARAMETER_DOUBLE:
        d.floating_point_range = [FloatingPointRange(from_value=float(doc.bounds[0]),
                                                     to_value=float(doc.bounds[1]), step=0.0)]
    if doc.bounds is not None and ptype == ParameterType.PARAMETER_INTEGER:
        d.integer_range = [IntegerRange(from_value=int(doc.bounds[0]),
                                        to_value=int(doc.bounds[1]), step=1)]
    return d


def widened(value: Any, ptype: int) -> Any:
    """Return an override value as the parameter's type takes it: integers for doubles as doubles.

    Anything else (a string, a bool, a double for an integer) is returned as it is, for the
    typed declaration to refuse.
    """
    def integer(v: Any) -> bool:
        return isinstance(v, int) and not isinstance(v, bool)
    if ptype == ParameterType.PARAMETER_DOUBLE and integer(value):
        return float(value)
    if ptype == ParameterType.PARAMETER_DOUBLE_ARRAY and not isinstance(value, (str, bytes)) \
            and hasattr(value, '__len__') and len(value) and all(integer(v) for v in value):
        return [float(v) for v in value]
    return value


#: Default of the probe in :func:`_override`: no override can give this value.
_NO_OVERRIDE = '\0relloc: no override'


def _override(node: Node, name: str) -> tuple[bool, Any]:
    """Return (whether the node's overrides set a parameter, its value), leaving it undeclared.

    An override rcl read as no value (``name:=[]``) is present, with the value None.
    """
    param = node.declare_parameter(name, _NO_OVERRIDE, ParameterDescriptor(dynamic_typing=True))
    node.undeclare_parameter(name)
    return param.value != _NO_OVERRIDE, param.value


def declare(node: Node, name: str, default: Any, doc: FieldDoc) -> Any:
    """Declare one parameter and return its value as plain Python.

    A parameter declared already (by an earlier attempt, e.g. a lifecycle node's configure)
    keeps its value.

    Raises:
        ParameterError: the override has the wrong type or is out of range.
    """
    value, ptype = ros_default(default)
    wrong_type = ParameterError(f"parameter '{name}': expected a {_TYPE_NAMES[ptype]}; "
                                f'{doc.constraints or doc.description}')
    try:
        if node.has_parameter(name):
            param = node.get_parameter(name)
        elif ptype in (ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_DOUBLE_ARRAY):
            # (rclpy types the parameter by the value given; the override is applied here)
            overridden, override = _override(node, name)
            if overridden:
                value = widened(override, ptype)
                if value is None or Parameter.Type.from_parameter_value(value).value != ptype:
                    raise wrong_type
            param = node.declare_parameter(name, value, descriptor(name, doc, ptype),
                                           ignore_override=True)
        else:
            param = node.declare_parameter(name, value, descriptor(name, doc, ptype))
    except InvalidParameterTypeException as err:
        raise wrong_type from err
    except (InvalidParameterValueException, ParameterException) as err:
        raise ParameterError(f"parameter '{name}': {err}; allowed: "
                             f'{doc.constraints or doc.description}') from err
    out = param.value
    if ptype in (ParameterType.PARAMETER_DOUBLE_ARRAY, ParameterType.PARAMETER_INTEGER_ARRAY):
        out = list(out)
    return out


def estimator_config(node: Node) -> EstimatorConfig:
    """Declare every estimator parameter on the node and return the validated config.

    Raises:
        ParameterError: naming the parameter, for a bad type, range or value.
    """
    defaults = EstimatorConfig()
    values = {f.name: declare(node, f.name, getattr(defaults, f.name), FIELD_DOCS[f.name])
              for f in dataclasses.fields(EstimatorConfig)}
    try:
        return EstimatorConfig.from_mapping(values)
    except ConfigError as err:
        raise ParameterError(f'parameter {err}') from err


#: Team mode's parameters of the estimator (declared by :func:`team_parameters`).
TEAM_DOCS: dict[str, FieldDoc] = {
    'robot_name': FieldDoc("Team mode: this robot's name, one of team."),
    'team': FieldDoc(
        "Team mode: every robot's name (this robot's included); empty runs the single-target "
        'estimator.', constraints='names of letters, digits and underscores'),
    'team_prefix': FieldDoc(
        "Team mode: namespace of the team's topics (/<prefix>/R/odom, "
        '/<prefix>/R/sightings/S); empty: /R/odom, /R/sightings/S.',
        constraints='empty, or name tokens separated by /'),
}


def declare_names(node: Node, name: str, doc: FieldDoc) -> tuple[str, ...]:
    """Declare a string-array parameter without a default and return its value (empty if unset).

    (rclpy gives an unset string array no value: it is declared by type. A lifecycle node's
    second configure finds it declared already, still unset or with its value.)

    Raises:
        ParameterError: the override is not a string array.
    """
    try:
        if node.has_parameter(name):
            try:
                param = node.get_parameter(name)
            except ParameterUninitializedException:
                return ()
        else:
            param = node.declare_parameter(
                name, Parameter.Type.STRING_ARRAY,
                descriptor(name, doc, ParameterType.PARAMETER_STRING_ARRAY))
    except (InvalidParameterTypeException, InvalidParameterValueException,
            ParameterException) as err:
        raise ParameterError(f"parameter '{name}': expected a string array of robot names; "
                             f'{doc.constraints}') from err
    return tuple(str(v) for v in (param.value or ()))


def team_parameters(node: Node) -> tuple[str, tuple[str, ...], str]:
    """Declare the team-mode parameters; return (robot_name, team, team_prefix).

    ``team`` is empty unless given (then the node runs the single-target estimator).

    Raises:
        ParameterError: a parameter of the wrong type, or a prefix that is not a name.
    """
    name = declare(node, 'robot_name', '', TEAM_DOCS['robot_name'])
    prefix = str(declare(node, 'team_prefix', '', TEAM_DOCS['team_prefix'])).strip('/')
    team = declare_names(node, 'team', TEAM_DOCS['team'])
    try:
        prefix = normalized_prefix(prefix)
    except ConfigError as err:
        raise ParameterError(f'parameter {err}') from err
    return str(name), team, prefix


#: The simulator node's parameters: name -> (default, meaning).
SIM_PARAMETERS: dict[str, tuple[Any, FieldDoc]] = {
    'scenario': ('permanent', FieldDoc(
        "Velocity schedule: the paper's 'permanent' or 'non_permanent' scenario, or 'custom' "
        '(from the schedule parameter).', constraints="'permanent', 'non_permanent', 'custom'")),
    'schedule': ((0.0,) * 9, FieldDoc(
        'Custom schedule, rows of [t_start (s), vlx, vly, vlz (m/s), wl (rad/s), vix, viy, viz '
        '(m/s), wi (rad/s)] concatenated; used when scenario is custom.',
        constraints='a multiple of 9 values, first t_start 0, ascending')),
    'duration': (30.0, FieldDoc('Length of the run (s).', (0.01, 1e6), '> 0')),
    'odom_rate': (100.0, FieldDoc('Odometry rate of both robots (Hz).', (0.1, 10000.0))),
    'sighting_rate': (20.0, FieldDoc('Rate of both sighting topics (Hz).', (0.01, 10000.0))),
    'process_noise': ((5e-3, 1e-5, 1e-5, 2e-2), FieldDoc(
        'Noise density on the target twist (vx, vy, vz, wz), target frame (m^2/s, rad^2/s): '
        "the paper's Q.", constraints='4 values >= 0')),
    'position_noise': ((0.05, 0.05, 0.05), FieldDoc(
        'Variances of the simulated relative position sensor (m^2).',
        constraints='3 values >= 0')),
    'range_bearing_noise': ((0.01, 0.0025, 0.0025), FieldDoc(
        'Variances of simulated range (m^2), azimuth, elevation (rad^2).',
        constraints='3 values >= 0')),
    'local_odom_noise': ((0.0, 0.0, 0.0, 0.0), FieldDoc(
        "Variances of the local robot's reported twist per sample ((m/s)^2, (rad/s)^2); also "
        'published as the odometry twist covariance.', constraints='4 values >= 0')),
    'target_odom_noise': ((0.0, 0.0, 0.0, 0.0), FieldDoc(
        'As local_odom_noise, for the target robot.', constraints='4 values >= 0')),
    'initial_state': ((2.0, 0.0, 0.5, 0.0), FieldDoc(
        'True relative pose at the start: x, y, z (m), theta (rad).', constraints='4 values')),
    'seed': (0, FieldDoc('Seed of the noise generator.', (0, 2 ** 31 - 1))),
    'on_end': ('stop', FieldDoc(
        "After duration: 'stop' exits the node, 'hold' stays up publishing nothing.",
        constraints="'stop' or 'hold'")),
    'wait_for_subscribers': (0, FieldDoc(
        'Start the run only once local/odom (team mode: every odometry and sighting topic) has '
        'this many matched subscriptions.', (0, 1000))),
    'clock_speed': (0.0, FieldDoc(
        'With a value > 0 the node is the clock: it publishes /clock itself, one odometry period '
        'of simulated time per step, at this many simulated seconds per wall second (the '
        "achieved speed is logged at the end); 0 follows the node's own clock.",
        (0.0, 10000.0), '>= 0; > 0 needs use_sim_time false')),
    'clock_start': (1000.0, FieldDoc(
        'Time (s) of /clock at the start of the run, when clock_speed > 0.', (0.001, 1e9))),
    'local_frame': ('base_link', FieldDoc('Body frame of the local robot (sightings, truth).')),
    'target_frame': ('target_base_link', FieldDoc('Body frame of the target robot.')),
    'odom_frame': ('odom', FieldDoc('frame_id of both odometry messages.')),
    'mode': ('pair', FieldDoc(
        "'pair': a local and a target robot on the topics above; 'team': team_size robots, "
        'each on its own circle, with every odometry, every sighting and the truth of every '
        'ordered pair on the team topics (scenario, schedule, initial_state, position_noise, '
        'the odometry noises and the frames are unused there).',
        constraints="'pair' or 'team'")),
    'team_size': (4, FieldDoc(
        'Team mode: number of robots, named robot1 .. robotN.', (2, 64))),
    'team_prefix': ('', FieldDoc(
        "Team mode: namespace of the team topics: '' gives /robot1/odom, 'sim' "
        '/sim/robot1/odom.',
        constraints="'' or names of letters, digits, underscores separated by '/'")),
    'field_of_view': (2.0 * math.pi / 3.0, FieldDoc(
        "Team mode: full horizontal angle of each robot's sensor, centred on its heading (rad).",
        (0.0, 2.0 * math.pi), '> 0, at most 2 pi')),
    'max_range': (6.0, FieldDoc('Team mode: farthest sighting (m).', (0.0, 1e6), '> 0')),
    'miss_probability': (0.2, FieldDoc(
        'Team mode: chance that a robot in view and in range is not sighted.', (0.0, 1.0),
        '>= 0 and < 1')),
    'start_time': (0.0, FieldDoc(
        'Time zero of the run on the node clock (s since the epoch), for several sim_nodes '
        'that run one team between them (same seed and parameters, each publishing its own '
        'robots): messages due before this node started are skipped, so a robot started again '
        'rejoins the run where it is. 0: the run starts when wait_for_subscribers is met.',
        (0.0, 1e10), '>= 0; > 0 needs clock_speed 0')),
}

#: The simulator's string-array parameters (no default: see :func:`declare_names`).
SIM_NAME_PARAMETERS: dict[str, FieldDoc] = {
    'publish_robots': FieldDoc(
        'Team mode: the robots whose odometry, sightings (as the observer) and truth (as L) '
        'this node publishes; empty: every robot.',
        constraints='names among robot1 .. robot<team_size>, no repeats'),
}


#: The simulator's parameters that team mode reads (the others are pair mode's alone).
TEAM_MODE_PARAMETERS = ('mode', 'team_size', 'team_prefix', 'duration', 'odom_rate',
                        'sighting_rate', 'field_of_view', 'max_range', 'miss_probability',
                        'range_bearing_noise', 'process_noise', 'seed', 'on_end',
                        'wait_for_subscribers', 'clock_speed', 'clock_start', 'start_time')


def sim_parameters(node: Node) -> dict[str, Any]:
    """Declare the simulator's parameters on the node and return their values.

    Raises:
        ParameterError: naming the parameter, for a bad type or range.
    """
    values = {name: declare(node, name, default, doc)
              for name, (default, doc) in SIM_PARAMETERS.items()}
    values.update({name: declare_names(node, name, doc)
                   for name, doc in SIM_NAME_PARAMETERS.items()})
    return values
