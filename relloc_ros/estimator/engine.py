"""The estimator's rules, written once and compiled: one step per input, for F filters at once.

Every path runs this code: the live estimator (estimator.timeline, one filter, one input at a
time between the node's ticks), ``relloc eval`` (eval.replay, every configuration of a bag
side by side), ``relloc mc`` (studies.montecarlo, every run and filter of a study side by
side) and ``relloc mrclam-report``. The live path calls :func:`odometry` and :func:`sighting`
for each input it takes from its queue; the offline paths call :func:`run`, which loops over
the same two functions, compiled. Nothing here is derived a second time.

A bank of F filters
    Each filter is a row of four arrays with a leading axis F (:class:`Bank`): its settings
    (``fp`` floats, ``ip`` integers, from its EstimatorConfig, :func:`settings`) and its
    state (``fs`` floats, ``is_`` integers). The state row holds everything processing an input
    may change, so a copy of the two state rows is a checkpoint (the live estimator's history)
    and filters with different settings step side by side.

    fs: x (4) | P (16, the filter's error coordinates) | gain (12, the last accepted update's,
        4 x 3) | u (8, each robot's held twist) | var (8) | density (8, the twists' noise
        density) | period (2, each robot's running odometry period, s) | sighting period (the
        local sightings' running mean, s) | where (5, the table point of the scheduled
        observer's last gain) | the gain cache (kernels.CACHE_SIZE, kernels.schedule_gain) |
        the rival (ESTIMATE: x and P of the estimate a restart replaced, misidentification_check) |
        with heading_hypotheses k > 1, the heading bank (1 + k COMPONENT: the hypotheses'
        starting heading variance, then per hypothesis x, P and its log-weight)
    is_: time (ns, NONE before the first) | start (ns) | last odometry stamp per robot (2) |
        started | gated run | period seen per robot (2) | scheduled (on the table) | last local
        sighting (ns) | sighting period seen | hypotheses open (0: no bank) | rival held |
        sightings the restart alone took | ring (started from a reciprocal sighting, no own
        one accepted yet)
    fp holds the table of the scheduled observer after its SETTING_FLOATS settings.

The rules (the time line)
    Odometry: predict to the sample's stamp with the twists held so far, then hold its twist
        from there (a sample stamped before the filter's time is late: its twist holds from
        the filter's time, counted as LATE_ODOMETRY). Its noise density is its variance (else
        the configured ``*_twist_variance``) times the robot's running mean odometry period,
        plus ``*_twist_noise_gain * |twist|``; the period's running mean takes each new
        spacing with weight PERIOD_SMOOTHING (the first spacing as it is).
    Dropout: from ``sensor_timeout`` after a robot's last sample (after the start, before its
        first) its twist is unknown: the prediction is cut at that onset, and past it the
        robot's twist is zero with the dropout density ``(dropout_twist_variance + u^2)
        (tau_a + tau_b)`` over a piece [a, b] (estimator.dropout explains the model).
    Start: with ``init_from_first_sighting`` at the first usable own sighting (position from
        it, covariance R or J R J^T, heading ``initial_state[3]`` with
        ``init_heading_variance``); otherwise at ``initial_state`` at the first input's stamp.
        A reciprocal sighting before the start is refused (BEFORE_START), unless
        ``start_from_reciprocal`` (with a heading bank): then it starts the filter as a ring
        of hypotheses (:func:`open_ring`), provisional until an own sighting is accepted: the
        first own sighting every hypothesis gates restarts the filter from it at once.
    Sightings: one older than the filter's time is STALE; else predict to it and update
        (filters.kernels.update: gate, Joseph form). ``reinit_after_gated`` own sightings gated
        in a row restart the filter from the last of them, keeping its heading estimate
        (REINITIALIZED).
    Misidentification (``misidentification_check``): the restart keeps the estimate it
        replaces as a rival, predicted along; a later sighting (own or reciprocal) the rival's
        gate accepts and the restarted filter's gates sends the filter back to the rival, this
        sighting fused (RECOVERED: the gated run was not the target). The rival is dropped
        when both accept a sighting, or when the restart alone has accepted
        ``reinit_after_gated`` of them.
    Heading bank (``heading_hypotheses`` k > 1): a start or restart splits the estimate into
        k hypotheses along its heading (:func:`open_bank`); each predicts and updates as the
        filter would, its weight multiplied by each sighting's likelihood under it
        (:func:`bank_update`); below PRUNE_WEIGHT one is dropped, and the bank closes into one
        filter once its moment-matched heading spread is no wider than one hypothesis
        (:func:`_reweigh`). While open, the state's x and P are the heaviest hypothesis with
        a covariance over the bank's spread (:func:`_publish`).
    Estimates: :func:`estimate_at` predicts a copy of the state to a later time and gives its
        local-frame covariance; the state itself stays at the last input.
    The scheduled observer (filter iekf_scheduled, filters.scheduled): the IEKF as above until
        an accepted local sighting's gain is within ``schedule_threshold`` (Frobenius, relative)
        of the table's at the target's held twist, the sighting period's running mean and (for
        range-bearing) the sighting's range; from then on it predicts the state alone, fuses a
        sighting with the table's gain (and NIS from its S) and publishes the tabulated
        covariance ``P+ + (tau / T) (P- - P+)`` (:func:`tabulated_covariance`). It hands back
        to the full IEKF, from that covariance, at a robot's dropout onset, more than two
        periods after the last sighting, while odometry noise applies (mode auto), on a twist,
        period or range outside the grid, and on a gated sighting (which the IEKF then
        decides); a reset or restart starts it over.

Validation and calibration of the inputs come before (estimator.validation,
EstimatorConfig.range_bearing_sightings, :func:`calibrated_odometry`, a sighting's stamp moved
back by ``sighting_delay``), the order of the inputs
and the history of late ones are the live estimator's (estimator.timeline); both offline paths
take inputs whose order needs no history (eval.replay says when).
"""
from __future__ import annotations

from collections.abc import Sequence
import dataclasses
import math

import numpy as np
import numpy.typing as npt
from relloc_ros.core.compiled import jit
from relloc_ros.core.config import EstimatorConfig, FilterKind, RangeBearingForm
from relloc_ros.estimator import validation
from relloc_ros.filters import kalman, kernels, scheduled

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
Int8Array = npt.NDArray[np.int8]

#: Odometry period (s) assumed for a robot until two of its samples have been seen.
DEFAULT_ODOM_PERIOD = 0.02
#: Weight of the newest spacing in the running mean of a robot's odometry period.
PERIOD_SMOOTHING = 0.05
#: A time not set (ns).
NONE = np.iinfo(np.int64).min

# --- the state row: floats --------------------------------------------------------------------
X, P, GAIN, U, VAR, DENSITY, PERIOD, SIGHT_PERIOD, WHERE, CACHE = (0, 4, 20, 32, 40, 48, 56, 58,
                                                                   59, 64)
#: The floats of an estimate, laid out as the row begins: x (4, at X) | P (16, at P).
ESTIMATE = 20
#: The estimate a restart replaced, kept as a rival until the sightings decide.
RIVAL = CACHE + kernels.CACHE_SIZE
#: The heading bank's part of the row (heading_hypotheses > 1 only): the hypotheses' starting
#: heading variance, then COMPONENT floats per hypothesis.
BANK = RIVAL + ESTIMATE
#: The floats of one hypothesis: its estimate (ESTIMATE, error coordinates) | its log-weight
#: (at LOGW).
LOGW = ESTIMATE
COMPONENT = ESTIMATE + 1
#: The state row's floats without a heading bank (:func:`state_floats`).
STATE_FLOATS = BANK
# --- the state row: integers ------------------------------------------------------------------
(TIME, START, LAST_ODOM, STARTED, GATED_RUN, SEEN_PERIOD, SCHEDULED, LAST_SIGHT,
 SEEN_SIGHT, HYPOTHESES, HAS_RIVAL, RIVAL_RUN) = 0, 1, 2, 4, 5, 6, 8, 9, 10, 11, 12, 13
#: Set while the filter started from a reciprocal sighting has taken none of its own.
RING = 14
STATE_INTS = 15
# --- the settings row: floats (then, for the scheduled observer, its table) -------------------
(F_Q, F_Q_FLOOR, F_FALLBACK, F_NOISE_GAIN, F_DROPOUT, F_R_POSITION, F_R_RANGE_BEARING, F_GATE,
 F_INITIAL_STATE, F_INITIAL_COVARIANCE, F_HEADING_VARIANCE, F_THRESHOLD, F_LOST) = (
    0, 16, 32, 40, 48, 52, 61, 70, 71, 75, 79, 80, 81)
