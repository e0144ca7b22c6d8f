"""The scheduled-gain observer's table: the invariant filter's steady state over a grid of twists.

The paper's closing claim (De Silva et al. 2014, section V): the IEKF's gains converge like a
linear Kalman filter's, so a low-cost observer can look its gain up instead of propagating a
covariance. This module computes, stores and reads that table; estimator.engine runs the
observer (``filter: iekf_scheduled``).

Why the invariant filter's covariance is state-free (iekf.py has the symbols)
    The error dynamics ``Phi = [[R(-psi_i), R(-psi_i) S(e3) d_i], [0, 1]]`` depend only on the
    target's arc over the step; with the fixed density Q (target frame) the step noise is
    ``Q dt``; a position sighting has ``H = [I3, 0]`` and ``N = R_hat^T R R_hat``, which is R
    itself when R is isotropic in x-y. Nothing depends on the estimate, so for a twist held
    constant and sightings every T seconds the recursion is that of a linear time-invariant
    filter. Over one sighting period of m equal odometry steps dt = T / m::

        P-_{k+1} = Phi_c P+_k Phi_c^T + Q_c,   Phi_c = Phi(dt)^m,
        Q_c = sum_{j < m} Phi(dt)^j (Q dt) Phi(dt)^jT          (the node's own steps)
        K = P- H^T (H P- H^T + N)^-1,          P+ = (I - K H) P-

    and the steady prior solves the discrete algebraic Riccati equation::

        P- = Phi_c P- Phi_c^T - Phi_c P- H^T (H P- H^T + N)^-1 H P- Phi_c^T + Q_c

    (scipy.linalg.solve_discrete_are with a = Phi_c^T, b = H^T, q = Q_c, r = N). A twist
    without translation (v_ix = v_iy = 0) leaves the heading unobservable: no steady state
    exists there, those entries are NaN and the observer runs the full IEKF near them. v_iz
    never enters: S(e3) d_i has no vertical component, so it is not an axis.

The axes (each ascending, any of them a single value)
    vx, vy, w: the target's twist (m/s, rad/s); period: the sighting period T (s);
    range (m): only for range-bearing sightings (below); a single 0 for position sightings.
    Lookups interpolate multilinearly, in vx, vy, w and in the square roots of the period and
    the range (the gain grows about as sqrt(T)).

The harder cases, decided
    - Odometry-derived process noise (process_noise_mode odometry): ``G Q_u G^T`` holds
      ``-S(e3) p`` and ``R(theta)`` (iekf.input_jacobian): the local robot's twist noise
      enters through the relative position, so the steady state depends on the state.
      Refused with a message; in mode auto the table applies only while the noise is the
      fixed density (the observer runs the full IEKF while odometry noise applies).
    - Range-bearing, converted: ``N = R_hat^T J R_rb J^T R_hat`` depends on the range, the
      bearing in the target's frame and the elevation. The table covers it with a bound: a
      range axis, and at each range the isotropic ``N = lambda_max I3``, lambda_max the
      largest of ``sigma_r^2, r^2 sigma_az^2, r^2 sigma_el^2`` (the eigenvalues of
      ``J R_rb J^T`` are sigma_r^2, r^2 cos^2(el) sigma_az^2 and r^2 sigma_el^2). The
      tabulated covariance is then an upper bound of the error's (a gain computed for more
      noise than there is), the gain smaller than the full filter's: accuracy is lost, and
      docs/design.md gives the figures.
    - Range-bearing, direct: ``H = [J_rb(p_hat) R_hat, 0]`` depends on the estimate: refused.
    - Position noise that differs in x and y: N depends on the heading: refused.
    - Reciprocal sightings: refused (the table has no second sensor).

Stored as JSON (:meth:`GainTable.write`), and as a C header for a microcontroller
(:meth:`GainTable.c_header`); the engine reads it as one flat float row (:meth:`GainTable.flat`).
"""
from __future__ import annotations

from collections.abc import Sequence
import dataclasses
import functools
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from relloc_ros.core.config import (EstimatorConfig, FilterKind, MeasurementModel,
                                    ProcessNoiseMode, RangeBearingForm)
from relloc_ros.core.errors import ConfigError
from relloc_ros.filters import iekf, kernels

FloatArray = npt.NDArray[np.float64]

