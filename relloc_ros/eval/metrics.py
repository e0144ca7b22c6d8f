"""Accuracy and consistency metrics of relative-pose estimates.

States are ``[x, y, z, theta]``: the target's position in the local robot's frame (m) and its
heading relative to the local robot (rad). Errors are "true minus estimate" with the heading
wrapped to [-pi, pi), matching the filters' error convention (filters.ekf, filters.iekf); the NEES
uses the covariance of that error in the same frame (the local frame for published
covariances).

- RMSE: ``sqrt(mean |e_p|^2)`` over the rows given (Euclidean position error), and
  ``sqrt(mean e_theta^2)``.
- NEES: ``e^T P^-1 e`` per row, on selected components; for a consistent filter it is chi-square
  distributed with dof = number of components, so its mean over N independent runs lies inside
  :func:`chi2_bounds` with the band's probability.
- Gain spread: how much filter gains still move at the end of a run (paper Fig. 4, 6, 8).
"""
from __future__ import annotations

from collections.abc import Sequence
import math

import numpy as np
import numpy.typing as npt
from relloc_ros.core.errors import ConfigError
from relloc_ros.core.geometry import wrap_angles

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: Column of the heading in a state or error row; columns 0..2 are the position.
THETA = 3
STATE_DIM = 4
_NS_PER_S = 1_000_000_000
# Relative tolerance of the symmetry check of covariances in :func:`nees`.
_SYMMETRY_RTOL = 1e-8


def _states(name: str, value: npt.ArrayLike) -> FloatArray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != STATE_DIM:
        raise ConfigError(f'{name} must have shape (N, {STATE_DIM}), got {arr.shape}')
    return arr


def _stamps(name: str, value: npt.ArrayLike) -> IntArray:
    arr = np.asarray(value)
    if arr.ndim != 1 or not np.issubdtype(arr.dtype, np.integer):
        raise ConfigError(f'{name} must be a 1-D array of int nanoseconds, got {arr.dtype} '
                          f'{arr.shape}')
    return arr.astype(np.int64)


def interpolate_truth(query_ns: npt.ArrayLike, truth_ns: npt.ArrayLike,
                      truth: npt.ArrayLike) -> FloatArray:
    """Interpolate a ground-truth trajectory at query stamps.

    The position is interpolated linearly; the heading along the shortest arc between the two
    neighbouring samples (so across the +-pi seam), then wrapped to [-pi, pi). Queries outside
    ``[truth_ns[0], truth_ns[-1]]`` get a row of NaN: callers mask them, e.g. with
    ``np.isfinite(out[:, 0])``. Time differences are taken in int64, so absolute epoch stamps
    lose no precision.

    Args:
        query_ns: (Q,) int query stamps (ns), any order.
        truth_ns: (N,) int truth stamps (ns), strictly ascending, N >= 1.
        truth: (N, 4) true states [x, y, z, theta] (m, rad) at those stamps.

    Returns:
        (Q, 4) interpolated states (m, rad), NaN rows outside the truth's time range.

    Raises:
        ConfigError: on wrong shapes or dtypes, or truth stamps not strictly ascending.
    """
    q = _stamps('query_ns', query_ns)
    t = _stamps('truth_ns', truth_ns)
    x = _states('truth', truth)
    if t.size == 0 or x.shape[0] != t.size:
        raise ConfigError(f'truth must have one row per truth stamp (N >= 1), got {x.shape[0]} '
                          f'rows for {t.size} stamps')
    if np.any(np.diff(t) <= 0):
        raise ConfigError('truth_ns must be strictly ascending')
    out = np.full((q.size, STATE_DIM), np.nan)
    inside = (q >= t[0]) & (q <= t[-1])
    if t.size == 1:
        out[inside] = x[0]
        return out
    qi = q[inside]
    j = np.clip(np.searchsorted(t, qi, side='right') - 1, 0, t.size - 2)
    frac = ((qi - t[j]) / (t[j + 1] - t[j]))[:, None]
    x0 = x[j]
    x1 = x[j + 1]
    res = np.empty((qi.size, STATE_DIM))
    res[:, :THETA] = x0[:, :THETA] + frac * (x1[:, :THETA] - x0[:, :THETA])
    dtheta = wrap_angles(x1[:, THETA] - x0[:, THETA])
    res[:, THETA] = wrap_angles(x0[:, THETA] + frac[:, 0] * dtheta)
    out[inside] = res
    return out