SETTING_FLOATS = 82
F_TABLE = SETTING_FLOATS
# --- the settings row: integers ---------------------------------------------------------------
(I_KIND, I_DIRECT, I_MODE, I_REINIT, I_FROM_SIGHTING, I_TIMEOUT, I_SCHEDULE,
 I_HYPOTHESES, I_MISIDENTIFICATION, I_FROM_RECIPROCAL) = 0, 1, 2, 3, 4, 5, 6, 7, 8, 9
SETTING_INTS = 10
#: A hypothesis whose weight falls below this is dropped from the heading bank.
PRUNE_WEIGHT = 1e-3

#: Robots, as estimator.timeline.Robot numbers them.
LOCAL, TARGET = 0, 1
#: What became of an input (odometry: OK or LATE_ODOMETRY; sightings: the others).
(OK, LATE_ODOMETRY, ACCEPTED, INITIALIZED, REINITIALIZED, GATED, STALE, BEFORE_START, INVALID,
 RECOVERED) = range(10)
#: The outcomes of a sighting that updated the estimate.
UPDATED = (ACCEPTED, RECOVERED)
#: The estimator's counter each outcome adds to (REINITIALIZED adds to both of its).
OUTCOME_COUNTERS: dict[int, tuple[str, ...]] = {
    LATE_ODOMETRY: ('late_odometry',), ACCEPTED: ('accepted_sighting',),
    INITIALIZED: ('initialized',), REINITIALIZED: ('gated_sighting', 'reinitialized'),
    GATED: ('gated_sighting',), STALE: ('stale_sighting',),
    BEFORE_START: ('reciprocal_before_start',), INVALID: ('invalid_sighting',),
    RECOVERED: ('accepted_sighting', 'misidentified')}
#: Input kinds of :func:`run`: odometry, or a sighting of a kernels model code (POSITION, ...).
ODOMETRY_INPUT = -1

_KINDS = {FilterKind.IEKF: kernels.IEKF_KIND, FilterKind.EKF: kernels.EKF_KIND,
          FilterKind.IEKF_SCHEDULED: kernels.IEKF_KIND}
#: kernels' model code of each measurement model (the filters').
MODEL_CODES = kalman.MODEL_CODES


def settings(config: EstimatorConfig) -> tuple[FloatArray, IntArray]:
    """Return a filter's settings rows (fp, ip (SETTING_INTS,)) from config.

    fp has SETTING_FLOATS floats, followed for filter iekf_scheduled by its gain table
    (filters.scheduled.GainTable.flat, from F_TABLE on).

    Raises:
        ConfigError: iekf_scheduled without a gain table that matches config.
    """
    table = scheduled.table_for(config).flat() if scheduled.is_scheduled(config) else \
        np.zeros(0)
    fp = np.zeros(SETTING_FLOATS + table.size)
    fp[F_TABLE:] = table
    fp[F_THRESHOLD] = config.schedule_threshold
    fp[F_Q:F_Q + 16] = np.diag(config.process_noise).ravel()
    fp[F_Q_FLOOR:F_Q_FLOOR + 16] = np.diag(config.process_noise_floor).ravel()
    fp[F_FALLBACK:F_FALLBACK + 8] = config.local_twist_variance + config.target_twist_variance
    fp[F_NOISE_GAIN:F_NOISE_GAIN + 8] = (config.local_twist_noise_gain
                                         + config.target_twist_noise_gain)
    fp[F_DROPOUT:F_DROPOUT + 4] = config.dropout_twist_variance
    fp[F_R_POSITION:F_R_POSITION + 9] = config.position_noise_matrix().ravel()
    fp[F_R_RANGE_BEARING:F_R_RANGE_BEARING + 9] = config.range_bearing_noise_matrix().ravel()
    fp[F_GATE] = config.gate_threshold
    fp[F_INITIAL_STATE:F_INITIAL_STATE + 4] = config.initial_state
    fp[F_INITIAL_COVARIANCE:F_INITIAL_COVARIANCE + 4] = config.initial_covariance
    fp[F_HEADING_VARIANCE] = config.init_heading_variance
    fp[F_LOST] = config.lost_position_sigma ** 2
    ip = np.zeros(SETTING_INTS, dtype=np.int64)
    ip[I_KIND] = _KINDS[config.filter]
    ip[I_DIRECT] = int(config.range_bearing_form is RangeBearingForm.DIRECT)
    ip[I_MODE] = kalman.MODE_CODES[config.process_noise_mode]
    ip[I_REINIT] = config.reinit_after_gated
    ip[I_FROM_SIGHTING] = int(config.init_from_first_sighting)
    ip[I_TIMEOUT] = int(round(config.sensor_timeout * 1e9))
    ip[I_SCHEDULE] = int(scheduled.is_scheduled(config))
    ip[I_HYPOTHESES] = config.heading_hypotheses
    ip[I_MISIDENTIFICATION] = int(config.misidentification_check)
    ip[I_FROM_RECIPROCAL] = int(config.start_from_reciprocal)  # (a bank: EstimatorConfig)
    return fp, ip


def state_floats(config: EstimatorConfig) -> int:
    """Return the length of a filter's float state row: STATE_FLOATS, plus its heading bank."""
    k = config.heading_hypotheses
    return STATE_FLOATS + (1 + COMPONENT * k if k > 1 else 0)


@dataclasses.dataclass(eq=False)
class Bank:
    """F filters' settings and states, one row each (module docstring).

    Attributes:
        fp: (F, SETTING_FLOATS) settings, floats.
        ip: (F, SETTING_INTS) settings, integers.
        fs: (F, STATE_FLOATS) states, floats.
        is_: (F, STATE_INTS) states, integers.
    """

    fp: FloatArray
    ip: IntArray
    fs: FloatArray
    is_: IntArray

    @classmethod
    def of(cls, configs: Sequence[EstimatorConfig]) -> Bank:
        """Return a bank of one filter per config, each waiting for data (:meth:`reset`).

        The settings rows are as long as the longest (a gain table), the others zero-padded;
        the state rows as long as the longest (a heading bank).
        """
        rows = [settings(c) for c in configs]
        width = max([SETTING_FLOATS] + [r[0].size for r in rows])
        fp = np.zeros((len(rows), width))
        for f, r in enumerate(rows):
            fp[f, :r[0].size] = r[0]
        bank = cls(fp,
                   np.array([r[1] for r in rows], dtype=np.int64).reshape(len(rows),
                                                                          SETTING_INTS),
                   np.zeros((len(rows), max(state_floats(c) for c in configs))),
                   np.zeros((len(rows), STATE_INTS), dtype=np.int64))
        for f in range(len(rows)):
            bank.reset(f)
        return bank

    @property
    def size(self) -> int:
        """Return F, the number of filters."""
        return int(self.fp.shape[0])

    def reset(self, f: int) -> None:
        """Forget filter f's state: at the configured start, no twist held, no time."""
        reset_state(self.fp[f], self.ip[f], self.fs[f], self.is_[f])

    def state(self, f: int) -> FloatArray:
        """(4,) filter f's estimate [x, y, z, theta], local frame (a copy)."""
        return self.fs[f, X:X + 4].copy()

    def error_covariance(self, f: int) -> FloatArray:
        """(4, 4) filter f's covariance in its own error coordinates (a copy)."""
        return self.fs[f, P:P + 16].reshape(4, 4).copy()

    def covariance(self, f: int) -> FloatArray:
        """(4, 4) filter f's covariance in the local frame."""
        out = np.empty((4, 4))
        local_covariance(int(self.ip[f, I_KIND]), self.fs[f, X:X + 4],
                         self.fs[f, P:P + 16].reshape(4, 4), out)
        return out

    def gain(self, f: int) -> FloatArray:
        """(4, 3) the gain of filter f's last accepted update, error coordinates (a copy)."""
        return self.fs[f, GAIN:GAIN + 12].reshape(4, 3).copy()

    def time_ns(self, f: int) -> int | None:
        """Return the stamp of filter f's state, None before its first input."""
        t = int(self.is_[f, TIME])
        return None if t == NONE else t

    def started(self, f: int) -> bool:
        """Tell whether filter f is running: whether an estimate exists."""
        return bool(self.is_[f, STARTED])

    def scheduled(self, f: int) -> bool:
        """Tell whether filter f (iekf_scheduled) runs on its table's gains now."""
        return bool(self.is_[f, SCHEDULED])

    def sighting_period(self, f: int) -> float | None:
        """Return filter f's running mean sighting period (s), None before two sightings."""
        return float(self.fs[f, SIGHT_PERIOD]) if self.is_[f, SEEN_SIGHT] else None

    def hypotheses(self, f: int) -> int:
        """Return how many heading hypotheses filter f's bank holds, 0 when it is closed."""
        return int(self.is_[f, HYPOTHESES])

    def weights(self, f: int) -> FloatArray:
        """(n,) the weights of filter f's open heading hypotheses, best first (none: closed)."""
        n = int(self.is_[f, HYPOTHESES])
        w = np.exp(self.fs[f, BANK + 1 + COMPONENT - 1:BANK + 1 + COMPONENT * n:COMPONENT])
        return np.sort(w)[::-1]


