"""Team mode's rules, compiled: one joint filter holds every teammate of the local robot.

The local robot L tracks n teammates T_0 .. T_{n-1}; the state stacks their single-pair states
(filters.joint states the mathematics in numpy and derives the teammate sighting's H; this
module is that mathematics over flat arrays, compiled, as estimator.engine is for one pair).
The rules are estimator.engine's, robot by robot and block by block, and with one teammate
they are that engine's to 1e-9 (tested on whole runs): settings come from the same
EstimatorConfig rows (engine.settings), the odometry, dropout, start, gate and restart rules
are the same, and the per-block arithmetic is the same kernels (filters.kernels).

Robots and blocks
    Robot r = 0 is L, r = 1 + j teammate j; in a sighting L is LOCAL (-1) and teammate j is j.
    Block j of the state is teammate j's [p, theta] in L's frame and its error (the IEKF's
    invariant error, or the EKF's linear one).

The state rows (:class:`TeamLayout` gives the offsets for n teammates)
    fs: x (4n) | P (16 n^2, the stacked error's covariance) | u (4 (n+1), each robot's held
        twist) | var (4 (n+1)) | density (4 (n+1)) | period (n + 1, each robot's running
        odometry period, s)
    is_: time (ns, NONE before the first start) | start (ns) | last odometry stamp (n + 1) |
        period seen (n + 1) | started (n) | gated run (n) | last fix (n, the last sighting
        that fixed the block, ns) | gated run of the sightings by each teammate (n)

The rules, beside estimator.engine's
    Prediction: every started block moves as the single pair does with [u_L, u_j] held; its
        error transition is the single filter's (block-diagonal Phi). The noise of L's twist
        enters every block through the same four numbers, so the off-diagonal blocks take
        ``G_j,L diag(q_L) G_k,L^T dt`` where both blocks take odometry noise (and L's dropout
        density the same way); each block's own twist noise, its floor or fixed density and
        its teammate's dropout density are its own. The prediction is cut at every robot's
        dropout onset inside the step (the pieces of engine.predict_span, for n + 1 robots).
    Sightings (observer O, target T):
        L -> j (own): starts block j when it has not started (engine.first_estimate), restarts
            it when it is lost, else updates block j; ``reinit_after_gated`` gated ones in a
            row restart it, keeping its heading (engine's rule).
        j -> L (reciprocal): updates block j; refused (OBSERVER_UNKNOWN) while j is not
            tracked (not started, or lost).
        k -> j (teammates): refused while k is not tracked; starts (or, when lost, restarts)
            block j through k (:func:`start_through`) once k's heading variance is at most
            START_HEADING_VARIANCE (refused before: OBSERVER_UNKNOWN), else updates blocks k
            and j together (filters.joint.linearize's H).
        Heading first: a sighting by a teammate whose heading is not known (variance above
            HEADING_UNKNOWN_VARIANCE: it has only been seen, not seen seeing) sets that
            heading from the sighting in closed form (:func:`set_heading_from`, HEADING_SET)
            instead of updating. An update would linearize at a heading wrong by anything:
            the prediction has coupled the teammate's position error to its heading error as
            if that were small, and a k -> j update maps j's position error through k's
            heading. (The single-pair engine updates on its first reciprocal sighting: with
            a known start heading, variance at most HEADING_UNKNOWN_VARIANCE, one teammate
            is that engine to 1e-9.)
        An accepted update fixes the blocks it involves; a block whose last fix is more than
        ``target_lost_timeout`` old is lost (0: never). A sighting of or by a robot outside the
        team never reaches this module (the node counts it).
    Gated runs: ``reinit_after_gated`` of a teammate's sightings of other teammates gated in a
        row forget its heading (variance init_heading_variance, uncorrelated:
        HEADING_FORGOTTEN), so its next sighting of a tracked robot sets it again: the others'
        sightings of it check its
        position, so a teammate whose sightings keep disagreeing has a wrong heading (a start
        that found the wrong one from the motion). Its reciprocal sightings are gated as the
        pair filter gates them, without this rule.
    The update is the Kalman update over the whole state, ``P+ = P - K H P - (K H P)^T +
    K S K^T`` (the Joseph form, expanded: equal to it for any K, and O(n^2) since H has two
    blocks at most), each block corrected as its filter corrects one target.

Every function here works on one filter's rows; :func:`run` loops over a run's inputs in
order, as engine.run does for a bank.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import numpy.typing as npt
from relloc_ros.core.compiled import jit
from relloc_ros.core.config import EstimatorConfig, FilterKind
from relloc_ros.core.errors import ConfigError
from relloc_ros.estimator import engine
from relloc_ros.estimator.engine import (F_DROPOUT, F_FALLBACK, F_GATE, F_HEADING_VARIANCE,
                                         F_INITIAL_COVARIANCE, F_INITIAL_STATE, F_NOISE_GAIN,
                                         F_Q, F_Q_FLOOR, I_DIRECT, I_FROM_SIGHTING, I_KIND,
                                         I_MODE, I_REINIT, NONE)
from relloc_ros.filters import kernels

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
Int8Array = npt.NDArray[np.int8]

#: L, as the observer or the target of a sighting.
LOCAL = -1
#: Outcomes: the engine's (engine.OK ... engine.INVALID), and team mode's own.
(OK, LATE_ODOMETRY, ACCEPTED, INITIALIZED, REINITIALIZED, GATED, STALE, BEFORE_START,
 INVALID) = (engine.OK, engine.LATE_ODOMETRY, engine.ACCEPTED, engine.INITIALIZED,
             engine.REINITIALIZED, engine.GATED, engine.STALE, engine.BEFORE_START,
             engine.INVALID)
#: A lost block seen again: restarted from the sighting.
RESTARTED = 9
#: A teammate's heading, not known yet, set from its sighting of a tracked robot.
HEADING_SET = 11
#: reinit_after_gated of a teammate's sightings gated in a row: its heading is forgotten.
HEADING_FORGOTTEN = 12
#: A sighting by a teammate not tracked (not started, or lost): it says nothing usable.
OBSERVER_UNKNOWN = 10
#: The estimator's counter each outcome adds to.
OUTCOME_COUNTERS: dict[int, tuple[str, ...]] = dict(engine.OUTCOME_COUNTERS)
OUTCOME_COUNTERS[RESTARTED] = ('restarted_lost',)
OUTCOME_COUNTERS[OBSERVER_UNKNOWN] = ('observer_not_tracked',)
OUTCOME_COUNTERS[BEFORE_START] = ('observer_not_tracked',)
OUTCOME_COUNTERS[HEADING_SET] = ('heading_set',)
OUTCOME_COUNTERS[HEADING_FORGOTTEN] = ('gated_sighting', 'heading_forgotten')
ODOMETRY_INPUT = engine.ODOMETRY_INPUT
#: A teammate's heading is not known while its variance (rad^2) is above this: its sighting of
#: a tracked robot then sets the heading (:func:`set_heading_from`) instead of updating.
HEADING_UNKNOWN_VARIANCE = 0.5 ** 2
#: A teammate starts another only with its own heading variance (rad^2) at most this: the
#: start ``p_j = p_k + R(theta_k) y`` is linearized in theta_k, and with a heading known to a
#: few tens of degrees that linearization (and the covariance it gives) is wrong by metres.
START_HEADING_VARIANCE = 0.15 ** 2
#: The settings' integers: the engine's (engine.settings), then team mode's own.
I_TRANSPORT = engine.SETTING_INTS


# --- the layout of the rows -------------------------------------------------------------------

@jit
def _p_at(n: int) -> int:
    return 4 * n


@jit
def _u_at(n: int) -> int:
    return 4 * n + 16 * n * n


@jit
def _var_at(n: int) -> int:
    return _u_at(n) + 4 * (n + 1)


@jit
def _density_at(n: int) -> int:
    return _var_at(n) + 4 * (n + 1)


@jit
def _period_at(n: int) -> int:
    return _density_at(n) + 4 * (n + 1)


# (as the pair engine's state row begins, so that its dropout_onset reads this row too)
TIME, START, LAST_ODOM = engine.TIME, engine.START, engine.LAST_ODOM


@jit
def _seen_at(n: int) -> int:
    return LAST_ODOM + n + 1


@jit
def _started_at(n: int) -> int:
    return _seen_at(n) + n + 1


@jit
def _gated_at(n: int) -> int:
    return _started_at(n) + n


@jit
def _fix_at(n: int) -> int:
    return _gated_at(n) + n


@jit
def _gated_by_at(n: int) -> int:
    return _fix_at(n) + n


@dataclasses.dataclass(frozen=True)
class TeamLayout:
    """Offsets into a filter's state rows for n teammates (module docstring)."""

    n: int

    @property
    def floats(self) -> int:
        """Return the length of fs."""
        return int(_period_at(self.n)) + self.n + 1

    @property
    def ints(self) -> int:
        """Return the length of is_."""
        return int(_gated_by_at(self.n)) + self.n


