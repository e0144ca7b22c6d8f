"""What the live view (``relloc view``) streams, computed from estimates and the ground truth.

States are ``[x, y, z, theta]`` in the local robot's frame (m, rad), covariances the (4, 4)
error covariance of the published estimate (relloc_ros.dataio.conversions: x, y, z, yaw rows
of the 6x6). Errors are true minus estimate with the heading wrapped, as in
:mod:`relloc_ros.eval.metrics`.

- :func:`ellipse_points`: the k-sigma ellipse of the x-y block ``P_xy``, the points ``c + k L
  u`` for unit vectors u, with ``L L^T = P_xy`` (eigen-decomposition ``L = V sqrt(D)``): the
  curve where the Mahalanobis distance ``d^T P_xy^-1 d`` is ``k^2``. k = 2 holds about 86% of
  a Gaussian's mass in 2-D (``1 - exp(-k^2 / 2)``), not 95%.
- :func:`heading_wedge`: the heading and its k-sigma interval as a fan of rays from the
  position.
- :func:`sigmas`: standard deviations and the ellipse's semi-axes, for plots.
- :class:`TruthMatcher`: the error of each estimate against the truth interpolated at the
  estimate's stamp (:func:`relloc_ros.eval.metrics.interpolate_truth`). Live, the truth
  sample after an estimate's stamp arrives after the estimate, so an estimate waits until the
  truth covers its stamp; stamps going back (a bag played again) start afresh.
"""
from __future__ import annotations

from collections import deque
import dataclasses
import math

import numpy as np
import numpy.typing as npt
from relloc_ros.core.errors import ConfigError
from relloc_ros.core.geometry import wrap_angle
from relloc_ros.eval import metrics

FloatArray = npt.NDArray[np.float64]

#: Channels of the live view (Foxglove topics), by role; the shipped layout
#: (config/foxglove_layout.json) refers to these.
ESTIMATE_CHANNEL = '/relloc/estimate'
ELLIPSE_CHANNEL = '/relloc/estimate_ellipse'
TRUTH_CHANNEL = '/relloc/truth'
TF_CHANNEL = '/relloc/tf'
ERRORS_CHANNEL = '/relloc/errors'
SIGMAS_CHANNEL = '/relloc/sigmas'
CHANNELS = (ESTIMATE_CHANNEL, ELLIPSE_CHANNEL, TRUTH_CHANNEL, TF_CHANNEL, ERRORS_CHANNEL,
            SIGMAS_CHANNEL)
#: Child frames of the transforms from the local frame to the target, estimated and true.
ESTIMATE_FRAME = 'relloc_target_estimate'
TRUTH_FRAME = 'relloc_target_truth'
#: The ellipse drawn: this many standard deviations.
SIGMA_SCALE = 2.0

_X, _Y, _Z, _THETA = range(4)


def _covariance(cov: npt.ArrayLike) -> FloatArray:
    p = np.asarray(cov, dtype=np.float64)
    if p.shape != (4, 4) or not np.all(np.isfinite(p)):
        raise ConfigError(f'covariance must be a finite (4, 4) array, got shape {p.shape}')
    return p