# --- the rules, compiled ----------------------------------------------------------------------

@jit
def calibrated_odometry(stamp: int, twist: FloatArray, variance: FloatArray, lin: float,
                        ang: float, delay_ns: int) -> int:
    """Apply the odometry calibration in place; return the stamp the twist holds from.

    ``odometry_scale`` = (lin, ang) multiplies the twist (the variances by the square) and the
    twist stamped s holds from ``s + odometry_delay``.
    """
    for c in range(4):
        scale = ang if c == 3 else lin
        twist[c] *= scale
        variance[c] *= scale * scale
    return stamp + delay_ns


@jit
def reset_state(fp: FloatArray, ip: IntArray, fs: FloatArray, is_: IntArray) -> None:
    """Set a state row to the start: initial_state, initial_covariance, nothing held."""
    fs[:] = 0.0
    x0 = np.empty(4)
    p0 = np.zeros((4, 4))
    for i in range(4):
        x0[i] = fp[F_INITIAL_STATE + i]
        p0[i, i] = fp[F_INITIAL_COVARIANCE + i]
    set_estimate(ip[I_KIND], fs, x0, p0)
    fs[PERIOD] = fs[PERIOD + 1] = DEFAULT_ODOM_PERIOD
    is_[:] = 0
    is_[TIME] = is_[START] = is_[LAST_ODOM] = is_[LAST_ODOM + 1] = is_[LAST_SIGHT] = NONE


@jit
def set_estimate(kind: int, fs: FloatArray, x: FloatArray, p_local: FloatArray) -> None:
    """Restart the filter at x (4,) with a local-frame covariance (4, 4); the gain is cleared.

    (:func:`store_estimate` into the row's x and P; the heading bank is left as it is.)
    """
    store_estimate(kind, fs[X:X + 4], fs[P:P + 16].reshape((4, 4)), x, p_local)
    fs[GAIN:GAIN + 12] = 0.0


@jit
def store_estimate(kind: int, x_out: FloatArray, p: FloatArray, x: FloatArray,
                   p_local: FloatArray) -> None:
    """Write x (4,) and a local-frame covariance (4, 4) as a filter's x_out (4,), P (4, 4).

    The heading is wrapped; the IEKF stores ``T^T P_l T`` (T = diag(R(theta), 1)), the EKF
    P_l itself, both exactly symmetric.
    """
    for i in range(3):
        x_out[i] = x[i]
    theta = kernels.wrap(x[3])
    x_out[3] = theta
    if kind == kernels.IEKF_KIND:
        t = np.eye(4)
        c, s = math.cos(theta), math.sin(theta)
        t[0, 0], t[0, 1], t[1, 0], t[1, 1] = c, s, -s, c  # T^T
        kernels.abat(t, p_local, p)
    else:
        for i in range(4):
            for j in range(4):
                p[i, j] = 0.5 * (p_local[i, j] + p_local[j, i])


@jit
def local_covariance(kind: int, x: FloatArray, p: FloatArray, out: FloatArray) -> None:
    """Write the local-frame covariance of an error covariance p at x into out (4, 4).

    IEKF: ``T P T^T``, T = diag(R(theta_hat), 1); EKF: P (its error is already local).
    """
    if kind == kernels.IEKF_KIND:
        t = np.eye(4)
        c, s = math.cos(x[3]), math.sin(x[3])
        t[0, 0], t[0, 1], t[1, 0], t[1, 1] = c, -s, s, c
        kernels.abat(t, p, out)
    else:
        out[:, :] = p


@jit
def dropout_onset(fp: FloatArray, ip: IntArray, is_: IntArray, robot: int) -> int:
    """Return when the robot's twist is (or will be) unknown: its last stamp + sensor_timeout.

    Before its first sample the reference is the start; NONE when neither exists yet.
    """
    ref = is_[LAST_ODOM + robot]
    if ref == NONE:
        ref = is_[START]
    if ref == NONE:
        return NONE
    return int(ref + ip[I_TIMEOUT])


@jit
def predict_span(fp: FloatArray, ip: IntArray, fs: FloatArray, is_: IntArray, x: FloatArray,
                 p: FloatArray, t0: int, t1: int) -> None:
    """Predict (x, P) from t0 to t1 (ns) with the held twists, cut where a dropout starts.

    Without an onset before t1 one prediction; otherwise the pieces of
    kernels.predict_through_dropouts.
    """
    kind, mode = ip[I_KIND], ip[I_MODE]
    q = fp[F_Q:F_Q + 16].reshape((4, 4))
    q_floor = fp[F_Q_FLOOR:F_Q_FLOOR + 16].reshape((4, 4))
    u = fs[U:U + 8]
    density = fs[DENSITY:DENSITY + 8]
    big = np.iinfo(np.int64).max
    on0 = dropout_onset(fp, ip, is_, 0)
    on1 = dropout_onset(fp, ip, is_, 1)
    on0 = big if on0 == NONE else on0
    on1 = big if on1 == NONE else on1
    if on0 >= t1 and on1 >= t1:
        dt = (t1 - t0) * 1e-9
        if dt > 0.0:
            kernels.predict(kind, x, p, u, dt, q, q_floor, mode, density, True, density, False)
        return
    kernels.predict_through_dropouts(kind, x, p, q, q_floor, mode, t0, t1, on0, on1, u,
                                     density, fp[F_DROPOUT:F_DROPOUT + 4])


@jit
def predict_to(fp: FloatArray, ip: IntArray, fs: FloatArray, is_: IntArray, t: int) -> None:
    """Move the filter's state forward to t (ns); nothing when t is not after its time."""
    if is_[TIME] == NONE:
        if is_[STARTED]:
            is_[TIME] = t
        return
    if t <= is_[TIME]:
        return
    if is_[SCHEDULED] and not _schedule_holds(fp, ip, fs, is_, t):
        leave_schedule(fp, fs, is_)
    if is_[SCHEDULED]:
        kernels.propagate_state(fs[X:X + 4], fs[U:U + 8], (t - is_[TIME]) * 1e-9)
    elif is_[HYPOTHESES]:
        for c in range(is_[HYPOTHESES]):
            b = _slot(c)
            predict_span(fp, ip, fs, is_, fs[b:b + 4], fs[b + P:b + P + 16].reshape((4, 4)),
                         is_[TIME], t)
        _publish(ip, fs, is_)
    else:
        predict_span(fp, ip, fs, is_, fs[X:X + 4], fs[P:P + 16].reshape((4, 4)), is_[TIME], t)
    if is_[HAS_RIVAL]:
        predict_span(fp, ip, fs, is_, fs[RIVAL:RIVAL + 4],
                     fs[RIVAL + P:RIVAL + P + 16].reshape((4, 4)), is_[TIME], t)
    is_[TIME] = t


# --- the heading bank (heading_hypotheses > 1) ------------------------------------------------

@jit
def _slot(c: int) -> int:
    """Return where hypothesis c starts in the state row."""
    return BANK + 1 + COMPONENT * c


@jit
def _split(fs: FloatArray, k: int, var0: float) -> tuple[float, float]:
    """Return the k hypotheses' spacing and heading variance (stored at BANK) from var0.

    ``2 pi / k`` and ``sigma_c^2 = min(var0, (pi / k)^2)``: half the spacing as standard
    deviation, so that the truth lies within one of some hypothesis.
    """
    spacing = 2.0 * math.pi / k
    var_c = min(var0, 0.25 * spacing * spacing)
    fs[BANK] = var_c
    return spacing, var_c