# --- settings ---------------------------------------------------------------------------------

def team_settings(config: EstimatorConfig) -> tuple[FloatArray, IntArray, int]:
    """Return (fp, ip, lost_ns): the engine's settings rows and the lost timeout (ns).

    Raises:
        ConfigError: filter iekf_scheduled (its table is a single pair's steady state).
    """
    if config.filter is FilterKind.IEKF_SCHEDULED:
        raise ConfigError('filter: iekf_scheduled tracks one target; team mode runs iekf or '
                          'ekf')
    fp, ip = engine.settings(config)
    ip = np.append(ip, np.int64(config.team_covariance_transport))
    return fp, ip, int(round(config.target_lost_timeout * 1e9))


# --- the rules, compiled ----------------------------------------------------------------------

@jit
def reset_state(fp: FloatArray, ip: IntArray, n: int, fs: FloatArray, is_: IntArray) -> None:
    """Set a filter's rows to the start: no block started, nothing held, no time."""
    fs[:] = 0.0
    pr = _period_at(n)
    for r in range(n + 1):
        fs[pr + r] = engine.DEFAULT_ODOM_PERIOD
    is_[:] = 0
    is_[TIME] = is_[START] = NONE
    for r in range(n + 1):
        is_[LAST_ODOM + r] = NONE
    fx = _fix_at(n)
    for j in range(n):
        is_[fx + j] = NONE


@jit
def set_block(kind: int, n: int, fs: FloatArray, j: int, x: FloatArray,
              p_local: FloatArray) -> None:
    """Set block j to x (4,) with a local-frame covariance (4, 4), uncorrelated with the rest.

    As engine.set_estimate for one pair: the heading wrapped, the IEKF's block ``T^T P_l T``.
    """
    for i in range(3):
        fs[4 * j + i] = x[i]
    theta = kernels.wrap(x[3])
    fs[4 * j + 3] = theta
    m = 4 * n
    p = fs[_p_at(n):_p_at(n) + m * m].reshape((m, m))
    for a in range(4):
        for b in range(m):
            p[4 * j + a, b] = 0.0
            p[b, 4 * j + a] = 0.0
    block = np.empty((4, 4))
    if kind == kernels.IEKF_KIND:
        t = np.eye(4)
        c, s = math.cos(theta), math.sin(theta)
        t[0, 0], t[0, 1], t[1, 0], t[1, 1] = c, s, -s, c  # T^T
        kernels.abat(t, p_local, block)
    else:
        for a in range(4):
            for b in range(4):
                block[a, b] = 0.5 * (p_local[a, b] + p_local[b, a])
    for a in range(4):
        for b in range(4):
            p[4 * j + a, 4 * j + b] = block[a, b]


@jit
def _started(n: int, is_: IntArray, j: int) -> bool:
    return bool(is_[_started_at(n) + j] != 0)


@jit
def _lost(n: int, is_: IntArray, lost_ns: int, j: int) -> bool:
    """Tell whether started block j has had no fix for more than lost_ns (0: never lost)."""
    if lost_ns <= 0 or not _started(n, is_, j):
        return False
    fix = is_[_fix_at(n) + j]
    return bool(fix != NONE and is_[TIME] != NONE and is_[TIME] - fix > lost_ns)


@jit
def _pair(v: FloatArray, j: int, out: FloatArray) -> None:
    """Write the single pair's 8 numbers of block j: robot 0's four, then robot 1 + j's."""
    for c in range(4):
        out[c] = v[c]
        out[4 + c] = v[4 * (1 + j) + c]