def state_errors(truth: npt.ArrayLike, estimate: npt.ArrayLike) -> FloatArray:
    """Return the errors true minus estimate, heading wrapped.

    Args:
        truth: (N, 4) true states [x, y, z, theta] (m, rad), local frame.
        estimate: (N, 4) estimated states, same stamps and frame.

    Returns:
        (N, 4) errors (m, rad in [-pi, pi)).

    Raises:
        ConfigError: on wrong or mismatched shapes.
    """
    xt = _states('truth', truth)
    xe = _states('estimate', estimate)
    if xt.shape != xe.shape:
        raise ConfigError(f'truth {xt.shape} and estimate {xe.shape} must have the same shape')
    err = xt - xe
    err[:, THETA] = wrap_angles(err[:, THETA])
    return err


def position_rmse(errors: npt.ArrayLike) -> float:
    """Return the root-mean-square Euclidean position error ``sqrt(mean |e_p|^2)`` (m).

    Args:
        errors: (N, 4) errors from :func:`state_errors`; every row given is used (a NaN row
            gives NaN: mask first).

    Raises:
        ConfigError: on a wrong shape or no rows.
    """
    e = _states('errors', errors)
    if e.shape[0] == 0:
        raise ConfigError('position_rmse needs at least one row')
    return float(np.sqrt(np.mean(np.sum(e[:, :THETA] ** 2, axis=1))))


def heading_rmse(errors: npt.ArrayLike) -> float:
    """Return the root-mean-square heading error (rad).

    Args:
        errors: (N, 4) errors from :func:`state_errors` (heading already wrapped).

    Raises:
        ConfigError: on a wrong shape or no rows.
    """
    e = _states('errors', errors)
    if e.shape[0] == 0:
        raise ConfigError('heading_rmse needs at least one row')
    return float(np.sqrt(np.mean(e[:, THETA] ** 2)))


def _select(dims: slice | Sequence[int] | npt.NDArray[np.integer] | None) -> npt.NDArray[np.intp]:
    if dims is None:
        return np.arange(STATE_DIM, dtype=np.intp)
    if isinstance(dims, slice):
        return np.arange(STATE_DIM, dtype=np.intp)[dims]
    idx = np.asarray(dims)
    if idx.ndim != 1 or idx.size == 0 or not np.issubdtype(idx.dtype, np.integer):
        raise ConfigError(f'dims must be a slice or a non-empty list of indices, got {dims!r}')
    if np.any(idx < 0) or np.any(idx >= STATE_DIM) or np.unique(idx).size != idx.size:
        raise ConfigError(f'dims must be distinct indices in 0..{STATE_DIM - 1}, got {dims!r}')
    return idx.astype(np.intp)


def nees(errors: npt.ArrayLike, covariances: npt.ArrayLike,
         dims: slice | Sequence[int] | npt.NDArray[np.integer] | None = None) -> FloatArray:
    """Return the normalized estimation error squared ``e_s^T P_s^-1 e_s`` per row.

    ``e_s`` and ``P_s`` are the selected components of the error and the matching block of its
    covariance; the product is computed with a linear solve, never an explicit inverse.

    Args:
        errors: (N, 4) errors true minus estimate (m, rad), in the covariance's frame.
        covariances: (N, 4, 4) error covariances (m^2, m rad, rad^2).
        dims: components to use: a slice, or distinct indices into [x, y, z, theta] (e.g.
            ``slice(0, 3)`` for position); all four by default. dof = their number.

    Returns:
        (N,) NEES values (NaN where the error row is NaN).

    Raises:
        ConfigError: on wrong shapes, bad ``dims``, or a selected covariance block that is
            not finite, symmetric and positive definite.
    """
    e = _states('errors', errors)
    p = np.asarray(covariances, dtype=np.float64)
    if p.shape != (e.shape[0], STATE_DIM, STATE_DIM):
        raise ConfigError(
            f'covariances must have shape ({e.shape[0]}, {STATE_DIM}, {STATE_DIM}), got {p.shape}')
    idx = _select(dims)
    if idx.size == 0:
        raise ConfigError(f'dims selects no component: {dims!r}')
    es = e[:, idx]
    ps = p[:, idx[:, None], idx[None, :]]
    if not np.all(np.isfinite(ps)):
        raise ConfigError('covariances must be finite')
    scale = np.max(np.abs(ps), axis=(1, 2), keepdims=True)
    asym = np.abs(ps - np.swapaxes(ps, 1, 2))
    if np.any(asym > _SYMMETRY_RTOL * scale):
        raise ConfigError('covariances must be symmetric')
    try:
        np.linalg.cholesky(ps)
    except np.linalg.LinAlgError as err:
        raise ConfigError(f'covariances must be positive definite: {err}') from err
    sol = np.linalg.solve(ps, es[:, :, None])[:, :, 0]
    return np.asarray(np.einsum('ni,ni->n', es, sol), dtype=np.float64)