@jit
def open_bank(ip: IntArray, fs: FloatArray, is_: IntArray) -> None:
    """Split the filter's estimate into heading_hypotheses hypotheses; nothing when it is 1.

    The estimate (x, local-frame P, heading variance ``sigma_0^2``) is split along its heading:
    k offsets ``delta_c = wrap(2 pi c / k)``, each hypothesis the Gaussian conditioned on the
    heading ``theta + delta_c`` with a heading variance ``sigma_c^2 = min(sigma_0^2,
    (pi / k)^2)`` (half the spacing as standard deviation, so that the truth lies within one
    of some hypothesis): with ``g = [P_p theta; 1] / sigma_0^2``, ``x_c = x + g delta_c`` and
    ``P_c = P - sigma_0^2 g g^T + sigma_c^2 g g^T`` (at a start the heading is uncorrelated:
    g = e_theta). Its prior weight is the heading density there, ``exp(-delta_c^2 / (2
    sigma_0^2))``; then the bank is weighed as after a sighting (:func:`_reweigh`).
    """
    k = ip[I_HYPOTHESES]
    if k <= 1:
        return
    kind = ip[I_KIND]
    x = fs[X:X + 4].copy()
    pl = np.empty((4, 4))
    local_covariance(kind, x, fs[P:P + 16].reshape((4, 4)), pl)
    var0 = pl[3, 3]
    spacing, var_c = _split(fs, k, var0)
    g = np.empty(4)
    for i in range(4):
        g[i] = pl[i, 3] / var0
    pc = np.empty((4, 4))
    for i in range(4):
        for j in range(4):
            pc[i, j] = pl[i, j] + (var_c - var0) * g[i] * g[j]
    xc = np.empty(4)
    for c in range(k):
        off = kernels.wrap(c * spacing)
        for i in range(4):
            xc[i] = x[i] + g[i] * off
        b = _slot(c)
        store_estimate(kind, fs[b:b + 4], fs[b + P:b + P + 16].reshape((4, 4)), xc, pc)
        fs[b + LOGW] = -0.5 * off * off / var0
    is_[HYPOTHESES] = k
    _reweigh(ip, fs, is_)


@jit
def open_ring(fp: FloatArray, ip: IntArray, fs: FloatArray, is_: IntArray, z: FloatArray,
              noise: FloatArray) -> None:
    """Start the bank from the target's sighting z of the local robot (start_from_reciprocal).

    The sighting puts the local robot at q (its polar conversion, covariance R_q) in the
    target's frame, so the target is at ``p = -R(theta) q`` for a heading theta it does not
    tell: a ring about the local robot. Hypothesis c takes the heading ``theta_c = theta_0 +
    delta_c`` (the offsets of :func:`open_bank`, theta_0 = initial_state's heading) with
    variance ``sigma_c^2``, and the ring's point there, linearized along it: ``p_c = -R_c q``,
    ``P_pp = R_c R_q R_c^T + sigma_c^2 g g^T``, ``P_p theta = sigma_c^2 g`` with ``g = dp/dtheta
    = S(e3) p_c``. Prior weights as in :func:`open_bank`.
    """
    k = ip[I_HYPOTHESES]
    kind = ip[I_KIND]
    q = np.empty(3)
    rq = np.empty((3, 3))
    kernels.polar_position(z, noise, q, rq)
    var0 = fp[F_HEADING_VARIANCE]
    spacing, var_c = _split(fs, k, var0)
    rot = np.eye(3)
    rrr = np.empty((3, 3))
    xc = np.empty(4)
    pc = np.zeros((4, 4))
    g = np.zeros(3)
    for c in range(k):
        off = kernels.wrap(c * spacing)
        theta = kernels.wrap(fp[F_INITIAL_STATE + 3] + off)
        ct, st = math.cos(theta), math.sin(theta)
        rot[0, 0], rot[0, 1], rot[1, 0], rot[1, 1] = ct, -st, st, ct
        for i in range(3):
            xc[i] = -(rot[i, 0] * q[0] + rot[i, 1] * q[1] + rot[i, 2] * q[2])
        xc[3] = theta
        g[0], g[1], g[2] = -xc[1], xc[0], 0.0
        kernels.abat(rot, rq, rrr)
        for i in range(3):
            for j in range(3):
                pc[i, j] = rrr[i, j] + var_c * g[i] * g[j]
            pc[i, 3] = pc[3, i] = var_c * g[i]
        pc[3, 3] = var_c
        b_ = _slot(c)
        store_estimate(kind, fs[b_:b_ + 4], fs[b_ + P:b_ + P + 16].reshape((4, 4)), xc, pc)
        fs[b_ + LOGW] = -0.5 * off * off / var0
    is_[HYPOTHESES] = k
    _reweigh(ip, fs, is_)


@jit
def _moments(ip: IntArray, fs: FloatArray, n: int, about: int, mean: bool, x_out: FloatArray,
             p_out: FloatArray) -> None:
    """Write the bank's first n hypotheses' spread about a centre: x_out (4,), p_out (4, 4).

    The centre is hypothesis ``about`` or (mean) the weighted mean, its heading taken as
    ``theta_about + sum w_c wrap(theta_c - theta_about)``; ``p_out = sum w_c (P_c + d_c d_c^T)``
    with P_c local-frame and ``d_c = x_c - centre`` (heading wrapped): the moment-matched
    covariance (about the mean) or one that covers the bank's spread (about a hypothesis).
    """
    kind = ip[I_KIND]
    w = np.empty(n)
    total = 0.0
    for c in range(n):
        w[c] = math.exp(fs[_slot(c) + LOGW])
        total += w[c]
    ref = _slot(about)
    for i in range(4):
        x_out[i] = fs[ref + i]
    if mean:
        dh = 0.0
        for i in range(3):
            x_out[i] = 0.0
        for c in range(n):
            b = _slot(c)
            for i in range(3):
                x_out[i] += w[c] / total * fs[b + i]
            dh += w[c] / total * kernels.wrap(fs[b + 3] - fs[ref + 3])
        x_out[3] = kernels.wrap(fs[ref + 3] + dh)
    p_out[:, :] = 0.0
    pl = np.empty((4, 4))
    d = np.empty(4)
    for c in range(n):
        b = _slot(c)
        local_covariance(kind, fs[b:b + 4], fs[b + P:b + P + 16].reshape((4, 4)), pl)
        for i in range(3):
            d[i] = fs[b + i] - x_out[i]
        d[3] = kernels.wrap(fs[b + 3] - x_out[3])
        for i in range(4):
            for j in range(4):
                p_out[i, j] += w[c] / total * (pl[i, j] + d[i] * d[j])


@jit
def _best(fs: FloatArray, n: int) -> int:
    """Return the heaviest of the bank's first n hypotheses."""
    best = 0
    for c in range(1, n):
        if fs[_slot(c) + LOGW] > fs[_slot(best) + LOGW]:
            best = c
    return best


@jit
def _publish(ip: IntArray, fs: FloatArray, is_: IntArray) -> None:
    """Write the heaviest hypothesis as the filter's estimate, with the bank's covering spread."""
    n = is_[HYPOTHESES]
    x, pl = np.empty(4), np.empty((4, 4))
    _moments(ip, fs, n, _best(fs, n), False, x, pl)
    store_estimate(ip[I_KIND], fs[X:X + 4], fs[P:P + 16].reshape((4, 4)), x, pl)


@jit
def _reweigh(ip: IntArray, fs: FloatArray, is_: IntArray) -> None:
    """Normalize the bank's weights, prune it, then close it or publish its best hypothesis.

    Hypotheses below PRUNE_WEIGHT are dropped (the rest renormalized). The bank closes when one
    hypothesis is left, or when the moment-matched heading variance of what is left is no
    wider than a hypothesis started (the data has picked one heading): the filter goes on from
    the moment-matched estimate (:func:`_moments` about the mean).
    """
    n = is_[HYPOTHESES]
    for rnd in range(2):
        top = -math.inf
        for c in range(n):
            top = max(top, fs[_slot(c) + LOGW])
        total = 0.0
        for c in range(n):
            total += math.exp(fs[_slot(c) + LOGW] - top)
        norm = top + math.log(total)
        kept = 0
        for c in range(n):
            b = _slot(c)
            lw = fs[b + LOGW] - norm
            if rnd == 0 and math.exp(lw) < PRUNE_WEIGHT:
                continue
            d = _slot(kept)
            if d != b:
                fs[d:d + COMPONENT] = fs[b:b + COMPONENT]
            fs[d + LOGW] = lw
            kept += 1
        n = kept
    is_[HYPOTHESES] = n
    x, pl = np.empty(4), np.empty((4, 4))
    _moments(ip, fs, n, _best(fs, n), True, x, pl)
    if n == 1 or pl[3, 3] <= fs[BANK]:
        store_estimate(ip[I_KIND], fs[X:X + 4], fs[P:P + 16].reshape((4, 4)), x, pl)
        is_[HYPOTHESES] = 0
        return
    _publish(ip, fs, is_)