@jit
def predict_piece(fp: FloatArray, ip: IntArray, n: int, is_: IntArray, x: FloatArray,
                  p: FloatArray, u: FloatArray, density: FloatArray, drop: FloatArray,
                  has_dropout: bool, dt: float) -> None:
    """One joint prediction over dt > 0 with the twists u (4 (n + 1)) held, in place.

    Args:
        fp: the settings, floats.
        ip: the settings, integers.
        n: teammates.
        is_: the state's integers (which blocks started).
        x: (4n,) the stacked state.
        p: (4n, 4n) its error covariance.
        u: (4 (n + 1),) the twists.
        density: (4 (n + 1),) their noise density.
        drop: (4 (n + 1),) the dropout density, if has_dropout.
        has_dropout: whether drop applies.
        dt: duration (s).
    """
    kind, mode = ip[I_KIND], ip[I_MODE]
    q = fp[F_Q:F_Q + 16].reshape((4, 4))
    q_floor = fp[F_Q_FLOOR:F_Q_FLOOR + 16].reshape((4, 4))
    phis = np.zeros((n, 4, 4))
    gs = np.zeros((n, 4, 8))
    use = np.zeros(n, dtype=np.bool_)
    live = np.zeros(n, dtype=np.bool_)
    u8, d8, q8 = np.empty(8), np.empty(8), np.empty(8)
    qd = np.zeros((4 * n, 4 * n))
    for j in range(n):
        if not _started(n, is_, j):
            continue
        live[j] = True
        xj = x[4 * j:4 * j + 4]
        _pair(u, j, u8)
        _pair(density, j, d8)
        c, s = math.cos(xj[3]), math.sin(xj[3])
        dlx, dly, dlz, psil = kernels.arc(u8, 0, dt)
        dix, diy, diz, psii = kernels.arc(u8, 4, dt)
        rdx, rdy = c * dix - s * diy, s * dix + c * diy
        phi = phis[j]
        for a in range(4):
            phi[a, a] = 1.0
        kernels.transition(kind, dix, diy, rdx, rdy, psil, psii, phi)
        use[j] = kernels.odometry_noise_applies(mode, d8)
        gs[j] = kernels.error_input_jacobian(kind, xj)
        block = np.zeros((4, 4))
        if has_dropout:
            _pair(drop, j, q8)
        kernels.process_noise(kind, gs[j], c, s, dt, q, q_floor, use[j], d8, has_dropout, q8,
                              block)
        for a in range(4):
            for b in range(4):
                qd[4 * j + a, 4 * j + b] = 0.5 * (block[a, b] + block[b, a])
        kernels._propagate(xj, rdx, rdy, dlx, dly, dlz, psil, diz, psii)
    # L's twist noise (and dropout) correlates the blocks: G_j,L diag(q_L) G_k,L^T dt
    for j in range(n):
        for k in range(j + 1, n):
            if not (live[j] and live[k]):
                continue
            for a in range(4):
                for b in range(4):
                    acc = 0.0
                    for c in range(4):
                        w = 0.0
                        if use[j] and use[k]:
                            w += density[c]
                        if has_dropout:
                            w += drop[c]
                        acc += gs[j, a, c] * w * gs[k, b, c]
                    qd[4 * j + a, 4 * k + b] = acc * dt
                    qd[4 * k + b, 4 * j + a] = acc * dt
    # P <- Phi P Phi^T + Qd, block by block (Phi is block-diagonal)
    tmp = np.empty((4, 4))
    for j in range(n):
        if not live[j]:
            continue
        for k in range(j, n):
            if not live[k]:
                continue
            for a in range(4):
                for b in range(4):
                    acc = 0.0
                    for c in range(4):
                        acc += phis[j, a, c] * p[4 * j + c, 4 * k + b]
                    tmp[a, b] = acc
            for a in range(4):
                for b in range(4):
                    acc = 0.0
                    for c in range(4):
                        acc += tmp[a, c] * phis[k, b, c]
                    p[4 * j + a, 4 * k + b] = acc + qd[4 * j + a, 4 * k + b]
            if k != j:
                for a in range(4):
                    for b in range(4):
                        p[4 * k + b, 4 * j + a] = p[4 * j + a, 4 * k + b]
            else:
                for a in range(4):
                    for b in range(a + 1, 4):
                        v = 0.5 * (p[4 * j + a, 4 * j + b] + p[4 * j + b, 4 * j + a])
                        p[4 * j + a, 4 * j + b] = v
                        p[4 * j + b, 4 * j + a] = v


@jit
def predict_span(fp: FloatArray, ip: IntArray, n: int, fs: FloatArray, is_: IntArray,
                 x: FloatArray, p: FloatArray, t0: int, t1: int) -> None:
    """Predict (x, P) from t0 to t1 (ns) with the held twists, cut at the dropout onsets.

    Without an onset before t1, one prediction; otherwise the pieces between t0, the onsets
    strictly inside (t0, t1) and t1 (the first kept even when empty), each robot whose onset
    is at or before a piece's start with a zero twist and the dropout density
    ``(dropout_twist_variance + u^2) ((s - t_k) + (e - t_k))`` over the piece [s, e]
    (kernels.predict_through_dropouts, for n + 1 robots).
    """
    robots = n + 1
    u = fs[_u_at(n):_u_at(n) + 4 * robots]
    density = fs[_density_at(n):_density_at(n) + 4 * robots]
    big = np.iinfo(np.int64).max
    onsets = np.empty(robots, dtype=np.int64)
    inside = np.empty(robots, dtype=np.int64)
    m = 0
    any_before = False
    for r in range(robots):
        on = engine.dropout_onset(fp, ip, is_, r)
        onsets[r] = big if on == NONE else on
        if onsets[r] < t1:
            any_before = True
        if t0 < onsets[r] < t1:
            inside[m] = onsets[r]
            m += 1
    if not any_before:
        dt = (t1 - t0) * 1e-9
        if dt > 0.0:
            predict_piece(fp, ip, n, is_, x, p, u, density, density, False, dt)
        return
    bounds = np.empty(m + 2, dtype=np.int64)
    bounds[0] = t0
    bounds[1:m + 1] = np.sort(inside[:m])
    bounds[m + 1] = t1
    piece_u = np.empty(4 * robots)
    dens = np.empty(4 * robots)
    variance = fp[F_DROPOUT:F_DROPOUT + 4]
    for k in range(m + 1):
        s, e = bounds[k], bounds[k + 1]
        if k > 0 and not e > s:
            continue
        for r in range(robots):
            on = onsets[r]
            for c in range(4):
                i = 4 * r + c
                if on <= s:
                    dens[i] = (variance[c] + u[i] * u[i]) * ((s - on) + (e - on)) * 1e-9
                    piece_u[i] = 0.0
                else:
                    dens[i] = 0.0
                    piece_u[i] = u[i]
        dt = (e - s) * 1e-9
        if dt > 0.0:
            predict_piece(fp, ip, n, is_, x, p, piece_u, density, dens, True, dt)


@jit
def _views(n: int, fs: FloatArray) -> tuple[FloatArray, FloatArray]:
    m = 4 * n
    return fs[0:m], fs[_p_at(n):_p_at(n) + m * m].reshape((m, m))


@jit
def predict_to(fp: FloatArray, ip: IntArray, n: int, fs: FloatArray, is_: IntArray,
               t: int) -> None:
    """Move the state forward to t (ns); nothing when t is not after its time."""
    if is_[TIME] == NONE or t <= is_[TIME]:
        return
    x, p = _views(n, fs)
    predict_span(fp, ip, n, fs, is_, x, p, is_[TIME], t)
    is_[TIME] = t


@jit
def _start_here(fp: FloatArray, ip: IntArray, n: int, fs: FloatArray, is_: IntArray,
                stamp: int) -> None:
    """Without init_from_first_sighting: start every block at initial_state at this stamp."""
    if ip[I_FROM_SIGHTING] or is_[TIME] != NONE:
        return
    x0 = np.empty(4)
    p0 = np.zeros((4, 4))
    for i in range(4):
        x0[i] = fp[F_INITIAL_STATE + i]
        p0[i, i] = fp[F_INITIAL_COVARIANCE + i]
    for j in range(n):
        set_block(ip[I_KIND], n, fs, j, x0, p0)
        is_[_started_at(n) + j] = 1
        is_[_fix_at(n) + j] = stamp
    is_[TIME] = is_[START] = stamp


