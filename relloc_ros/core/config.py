"""The estimator's configuration: one validated, frozen object for node, tools and tests.

Every field is checked once, here; the filters take the object as it is. Field names are the
ROS parameter names of the contract (docs/design.md section 5) plus the package's own additions.
:func:`EstimatorConfig.from_mapping` builds the object from plain values (ROS parameters, a
YAML params file, command-line options) and raises :class:`ConfigError` naming the field and,
for choices, the allowed values.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
import dataclasses
from enum import Enum
import math
from typing import Any

import numpy as np
import numpy.typing as npt

from relloc_ros.core.errors import ConfigError

FloatArray = npt.NDArray[np.float64]


class FilterKind(str, Enum):
    """Which filter runs.

    IEKF: the invariant EKF (paper section III). EKF: the EKF (section II-B).
    IEKF_SCHEDULED: the paper's low-cost observer (section V): the IEKF until its gain is
    within schedule_threshold of the tabulated steady-state gain (gain_table), then the
    tabulated gain and covariance (filters.scheduled).
    """

    IEKF = 'iekf'
    EKF = 'ekf'
    IEKF_SCHEDULED = 'iekf_scheduled'


class MeasurementModel(str, Enum):
    """The relative sensor: range-azimuth-elevation (eq. 10) or relative position (eq. 2).

    RECIPROCAL is the target's range-bearing sighting of the local robot, in the target's
    frame; it is fused beside the local sensor (``use_reciprocal``), never as the
    ``measurement_model`` itself.
    """

    RANGE_BEARING = 'range_bearing'
    POSITION = 'position'
    RECIPROCAL = 'reciprocal'


class RangeBearingForm(str, Enum):
    """How the IEKF applies a range-bearing sighting.

    CONVERTED: the paper's form, the sighting turned into a position with noise J R J^T.
    DIRECT: the raw range-bearing innovation with ``H = [dh/dp R(theta_hat), 0]``.
    """

    CONVERTED = 'converted'
    DIRECT = 'direct'


class ProcessNoiseMode(str, Enum):
    """Where the process noise comes from.

    FIXED: the density ``process_noise`` (target frame), discrete covariance Q dt.
    ODOMETRY: from the twists' variances, ``G Q_u G^T dt``, G = df/du (see the filters).
    AUTO: ODOMETRY while both robots' twists carry a variance, FIXED otherwise.
    """

    FIXED = 'fixed'
    ODOMETRY = 'odometry'
    AUTO = 'auto'


class FrameIdPolicy(str, Enum):
    """What the node does with a sighting whose frame_id is not local_frame (or is empty).

    IGNORE: no check. WARN: counted (frame_id_mismatch) and warned, still used. REJECT: counted
    and not used.
    """

    IGNORE = 'ignore'
    WARN = 'warn'
    REJECT = 'reject'


#: Variance (rad^2) of a heading that is unknown: uniform on [-pi, pi).
UNKNOWN_HEADING_VARIANCE = math.pi ** 2 / 3.0
#: Most heading hypotheses a filter starts with (heading_hypotheses).
MAX_HEADING_HYPOTHESES = 36


@dataclasses.dataclass(frozen=True)
class EstimatorConfig:
    """Validated estimator settings; each field is described in :data:`FIELD_DOCS`."""

    filter: FilterKind = FilterKind.IEKF  # noqa: A003 (the contract's parameter name)
    measurement_model: MeasurementModel = MeasurementModel.RANGE_BEARING
    frequency: float = 50.0
    process_noise: tuple[float, ...] = (5e-3, 1e-5, 1e-5, 2e-2)
    measurement_noise: tuple[float, ...] = (0.01, 0.0025, 0.0025)
    position_noise: tuple[float, ...] = (0.05, 0.05, 0.05)
    initial_state: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0)
    initial_covariance: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)
    local_frame: str = 'base_link'
    range_bearing_form: RangeBearingForm = RangeBearingForm.CONVERTED
    process_noise_mode: ProcessNoiseMode = ProcessNoiseMode.AUTO
    local_twist_variance: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    target_twist_variance: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    process_noise_floor: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    local_twist_noise_gain: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    target_twist_noise_gain: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    init_from_first_sighting: bool = True
    init_heading_variance: float = UNKNOWN_HEADING_VARIANCE
    gate_threshold: float = 0.0
    sensor_timeout: float = 1.0
    dropout_twist_variance: tuple[float, ...] = (0.25, 0.25, 0.25, 0.25)
    range_correction: tuple[float, ...] = (0.0, 0.0)
    range_noise_model: tuple[float, ...] = (0.0, 0.0)
    odometry_delay: float = 0.0
    sighting_delay: float = 0.0
    odometry_scale: tuple[float, ...] = (1.0, 1.0)
    queue_limit: int = 10000
    use_reciprocal: bool = False
    max_speed: float = 50.0
    max_yaw_rate: float = 20.0
    max_range: float = 1000.0
    history_length: float = 2.0
    max_time_jump: float = 10.0
    reinit_after_gated: int = 0
    lost_position_sigma: float = 0.0
    frame_id_policy: FrameIdPolicy = FrameIdPolicy.WARN
    future_tolerance: float = 0.5
    publish_on_sighting: bool = False
    gain_table: str = ''
    schedule_threshold: float = 0.05
    nis_window: int = 20
    nis_alarm_windows: int = 3
    pscale_window: int = 1000
    target_lost_timeout: float = 30.0
    heading_hypotheses: int = 1
    misidentification_check: bool = False
    start_from_reciprocal: bool = False
    team_covariance_transport: bool = True

    def __post_init__(self) -> None:
        """Coerce and validate every field; raise ConfigError naming the first bad one."""
        coerce = object.__setattr__
        coerce(self, 'filter', _choice('filter', self.filter, FilterKind))
        coerce(self, 'measurement_model',
               _choice('measurement_model', self.measurement_model, MeasurementModel,
                       exclude=(MeasurementModel.RECIPROCAL,)))
        coerce(self, 'range_bearing_form',
               _choice('range_bearing_form', self.range_bearing_form, RangeBearingForm))
        coerce(self, 'process_noise_mode',
               _choice('process_noise_mode', self.process_noise_mode, ProcessNoiseMode))
        coerce(self, 'frequency', _number('frequency', self.frequency, positive=True))
        for name, length, non_negative, positive in _VECTORS:
            coerce(self, name, _vector(name, getattr(self, name), length, non_negative, positive))
        coerce(self, 'init_heading_variance',
               _number('init_heading_variance', self.init_heading_variance, positive=True))
        coerce(self, 'gate_threshold',
               _number('gate_threshold', self.gate_threshold, non_negative=True))
        coerce(self, 'sensor_timeout', _number('sensor_timeout', self.sensor_timeout,
                                               positive=True))
        for name in ('max_speed', 'max_yaw_rate', 'max_range'):
            coerce(self, name, _number(name, getattr(self, name), positive=True))
        coerce(self, 'history_length', _number('history_length', self.history_length,
                                               non_negative=True))
        coerce(self, 'lost_position_sigma', _number('lost_position_sigma',
                                                    self.lost_position_sigma,
                                                    non_negative=True))
        coerce(self, 'target_lost_timeout', _number('target_lost_timeout',
                                                    self.target_lost_timeout,
                                                    non_negative=True))
        coerce(self, 'max_time_jump', _number('max_time_jump', self.max_time_jump,
                                              positive=True))
        for name in ('odometry_delay', 'sighting_delay'):
            coerce(self, name, _number(name, getattr(self, name)))
            if not -2.0 <= getattr(self, name) <= 2.0:
                raise ConfigError(f'{name}: must be in -2..2 s, got {getattr(self, name)}')
        if isinstance(self.queue_limit, bool) or not isinstance(self.queue_limit,
                                                                (int, np.integer)):
            raise ConfigError(f'queue_limit: expected an integer, got {self.queue_limit!r}')
        if not 1 <= self.queue_limit <= 10_000_000:
            raise ConfigError(f'queue_limit: must be in 1..10000000, got {self.queue_limit}')
        coerce(self, 'queue_limit', int(self.queue_limit))
        if isinstance(self.reinit_after_gated, bool) or not isinstance(
                self.reinit_after_gated, (int, np.integer)) or not \
                0 <= self.reinit_after_gated <= 1000:
            raise ConfigError('reinit_after_gated: expected an integer in 0..1000, got '
                              f'{self.reinit_after_gated!r}')
        coerce(self, 'reinit_after_gated', int(self.reinit_after_gated))
        if not isinstance(self.local_frame, str) or not self.local_frame.strip():
            raise ConfigError('local_frame: must be a non-empty string')
        if not isinstance(self.publish_on_sighting, bool):
            raise ConfigError(f'publish_on_sighting: must be true or false, got '
                              f'{self.publish_on_sighting!r}')
        if not isinstance(self.use_reciprocal, bool):
            raise ConfigError(f'use_reciprocal: must be true or false, got '
                              f'{self.use_reciprocal!r}')
        if not isinstance(self.misidentification_check, bool):
            raise ConfigError('misidentification_check: must be true or false, got '
                              f'{self.misidentification_check!r}')
        if not isinstance(self.start_from_reciprocal, bool):
            raise ConfigError('start_from_reciprocal: must be true or false, got '
                              f'{self.start_from_reciprocal!r}')
        if not isinstance(self.team_covariance_transport, bool):
            raise ConfigError('team_covariance_transport: must be true or false, got '
                              f'{self.team_covariance_transport!r}')
        if not isinstance(self.init_from_first_sighting, bool):
            raise ConfigError('init_from_first_sighting: must be true or false, got '
                              f'{self.init_from_first_sighting!r}')
        coerce(self, 'frame_id_policy',
               _choice('frame_id_policy', self.frame_id_policy, FrameIdPolicy))
        coerce(self, 'future_tolerance',
               _number('future_tolerance', self.future_tolerance, non_negative=True))
        if not isinstance(self.gain_table, str):
            raise ConfigError(f'gain_table: expected a path (string), got {self.gain_table!r}')
        coerce(self, 'schedule_threshold',
               _number('schedule_threshold', self.schedule_threshold, positive=True))
        if self.schedule_threshold > 1.0:
            raise ConfigError('schedule_threshold: must be in (0, 1], got '
                              f'{self.schedule_threshold}')
        for name, top in (('nis_window', 100_000), ('nis_alarm_windows', 1000),
                          ('heading_hypotheses', MAX_HEADING_HYPOTHESES),
                          ('pscale_window', 1_000_000)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or \
                    not 1 <= value <= top:
                raise ConfigError(f'{name}: expected an integer in 1..{top}, got {value!r}')
            coerce(self, name, int(value))
        if self.start_from_reciprocal and (self.heading_hypotheses < 2
                                           or not self.init_from_first_sighting):
            raise ConfigError('start_from_reciprocal: needs heading_hypotheses of 2 or more and '
                              'init_from_first_sighting (the start is a ring of hypotheses), got '
                              f'heading_hypotheses {self.heading_hypotheses}, '
                              f'init_from_first_sighting {self.init_from_first_sighting}')

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """Names of all fields, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> EstimatorConfig:
        """Build a config from plain values; unspecified fields keep their defaults.

        Raises:
            ConfigError: for an unknown key (listing the known ones) or a bad value.
        """
        known = cls.field_names()
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise ConfigError(f'unknown parameter(s) {", ".join(unknown)}; known: '
                              f'{", ".join(known)}')
        return cls(**dict(values))

    def replace(self, **changes: Any) -> EstimatorConfig:
        """Return a validated copy with some fields changed."""
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        """Plain values (strings, floats, lists), as a params file or ROS parameters hold them."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, Enum):
                v = v.value
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    # Arrays the filters use, built on demand (the config itself holds immutable tuples).

    def position_noise_matrix(self) -> FloatArray:
        """(3, 3) covariance of the relative position sensor (m^2), local frame."""
        return np.diag(self.position_noise)

    def range_bearing_noise_matrix(self) -> FloatArray:
        """(3, 3) covariance of (range, azimuth, elevation) (measurement_noise)."""
        return np.diag(self.measurement_noise)

    def range_bearing_sightings(self, z: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Calibrate range-bearing sightings and give each its covariance.

        With ``range_correction`` = [k0, k2] the range becomes ``r' = r (1 + k0 + k2 a^2)``
        (a the measured azimuth: a camera whose range error depends on where the target sits in
        the image); with ``range_noise_model`` = [s0, k] (either > 0) the range variance is
        ``s0^2 + (k r')^2`` instead of measurement_noise[0] (the azimuth and elevation ones stay).

        Args:
            z: (M, 3) [range (m), azimuth, elevation (rad)].

        Returns:
            (z' (M, 3), covariances (M, 3, 3)).
        """
        z = np.array(z, dtype=np.float64).reshape(-1, 3)
        k0, k2 = self.range_correction
        if k0 or k2:
            z[:, 0] *= 1.0 + k0 + k2 * z[:, 1] ** 2
        noise = np.repeat(np.diag(self.measurement_noise)[None, :, :], z.shape[0], axis=0)
        s0, k = self.range_noise_model
        if s0 or k:
            noise[:, 0, 0] = s0 * s0 + (k * z[:, 0]) ** 2
        return z, noise