@jit
def _det3(a: FloatArray) -> float:
    """Return the determinant of a (3, 3) matrix."""
    det: float = (a[0, 0] * (a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1])
                  - a[0, 1] * (a[1, 0] * a[2, 2] - a[1, 2] * a[2, 0])
                  + a[0, 2] * (a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]))
    return det


@jit
def bank_update(ip: IntArray, fs: FloatArray, is_: IntArray, model: int, z: FloatArray,
                noise: FloatArray, gate: float, nu: FloatArray, s: FloatArray,
                k: FloatArray) -> tuple[int, float]:
    """Fuse a sighting into each hypothesis and weigh them by its likelihood: (code, NIS).

    Each hypothesis is updated as a single filter would be (kernels.update, its own gate).
    When at least one accepts, each weight is multiplied by the sighting's likelihood under
    it, ``N(nu_c; 0, S_c)``, i.e. ``log w_c += -(NIS_c + log det S_c) / 2`` (a gated one's
    too: it stays put and loses weight; one whose update is undefined takes the least likely
    one's), then :func:`_reweigh`. When every hypothesis gates it, the weights stay and the
    sighting is GATED. nu, S, K and the NIS returned are the heaviest accepting hypothesis's
    (of the heaviest gating one, when gated).
    """
    n = is_[HYPOTHESES]
    kind, direct = ip[I_KIND], bool(ip[I_DIRECT])
    ll = np.full(n, math.nan)
    code = np.full(n, kernels.SINGULAR)
    nis = np.full(n, math.nan)
    nus, ss, ks = np.empty((n, 3)), np.empty((n, 3, 3)), np.zeros((n, 4, 3))
    low = math.inf
    for c in range(n):
        b = _slot(c)
        got, value = kernels.update(kind, fs[b:b + 4], fs[b + P:b + P + 16].reshape((4, 4)), model,
                                    direct, z, noise, gate, nus[c], ss[c], ks[c])
        code[c], nis[c] = got, value
        if code[c] == kernels.ACCEPTED or code[c] == kernels.GATED:
            det = _det3(ss[c])
            if det > 0.0:
                ll[c] = -0.5 * (nis[c] + math.log(det))
                low = min(low, ll[c])
    pick, accepted = -1, False
    for c in range(n):
        if code[c] == kernels.ACCEPTED:
            accepted = True
    if accepted:
        for c in range(n):
            b = _slot(c)
            fs[b + LOGW] += ll[c] if math.isfinite(ll[c]) else low
    for c in range(n):
        if code[c] == (kernels.ACCEPTED if accepted else kernels.GATED) and (
                pick < 0 or fs[_slot(c) + LOGW] > fs[_slot(pick) + LOGW]):
            pick = c
    if pick < 0:
        return kernels.SINGULAR, math.nan
    nu[:] = nus[pick]
    s[:, :] = ss[pick]
    k[:, :] = ks[pick]
    if accepted:
        _reweigh(ip, fs, is_)
        return kernels.ACCEPTED, nis[pick]
    return kernels.GATED, nis[pick]


# --- the scheduled-gain observer (filters.scheduled; filter iekf_scheduled) -------------------

@jit
def _running_period(fs: FloatArray, is_: IntArray, at: int, seen: int, spacing: float) -> None:
    """Take a new spacing (s) into the running mean fs[at] (the first as it is)."""
    if is_[seen]:
        fs[at] += PERIOD_SMOOTHING * (spacing - fs[at])
    else:
        fs[at] = spacing
        is_[seen] = 1


@jit
def _schedule_holds(fp: FloatArray, ip: IntArray, fs: FloatArray, is_: IntArray,
                    t: int) -> bool:
    """Tell whether the tabulated steady state still describes the filter up to t.

    Not past a robot's dropout onset, nor beyond two tabulated sighting periods after the last
    sighting (sightings missed), nor while the step noise comes from the twists (mode auto).
    """
    for robot in range(2):
        onset = dropout_onset(fp, ip, is_, robot)
        if onset != NONE and onset < t:
            return False
    if (t - is_[LAST_SIGHT]) * 1e-9 > 2.0 * fs[WHERE + 3]:
        return False
    return not kernels.odometry_noise_applies(ip[I_MODE], fs[DENSITY:DENSITY + 8])


@jit
def tabulated_covariance(fp: FloatArray, fs: FloatArray, is_: IntArray, t: int,
                         out: FloatArray) -> bool:
    """Write the observer's covariance at t (invariant error, (4, 4)) into out.

    ``P(tau) = P+ + (tau / T) (P- - P+)``, tau = t - the last sighting, P+ and P- the table's
    steady posterior and prior interpolated where the last gain was looked up, T the sighting
    period there: the steady covariance's growth between sightings, linear in tau (and
    extrapolated up to 2 T, when the observer gives way to the full filter).
    """
    buf = np.empty(32)
    if not kernels.schedule_lookup(fp[F_TABLE:], fs[WHERE:WHERE + 5], kernels.T_POST, 32, buf):
        return False
    frac = (t - is_[LAST_SIGHT]) * 1e-9 / fs[WHERE + 3]
    for i in range(4):
        for j in range(4):
            e = 4 * i + j
            out[i, j] = buf[e] + frac * (buf[16 + e] - buf[e])
    return True


@jit
def leave_schedule(fp: FloatArray, fs: FloatArray, is_: IntArray) -> None:
    """Hand over to the full IEKF at the state's time, from the tabulated covariance there."""
    tabulated_covariance(fp, fs, is_, is_[TIME], fs[P:P + 16].reshape((4, 4)))
    is_[SCHEDULED] = 0


@jit
def _lookup_point(fs: FloatArray, model: int, z: FloatArray, where: FloatArray) -> bool:
    """Write where the table is read for a sighting z: the target's twist, period, range."""
    if not fs[SIGHT_PERIOD] > 0.0:
        return False
    where[0], where[1], where[2] = fs[U + 4], fs[U + 5], fs[U + 7]
    where[3] = fs[SIGHT_PERIOD]
    where[4] = z[0] if model == kernels.RANGE_BEARING else 0.0
    return True


@jit
def _start_here(ip: IntArray, fs: FloatArray, is_: IntArray, stamp: int) -> None:
    """Start a filter that starts at its first input (not from a sighting) at this stamp."""
    if not is_[STARTED] and not ip[I_FROM_SIGHTING]:
        is_[STARTED] = 1
        is_[TIME] = is_[START] = stamp
        open_bank(ip, fs, is_)


@jit
def odometry(fp: FloatArray, ip: IntArray, fs: FloatArray, is_: IntArray, stamp: int,
             holds_from: int, robot: int, twist: FloatArray, variance: FloatArray,
             has_variance: bool) -> int:
    """Take one (calibrated) odometry sample: predict to its stamp, then hold its twist.

    Args:
        fp, ip, fs, is_: the filter's rows.
        stamp: where it stands in the input order (ns); holds_from: the stamp from which its
            twist holds (differs once the live estimator requeued it, too late to replay).
        robot: LOCAL or TARGET.
        twist: (4,) [vx, vy, vz, wz]; variance: (4,) its variances, if has_variance.

    Returns:
        OK, or LATE_ODOMETRY for a twist stamped before the filter's time.
    """
    predict_to(fp, ip, fs, is_, stamp)
    _start_here(ip, fs, is_, holds_from)
    outcome = OK
    if is_[TIME] != NONE and holds_from < is_[TIME]:
        outcome = LATE_ODOMETRY
    last = is_[LAST_ODOM + robot]
    if last != NONE and holds_from > last:
        _running_period(fs, is_, PERIOD + robot, SEEN_PERIOD + robot, (holds_from - last) * 1e-9)
    is_[LAST_ODOM + robot] = holds_from if last == NONE else max(last, holds_from)
    given = False
    if has_variance:
        for c in range(4):
            given = given or variance[c] > 0.0
    for c in range(4):
        i = 4 * robot + c
        fs[U + i] = twist[c]
        var = variance[c] if given else fp[F_FALLBACK + i]
        fs[VAR + i] = var
        fs[DENSITY + i] = var * fs[PERIOD + robot] + fp[F_NOISE_GAIN + i] * abs(twist[c])
    return outcome