@jit
def odometry(fp: FloatArray, ip: IntArray, n: int, fs: FloatArray, is_: IntArray, stamp: int,
             holds_from: int, robot: int, twist: FloatArray, variance: FloatArray,
             has_variance: bool) -> int:
    """Take one robot's (calibrated) odometry sample (engine.odometry's rule).

    Args:
        fp: the settings, floats.
        ip: the settings, integers.
        n: teammates.
        fs: the state, floats, updated.
        is_: the state, integers, updated.
        stamp: its place in the input order (ns).
        holds_from: the stamp its twist holds from.
        robot: 0 for L, 1 + j for teammate j.
        twist: (4,) [vx, vy, vz, wz].
        variance: (4,) its variances, if has_variance.
        has_variance: whether variance is given.

    Returns:
        OK, or LATE_ODOMETRY for a twist stamped before the filter's time.
    """
    predict_to(fp, ip, n, fs, is_, stamp)
    _start_here(fp, ip, n, fs, is_, holds_from)
    outcome = OK
    if is_[TIME] != NONE and holds_from < is_[TIME]:
        outcome = LATE_ODOMETRY
    last = is_[LAST_ODOM + robot]
    pr = _period_at(n) + robot
    if last != NONE and holds_from > last:
        spacing = (holds_from - last) * 1e-9
        seen = _seen_at(n) + robot
        if is_[seen]:
            fs[pr] += engine.PERIOD_SMOOTHING * (spacing - fs[pr])
        else:
            fs[pr] = spacing
            is_[seen] = 1
    is_[LAST_ODOM + robot] = holds_from if last == NONE else max(last, holds_from)
    given = False
    if has_variance:
        for c in range(4):
            given = given or variance[c] > 0.0
    side = 0 if robot == 0 else 4  # the settings' local or target entries
    for c in range(4):
        i = 4 * robot + c
        var = variance[c] if given else fp[F_FALLBACK + side + c]
        fs[_u_at(n) + i] = twist[c]
        fs[_var_at(n) + i] = var
        fs[_density_at(n) + i] = var * fs[pr] + fp[F_NOISE_GAIN + side + c] * abs(twist[c])
    return outcome


@jit
def _block_rows(n: int, is_: IntArray, g: FloatArray, p: FloatArray) -> None:
    """P <- G P in place for G = blockdiag(g_j) (n, 4, 4), the identity where not started."""
    row = np.empty(4)
    for j in range(n):
        if not _started(n, is_, j):
            continue
        for b in range(4 * n):
            for a in range(4):
                acc = 0.0
                for c in range(4):
                    acc += g[j, a, c] * p[4 * j + c, b]
                row[a] = acc
            for a in range(4):
                p[4 * j + a, b] = row[a]


@jit
def transport(kind: int, n: int, is_: IntArray, x_old: FloatArray, x: FloatArray,
              p: FloatArray) -> None:
    """Carry P from the estimate x_old to x along the rotation of the team about L, in place.

    A sighting by a teammate (of L, or of another teammate) is the same for every rotation of
    the whole team about L: ``p_j -> R(d) p_j, theta_j -> theta_j + d`` for every j. In L's
    frame that orbit's direction at the estimate is ``(S(e3) p_j, 1)`` block by block, which
    moves with the estimate; in the error ``xi_j = [e_p - S(e3) p_hat_j e_theta, e_theta]``
    (``e`` the local-frame error; the error ``x x_hat^-1`` of the right-invariant filter, to
    first order) it is ``(0, 1)`` wherever the estimate is. The update keeps the information
    along the orbit at x_old (its H annihilates it); keeping xi's covariance while the
    estimate moves to x keeps it along the orbit at x too. With ``xi = M(p_hat) e``,
    ``M(p) = [[I, -S(e3) p], [0, 1]]``, the local error's covariance goes through
    ``A = M(p_j)^-1 M(p_old_j) = [[I, S(e3) (p_j - p_old_j)], [0, 1]]``; the IEKF's block
    (``e = T(theta) xi_iekf``, T = diag(R(theta), 1)) through ``T(theta_j)^T A T(theta_old_j)``.
    Then ``P <- G P G^T`` with G = blockdiag(G_j) (identity for blocks not started).
    """
    g = np.zeros((n, 4, 4))
    for j in range(n):
        gj = g[j]
        for a in range(4):
            gj[a, a] = 1.0
        if not _started(n, is_, j):
            continue
        dx, dy = x[4 * j] - x_old[4 * j], x[4 * j + 1] - x_old[4 * j + 1]
        if kind == kernels.IEKF_KIND:
            # R(theta)^T R(theta_old) = R(theta_old - theta); the heading column R(theta)^T S dp
            c, s = math.cos(x[4 * j + 3]), math.sin(x[4 * j + 3])
            d = x_old[4 * j + 3] - x[4 * j + 3]
            cd, sd = math.cos(d), math.sin(d)
            gj[0, 0], gj[0, 1], gj[1, 0], gj[1, 1] = cd, -sd, sd, cd
            gj[0, 3] = c * -dy + s * dx
            gj[1, 3] = -s * -dy + c * dx
        else:
            gj[0, 3], gj[1, 3] = -dy, dx
    # G P G^T = G (G P)^T with P symmetric: the block rows twice, transposed between
    _block_rows(n, is_, g, p)
    p[:, :] = p.T.copy()
    _block_rows(n, is_, g, p)
    m = 4 * n
    for a in range(m):
        for b in range(a + 1, m):
            v = 0.5 * (p[a, b] + p[b, a])
            p[a, b] = v
            p[b, a] = v