@dataclasses.dataclass(frozen=True)
class FieldDoc:
    """What a field means, for ROS parameter descriptors, config files and --help.

    Attributes:
        description: meaning, unit and frame.
        bounds: (low, high) for a scalar, shown to users and enforced by ROS as a range;
            None where there is none (strings, booleans, vectors).
        constraints: the rule in words (allowed values, vector lengths).
    """

    description: str
    bounds: tuple[float, float] | None = None
    constraints: str = ''


#: Meaning of every EstimatorConfig field, keyed by field (= ROS parameter) name.
FIELD_DOCS: dict[str, FieldDoc] = {
    'filter': FieldDoc(
        'Filter: the invariant EKF (paper section III), the EKF (II-B), or the scheduled-gain '
        'observer (iekf_scheduled: the IEKF, then gains and covariance looked up in '
        'gain_table once the gain has converged).',
        constraints="'iekf', 'ekf' or 'iekf_scheduled'"),
    'measurement_model': FieldDoc(
        'Relative sensor: range/azimuth/elevation on topic range_bearing, or a relative '
        'position on topic relative_position.', constraints="'range_bearing' or 'position'"),
    'frequency': FieldDoc('Rate of the predict/update/publish timer (Hz), on the node clock.',
                          (0.1, 1000.0), '0.1 to 1000'),
    'process_noise': FieldDoc(
        'Continuous-time noise density of (w_vx, w_vy, w_vz, w_w) on the target twist, target '
        'frame (m^2/s, m^2/s, m^2/s, rad^2/s); discrete covariance is this times dt.',
        constraints='4 values >= 0'),
    'measurement_noise': FieldDoc('Variances of range (m^2), azimuth (rad^2), elevation (rad^2).',
                                  constraints='3 values > 0'),
    'position_noise': FieldDoc('Variances of the relative position sensor x, y, z (m^2).',
                               constraints='3 values > 0'),
    'initial_state': FieldDoc(
        'Initial x, y, z (m) of the target in the local frame and relative heading theta '
        '(rad); with init_from_first_sighting only theta is used.', constraints='4 values'),
    'initial_covariance': FieldDoc('Variances of initial_state (m^2, m^2, m^2, rad^2).',
                                   constraints='4 values > 0'),
    'local_frame': FieldDoc('frame_id of the published estimate (the local robot body frame).',
                            constraints='non-empty'),
    'range_bearing_form': FieldDoc(
        "IEKF range-bearing update: converted (the paper's, to a position with noise J R J^T) "
        'or direct (raw innovation); the EKF always linearizes h directly.',
        constraints="'converted' or 'direct'"),
    'process_noise_mode': FieldDoc(
        "Process noise source: fixed (process_noise), odometry (from the twists' "
        'variances, G Q_u G^T), auto (odometry when both odometries carry a variance).',
        constraints="'fixed', 'odometry' or 'auto'"),
    'local_twist_variance': FieldDoc(
        'Variances of the local twist (vx, vy, vz, wz) per odometry sample ((m/s)^2, '
        '(rad/s)^2), used when an Odometry message carries no twist covariance.',
        constraints='4 values >= 0'),
    'target_twist_variance': FieldDoc('As local_twist_variance, for the target robot.',
                                      constraints='4 values >= 0'),
    'process_noise_floor': FieldDoc(
        'Density added to the odometry-derived process noise, target frame (units of '
        'process_noise): slip and timing errors the twist variances do not cover.',
        constraints='4 values >= 0'),
    'local_twist_noise_gain': FieldDoc(
        'Odometry noise that grows with motion: each twist component (vx, vy, vz, wz) adds '
        'gain x |component| to its noise density, i.e. variance per metre travelled (m^2/m) or '
        'per radian turned (rad^2/rad); used in odometry mode.', constraints='4 values >= 0'),
    'target_twist_noise_gain': FieldDoc('As local_twist_noise_gain, for the target robot.',
                                        constraints='4 values >= 0'),
    'init_from_first_sighting': FieldDoc(
        'Start at the first sighting (position from it, heading initial_state[3] with '
        'variance init_heading_variance) instead of at initial_state.'),
    'init_heading_variance': FieldDoc(
        'Heading variance (rad^2) when starting from a sighting; pi^2/3 is a uniform heading.',
        (1e-9, 100.0), '> 0'),
    'gate_threshold': FieldDoc(
        'Reject a sighting whose normalized innovation squared exceeds this (chi-square, 3 '
        'dof: 16.27 is the 99.9% quantile); 0 disables the gate.', (0.0, 1e9), '>= 0'),
    'queue_limit': FieldDoc(
        'Most inputs buffered between ticks; beyond it the oldest is dropped and counted.',
        (1, 10_000_000), '1 to 10000000'),
    'use_reciprocal': FieldDoc(
        "Also fuse the target's range-bearing sightings of the local robot (topic "
        'target/range_bearing, target frame, noise measurement_noise); with the local '
        'sightings they constrain the relative heading directly.'),
    'reinit_after_gated': FieldDoc(
        'Restart from the sighting (position from it, heading kept with variance '
        'init_heading_variance) after this many consecutive gated sightings: the filter is '
        'lost. 0 never restarts.', (0, 1000), '0 to 1000'),
    'lost_position_sigma': FieldDoc(
        'With reinit_after_gated: one gated own sighting restarts at once when the position '
        'sigma of the estimate (m, the square root of its x and y variances summed) is at least '
        'this: a filter that unsure which still refuses the sighting does not know where the '
        'target is (after a long dead-reckoned gap, where a linearized update cannot bring it '
        'back). 0: only reinit_after_gated gated sightings in a row restart.', (0.0, 1e3),
        '>= 0'),
    'max_speed': FieldDoc('Odometry with a speed above this (m/s) is refused as absurd.',
                          (1e-3, 1e6), '> 0'),
    'max_yaw_rate': FieldDoc('Odometry with |yaw rate| above this (rad/s) is refused.',
                             (1e-3, 1e6), '> 0'),
    'max_range': FieldDoc('Sightings farther than this (m) are refused.', (1e-3, 1e9), '> 0'),
    'history_length': FieldDoc(
        'Seconds of past inputs kept so that a late input (stamped before the filter time) is '
        'applied at its stamp and the later ones replayed; older ones are refused. 0 keeps none.',
        (0.0, 600.0), '0 to 600'),
    'max_time_jump': FieldDoc(
        'A node tick more than this many seconds after the previous one (the clock jumped '
        'forward) resets the estimator instead of predicting across the gap.',
        (0.01, 1e6), '> 0'),
    'sensor_timeout': FieldDoc(
        'Seconds without odometry or sightings before the node warns; also when a robot whose '
        'odometry stopped is taken as stopped with an unknown twist (dropout_twist_variance).',
        (0.001, 3600.0), '> 0'),
    'range_correction': FieldDoc(
        "Camera range calibration [k0, k2]: a range-bearing sighting's range r becomes "
        'r (1 + k0 + k2 azimuth^2), for the local and the reciprocal sightings; [0, 0] leaves it.',
        constraints='2 values'),
    'range_noise_model': FieldDoc(
        'Range noise growing with range [s0 (m), k]: range variance s0^2 + (k r)^2 instead of '
        'measurement_noise[0]; [0, 0] uses measurement_noise.', constraints='2 values >= 0'),
    'odometry_delay': FieldDoc(
        'Seconds by which odometry leads the motion it reports: a twist stamped s holds from '
        's + odometry_delay (negative: it lags, and every sample is replayed from the history).',
        (-2.0, 2.0), '-2 to 2'),
    'sighting_delay': FieldDoc(
        'Seconds by which sightings lag the moment they show (camera latency): a sighting '
        "stamped s, the local robot's or the target's reciprocal one, was taken at "
        's - sighting_delay and is applied there (before the filter time: as a late input, '
        'from the history; negative: it is applied later than its stamp).',
        (-2.0, 2.0), '-2 to 2'),
    'odometry_scale': FieldDoc(
        "Odometry calibration [linear, angular]: both robots' reported velocities and yaw "
        'rates are multiplied by these (variances by their squares).',
        constraints='2 values > 0'),
    'dropout_twist_variance': FieldDoc(
        "Variances (vx, vy, vz, wz; (m/s)^2, (rad/s)^2) of a robot's unknown twist once its "
        'odometry has been silent for sensor_timeout, added to the square of its last twist: '
        'the twist is predicted as zero and its error, an unknown constant, makes the '
        'covariance grow with the square of the time (README "Dropouts").',
        constraints='4 values >= 0'),
    'frame_id_policy': FieldDoc(
        'Node only: a sighting whose frame_id is empty or not local_frame is ignored (no '
        'check), warned about and used, or rejected; warn and reject count it as '
        'frame_id_mismatch.', constraints="'ignore', 'warn' or 'reject'"),
    'future_tolerance': FieldDoc(
        'Node only: inputs stamped more than this (s) ahead of the node clock are refused '
        '(stamp_in_future).', (0.0, 86400.0), '0 to 86400'),
    'publish_on_sighting': FieldDoc(
        'Node only: also estimate and publish as each local sighting arrives (the estimate '
        'at the node clock), besides every tick: the lowest latency from a sighting to an '
        'estimate, at the cost of an output rate of frequency plus the sighting rate.'),
    'gain_table': FieldDoc(
        'filter iekf_scheduled: the table of steady-state gains (JSON, written by relloc '
        'gains --out); refused when its noise or sensor differs from this configuration.'),
    'schedule_threshold': FieldDoc(
        'filter iekf_scheduled: switch to the table once the IEKF gain is within this '
        'fraction (Frobenius norm) of the tabulated one.', (1e-6, 1.0), '> 0 and <= 1'),
    'nis_window': FieldDoc(
        'Self-check: sightings per window of the mean NIS, compared with its 99% chi-square '
        'band (/diagnostics; relloc eval without ground truth).', (1, 100_000),
        '1 to 100000'),
    'nis_alarm_windows': FieldDoc(
        'Self-check: WARN overconfident (underconfident) when this many consecutive windows '
        'of nis_window sightings lie above (below) the band, or this many consecutive checks '
        'of the P-scale Z (one per window) lie above (below) its bound.', (1, 1000),
        '1 to 1000'),
    'pscale_window': FieldDoc(
        'Self-check: the P-scale Z (a score test of the scale of the covariance, which sees '
        'a process noise set too large) is taken over the last this many sightings (all of '
        'them until there are this many), against its 99% normal bound.', (1, 1_000_000),
        '1 to 1000000'),
    'target_lost_timeout': FieldDoc(
        'Team mode: a teammate without a sighting that fixes it (its own, its reciprocal, or '
        "a teammate's of it) for this many seconds is lost: reported (WARN) with its grown "
        'covariance, and restarted from the next sighting of it; 0 never loses one.',
        (0.0, 1e6), '>= 0'),
    'heading_hypotheses': FieldDoc(
        'Start and restart with this many heading hypotheses, evenly spaced on the circle around '
        'the start heading and weighted by its variance (a Gaussian sum, one filter each, '
        'weighted by their innovations, pruned below 0.001 and merged once their spread is no '
        'wider than one of them); the best is published, with a covariance that covers the '
        'spread. 1 starts a single filter. Pairwise estimator only: team mode starts each '
        'teammate as one Gaussian.', (1, 36), '1 to 36'),
    'misidentification_check': FieldDoc(
        'With reinit_after_gated: keep the estimate a restart replaces, predicted along, and go '
        'back to it (counted misidentified) when a sighting, own or reciprocal, agrees with it '
        'and not with the restart: the gated run was something else read as the target. The '
        'restart holds once it alone has taken reinit_after_gated sightings, or both agree. '
        'Pairwise estimator only.'),
    'start_from_reciprocal': FieldDoc(
        "With heading_hypotheses > 1 and init_from_first_sighting: the target's sighting of "
        'this robot can start the filter too. It places the target on a ring around this robot '
        '(its heading unknown): one hypothesis per heading, weighed by the sightings that follow; '
        "the first of this robot's own sightings that they all refuse restarts the filter from "
        'it. false waits for an own sighting and refuses the earlier reciprocal ones. Pairwise '
        'estimator only.'),
    'team_covariance_transport': FieldDoc(
        "Team mode: after a teammate's sighting (of this robot, or of another teammate) moves "
        'the estimate, carry the covariance to the new estimate along a rotation of the whole '
        'team about this robot, which such a sighting cannot see: that rotation keeps the '
        'variance it had instead of gaining information the sighting does not carry. false '
        'keeps each block in its own coordinates, as the pair filter does (with one teammate '
        'team mode is then the pair filter). Team mode only.'),
}