@jit
def first_estimate(fp: FloatArray, model: int, z: FloatArray, noise: FloatArray,
                   heading: float, x0: FloatArray, p0: FloatArray) -> None:
    """Write the start (x0 (4,), P0 (4, 4), local frame) from a first sighting z.

    Position from the sighting, its covariance the noise (for range-bearing, the polar
    conversion and J R J^T, kernels.polar_position), the heading given with variance
    init_heading_variance, uncorrelated.
    """
    y = np.empty(3)
    r = np.empty((3, 3))
    if model == kernels.POSITION:
        y[:] = z
        r[:, :] = noise
    else:
        kernels.polar_position(z, noise, y, r)
    p0[:, :] = 0.0
    for i in range(3):
        x0[i] = y[i]
        for j in range(3):
            p0[i, j] = r[i, j]
    x0[3] = heading
    p0[3, 3] = fp[F_HEADING_VARIANCE]


@jit
def _maybe_enter_schedule(fp: FloatArray, ip: IntArray, fs: FloatArray, is_: IntArray,
                          k: FloatArray, where: FloatArray) -> None:
    """Switch to the table when the IEKF's gain k is within schedule_threshold of its gain.

    ``||K - K_table||_F <= threshold ||K_table||_F`` at the twist, period and range of this
    sighting, and the steady state holds (:func:`_schedule_holds`).
    """
    row = np.empty(12)
    if not kernels.schedule_lookup(fp[F_TABLE:], where, kernels.T_GAIN, 12, row):
        return
    num = den = 0.0
    for i in range(4):
        for j in range(3):
            d = k[i, j] - row[3 * i + j]
            num += d * d
            den += row[3 * i + j] * row[3 * i + j]
    if num > fp[F_THRESHOLD] * fp[F_THRESHOLD] * den:
        return
    fs[WHERE:WHERE + 5] = where
    if not is_[HAS_RIVAL] and _schedule_holds(fp, ip, fs, is_, is_[TIME]):
        is_[SCHEDULED] = 1


@jit
def sighting(fp: FloatArray, ip: IntArray, fs: FloatArray, is_: IntArray, stamp: int,
             model: int, own: bool, z: FloatArray, noise: FloatArray, nu: FloatArray,
             s: FloatArray, k: FloatArray) -> tuple[int, float]:
    """Take one (validated, calibrated) sighting at its stamp (module docstring's rules).

    Args:
        fp, ip, fs, is_: the filter's rows.
        stamp: its stamp (ns).
        model: kernels.POSITION, RANGE_BEARING or RECIPROCAL.
        own: whether it is the local sensor's (a restart after gated ones counts only those).
        z: (3,) its values; noise: (3, 3) its covariance.
        nu, s, k: the update's innovation (3,), S (3, 3) and gain (4, 3), written when an
            update was computed.

    Returns:
        (outcome, NIS): NIS is NaN unless an update was computed (ACCEPTED, GATED,
        REINITIALIZED).
    """
    for c in range(3):
        if not math.isfinite(z[c]):
            return INVALID, math.nan
    _start_here(ip, fs, is_, stamp)
    x = fs[X:X + 4]
    p = fs[P:P + 16].reshape((4, 4))
    kind = ip[I_KIND]
    if not is_[STARTED]:
        if model == kernels.RECIPROCAL:
            if not ip[I_FROM_RECIPROCAL]:
                # Without the heading the target's sighting says nothing about p (alone).
                return BEFORE_START, math.nan
            if z[0] <= 0.0:  # (as an own range-bearing sighting below)
                return INVALID, math.nan
            # a ring of heading hypotheses about the local robot
            is_[STARTED] = 1
            is_[TIME] = is_[START] = stamp
            open_ring(fp, ip, fs, is_, z, noise)
            is_[RING] = 1
            return INITIALIZED, math.nan
        if model == kernels.RANGE_BEARING and z[0] <= 0.0:
            return INVALID, math.nan
        x0, p0 = np.empty(4), np.empty((4, 4))
        first_estimate(fp, model, z, noise, fp[F_INITIAL_STATE + 3], x0, p0)
        set_estimate(kind, fs, x0, p0)
        is_[STARTED] = 1
        is_[TIME] = is_[START] = stamp
        open_bank(ip, fs, is_)
        return INITIALIZED, math.nan
    if stamp < is_[TIME]:
        return STALE, math.nan
    predict_to(fp, ip, fs, is_, stamp)
    schedule = ip[I_SCHEDULE] != 0 and own and model != kernels.RECIPROCAL
    if schedule:
        where = np.empty(5)  # (allocated for the scheduled observer only: a hot path)
        last = is_[LAST_SIGHT]
        if last != NONE and stamp > last:
            _running_period(fs, is_, SIGHT_PERIOD, SEEN_SIGHT, (stamp - last) * 1e-9)
        if is_[SCHEDULED]:
            # The table's gain, if the twist is in its grid and the sighting not gated; else
            # the full IEKF takes over from the tabulated covariance and decides.
            row = fs[CACHE + 6:CACHE + kernels.CACHE_SIZE]
            if _lookup_point(fs, model, z, where) and kernels.schedule_gain(
                    fp[F_TABLE:], where, fs[CACHE:CACHE + kernels.CACHE_SIZE]):
                code, nis = kernels.scheduled_update(x, model, z, noise, fp[F_GATE], row, nu)
                if code == kernels.ACCEPTED:
                    k[:, :] = row[:12].reshape((4, 3))
                    fs[GAIN:GAIN + 12] = row[:12]
                    fs[WHERE:WHERE + 5] = where
                    is_[LAST_SIGHT] = stamp
                    is_[GATED_RUN] = 0
                    return ACCEPTED, nis
            leave_schedule(fp, fs, is_)
        is_[LAST_SIGHT] = stamp
    rival = is_[HAS_RIVAL] != 0
    # the rival's update, on a copy (allocated only while there is one: a hot path)
    scratch = np.zeros(44) if rival else np.zeros(0)
    rival_code, rival_nis = kernels.SINGULAR, math.nan
    if rival:
        scratch[:ESTIMATE] = fs[RIVAL:RIVAL + ESTIMATE]
        rival_code, rival_nis = kernels.update(
            kind, scratch[:4], scratch[4:20].reshape((4, 4)), model, bool(ip[I_DIRECT]), z,
            noise, fp[F_GATE], scratch[20:23], scratch[23:32].reshape((3, 3)),
            scratch[32:44].reshape((4, 3)))
    banked = is_[HYPOTHESES] > 0
    if banked:
        outcome, nis = bank_update(ip, fs, is_, model, z, noise, fp[F_GATE], nu, s, k)
    else:
        outcome, nis = kernels.update(kind, x, p, model, bool(ip[I_DIRECT]), z, noise,
                                      fp[F_GATE], nu, s, k)
    if rival:
        if rival_code == kernels.ACCEPTED and outcome == kernels.GATED:
            # the sightings that made the restart were not the target (a misidentification):
            # back to the estimate they replaced, which takes this sighting
            fs[X:X + ESTIMATE] = scratch[:ESTIMATE]
            nu[:] = scratch[20:23]
            s[:, :] = scratch[23:32].reshape((3, 3))
            k[:, :] = scratch[32:44].reshape((4, 3))
            fs[GAIN:GAIN + 12] = scratch[32:44]
            is_[HYPOTHESES] = 0
            is_[HAS_RIVAL] = 0
            is_[GATED_RUN] = 0
            return RECOVERED, rival_nis
        if rival_code == kernels.ACCEPTED and outcome == kernels.ACCEPTED:
            is_[HAS_RIVAL] = 0  # the restart agrees with it
        elif outcome == kernels.ACCEPTED:
            is_[RIVAL_RUN] += 1
            if is_[RIVAL_RUN] >= ip[I_REINIT]:
                is_[HAS_RIVAL] = 0  # the target was lost indeed
    if outcome == kernels.ACCEPTED:
        fs[GAIN:GAIN + 12] = k.ravel()
        if own:
            is_[GATED_RUN] = 0
            is_[RING] = 0
        if schedule and not banked:
            where = np.empty(5)
            if _lookup_point(fs, model, z, where):
                _maybe_enter_schedule(fp, ip, fs, is_, k, where)
        return ACCEPTED, nis
    if outcome != kernels.GATED:
        return INVALID, math.nan
    if own:
        is_[GATED_RUN] += 1
        limit = ip[I_REINIT]
        if limit > 0 and (is_[GATED_RUN] >= limit or lost(fp, p) or is_[RING]):
            # Lost: the sightings keep disagreeing with a confident estimate, or one disagrees
            # with an estimate that hardly knows where the target is, or with one that only the
            # target's sightings made (a ring that dead reckoning took the wrong way). Restart
            # from them (with misidentification_check, keep the estimate they replace, the
            # first when restarts follow one another, as a rival until the sightings decide).
            if ip[I_MISIDENTIFICATION] and not is_[HAS_RIVAL]:
                fs[RIVAL:RIVAL + ESTIMATE] = fs[X:X + ESTIMATE]
                is_[HAS_RIVAL] = 1
                is_[RIVAL_RUN] = 0
            x0, p0 = np.empty(4), np.empty((4, 4))
            first_estimate(fp, model, z, noise, x[3], x0, p0)
            set_estimate(kind, fs, x0, p0)
            is_[GATED_RUN] = 0
            is_[SCHEDULED] = 0
            is_[HYPOTHESES] = 0
            is_[RING] = 0
            open_bank(ip, fs, is_)
            return REINITIALIZED, nis
    return GATED, nis