#: The table's axes, in storage order.
AXES = ('vx', 'vy', 'w', 'period', 'range')
#: Floats per entry (kernels.TABLE_ENTRY): gain (4 x 3) | S^-1 (3 x 3), S = H P- H^T + N |
#: steady posterior (4 x 4) | steady prior (4 x 4).
ENTRY = 53
#: Floats per entry in the C header: gain (12) and the upper triangles of S^-1 (6), the
#: posterior and the prior (10 each).
HEADER_ENTRY = 38
#: Format version of the JSON file.
FORMAT = 1
#: The default grid (relloc gains): ground robots forward and back, little sideways motion.
DEFAULT_AXES: dict[str, tuple[float, ...]] = {
    'vx': tuple(np.round(np.linspace(-1.0, 1.0, 21), 6).tolist()),
    'vy': (-0.1, 0.0, 0.1),
    'w': tuple(np.round(np.linspace(-1.0, 1.0, 21), 6).tolist()),
    'period': (0.02, 0.05, 0.1, 0.2),
    'range': (0.5, 1.0, 2.0, 4.0, 8.0),
}
#: Default odometry period (s) the table assumes: the prediction steps between sightings.
DEFAULT_ODOMETRY_PERIOD = 0.01
#: Relative difference below which two noise values count as the same.
NOISE_RTOL = 1e-9