def _regularized_gamma(a: float, x: float) -> tuple[float, float]:
    """Return (P(a, x), Q(a, x)), the regularized incomplete gamma functions, a > 0, x >= 0.

    ``P(a, x) = gamma(a, x) / Gamma(a)``, ``Q = 1 - P``: by the series
    ``P = x^a e^-x / Gamma(a + 1) sum_n x^n / ((a + 1) ... (a + n))`` below ``x = a + 1``,
    else by the continued fraction of Q (modified Lentz), each to double precision; the
    other is ``1 -`` it.
    """
    if x <= 0.0:
        return 0.0, 1.0
    log_front = a * math.log(x) - x - math.lgamma(a)
    tiny = 1e-300
    if x < a + 1.0:
        term = total = 1.0 / a
        n = a
        while abs(term) > abs(total) * 1e-17:
            n += 1.0
            term *= x / n
            total += term
        p = total * math.exp(log_front)
        return p, 1.0 - p
    # Q = e^-x x^a / Gamma(a) * 1 / (x + 1 - a - 1 (1 - a) / (x + 3 - a - ...))
    b = x + 1.0 - a
    c = 1.0 / tiny
    d = 1.0 / b
    h = d
    i = 0
    while True:
        i += 1
        an = -i * (i - a)
        b += 2.0
        d = an * d + b
        d = tiny if abs(d) < tiny else d
        c = b + an / c
        c = tiny if abs(c) < tiny else c
        d = 1.0 / d
        step = d * c
        h *= step
        if abs(step - 1.0) < 1e-16 or i > 100_000:
            break
    q = math.exp(log_front) * h
    return 1.0 - q, q


def chi2_quantile(prob: float, dof: float) -> float:
    """Return the ``prob`` quantile of the chi-square distribution with ``dof`` degrees of freedom.

    Solves ``P(dof / 2, x / 2) = prob`` (:func:`_regularized_gamma`) by Newton's method on
    the cumulative distribution, kept inside a bracket that bisection narrows, from the
    Wilson-Hilferty approximation; relative accuracy about 1e-12 (a test holds it to
    scipy.stats.chi2.ppf, which this replaces: importing scipy.stats takes most of a second).

    Args:
        prob: in (0, 1).
        dof: > 0.

    Raises:
        ConfigError: prob outside (0, 1) or dof not positive.
    """
    if not 0.0 < prob < 1.0:
        raise ConfigError(f'prob must be in (0, 1), got {prob!r}')
    if not dof > 0.0:
        raise ConfigError(f'dof must be > 0, got {dof!r}')
    a = 0.5 * dof
    # Wilson-Hilferty: (x / k)^(1/3) is close to normal, mean 1 - 2 / 9k, variance 2 / 9k
    z = _normal_quantile(prob)
    v = 2.0 / (9.0 * dof)
    x = max(dof * (1.0 - v + z * math.sqrt(v)) ** 3, 1e-8 * dof)
    lo, hi = 0.0, math.inf
    for _ in range(400):
        p, q = _regularized_gamma(a, 0.5 * x)
        # F(x) - prob, from the smaller tail (the accurate one): (1 - prob) - Q = P - prob
        err = p - prob if p < 0.5 else (1.0 - prob) - q
        if err == 0.0:
            return x
        if err < 0.0:
            lo = x
        else:
            hi = x
        pdf = math.exp((a - 1.0) * math.log(0.5 * x) - 0.5 * x - math.lgamma(a)) * 0.5
        nxt = x - err / pdf if pdf > 0.0 else math.nan
        if not lo < nxt < hi:  # (also NaN) Newton left the bracket: bisect, or widen it
            nxt = 0.5 * (lo + hi) if math.isfinite(hi) else 2.0 * x
        if abs(nxt - x) <= 1e-15 * x:
            return nxt
        x = nxt
    return x