@jit
def joint_update(kind: int, n: int, is_: IntArray, x: FloatArray, p: FloatArray,
                 h: FloatArray, noise: FloatArray, nu: FloatArray, gate: float,
                 s: FloatArray, k: FloatArray) -> tuple[int, float]:
    """Fuse one linearized sighting (nu (3,), H (3, 4n), N (3, 3)) into the whole state.

    Writes S (3, 3) and, when accepted, K (4n, 3); x and P change only when accepted.

    Returns:
        (kernels outcome ACCEPTED, GATED or SINGULAR, NIS).
    """
    m = 4 * n
    ph_t = np.zeros((m, 3))
    for a in range(m):
        for b in range(3):
            acc = 0.0
            for c in range(m):
                acc += p[a, c] * h[b, c]
            ph_t[a, b] = acc
    for a in range(3):
        for b in range(3):
            acc = noise[a, b]
            for c in range(m):
                acc += h[a, c] * ph_t[c, b]
            s[a, b] = acc
    rhs = np.empty((3, 1 + m))
    for a in range(3):
        rhs[a, 0] = nu[a]
        for b in range(m):
            rhs[a, 1 + b] = ph_t[b, a]
    if not kernels.cholesky_solve(s, rhs):
        return kernels.SINGULAR, math.nan
    nis = nu[0] * rhs[0, 0] + nu[1] * rhs[1, 0] + nu[2] * rhs[2, 0]
    if not math.isfinite(nis):
        return kernels.SINGULAR, nis
    if gate > 0.0 and nis > gate:
        return kernels.GATED, nis
    for a in range(m):
        for b in range(3):
            k[a, b] = rhs[b, 1 + a]
    for j in range(n):
        if _started(n, is_, j):
            kernels.correct(kind, x[4 * j:4 * j + 4], k[4 * j:4 * j + 4], nu)
    # P - K (H P) - (K (H P))^T + K S K^T; H P = (P H^T)^T
    ks = np.empty((m, 3))
    for a in range(m):
        for b in range(3):
            ks[a, b] = k[a, 0] * s[0, b] + k[a, 1] * s[1, b] + k[a, 2] * s[2, b]
    for a in range(m):
        for b in range(a, m):
            v = p[a, b]
            for c in range(3):
                v += -k[a, c] * ph_t[b, c] - ph_t[a, c] * k[b, c] + ks[a, c] * k[b, c]
            p[a, b] = v
            p[b, a] = v
    return kernels.ACCEPTED, nis


@jit
def teammate_linearize(kind: int, n: int, x: FloatArray, observer: int, target: int,
                       direct: bool, z: FloatArray, noise: FloatArray, nu: FloatArray,
                       h: FloatArray, big_n: FloatArray) -> bool:
    """Write nu, H (3, 4n), N of teammate observer's sighting of teammate target.

    filters.joint.linearize: ``q_hat = R_k^T (p_j - p_k)``; IEKF ``H_k = J [-I3, -S(e3) q]``,
    ``H_j = J [R_k^T R_j, 0]``; EKF ``H_k = J [-R_k^T, -S(e3) q]``, ``H_j = J [R_k^T, 0]``;
    J = J_rb(q_hat), N = R (direct, or EKF); converted (IEKF): ``nu = polar(z) - q_hat``, H
    without J, N = J R J^T. Returns False where the azimuth is undefined.
    """
    ko, jt = 4 * observer, 4 * target
    ck, sk = math.cos(x[ko + 3]), math.sin(x[ko + 3])
    cj, sj = math.cos(x[jt + 3]), math.sin(x[jt + 3])
    dx, dy, dz = x[jt] - x[ko], x[jt + 1] - x[ko + 1], x[jt + 2] - x[ko + 2]
    qx, qy, qz = ck * dx + sk * dy, -sk * dx + ck * dy, dz
    jq = np.zeros((3, 8))  # dq / d(error of k, error of j)
    if kind == kernels.IEKF_KIND:
        jq[0, 0] = jq[1, 1] = jq[2, 2] = -1.0
        # R_k^T R_j = R(theta_j - theta_k)
        cd, sd = ck * cj + sk * sj, ck * sj - sk * cj
        jq[0, 4], jq[0, 5], jq[1, 4], jq[1, 5] = cd, -sd, sd, cd
    else:
        jq[0, 0], jq[0, 1], jq[1, 0], jq[1, 1] = -ck, -sk, sk, -ck
        jq[0, 4], jq[0, 5], jq[1, 4], jq[1, 5] = ck, sk, -sk, ck
    jq[2, 2], jq[2, 6] = -1.0, 1.0
    jq[0, 3], jq[1, 3] = qy, -qx  # -S(e3) q
    for a in range(3):
        for b in range(4 * n):
            h[a, b] = 0.0
    if direct or kind == kernels.EKF_KIND:
        jac = np.empty((3, 3))
        if not kernels.j_rb_p(qx, qy, qz, jac):
            return False
        for a in range(3):
            for b in range(8):
                acc = jac[a, 0] * jq[0, b] + jac[a, 1] * jq[1, b] + jac[a, 2] * jq[2, b]
                if b < 4:
                    h[a, ko + b] = acc
                else:
                    h[a, jt + b - 4] = acc
        r_, az, el = kernels.range_bearing(qx, qy, qz)
        nu[0], nu[1], nu[2] = z[0] - r_, kernels.wrap(z[1] - az), kernels.wrap(z[2] - el)
        big_n[:, :] = noise
        return True
    y = np.empty(3)
    kernels.polar_position(z, noise, y, big_n)
    for a in range(3):
        for b in range(8):
            if b < 4:
                h[a, ko + b] = jq[a, b]
            else:
                h[a, jt + b - 4] = jq[a, b]
    nu[0], nu[1], nu[2] = y[0] - qx, y[1] - qy, y[2] - qz
    return True


@jit
def start_through(fp: FloatArray, ip: IntArray, n: int, fs: FloatArray, observer: int,
                  target: int, z: FloatArray, noise: FloatArray, heading: float) -> None:
    """Start block target from teammate observer's sighting of it, correlated with the rest.

    ``p_j = p_k + R_k y`` (y = polar(z) with covariance R_y = J R J^T), heading given with
    init_heading_variance. To first order the new block's error is ``A e_k + B dy`` plus an
    independent heading: IEKF ``A = [[R_j^T R_k, R_j^T S(e3) R_k y], 0]``, ``B = R_j^T R_k``;
    EKF ``A = [[I3, S(e3) R_k y], 0]``, ``B = R_k``. So ``P_jj = A P_kk A^T + B R_y B^T``
    (plus the heading variance) and ``P_jm = A P_km`` for every other block m.
    """
    kind = ip[I_KIND]
    x, p = _views(n, fs)
    ko, jt = 4 * observer, 4 * target
    y = np.empty(3)
    r_y = np.empty((3, 3))
    kernels.polar_position(z, noise, y, r_y)
    ck, sk = math.cos(x[ko + 3]), math.sin(x[ko + 3])
    ry0, ry1, ry2 = ck * y[0] - sk * y[1], sk * y[0] + ck * y[1], y[2]  # R_k y
    theta = kernels.wrap(heading)
    cj, sj = math.cos(theta), math.sin(theta)
    a_ = np.zeros((4, 4))
    b_ = np.zeros((4, 3))
    if kind == kernels.IEKF_KIND:
        cd, sd = cj * ck + sj * sk, cj * sk - sj * ck  # R_j^T R_k = R(theta_k - theta_j)
        a_[0, 0], a_[0, 1], a_[1, 0], a_[1, 1] = cd, -sd, sd, cd
        # R_j^T S(e3) R_k y, S(e3) v = (-v_y, v_x, 0)
        a_[0, 3] = cj * -ry1 + sj * ry0
        a_[1, 3] = -sj * -ry1 + cj * ry0
    else:
        a_[0, 0] = a_[1, 1] = 1.0
        a_[0, 3], a_[1, 3] = -ry1, ry0
        cd, sd = ck, sk
    a_[2, 2] = 1.0
    b_[0, 0], b_[0, 1], b_[1, 0], b_[1, 1] = cd, -sd, sd, cd
    b_[2, 2] = 1.0
    m = 4 * n
    # rows of the new block against every state: A P[k, :]
    row = np.zeros((4, m))
    for a in range(4):
        for b in range(m):
            acc = 0.0
            for c in range(4):
                acc += a_[a, c] * p[ko + c, b]
            row[a, b] = acc
    block = np.zeros((4, 4))
    for a in range(4):
        for b in range(4):
            acc = 0.0
            for c in range(4):
                acc += row[a, ko + c] * a_[b, c]
            for c in range(3):
                for d in range(3):
                    acc += b_[a, c] * r_y[c, d] * b_[b, d]
            block[a, b] = acc
    block[3, 3] += fp[F_HEADING_VARIANCE]
    x[jt], x[jt + 1], x[jt + 2], x[jt + 3] = x[ko] + ry0, x[ko + 1] + ry1, x[ko + 2] + ry2, theta
    for a in range(4):
        for b in range(m):
            p[jt + a, b] = row[a, b]
            p[b, jt + a] = row[a, b]
    for a in range(4):
        for b in range(4):
            p[jt + a, jt + b] = 0.5 * (block[a, b] + block[b, a])