@dataclasses.dataclass(frozen=True, eq=False)
class GainTable:
    """Steady-state gains and covariances of the IEKF over a grid (module docstring).

    Attributes:
        axes: each axis' values (AXES order), ascending.
        gain: (*shape, 4, 3) steady gains, invariant error coordinates.
        posterior: (*shape, 4, 4) steady covariance right after a sighting.
        prior: (*shape, 4, 4) steady covariance right before a sighting.
        measurement_model: 'position' or 'range_bearing' (converted).
        process_noise: (4,) the fixed density Q (target frame) assumed.
        sensor_noise: (3,) position_noise (position) or measurement_noise (range-bearing).
        odometry_period: the prediction step (s) assumed between sightings.
    """

    axes: tuple[tuple[float, ...], ...]
    gain: FloatArray
    posterior: FloatArray
    prior: FloatArray
    measurement_model: str
    process_noise: tuple[float, ...]
    sensor_noise: tuple[float, ...]
    odometry_period: float

    @property
    def shape(self) -> tuple[int, ...]:
        """Return the number of values of each axis."""
        return tuple(len(a) for a in self.axes)

    @property
    def covered(self) -> int:
        """Return how many entries have a steady state (the others are NaN)."""
        return int(np.count_nonzero(np.isfinite(self.gain[..., 0, 0])))

    def axis(self, name: str) -> tuple[float, ...]:
        """Return the values of one axis by name."""
        return self.axes[AXES.index(name)]

    # --- checks against a configuration ---

    def mismatches(self, config: EstimatorConfig) -> list[str]:
        """Say how config differs from what the table assumes (empty: the table applies)."""
        out = refusals(config)
        if config.measurement_model.value != self.measurement_model:
            out.append(f'measurement_model is {config.measurement_model.value!r}, the table '
                       f'is for {self.measurement_model!r}')
        if not _same(config.process_noise, self.process_noise):
            out.append(f'process_noise {list(config.process_noise)} differs from the '
                       f"table's {list(self.process_noise)}")
        noise_name = 'position_noise' if self.measurement_model == 'position' else \
            'measurement_noise'
        mine = getattr(config, noise_name)
        if not _same(mine, self.sensor_noise):
            out.append(f"{noise_name} {list(mine)} differs from the table's "
                       f'{list(self.sensor_noise)}')
        return out

    def check(self, config: EstimatorConfig) -> None:
        """Raise ConfigError naming every way config does not match the table."""
        bad = self.mismatches(config)
        if bad:
            raise ConfigError('gain_table: the table does not match this estimator: '
                              + '; '.join(bad))

    # --- lookup (the numpy reference of kernels.schedule_lookup) ---

    def lookup(self, vx: float, vy: float, w: float, period: float,
               range_m: float = 0.0) -> tuple[FloatArray, FloatArray, FloatArray] | None:
        """Interpolate (gain, posterior, prior) multilinearly; None outside the grid.

        Outside means what it means to kernels.schedule_lookup, this function's compiled
        twin: a value beyond an axis' ends, a single-valued axis' value more than 10% off
        (the range axis of position tables excepted), or a corner without a steady state.
        """
        flat = self.entries()
        where = [vx, vy, w, period, range_m]
        corners: list[tuple[int, float]] = [(0, 1.0)]
        stride = 1
        strides = []
        for n in reversed(self.shape):
            strides.append(stride)
            stride *= n
        strides.reverse()
        for a, values in enumerate(self.axes):
            pieces = _axis_weights(values, where[a], a == AXES.index('range')
                                   and self.measurement_model == 'position', a >= 3)
            if pieces is None:
                return None
            corners = [(i + j * strides[a], wi * wj) for i, wi in corners for j, wj in pieces]
        acc = np.zeros(ENTRY)
        for i, wi in corners:
            if wi == 0.0:
                continue
            if not np.all(np.isfinite(flat[i])):
                return None
            acc += wi * flat[i]
        return acc[:12].reshape(4, 3), acc[21:37].reshape(4, 4), acc[37:].reshape(4, 4)

    # --- storage ---

    def innovation_inverse(self) -> FloatArray:
        """(*shape, 3, 3) S^-1 of each entry, S = H P- H^T + N (N at the entry's range)."""
        noise = np.array([sensor_noise_matrix(self.measurement_model, self.sensor_noise, r)
                          for r in self.axis('range')])
        s = self.prior[..., :3, :3] + noise
        out = np.full(s.shape, np.nan)
        ok = np.all(np.isfinite(s), axis=(-1, -2))
        out[ok] = np.linalg.inv(s[ok])
        return out

    def entries(self) -> FloatArray:
        """(prod(shape), ENTRY) each entry's gain | S^-1 | posterior | prior, row-major."""
        n = int(np.prod(self.shape))
        return np.concatenate([self.gain.reshape(n, 12),
                               self.innovation_inverse().reshape(n, 9),
                               self.posterior.reshape(n, 16), self.prior.reshape(n, 16)],
                              axis=1)

    def flat(self) -> FloatArray:
        """Return the engine's row: axis lengths, a flag, axis values, entries (kernels)."""
        head = np.array(self.shape, dtype=np.float64)
        values = np.concatenate([np.asarray(a, dtype=np.float64) for a in self.axes])
        flag = np.array([1.0 if self.measurement_model == 'position' else 0.0])
        return np.ascontiguousarray(np.concatenate([head, flag, values,
                                                    self.entries().ravel()]))

    def as_json(self) -> dict[str, Any]:
        """Plain values for JSON (NaN entries as null)."""
        return {
            'format': FORMAT, 'observer': 'iekf_scheduled',
            'measurement_model': self.measurement_model,
            'process_noise': list(self.process_noise), 'sensor_noise': list(self.sensor_noise),
            'odometry_period': self.odometry_period,
            'axes': {name: list(values) for name, values in zip(AXES, self.axes)},
            'entries': self.covered,
            'gain': _null(self.gain.tolist()), 'posterior': _null(self.posterior.tolist()),
            'prior': _null(self.prior.tolist()),
        }

    def write(self, path: Path) -> None:
        """Write the table as JSON."""
        path.write_text(json.dumps(self.as_json(), separators=(',', ':')) + '\n')

    @classmethod
    def from_json(cls, data: Any, source: str = 'table') -> GainTable:
        """Read a table from its JSON values.

        Raises:
            ConfigError: a malformed table (naming what is wrong).
        """
        try:
            if data.get('format') != FORMAT or data.get('observer') != 'iekf_scheduled':
                raise ConfigError(f'{source}: not a gain table of format {FORMAT} (write one '
                                  'with relloc gains)')
            axes = tuple(tuple(float(v) for v in data['axes'][name]) for name in AXES)
            shape = tuple(len(a) for a in axes)
            for name, values in zip(AXES, axes):
                if not values or any(b <= a for a, b in zip(values, values[1:])):
                    raise ConfigError(f'{source}: axis {name} must be non-empty and ascending')

            def arr(key: str, tail: tuple[int, ...]) -> FloatArray:
                a = np.array(_nan(data[key]), dtype=np.float64)
                if a.shape != shape + tail:
                    raise ConfigError(f'{source}: {key} has shape {a.shape}, expected '
                                      f'{shape + tail}')
                return a
            table = cls(axes, arr('gain', (4, 3)), arr('posterior', (4, 4)),
                        arr('prior', (4, 4)), str(data['measurement_model']),
                        tuple(float(v) for v in data['process_noise']),
                        tuple(float(v) for v in data['sensor_noise']),
                        float(data['odometry_period']))
        except ConfigError:
            raise
        except (KeyError, TypeError, ValueError, AttributeError) as err:
            raise ConfigError(f'{source}: malformed gain table ({type(err).__name__}: '
                              f'{err})') from err
        if table.measurement_model not in ('position', 'range_bearing'):
            raise ConfigError(f'{source}: measurement_model {table.measurement_model!r}')
        return table

    def c_header(self, name: str = 'relloc_gains') -> str:
        """Return a C header with the grid, the assumptions and the entries as float arrays.

        Per entry: the gain (12, row-major 4 x 3), then the upper triangles (row-major) of
        S^-1 (6, for the NIS) and of the steady posterior and prior (10 each); NaN (no steady
        state) as NAN.
        """
        macro = name.upper()
        n = int(np.prod(self.shape))
        lines = [
            f'/* {name}: steady-state gains of the invariant EKF (relloc_ros, relloc gains).',
            f' * measurement model: {self.measurement_model}; fixed process noise (target '
            f'frame): {", ".join(f"{v:g}" for v in self.process_noise)};',
            f' * sensor noise: {", ".join(f"{v:g}" for v in self.sensor_noise)}; odometry '
            f'period {self.odometry_period:g} s.',
            ' * Axes: vx, vy (m/s), w (rad/s) of the target twist, sighting period (s), '
            'range (m).',
            ' * Interpolate multilinearly, in vx, vy, w and in sqrt(period), sqrt(range); an '
            'entry with NAN',
            ' * has no steady state (run the full filter there). */',
            f'#ifndef {macro}_H', f'#define {macro}_H', '#include <math.h>', '',
        ]
        for axis, values in zip(AXES, self.axes):
            lines.append(f'#define {macro}_N_{axis.upper()} {len(values)}')
        lines.append(f'#define {macro}_ENTRIES {n}')
        lines.append(f'#define {macro}_ENTRY_FLOATS {HEADER_ENTRY}')
        lines.append('')
        for axis, values in zip(AXES, self.axes):
            body = ', '.join(_c_float(v) for v in values)
            lines.append(f'static const float {name}_{axis}[{len(values)}] = {{{body}}};')
        upper, upper3 = np.triu_indices(4), np.triu_indices(3)
        rows = []
        for e in self.entries():
            vals = np.concatenate([e[:12], e[12:21].reshape(3, 3)[upper3],
                                   e[21:37].reshape(4, 4)[upper], e[37:].reshape(4, 4)[upper]])
            rows.append('  ' + ', '.join(_c_float(v) for v in vals))
        lines.append(f'static const float {name}_entries[{n}][{HEADER_ENTRY}] = {{')
        lines.append(',\n'.join('{' + r.strip() + '}' for r in rows))
        lines.append('};')
        lines.append(f'#endif /* {macro}_H */')
        return '\n'.join(lines) + '\n'