def _normal_quantile(p: float) -> float:
    """Return the standard normal quantile (Acklam's rational approximation, about 1e-9)."""
    a = (-3.969683028665376e+01, 2.209460984245205e+02, -2.759285104469687e+02,
         1.383577518672690e+02, -3.066479806614716e+01, 2.506628277459239e+00)
    b = (-5.447609879822406e+01, 1.615858368580409e+02, -1.556989798598866e+02,
         6.680131188771972e+01, -1.328068155288572e+01)
    c = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e+00,
         -2.549732539343734e+00, 4.374664141464968e+00, 2.938163982698783e+00)
    d = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e+00,
         3.754408661907416e+00)
    lo = 0.02425
    if p < lo or p > 1.0 - lo:
        q = math.sqrt(-2.0 * math.log(p if p < lo else 1.0 - p))
        x = (((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) / \
            ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1.0)
        return x if p < lo else -x
    q = p - 0.5
    r = q * q
    return (((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q / \
        (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1.0)


def chi2_bounds(dof: int, n_runs: int, prob: float = 0.95) -> tuple[float, float]:
    """Return the two-sided band for the mean NEES over ``n_runs`` independent runs.

    The sum of ``n_runs`` NEES values of a consistent filter is chi-square with
    ``dof * n_runs`` degrees of freedom, so the mean lies in
    ``[chi2.ppf((1 - prob) / 2, dof n) / n, chi2.ppf((1 + prob) / 2, dof n) / n]``
    with probability ``prob``.

    Args:
        dof: degrees of freedom of one NEES value (selected components), >= 1.
        n_runs: number of runs averaged, >= 1.
        prob: probability of the band, in (0, 1).

    Returns:
        (lo, hi) of the band.

    Raises:
        ConfigError: on a dof or n_runs below 1 or a prob outside (0, 1).
    """
    if int(dof) != dof or dof < 1:
        raise ConfigError(f'dof must be an integer >= 1, got {dof!r}')
    if int(n_runs) != n_runs or n_runs < 1:
        raise ConfigError(f'n_runs must be an integer >= 1, got {n_runs!r}')
    if not 0.0 < prob < 1.0:
        raise ConfigError(f'prob must be in (0, 1), got {prob!r}')
    k = int(dof) * int(n_runs)
    lo = chi2_quantile(0.5 * (1.0 - prob), k) / n_runs
    hi = chi2_quantile(0.5 * (1.0 + prob), k) / n_runs
    return lo, hi


def fraction_inside(nees_values: npt.ArrayLike, dof: int, prob: float = 0.95) -> float:
    """Return the fraction of NEES values at or below the one-sided ``prob`` quantile.

    For a consistent filter about ``prob`` of single-run NEES values lie below
    ``chi2.ppf(prob, dof)``. NaN values (e.g. stamps outside the truth) are left out; +inf
    counts as outside.

    Args:
        nees_values: (N,) NEES values.
        dof: degrees of freedom, >= 1.
        prob: quantile, in (0, 1).

    Returns:
        The fraction in [0, 1].

    Raises:
        ConfigError: on a bad dof or prob, or no non-NaN value.
    """
    if int(dof) != dof or dof < 1:
        raise ConfigError(f'dof must be an integer >= 1, got {dof!r}')
    if not 0.0 < prob < 1.0:
        raise ConfigError(f'prob must be in (0, 1), got {prob!r}')
    v = np.asarray(nees_values, dtype=np.float64).ravel()
    v = v[~np.isnan(v)]
    if v.size == 0:
        raise ConfigError('fraction_inside needs at least one non-NaN NEES value')
    bound = chi2_quantile(prob, int(dof))
    return float(np.count_nonzero(v <= bound)) / v.size


def gain_spread(stamps_ns: npt.ArrayLike, gains: npt.ArrayLike, window_s: float = 5.0) -> float:
    """Return how much the gains still move at the end: ``max_entries (max - min)`` in a window.

    The window is the samples stamped within the last ``window_s`` seconds of the last stamp
    (``stamp >= last - window_s``). A converged gain has a spread near 0 (about 1e-6 for the
    IEKF position model on a permanent trajectory, docs/design.md section 2).

    Args:
        stamps_ns: (N,) int stamps of the gain samples (ns).
        gains: (N, 4, m) gains (any trailing shape), in the filter's own units.
        window_s: window length (s), > 0.

    Returns:
        The largest range of any gain entry over the window (the gains' units).

    Raises:
        ConfigError: on mismatched shapes, a non-positive window, or fewer than 2 samples in
            the window.
    """
    t = _stamps('stamps_ns', stamps_ns)
    g = np.asarray(gains, dtype=np.float64)
    if g.ndim < 2 or g.shape[0] != t.size:
        raise ConfigError(f'gains must have shape (N, ...) with N = {t.size} stamps, '
                          f'got {g.shape}')
    if not window_s > 0.0:
        raise ConfigError(f'window_s must be positive, got {window_s!r}')
    if t.size == 0:
        raise ConfigError('gain_spread needs at least 2 samples in the window, got none')
    last = int(np.max(t))
    in_window = (last - t) <= window_s * _NS_PER_S
    n = int(np.count_nonzero(in_window))
    if n < 2:
        raise ConfigError(f'gain_spread needs at least 2 samples in the last {window_s} s, '
                          f'got {n}')
    w = g[in_window]
    return float(np.max(np.max(w, axis=0) - np.min(w, axis=0)))