@jit
def _local_frame(n: int, x: FloatArray, rot: FloatArray) -> None:
    """Write T = blockdiag(diag(R(theta_j), 1)) (4n, 4n) at the state x into rot."""
    rot[:, :] = 0.0
    for j in range(n):
        c, s = math.cos(x[4 * j + 3]), math.sin(x[4 * j + 3])
        rot[4 * j, 4 * j], rot[4 * j, 4 * j + 1] = c, -s
        rot[4 * j + 1, 4 * j], rot[4 * j + 1, 4 * j + 1] = s, c
        rot[4 * j + 2, 4 * j + 2] = rot[4 * j + 3, 4 * j + 3] = 1.0


@jit
def set_heading_from(ip: IntArray, n: int, fs: FloatArray, observer: int, target: int,
                     z: FloatArray, noise: FloatArray) -> None:
    """Set teammate observer's heading from its sighting of target (LOCAL or tracked).

    ``theta_k = atan2(d_y, d_x) - azimuth`` with ``d = p_t - p_k`` in L's frame; to first order
    ``d theta_k = g (d p_t - d p_k) - d azimuth``, ``g = [-d_y, d_x, 0] / |d_xy|^2``. Applied in
    the local frame, where the map A is the identity but for theta_k's row: the covariance
    becomes ``A P_l A^T`` plus the azimuth variance, the old heading forgotten, and then goes
    back to the filter's coordinates at the new heading (IEKF: T^T P_l T block by block).
    """
    kind = ip[I_KIND]
    m = 4 * n
    x, p = _views(n, fs)
    ko = 4 * observer
    tx = ty = 0.0
    if target != LOCAL:
        tx, ty = x[4 * target], x[4 * target + 1]
    dx, dy = tx - x[ko], ty - x[ko + 1]
    rho2 = dx * dx + dy * dy
    if rho2 < 1e-12:
        return
    rot = np.zeros((m, m))
    p_l = np.empty((m, m))
    if kind == kernels.IEKF_KIND:
        _local_frame(n, x, rot)
        kernels.abat(rot, p, p_l)
    else:
        p_l[:, :] = p
    a = np.eye(m)
    r = ko + 3
    a[r, r] = 0.0
    g0, g1 = -dy / rho2, dx / rho2
    a[r, ko] -= g0
    a[r, ko + 1] -= g1
    if target != LOCAL:
        a[r, 4 * target] += g0
        a[r, 4 * target + 1] += g1
    out = np.empty((m, m))
    kernels.abat(a, p_l, out)
    out[r, r] += noise[1, 1]
    x[ko + 3] = kernels.wrap(math.atan2(dy, dx) - z[1])
    if kind == kernels.IEKF_KIND:
        _local_frame(n, x, rot)
        kernels.abat(rot.T.copy(), out, p)
    else:
        p[:, :] = out


@jit
def _restart_own(fp: FloatArray, ip: IntArray, n: int, fs: FloatArray, is_: IntArray, j: int,
                 model: int, z: FloatArray, noise: FloatArray, heading: float,
                 stamp: int) -> None:
    x0, p0 = np.empty(4), np.empty((4, 4))
    engine.first_estimate(fp, model, z, noise, heading, x0, p0)
    set_block(ip[I_KIND], n, fs, j, x0, p0)
    is_[_started_at(n) + j] = 1
    is_[_gated_at(n) + j] = 0
    is_[_fix_at(n) + j] = stamp