def _c_float(v: float) -> str:
    """Return a C float literal: 9 significant digits (float32 round-trips), NAN for NaN."""
    if not math.isfinite(v):
        return 'NAN'
    text = f'{v:.9g}'
    return (text if any(c in text for c in '.e') else text + '.0') + 'f'


def _null(v: Any) -> Any:
    """Nested lists with NaN as None (JSON null); :func:`_nan` reads them back."""
    if isinstance(v, list):
        return [_null(x) for x in v]
    return None if isinstance(v, float) and math.isnan(v) else v


def _nan(v: Any) -> Any:
    if isinstance(v, list):
        return [_nan(x) for x in v]
    return math.nan if v is None else v


def _same(a: Sequence[float], b: Sequence[float]) -> bool:
    return len(a) == len(b) and all(
        math.isclose(x, y, rel_tol=NOISE_RTOL, abs_tol=0.0) for x, y in zip(a, b))


def _axis_weights(values: tuple[float, ...], v: float, ignored: bool,
                  root: bool) -> list[tuple[int, float]] | None:
    """(index, weight) of the grid points around v on one axis; None when v is outside it."""
    if ignored or len(values) == 1:
        if ignored or abs(v - values[0]) <= kernels.SINGLE_AXIS_TOLERANCE * abs(values[0]):
            return [(0, 1.0)]
        return None
    edge = kernels.EDGE_TOLERANCE * (values[-1] - values[0])
    if not values[0] - edge <= v <= values[-1] + edge:
        return None
    v = min(max(v, values[0]), values[-1])
    i = min(int(np.searchsorted(values, v, side='right')) - 1, len(values) - 2)
    v0, v1 = values[i], values[i + 1]
    if root:  # period and range: linear in their square roots (kernels.schedule_lookup)
        v, v0, v1 = math.sqrt(v), math.sqrt(v0), math.sqrt(v1)
    t = (v - v0) / (v1 - v0)
    return [(i, 1.0 - t), (i + 1, t)]