@jit
def lost(fp: FloatArray, p: FloatArray) -> bool:
    """Tell whether a gated own sighting finds the estimate (P (4, 4)) lost outright.

    With lost_position_sigma set: its x and y variances sum to at least the sigma's square
    (P's position block in either filter's coordinates: the IEKF's is the local one rotated,
    with the same trace).
    """
    return bool(fp[F_LOST] > 0.0 and p[0, 0] + p[1, 1] >= fp[F_LOST])


@jit
def estimate_at(fp: FloatArray, ip: IntArray, fs: FloatArray, is_: IntArray, t: int,
                x_out: FloatArray, p_local_out: FloatArray) -> int:
    """Write the estimate predicted to t with the held twists; the state stays put.

    Returns:
        The estimate's stamp (the filter's time when t is not after it), NONE before the start
        (nothing written).
    """
    if not is_[STARTED] or is_[TIME] == NONE:
        return NONE
    x_out[:] = fs[X:X + 4]
    if is_[SCHEDULED]:
        # the tabulated covariance; the full prediction from it past what the table describes
        p = np.empty((4, 4))
        if t <= is_[TIME]:
            tabulated_covariance(fp, fs, is_, is_[TIME], p)
            local_covariance(ip[I_KIND], x_out, p, p_local_out)
            return int(is_[TIME])
        if _schedule_holds(fp, ip, fs, is_, t):
            kernels.propagate_state(x_out, fs[U:U + 8], (t - is_[TIME]) * 1e-9)
            tabulated_covariance(fp, fs, is_, t, p)
        else:
            tabulated_covariance(fp, fs, is_, is_[TIME], p)
            predict_span(fp, ip, fs, is_, x_out, p, is_[TIME], t)
        local_covariance(ip[I_KIND], x_out, p, p_local_out)
        return t
    p = fs[P:P + 16].reshape((4, 4)).copy()
    if t <= is_[TIME]:
        local_covariance(ip[I_KIND], x_out, p, p_local_out)
        return int(is_[TIME])
    predict_span(fp, ip, fs, is_, x_out, p, is_[TIME], t)
    local_covariance(ip[I_KIND], x_out, p, p_local_out)
    return t


@jit
def own_noise(fp: FloatArray, model: int) -> FloatArray:
    """(3, 3) the configured covariance of a sighting of a model (position or range-bearing)."""
    if model == kernels.POSITION:
        return fp[F_R_POSITION:F_R_POSITION + 9].reshape((3, 3))
    return fp[F_R_RANGE_BEARING:F_R_RANGE_BEARING + 9].reshape((3, 3))


@jit
def calibrate_rows(stamps: IntArray, values: FloatArray, variances: FloatArray,
                   rows: IntArray, lin: float, ang: float, delay_ns: int) -> None:
    """Apply :func:`calibrated_odometry` to the odometry rows of (N,) stamps and (N, 4) arrays."""
    for r in rows:
        stamps[r] = calibrated_odometry(stamps[r], values[r], variances[r], lin, ang, delay_ns)


@jit
def _log_step(fp: FloatArray, ip: IntArray, fs: FloatArray, is_: IntArray, time: IntArray,
              held: FloatArray, onset: IntArray) -> None:
    """Write what :func:`run` logs after an input: time, held twists and density, onset."""
    time[0] = is_[TIME]
    held[:8] = fs[U:U + 8]
    held[8:] = fs[DENSITY:DENSITY + 8]
    on0, on1 = dropout_onset(fp, ip, is_, 0), dropout_onset(fp, ip, is_, 1)
    if on0 == NONE:
        onset[0] = on1
    elif on1 == NONE:
        onset[0] = on0
    else:
        onset[0] = min(on0, on1)


@jit
def run(fp: FloatArray, ip: IntArray, fs: FloatArray, is_: IntArray, stamps: IntArray,
        kinds: IntArray, robots: Int8Array, own: npt.NDArray[np.bool_], values: FloatArray,
        variances: FloatArray, has_variance: npt.NDArray[np.bool_], noise: FloatArray,
        noise_of: IntArray, prefix: IntArray, sample_ns: IntArray, out_stamp: IntArray,
        out_x: FloatArray, out_p: FloatArray, outcome: Int8Array, out_nis: FloatArray,
        out_gain: FloatArray, log_time: IntArray, log_held: FloatArray,
        log_onset: IntArray, out_mode: Int8Array, out_score: FloatArray) -> None:
    """Run N inputs in order through each of F filters, with an estimate at each of S samples.

    :func:`run_with_extras` with no extras: sample j is taken after the first prefix[j]
    inputs.
    """
    none = np.zeros(prefix.shape[0], dtype=np.int64)
    run_with_extras(fp, ip, fs, is_, stamps, kinds, robots, own, values, variances,
                    has_variance, noise, noise_of, prefix, none, none,
                    np.zeros(0, dtype=np.int64), sample_ns, out_stamp, out_x, out_p, outcome,
                    out_nis, out_gain, log_time, log_held, log_onset, out_mode, out_score)