@jit
def sighting(fp: FloatArray, ip: IntArray, n: int, lost_ns: int, fs: FloatArray,
             is_: IntArray, stamp: int, model: int, observer: int, target: int,
             z: FloatArray, noise: FloatArray, nu: FloatArray, s: FloatArray,
             k: FloatArray) -> tuple[int, float]:
    """Take one (validated, calibrated) sighting of the team at its stamp (module docstring).

    Args:
        fp: the settings, floats.
        ip: the settings, integers.
        n: teammates.
        lost_ns: the lost timeout (ns, 0: never).
        fs: the state, floats, updated.
        is_: the state, integers, updated.
        stamp: its stamp (ns).
        model: kernels.POSITION or RANGE_BEARING for L's own, else RANGE_BEARING.
        observer: LOCAL or a teammate.
        target: LOCAL or a teammate, not the observer.
        z: (3,) its values.
        noise: (3, 3) its covariance.
        nu: (3,) written: the innovation, when an update was computed.
        s: (3, 3) written: its covariance S.
        k: (4n, 3) written: the gain, when accepted.

    Returns:
        (outcome, NIS): NIS is NaN unless an update was computed.
    """
    for c in range(3):
        if not math.isfinite(z[c]):
            return INVALID, math.nan
    if observer == target or observer < LOCAL or target < LOCAL or observer >= n or \
            target >= n:
        return INVALID, math.nan
    _start_here(fp, ip, n, fs, is_, stamp)
    kind = ip[I_KIND]
    x, p = _views(n, fs)
    if is_[TIME] != NONE and stamp < is_[TIME]:
        return STALE, math.nan
    predict_to(fp, ip, n, fs, is_, stamp)
    own = observer == LOCAL
    j = target if own else (observer if target == LOCAL else target)
    if not own and (not _started(n, is_, observer) or _lost(n, is_, lost_ns, observer)):
        return (BEFORE_START if target == LOCAL and not _started(n, is_, observer)
                else OBSERVER_UNKNOWN), math.nan
    if own and not _started(n, is_, j):
        if model == kernels.RANGE_BEARING and z[0] <= 0.0:
            return INVALID, math.nan
        _restart_own(fp, ip, n, fs, is_, j, model, z, noise, fp[F_INITIAL_STATE + 3], stamp)
        if is_[TIME] == NONE:
            is_[TIME] = is_[START] = stamp
        return INITIALIZED, math.nan
    if own and _lost(n, is_, lost_ns, j):
        if model == kernels.RANGE_BEARING and z[0] <= 0.0:
            return INVALID, math.nan
        _restart_own(fp, ip, n, fs, is_, j, model, z, noise, x[4 * j + 3], stamp)
        return RESTARTED, math.nan
    if not own and target != LOCAL and (not _started(n, is_, j) or _lost(n, is_, lost_ns, j)):
        if z[0] <= 0.0:
            return INVALID, math.nan
        if p[4 * observer + 3, 4 * observer + 3] > START_HEADING_VARIANCE:
            return OBSERVER_UNKNOWN, math.nan
        was = _started(n, is_, j)
        heading = x[4 * j + 3] if was else fp[F_INITIAL_STATE + 3]
        start_through(fp, ip, n, fs, observer, j, z, noise, heading)
        is_[_started_at(n) + j] = 1
        is_[_gated_at(n) + j] = 0
        is_[_fix_at(n) + j] = stamp
        return (RESTARTED if was else INITIALIZED), math.nan
    if not own and p[4 * observer + 3, 4 * observer + 3] > HEADING_UNKNOWN_VARIANCE:
        # (its H would map the target's position error, and the prediction's coupling of its
        # own position with its heading, through a heading not known)
        set_heading_from(ip, n, fs, observer, target, z, noise)
        return HEADING_SET, math.nan
    h = np.zeros((3, 4 * n))
    big_n = np.empty((3, 3))
    if own or target == LOCAL:
        hb = np.empty((3, 4))
        code = kernels.RECIPROCAL if target == LOCAL else model
        if not kernels.linearize(kind, x[4 * j:4 * j + 4], code, bool(ip[I_DIRECT]), z, noise,
                                 nu, hb, big_n):
            return INVALID, math.nan
        for a in range(3):
            for b in range(4):
                h[a, 4 * j + b] = hb[a, b]
    elif not teammate_linearize(kind, n, x, observer, target, bool(ip[I_DIRECT]), z, noise,
                                nu, h, big_n):
        return INVALID, math.nan
    carry = not own and ip[I_TRANSPORT] != 0
    x_old = x.copy() if carry else x  # (the estimate before the update, only where carried)
    outcome, nis = joint_update(kind, n, is_, x, p, h, big_n, nu, fp[F_GATE], s, k)
    fx = _fix_at(n)
    if outcome == kernels.ACCEPTED and carry:
        transport(kind, n, is_, x_old, x, p)
    if outcome == kernels.ACCEPTED:
        is_[fx + j] = stamp
        if not own and target != LOCAL:
            is_[fx + observer] = stamp
        if own:
            is_[_gated_at(n) + j] = 0
        elif target != LOCAL:
            is_[_gated_by_at(n) + observer] = 0
        return ACCEPTED, nis
    if outcome != kernels.GATED:
        return INVALID, math.nan
    if not own and target != LOCAL:
        # A teammate whose sightings keep disagreeing: its heading is wrong (its position is
        # checked by the others' sightings of it). Forget the heading: its next sighting of a
        # tracked robot sets it again.
        g = _gated_by_at(n) + observer
        is_[g] += 1
        if ip[I_REINIT] > 0 and is_[g] >= ip[I_REINIT]:
            r = 4 * observer + 3
            for b in range(4 * n):
                p[r, b] = 0.0
                p[b, r] = 0.0
            p[r, r] = fp[F_HEADING_VARIANCE]
            is_[g] = 0
            return HEADING_FORGOTTEN, nis
    if own:
        g = _gated_at(n) + j
        is_[g] += 1
        if ip[I_REINIT] > 0 and (is_[g] >= ip[I_REINIT] or
                                 engine.lost(fp, p[4 * j:4 * j + 4, 4 * j:4 * j + 4])):
            _restart_own(fp, ip, n, fs, is_, j, model, z, noise, x[4 * j + 3], stamp)
            return REINITIALIZED, nis
    return GATED, nis


@jit
def estimate_at(fp: FloatArray, ip: IntArray, n: int, fs: FloatArray, is_: IntArray, t: int,
                x_out: FloatArray, p_out: FloatArray, started: Int8Array) -> int:
    """Write the estimate predicted to t with the held twists; the state stays put.

    Args:
        fp: the settings, floats.
        ip: the settings, integers.
        n: teammates.
        fs: the state, floats (not changed).
        is_: the state, integers (not changed).
        t: the time (ns); a t before the filter's time gives the estimate at its time.
        x_out: (4n,) written: the stacked estimate.
        p_out: (4n, 4n) written: its covariance in L's frame (IEKF: T P T^T block by block).
        started: (n,) written: 1 for a block that has started.

    Returns:
        The estimate's stamp, NONE before any block started (nothing written).
    """
    if is_[TIME] == NONE:
        return NONE
    m = 4 * n
    x, p = _views(n, fs)
    x_out[:] = x
    pp = p.copy()
    stamp = is_[TIME]
    if t > stamp:
        predict_span(fp, ip, n, fs, is_, x_out, pp, stamp, t)
        stamp = t
    for j in range(n):
        started[j] = 1 if _started(n, is_, j) else 0
    if ip[I_KIND] != kernels.IEKF_KIND:
        p_out[:, :] = pp
        return int(stamp)
    # T P T^T, T = blockdiag(diag(R(theta_j), 1))
    rot = np.zeros((n, 2, 2))
    for j in range(n):
        c, s = math.cos(x_out[4 * j + 3]), math.sin(x_out[4 * j + 3])
        rot[j, 0, 0], rot[j, 0, 1], rot[j, 1, 0], rot[j, 1, 1] = c, -s, s, c
    tmp = np.empty((m, m))
    for a in range(m):
        ja, ia = a // 4, a % 4
        for b in range(m):
            if ia < 2:
                tmp[a, b] = rot[ja, ia, 0] * pp[4 * ja, b] + rot[ja, ia, 1] * pp[4 * ja + 1, b]
            else:
                tmp[a, b] = pp[a, b]
    for a in range(m):
        for b in range(m):
            jb, ib = b // 4, b % 4
            if ib < 2:
                p_out[a, b] = tmp[a, 4 * jb] * rot[jb, ib, 0] + tmp[a, 4 * jb + 1] * rot[jb, ib, 1]
            else:
                p_out[a, b] = tmp[a, b]
    for a in range(m):
        for b in range(a + 1, m):
            v = 0.5 * (p_out[a, b] + p_out[b, a])
            p_out[a, b] = v
            p_out[b, a] = v
    return int(stamp)