def refusals(config: EstimatorConfig) -> list[str]:
    """Return what in config the scheduled observer cannot cover at all (module docstring)."""
    out = []
    if config.process_noise_mode is ProcessNoiseMode.ODOMETRY:
        out.append('process_noise_mode odometry: the noise from the twists enters through the '
                   'relative position, so the steady state depends on the state (use fixed '
                   'or auto)')
    if config.measurement_model is MeasurementModel.RANGE_BEARING and \
            config.range_bearing_form is RangeBearingForm.DIRECT:
        out.append('range_bearing_form direct: H = [J(p_hat) R_hat, 0] depends on the '
                   'estimate (use converted)')
    if config.measurement_model is MeasurementModel.POSITION and \
            config.position_noise[0] != config.position_noise[1]:
        out.append('position_noise x and y differ: the invariant noise R_hat^T R R_hat then '
                   'depends on the heading')
    if config.use_reciprocal:
        out.append('use_reciprocal: the table covers the local sensor only')
    if any(config.range_correction) or any(config.range_noise_model):
        out.append('range_correction / range_noise_model: the table assumes '
                   'measurement_noise for every sighting')
    return out


# --- building ------------------------------------------------------------------------------------

def sensor_noise_matrix(model: str, sensor_noise: Sequence[float], range_m: float) -> FloatArray:
    """(3, 3) the invariant-frame sighting noise N the table assumes (module docstring)."""
    if model == 'position':
        return np.diag(np.asarray(sensor_noise, dtype=np.float64))
    s_r, s_a, s_e = sensor_noise
    lam = max(s_r, range_m * range_m * s_a, range_m * range_m * s_e)
    return lam * np.eye(3)


def cycle(vx: float, vy: float, w: float, period: float, odometry_period: float,
          process_noise: Sequence[float]) -> tuple[FloatArray, FloatArray]:
    """Return (Phi_c, Q_c) over one sighting period of equal odometry steps (module docstring)."""
    m = max(1, int(round(period / odometry_period)))
    dt = period / m
    u = np.array([0.0, 0.0, 0.0, 0.0, vx, vy, 0.0, w])
    phi = iekf.transition(u, dt)
    qdt = np.diag(np.asarray(process_noise, dtype=np.float64)) * dt
    phi_c, q_c = np.eye(4), np.zeros((4, 4))
    for _ in range(m):  # Q_c <- Phi Q_c Phi^T + Q dt: the node's steps, in its order
        phi_c = phi @ phi_c
        q_c = phi @ q_c @ phi.T + qdt
    return phi_c, 0.5 * (q_c + q_c.T)


def steady_state(phi_c: FloatArray, q_c: FloatArray,
                 noise: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray] | None:
    """Solve the DARE for (gain, posterior, prior); None where no steady state exists."""
    from scipy import linalg  # offline only: the node reads tables, it never builds them
    h = np.zeros((3, 4))
    h[:, :3] = np.eye(3)
    if np.linalg.matrix_rank(np.vstack([h, h @ phi_c, h @ phi_c @ phi_c]), tol=1e-9) < 4:
        return None  # the heading is unobservable (no translation): P grows without bound
    try:
        prior = linalg.solve_discrete_are(phi_c.T, h.T, q_c, noise)
    except (np.linalg.LinAlgError, ValueError):
        return None
    prior = 0.5 * (prior + prior.T)
    s = h @ prior @ h.T + noise
    gain = np.linalg.solve(s, h @ prior).T
    ikh = np.eye(4) - gain @ h
    post = ikh @ prior @ ikh.T + gain @ noise @ gain.T
    post = 0.5 * (post + post.T)
    if not (np.all(np.isfinite(prior)) and np.all(np.linalg.eigvalsh(prior) > 0.0)):
        return None
    return gain, post, prior