@jit
def run_with_extras(fp: FloatArray, ip: IntArray, fs: FloatArray, is_: IntArray,
                    stamps: IntArray, kinds: IntArray, robots: Int8Array,
                    own: npt.NDArray[np.bool_], values: FloatArray, variances: FloatArray,
                    has_variance: npt.NDArray[np.bool_], noise: FloatArray,
                    noise_of: IntArray, prefix: IntArray, extra_from: IntArray,
                    extra_to: IntArray, extra_index: IntArray, sample_ns: IntArray,
                    out_stamp: IntArray, out_x: FloatArray, out_p: FloatArray,
                    outcome: Int8Array, out_nis: FloatArray, out_gain: FloatArray,
                    log_time: IntArray, log_held: FloatArray, log_onset: IntArray,
                    out_mode: Int8Array, out_score: FloatArray) -> None:
    """Run N inputs in order through each of F filters, with an estimate at each of S samples.

    Every filter sees the same inputs (stamps, kinds, robots); their values may differ per
    filter (a study's runs). Filter f's rows are fp[f], ip[f], fs[f], is_[f], updated in place.

    Args:
        fp: (F, SETTING_FLOATS) the filters' settings, floats.
        ip: (F, SETTING_INTS) the filters' settings, integers.
        fs: (F, STATE_FLOATS) the filters' states, floats, updated.
        is_: (F, STATE_INTS) the filters' states, integers, updated.
        stamps: (N,) the inputs' stamps, in processing order (ns).
        kinds: (N,) ODOMETRY_INPUT or the sighting's kernels model code.
        robots: (N,) the robot of each odometry input.
        own: (N,) whether a sighting is the local sensor's.
        values: (V, N, 4) twists or sightings (3 values then unused), V = 1 (shared) or F.
        variances: (V, N, 4) twist variances where has_variance.
        has_variance: (N,) whether an odometry input carries variances.
        noise: (W, 3, 3) sighting covariances.
        noise_of: (N,) the row of noise of each sighting, -1 for the filter's own
            (position_noise or measurement_noise, :func:`own_noise`).
        prefix: (S,) how many inputs have been processed when sample j is taken
            (non-decreasing); inputs after prefix[-1] are not processed.
        extra_from: (S,) where sample j's extras start in extra_index: odometry inputs
            after the prefix that the estimator has also taken when sample j is taken (an
            earlier input has not arrived yet: eval.replay._late_inputs). Sample j is taken
            from a copy of the state with extra_index[extra_from[j]:extra_to[j]] applied to
            it (their outcome written, to be overwritten when the state takes them).
        extra_to: (S,) where they end.
        extra_index: (E,) the extras' input indices.
        sample_ns: (S,) the sample times.
        out_stamp: (F, S) each estimate's stamp, NONE where none exists yet.
        out_x: (F, S, 4) the estimates, written where they exist.
        out_p: (F, S, 4, 4) their local-frame covariances, written where they exist.
        outcome: (F, N) written: each input's outcome.
        out_nis: (F, N) each sighting's NIS where an update was computed (else NaN).
        out_gain: (F, N, 4, 3) the gain of each accepted sighting (the rest left as it is).
        log_time: the steps taken, logged when the second axis of the three logs is N (else
            (F, 0, ...): nothing is logged). (F, N) the filter's time after input i (NONE
            before the start). Input i predicts from log_time[i - 1] to log_time[i] with what
            was held after input i - 1, cut where that onset falls before log_time[i].
        log_held: (F, N, 16) after input i, the twists held from then on and their noise
            density (the state row's u and density).
        log_onset: (F, N) after input i, the earlier of the robots' dropout onsets
            (:func:`dropout_onset`), NONE when neither is set.
        out_mode: (F, S) written: 1 where the filter runs on its table's gains at sample j
            (iekf_scheduled), else 0.
        out_score: (F, N, 2) written: each sighting's score and information of the scale of
            H P H^T (kernels.scale_score_at at the prior the update linearized at, the state
            predicted to its stamp) where an update was computed by the full filter, NaN
            elsewhere (odometry, no update, a sighting taken on the table's gains).
    """
    shared = values.shape[0] == 1
    logged = log_time.shape[1] == stamps.shape[0]
    nu, s, k = np.empty(3), np.empty((3, 3)), np.zeros((4, 3))
    prior_f, prior_i = np.empty(fs.shape[1]), np.empty(is_.shape[1], dtype=np.int64)
    copy_f, copy_i = np.empty(fs.shape[1]), np.empty(is_.shape[1], dtype=np.int64)
    for f in range(fp.shape[0]):
        v = 0 if shared else f
        fpf, ipf, fsf, isf = fp[f], ip[f], fs[f], is_[f]
        i = 0
        for j in range(prefix.shape[0]):
            while i < prefix[j]:
                if kinds[i] == ODOMETRY_INPUT:
                    outcome[f, i] = odometry(fpf, ipf, fsf, isf, stamps[i], stamps[i],
                                             robots[i], values[v, i], variances[v, i],
                                             has_variance[i])
                    out_nis[f, i] = math.nan
                    out_score[f, i, 0] = out_score[f, i, 1] = math.nan
                else:
                    nz = noise[noise_of[i]] if noise_of[i] >= 0 else own_noise(fpf, kinds[i])
                    full = isf[SCHEDULED] == 0  # (on the table no covariance is propagated)
                    if full:
                        prior_f[:] = fsf
                        prior_i[:] = isf
                    code, nis = sighting(fpf, ipf, fsf, isf, stamps[i], kinds[i], own[i],
                                         values[v, i, :3], nz, nu, s, k)
                    outcome[f, i] = code
                    out_nis[f, i] = nis
                    if code == ACCEPTED or code == RECOVERED:
                        out_gain[f, i] = k
                    out_score[f, i, 0] = out_score[f, i, 1] = math.nan
                    if full and (code == ACCEPTED or code == GATED or code == REINITIALIZED
                                 or code == RECOVERED):
                        predict_to(fpf, ipf, prior_f, prior_i, stamps[i])
                        at = RIVAL if code == RECOVERED else X  # (the filter that took it)
                        kernels.scale_score_at(ipf[I_KIND], prior_f[at:at + 4],
                                               prior_f[at + P:at + P + 16].reshape((4, 4)),
                                               kinds[i], ipf[I_DIRECT] != 0, values[v, i, :3],
                                               nz, out_score[f, i])
                if logged:
                    _log_step(fpf, ipf, fsf, isf, log_time[f, i:i + 1], log_held[f, i],
                              log_onset[f, i:i + 1])
                i += 1
            if extra_to[j] > extra_from[j]:
                copy_f[:] = fsf
                copy_i[:] = isf
                for e in range(extra_from[j], extra_to[j]):
                    x = extra_index[e]
                    # (its outcome stands where the state itself never takes it: the last
                    # sample's)
                    outcome[f, x] = odometry(fpf, ipf, copy_f, copy_i, stamps[x], stamps[x],
                                             robots[x], values[v, x], variances[v, x],
                                             has_variance[x])
                out_stamp[f, j] = estimate_at(fpf, ipf, copy_f, copy_i, sample_ns[j],
                                              out_x[f, j], out_p[f, j])
                out_mode[f, j] = copy_i[SCHEDULED]
                continue
            out_stamp[f, j] = estimate_at(fpf, ipf, fsf, isf, sample_ns[j], out_x[f, j],
                                          out_p[f, j])
            out_mode[f, j] = isf[SCHEDULED]


def warm_up(offline: bool = True) -> None:
    """Compile (or load from numba's cache) the engine for the argument types its callers use.

    Args:
        offline: also :func:`run`, :func:`calibrate_rows` and the vectorized input checks
            (estimator.validation), which only the offline paths call (the node passes False).
    """
    kernels.warm_up()
    bank = Bank.of([EstimatorConfig()])
    fp, ip, fs, is_ = bank.fp[0], bank.ip[0], bank.fs[0], bank.is_[0]
    tw, var = np.zeros(4), np.zeros(4)
    calibrated_odometry(1, tw, var, 1.0, 1.0, 0)
    odometry(fp, ip, fs, is_, 1, 1, 0, tw, var, False)
    nu, s, k = np.empty(3), np.empty((3, 3)), np.zeros((4, 3))
    sighting(fp, ip, fs, is_, 2, kernels.RANGE_BEARING, True, np.array([1.0, 0.0, 0.0]),
             np.eye(3), nu, s, k)
    estimate_at(fp, ip, fs, is_, 3, np.empty(4), np.empty((4, 4)))
    set_estimate(0, fs, np.zeros(4), np.eye(4))
    reset_state(fp, ip, fs, is_)
    if not offline:
        return
    validation.warm_up()
    # run() with the argument types of eval.replay and studies.montecarlo: odometry, a
    # sighting, odometry; samples after each
    n = m = 3
    stamps = np.array([1, 2, 3], dtype=np.int64)
    kinds = np.array([ODOMETRY_INPUT, kernels.RANGE_BEARING, ODOMETRY_INPUT], dtype=np.int64)
    values = np.array([[[0.1, 0.0, 0.0, 0.1], [1.0, 0.1, 0.0, 0.0], [0.1, 0.0, 0.0, 0.0]]])
    calibrate_rows(stamps.copy(), values[0].copy(), values[0].copy(),
                   np.array([0, 2], dtype=np.int64), 1.0, 1.0, 0)
    run(bank.fp, bank.ip, bank.fs, bank.is_, stamps, kinds, np.zeros(n, dtype=np.int8),
        kinds == kernels.RANGE_BEARING, values, np.zeros((1, n, 4)), np.zeros(n, dtype=bool),
        np.eye(3)[None], np.full(n, -1, dtype=np.int64), np.arange(1, m + 1, dtype=np.int64),
        stamps.copy(), np.empty((1, m), dtype=np.int64), np.empty((1, m, 4)),
        np.empty((1, m, 4, 4)), np.empty((1, n), dtype=np.int8), np.empty((1, n)),
        np.empty((1, n, 4, 3)), np.empty((1, n), dtype=np.int64), np.empty((1, n, 16)),
        np.empty((1, n), dtype=np.int64), np.empty((1, m), dtype=np.int8), np.empty((1, n, 2)))
    # and with a sample taken beside an input not yet arrived (eval.replay._late_inputs)
    bank = Bank.of([EstimatorConfig()])
    run_with_extras(bank.fp, bank.ip, bank.fs, bank.is_, stamps, kinds,
                    np.zeros(n, dtype=np.int8), kinds == kernels.RANGE_BEARING, values,
                    np.zeros((1, n, 4)), np.zeros(n, dtype=bool), np.eye(3)[None],
                    np.full(n, -1, dtype=np.int64), np.array([1, 1, 3], dtype=np.int64),
                    np.array([0, 0, 0], dtype=np.int64), np.array([0, 1, 1], dtype=np.int64),
                    np.array([2], dtype=np.int64), stamps.copy(),
                    np.empty((1, m), dtype=np.int64), np.empty((1, m, 4)),
                    np.empty((1, m, 4, 4)), np.empty((1, n), dtype=np.int8), np.empty((1, n)),
                    np.empty((1, n, 4, 3)), np.empty((1, 0), dtype=np.int64),
                    np.empty((1, 0, 16)), np.empty((1, 0), dtype=np.int64),
                    np.empty((1, m), dtype=np.int8), np.empty((1, n, 2)))