@jit
def run(fp: FloatArray, ip: IntArray, n: int, lost_ns: int, fs: FloatArray, is_: IntArray,
        stamps: IntArray, kinds: IntArray, robots: IntArray, observers: IntArray,
        targets: IntArray, values: FloatArray, variances: FloatArray,
        has_variance: npt.NDArray[np.bool_], noise: FloatArray, prefix: IntArray,
        sample_ns: IntArray, out_stamp: IntArray, out_x: FloatArray, out_p: FloatArray,
        out_started: Int8Array, outcome: Int8Array, out_nis: FloatArray) -> None:
    """Run N inputs in order through one team filter, with an estimate at each of S samples.

    Args:
        fp: the filter's settings, floats (engine.settings).
        ip: the filter's settings, integers.
        n: teammates.
        lost_ns: the lost timeout (ns, 0: never).
        fs: the filter's state, floats (:class:`TeamLayout`), updated.
        is_: the filter's state, integers, updated.
        stamps: (N,) the inputs' stamps, in processing order (ns).
        kinds: (N,) ODOMETRY_INPUT or the sighting's kernels model code.
        robots: (N,) the robot of each odometry input (0: L, 1 + j: teammate j).
        observers: (N,) each sighting's observer (LOCAL or a teammate).
        targets: (N,) each sighting's target.
        values: (N, 4) twists, or sightings in the first 3.
        variances: (N, 4) twist variances where has_variance.
        has_variance: (N,) whether an odometry input carries variances.
        noise: (N, 3, 3) each sighting's covariance.
        prefix: (S,) how many inputs have been processed when sample j is taken.
        sample_ns: (S,) the sample times.
        out_stamp: (S,) written: each estimate's stamp, NONE where none exists yet.
        out_x: (S, n, 4) written where an estimate exists: each block's estimate.
        out_p: (S, n, 4, 4) written likewise: each block's covariance in L's frame.
        out_started: (S, n) written: 1 where the block had started.
        outcome: (N,) written: each input's outcome.
        out_nis: (N,) written: each sighting's NIS where an update was computed (else NaN).
    """
    m = 4 * n
    nu, s, k = np.empty(3), np.empty((3, 3)), np.zeros((m, 3))
    xs, ps = np.empty(m), np.empty((m, m))
    i = 0
    for j in range(prefix.shape[0]):
        while i < prefix[j]:
            if kinds[i] == ODOMETRY_INPUT:
                outcome[i] = odometry(fp, ip, n, fs, is_, stamps[i], stamps[i], robots[i],
                                      values[i], variances[i], has_variance[i])
                out_nis[i] = math.nan
            else:
                code, nis = sighting(fp, ip, n, lost_ns, fs, is_, stamps[i], kinds[i],
                                     observers[i], targets[i], values[i, :3], noise[i], nu, s,
                                     k)
                outcome[i] = code
                out_nis[i] = nis
            i += 1
        out_stamp[j] = estimate_at(fp, ip, n, fs, is_, sample_ns[j], xs, ps, out_started[j])
        if out_stamp[j] != NONE:
            for b in range(n):
                for a in range(4):
                    out_x[j, b, a] = xs[4 * b + a]
                    for c in range(4):
                        out_p[j, b, a, c] = ps[4 * b + a, 4 * b + c]


@dataclasses.dataclass(eq=False)
class TeamFilter:
    """One team filter's settings and state rows, for n teammates (module docstring)."""

    fp: FloatArray
    ip: IntArray
    lost_ns: int
    n: int
    fs: FloatArray
    is_: IntArray

    @classmethod
    def of(cls, config: EstimatorConfig, n: int) -> TeamFilter:
        """Return a filter for n >= 1 teammates, waiting for data.

        Raises:
            ConfigError: n < 1, or a config team mode cannot run (:func:`team_settings`).
        """
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ConfigError(f'a team filter tracks at least one teammate, got {n!r}')
        fp, ip, lost_ns = team_settings(config)
        lay = TeamLayout(int(n))
        out = cls(fp, ip, lost_ns, int(n), np.zeros(lay.floats),
                  np.zeros(lay.ints, dtype=np.int64))
        out.reset()
        return out

    def reset(self) -> None:
        """Forget the state: no block started, nothing held, no time."""
        reset_state(self.fp, self.ip, self.n, self.fs, self.is_)

    @property
    def kind(self) -> int:
        """Give which error coordinates the filter uses: kernels.IEKF_KIND or EKF_KIND."""
        return int(self.ip[I_KIND])

    def time_ns(self) -> int | None:
        """Return the stamp of the state, None before any block started."""
        t = int(self.is_[TIME])
        return None if t == NONE else t

    def started(self, j: int) -> bool:
        """Tell whether block j has started."""
        return bool(self.is_[_started_at(self.n) + j])

    def lost(self, j: int) -> bool:
        """Tell whether block j has started and had no fix for target_lost_timeout."""
        return bool(_lost(self.n, self.is_, self.lost_ns, j))

    def last_fix_ns(self, j: int) -> int | None:
        """Return the stamp of the last sighting that fixed block j, None before its start."""
        t = int(self.is_[_fix_at(self.n) + j])
        return None if t == NONE else t

    def state(self) -> FloatArray:
        """(4n,) the stacked estimate (a copy)."""
        return self.fs[:4 * self.n].copy()

    def error_covariance(self) -> FloatArray:
        """(4n, 4n) the stacked error's covariance (a copy)."""
        m = 4 * self.n
        return self.fs[_p_at(self.n):_p_at(self.n) + m * m].reshape(m, m).copy()

    def dropout_onset_ns(self, robot: int) -> int | None:
        """Return when robot's twist is (or will be) unknown, None when not yet known."""
        t = int(engine.dropout_onset(self.fp, self.ip, self.is_, robot))
        return None if t == NONE else t


def warm_up() -> None:
    """Compile (or load from numba's cache) what the live team estimator runs.

    (:func:`run`, the loop over whole arrays, is compiled at its first call.)
    """
    f = TeamFilter.of(EstimatorConfig(), 2)
    tw, var = np.array([0.1, 0.0, 0.0, 0.1]), np.zeros(4)
    nu, s, k = np.empty(3), np.empty((3, 3)), np.zeros((8, 3))
    for r in range(3):
        odometry(f.fp, f.ip, f.n, f.fs, f.is_, 1 + r, 1 + r, r, tw, var, False)
    rb = np.array([1.0, 0.2, 0.0])
    for obs, tgt in ((LOCAL, 0), (0, 1), (1, LOCAL), (0, 1), (LOCAL, 1)):
        sighting(f.fp, f.ip, f.n, f.lost_ns, f.fs, f.is_, 10, kernels.RANGE_BEARING, obs, tgt,
                 rb, np.eye(3) * 0.01, nu, s, k)
    estimate_at(f.fp, f.ip, f.n, f.fs, f.is_, 20, np.empty(8), np.empty((8, 8)),
                np.empty(2, dtype=np.int8))