def build(config: EstimatorConfig, axes: dict[str, Sequence[float]] | None = None,
          odometry_period: float = DEFAULT_ODOMETRY_PERIOD) -> GainTable:
    """Tabulate the steady state for config's noise over a grid (DEFAULT_AXES where not given).

    Raises:
        ConfigError: config is one the table cannot cover (:func:`refusals`), or a bad axis.
    """
    bad = refusals(config)
    if bad:
        raise ConfigError('iekf_scheduled: ' + '; '.join(bad))
    if not (math.isfinite(odometry_period) and odometry_period > 0.0):
        raise ConfigError(f'odometry period must be > 0, got {odometry_period}')
    model = config.measurement_model.value
    given = dict(DEFAULT_AXES, **(axes or {}))
    if model == 'position':
        given['range'] = (0.0,)
    grid = []
    for name in AXES:
        values = tuple(float(v) for v in given[name])
        if not values or any(b <= a for a, b in zip(values, values[1:])) or \
                not all(math.isfinite(v) for v in values):
            raise ConfigError(f'axis {name}: values must be finite and ascending, got '
                              f'{list(values)}')
        grid.append(values)
    if min(grid[AXES.index('period')]) <= 0.0:
        raise ConfigError('axis period: values must be > 0')
    sensor = config.position_noise if model == 'position' else config.measurement_noise
    shape = tuple(len(a) for a in grid)
    gain = np.full(shape + (4, 3), np.nan)
    post = np.full(shape + (4, 4), np.nan)
    prior = np.full(shape + (4, 4), np.nan)
    noises = [sensor_noise_matrix(model, sensor, r) for r in grid[4]]
    for idx in np.ndindex(*shape[:4]):
        vx, vy, w, period = (grid[a][i] for a, i in enumerate(idx))
        phi_c, q_c = cycle(vx, vy, w, period, odometry_period, config.process_noise)
        for ir, noise in enumerate(noises):
            ss = steady_state(phi_c, q_c, noise)
            if ss is not None:
                gain[idx + (ir,)], post[idx + (ir,)], prior[idx + (ir,)] = ss
    return GainTable(tuple(grid), gain, post, prior, model, tuple(config.process_noise),
                     tuple(float(v) for v in sensor), float(odometry_period))


def interpolation_errors(table: GainTable, rng: np.random.Generator,
                         cells: int = 200) -> FloatArray:
    """Relative error of the interpolated gain at random cell centres (Frobenius norm).

    Each sampled cell (all of whose corners have a steady state) is solved exactly at its
    centre and compared with :meth:`GainTable.lookup` there.
    """
    shape = table.shape
    free = [a for a, n in enumerate(shape) if n > 1]
    out: list[float] = []
    noise_model = table.measurement_model
    for _ in range(cells * 5):
        if len(out) >= cells:
            break
        centre = []
        for a, values in enumerate(table.axes):
            if a in free:
                i = int(rng.integers(0, len(values) - 1))
                centre.append(0.5 * (values[i] + values[i + 1]))
            else:
                centre.append(values[0])
        got = table.lookup(*centre)
        if got is None:
            continue
        vx, vy, w, period, range_m = centre
        exact = steady_state(*cycle(vx, vy, w, period, table.odometry_period,
                                    table.process_noise),
                             sensor_noise_matrix(noise_model, table.sensor_noise, range_m))
        if exact is None:
            continue
        out.append(float(np.linalg.norm(got[0] - exact[0]) / np.linalg.norm(exact[0])))
    return np.array(out)


# --- reading, cached -------------------------------------------------------------------------

def load(path: str | Path) -> GainTable:
    """Read a table file (cached by path and modification time).

    Raises:
        ConfigError: the file is missing, not JSON or not a gain table.
    """
    p = Path(path).expanduser()
    try:
        stat = p.stat()
    except OSError as err:
        raise ConfigError(f'gain_table: cannot read {str(p)!r} ({err.strerror}); write one '
                          'with relloc gains --out') from err
    return _load(str(p.resolve()), stat.st_mtime_ns, stat.st_size)


@functools.lru_cache(maxsize=8)
def _load(path: str, mtime_ns: int, size: int) -> GainTable:
    del mtime_ns, size  # (the cache key)
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as err:
        raise ConfigError(f'gain_table: {path!r} is not a JSON gain table ({err})') from err
    return GainTable.from_json(data, f'gain_table {path!r}')


def table_for(config: EstimatorConfig) -> GainTable:
    """Return the table config names (gain_table), checked against config.

    Raises:
        ConfigError: no gain_table with filter iekf_scheduled, or a mismatch.
    """
    if not config.gain_table:
        raise ConfigError('gain_table: filter iekf_scheduled needs a gain table (write one '
                          'with relloc gains --out TABLE, then set gain_table)')
    table = load(config.gain_table)
    table.check(config)
    return table


def is_scheduled(config: EstimatorConfig) -> bool:
    """Tell whether config runs the scheduled-gain observer."""
    return config.filter is FilterKind.IEKF_SCHEDULED