def _axes(cov: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Eigenvalues (ascending, clipped at 0) and eigenvectors of the symmetrized x-y block."""
    block = cov[:2, :2]
    values, vectors = np.linalg.eigh(0.5 * (block + block.T))
    return np.clip(values, 0.0, None), vectors


def ellipse_points(center: npt.ArrayLike, cov: npt.ArrayLike, k: float = SIGMA_SCALE,
                   n: int = 48) -> FloatArray:
    """Return the k-sigma ellipse of the x-y position, closed (last point = first).

    Args:
        center: (2,) or more; x, y of the estimate (m), local frame.
        cov: (4, 4) covariance of [x, y, z, theta]; only the x-y block is used (a negative
            eigenvalue from rounding counts as zero: a flat ellipse).
        k: how many standard deviations, > 0.
        n: points around it, >= 3 (the returned array has n + 1 rows).

    Returns:
        (n + 1, 2) points x, y (m), counter-clockwise from the major axis.

    Raises:
        ConfigError: a non-finite or mis-shaped input, k <= 0 or n < 3.
    """
    c = np.asarray(center, dtype=np.float64).reshape(-1)[:2]
    p = _covariance(cov)
    if c.size != 2 or not np.all(np.isfinite(c)):
        raise ConfigError(f'center must hold finite x, y, got {center!r}')
    if not k > 0.0 or n < 3:
        raise ConfigError(f'need k > 0 and n >= 3, got k={k}, n={n}')
    values, vectors = _axes(p)
    # major axis first, so the first point lies on it
    scale = vectors[:, ::-1] * np.sqrt(values[::-1])
    angles = np.linspace(0.0, 2.0 * math.pi, n + 1)
    unit = np.stack([np.cos(angles), np.sin(angles)])
    if np.linalg.det(scale) < 0.0:  # keep the points counter-clockwise
        unit[1] = -unit[1]
    points = c[:, None] + k * (scale @ unit)
    points[:, -1] = points[:, 0]
    return np.asarray(points.T, dtype=np.float64)


def heading_wedge(state: npt.ArrayLike, sigma_theta: float, radius: float,
                  k: float = SIGMA_SCALE, n: int = 16) -> FloatArray:
    """Return the heading interval theta +- k sigma as a fan: position, the arc, position.

    Args:
        state: (4,) [x, y, z, theta] (m, rad).
        sigma_theta: heading standard deviation (rad), >= 0.
        radius: length of the rays (m), > 0.
        k: how many standard deviations, > 0; the half-angle is capped at pi (a full turn).
        n: points along the arc, >= 2.

    Returns:
        (n + 2, 2) points x, y: the position, the arc from theta - k sigma to theta + k sigma,
        the position again.

    Raises:
        ConfigError: non-finite input or a bad sigma, radius, k or n.
    """
    x = np.asarray(state, dtype=np.float64).reshape(-1)
    if x.size != 4 or not np.all(np.isfinite(x)) or not math.isfinite(sigma_theta) or \
            sigma_theta < 0.0 or not radius > 0.0 or not k > 0.0 or n < 2:
        raise ConfigError(f'heading_wedge: bad input (state {x.tolist()}, sigma {sigma_theta}, '
                          f'radius {radius}, k {k}, n {n})')
    half = min(k * sigma_theta, math.pi)
    angles = x[_THETA] + np.linspace(-half, half, n)
    arc = np.column_stack([x[_X] + radius * np.cos(angles), x[_Y] + radius * np.sin(angles)])
    tip = x[None, :2]
    return np.asarray(np.concatenate([tip, arc, tip]), dtype=np.float64)


def sigmas(cov: npt.ArrayLike, k: float = SIGMA_SCALE) -> dict[str, float]:
    """Return the standard deviations and the k-sigma ellipse's semi-axes, for plots.

    Args:
        cov: (4, 4) covariance of [x, y, z, theta] (m^2, rad^2).
        k: the ellipse's number of standard deviations (> 0).

    Returns:
        ``x_m``, ``y_m``, ``z_m``, ``heading_rad`` (one sigma each), ``ellipse_major_m`` and
        ``ellipse_minor_m`` (k-sigma semi-axes), ``ellipse_angle_rad`` (the major axis from
        x, in [-pi/2, pi/2)) and ``heading_bound_rad`` (k sigma of the heading).

    Raises:
        ConfigError: a non-finite or mis-shaped covariance, or k <= 0.
    """
    p = _covariance(cov)
    if not k > 0.0:
        raise ConfigError(f'k must be > 0, got {k}')
    std = np.sqrt(np.clip(np.diag(p), 0.0, None))
    values, vectors = _axes(p)
    major = vectors[:, 1]
    angle = math.atan2(float(major[1]), float(major[0]))
    angle = wrap_angle(2.0 * angle) / 2.0  # an axis, not a direction: modulo pi
    return {'x_m': float(std[_X]), 'y_m': float(std[_Y]), 'z_m': float(std[_Z]),
            'heading_rad': float(std[_THETA]),
            'ellipse_major_m': float(k * math.sqrt(values[1])),
            'ellipse_minor_m': float(k * math.sqrt(values[0])),
            'ellipse_angle_rad': float(angle),
            'heading_bound_rad': float(k * std[_THETA])}


@dataclasses.dataclass(frozen=True)
class StateError:
    """The error of one estimate against the truth interpolated at its stamp.

    Attributes:
        stamp_ns: the estimate's stamp (ns).
        error: (4,) true minus estimate [x, y, z, theta] (m, rad in [-pi, pi)), local frame.
        truth: (4,) the interpolated true state.
    """

    stamp_ns: int
    error: FloatArray
    truth: FloatArray

    @property
    def position(self) -> float:
        """Return the Euclidean position error (m)."""
        return float(np.linalg.norm(self.error[:3]))

    @property
    def heading(self) -> float:
        """Return the signed heading error (rad, wrapped)."""
        return float(self.error[_THETA])

    def as_dict(self) -> dict[str, float]:
        """Return the error as plot-able numbers: position_m, heading_rad, x_m, y_m, z_m."""
        e = self.error
        return {'position_m': self.position, 'heading_rad': self.heading,
                'x_m': float(e[_X]), 'y_m': float(e[_Y]), 'z_m': float(e[_Z])}


class TruthMatcher:
    """Pairs estimates with the ground truth interpolated at their stamps, as both stream in.

    An estimate is scored once a truth sample at or after its stamp has arrived (and one at or
    before it is still held): until then it waits. Truth samples older than ``window_s``
    before the newest are forgotten, and so are waiting estimates older than that (no truth
    will come for them: the truth stopped, or started later); at most ``max_pending`` wait.
    A stamp older than the newest of its kind (truth or estimate) clears everything: the time
    line restarted (a bag looped, a simulation restarted).

    Args:
        window_s: seconds of truth kept, > 0.
        max_pending: most estimates waiting, >= 1.

    Raises:
        ConfigError: a bad window or max_pending.
    """

    def __init__(self, window_s: float = 2.0, max_pending: int = 1000) -> None:
        """Start empty."""
        if not window_s > 0.0 or not math.isfinite(window_s) or max_pending < 1:
            raise ConfigError(f'need window_s > 0 and max_pending >= 1, got {window_s}, '
                              f'{max_pending}')
        self._window_ns = int(window_s * 1e9)
        self._truth: deque[tuple[int, FloatArray]] = deque()
        self._pending: deque[tuple[int, FloatArray]] = deque(maxlen=max_pending)
        self._last_estimate_ns: int | None = None
        self.restarts = 0
        self.unmatched = 0

    @property
    def pending(self) -> int:
        """Return how many estimates wait for the truth."""
        return len(self._pending)

    def add_truth(self, stamp_ns: int, state: npt.ArrayLike) -> list[StateError]:
        """Take a truth sample; return the errors of the estimates it lets be scored.

        Args:
            stamp_ns: its stamp (ns).
            state: (4,) true [x, y, z, theta] (m, rad), local frame.
        """
        x = _state(state)
        if self._truth and stamp_ns <= self._truth[-1][0]:
            if stamp_ns == self._truth[-1][0]:
                return []  # the same sample again
            self._restart()
        self._truth.append((int(stamp_ns), x))
        while self._truth[0][0] < stamp_ns - self._window_ns:
            self._truth.popleft()
        return self._score()

    def add_estimate(self, stamp_ns: int, state: npt.ArrayLike) -> list[StateError]:
        """Take an estimate; return the errors that can be scored now (it, or none).

        Args:
            stamp_ns: its stamp (ns).
            state: (4,) estimated [x, y, z, theta] (m, rad), local frame.
        """
        x = _state(state)
        if self._last_estimate_ns is not None and stamp_ns < self._last_estimate_ns:
            self._restart()
        self._last_estimate_ns = int(stamp_ns)
        if len(self._pending) == self._pending.maxlen:
            self.unmatched += 1  # the oldest falls out
        self._pending.append((int(stamp_ns), x))
        return self._score()

    def _restart(self) -> None:
        self.unmatched += len(self._pending)
        self._truth.clear()
        self._pending.clear()
        self._last_estimate_ns = None
        self.restarts += 1

    def _score(self) -> list[StateError]:
        if not self._truth:
            return []
        first, last = self._truth[0][0], self._truth[-1][0]
        ready = []
        while self._pending and self._pending[0][0] <= last:
            stamp, x = self._pending.popleft()
            if stamp < first:
                self.unmatched += 1  # before the truth held: never scored
            else:
                ready.append((stamp, x))
        # the truth lags the newest estimate by more than the window: it stopped
        newest = self._pending[-1][0] if self._pending else 0
        while self._pending and self._pending[0][0] < newest - self._window_ns:
            self._pending.popleft()
            self.unmatched += 1
        if not ready:
            return []
        t = np.array([s for s, _ in self._truth], dtype=np.int64)
        truth = np.array([x for _, x in self._truth])
        stamps = np.array([s for s, _ in ready], dtype=np.int64)
        ref = metrics.interpolate_truth(stamps, t, truth)
        errors = metrics.state_errors(ref, np.array([x for _, x in ready]))
        return [StateError(int(s), e, r) for s, e, r in zip(stamps.tolist(), errors, ref)]


def _state(state: npt.ArrayLike) -> FloatArray:
    x = np.asarray(state, dtype=np.float64).reshape(-1)
    if x.size != 4 or not np.all(np.isfinite(x)):
        raise ConfigError(f'a state must be 4 finite values, got {x.tolist()}')
    return x


class RateCounter:
    """Counts events and their mean rate over the time from the first to the last.

    Attributes:
        count: events so far.
    """

    def __init__(self) -> None:
        """Start with no events."""
        self.count = 0
        self._first: float | None = None
        self._last = 0.0

    def tick(self, t: float) -> None:
        """Count an event at time t (s, e.g. a monotonic clock; not before the previous)."""
        if self._first is None:
            self._first = t
        self._last = t
        self.count += 1

    @property
    def rate(self) -> float:
        """Return the mean events per second after the first one; 0 for fewer than 2."""
        if self._first is None or self.count < 2 or self._last <= self._first:
            return 0.0
        return (self.count - 1) / (self._last - self._first)