# (name, length, non-negative, strictly positive)
_VECTORS: tuple[tuple[str, int, bool, bool], ...] = (
    ('process_noise', 4, True, False),
    ('measurement_noise', 3, True, True),
    ('position_noise', 3, True, True),
    ('initial_state', 4, False, False),
    ('initial_covariance', 4, True, True),
    ('local_twist_variance', 4, True, False),
    ('target_twist_variance', 4, True, False),
    ('dropout_twist_variance', 4, True, False),
    ('range_correction', 2, False, False),
    ('range_noise_model', 2, True, False),
    ('odometry_scale', 2, True, True),
    ('process_noise_floor', 4, True, False),
    ('local_twist_noise_gain', 4, True, False),
    ('target_twist_noise_gain', 4, True, False),
)

_E = Any


def _choice(name: str, value: object, enum: type[_E], exclude: tuple[Any, ...] = ()) -> _E:
    allowed = ', '.join(repr(m.value) for m in enum if m not in exclude)
    try:
        member = enum(value.value if isinstance(value, Enum) else value)
    except ValueError as err:
        raise ConfigError(f'{name}: {value!r} is not one of {allowed}') from err
    if member in exclude:
        raise ConfigError(f'{name}: {value!r} is not one of {allowed}')
    return member


def _number(name: str, value: object, positive: bool = False,
            non_negative: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ConfigError(f'{name}: expected a number, got {value!r}')
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(f'{name}: must be finite, got {v}')
    if positive and v <= 0.0:
        raise ConfigError(f'{name}: must be > 0, got {v}')
    if non_negative and v < 0.0:
        raise ConfigError(f'{name}: must be >= 0, got {v}')
    return v


def _vector(name: str, value: object, length: int, non_negative: bool,
            positive: bool) -> tuple[float, ...]:
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        raise ConfigError(f'{name}: expected a list of {length} numbers, got {value!r}')
    if len(value) != length:
        raise ConfigError(f'{name}: expected {length} values, got {len(value)}')
    out = tuple(_number(f'{name}[{k}]', v, positive=positive, non_negative=non_negative)
                for k, v in enumerate(value))
    return out
