"""Truth and sensor simulation of two robots moving in 2.5D.

Frames and symbols:

- World frame W: robot l starts at the origin with heading 0; robot i starts at
  ``SimConfig.initial_state`` (which is therefore also the true relative pose at t = 0).
- A world pose is ``[x, y, z, yaw]`` (m, rad); a body twist is ``[vx, vy, vz, wz]`` (m/s, rad/s)
  in the robot's own body frame. Rotation is about z only.
- The relative pose is ``inverse(T_l) * T_i``: ``p = R(-yaw_l) (p_i - p_l)`` (m, in l's frame),
  ``theta = wrap(yaw_i - yaw_l)`` (rad, in [-pi, pi)). It obeys the paper's eq. 1,
  ``p_dot = R_theta v_i - v_l - w_l e3 x p``, ``theta_dot = w_i - w_l``.

Time: stamps are int64 nanoseconds; ``start_ns`` is t = 0. Each robot's odometry sample stamped
t_k carries the twist held over [t_k, t_{k+1}) (zero-order hold forward). Local stamps are
``start + k / odom_rate`` and target stamps ``start + k / odom_rate + target_odom_offset_s`` for
k = 0 .. n, n = floor(duration * odom_rate). Sightings are at ``start + k / sighting_rate``,
k >= 1, up to the duration.

Truth: each robot's world pose is integrated with exact constant-twist arcs on the merged,
sorted set of both robots' odometry stamps (the integration grid), so each robot switches twist
at its own stamps. Over grid step j (length dt_j) the local robot holds the schedule's twist at
its latest stamp, the target the schedule's twist at its latest stamp plus process noise drawn
from N(0, diag(process_noise) / dt_j), held over the step (its integrated effect has covariance
``process_noise * dt_j``: the paper's Q, as invariant noise on the target's body twist). Before
the target's first stamp (only with an offset) it holds the schedule's first row plus noise.

Sensors: odometry reports the schedule's twist at the robot's stamp plus N(0, odom_noise), per
sample. With the paper's settings (odometry noise 0) odometry reports the commanded twist and
the process noise is the unmodelled part; in odometry-noise mode (process noise 0) the truth
follows the schedule exactly and the reports are noisy. Sightings evaluate the true relative pose
exactly (arc from the last grid point) and report ``position = p + N(0, position_noise)`` and
``range_bearing = h(p) + N(0, range_bearing_noise)``, ``h(p) = (|p|, atan2(y, x),
atan2(z, sqrt(x^2 + y^2)))``, the azimuth wrapped to [-pi, pi).

Random numbers are drawn from the caller's ``numpy.random.Generator`` in a fixed order and
amount (standard normals scaled by the standard deviations, also when a variance is 0), so a seed
gives identical results, and changing one noise level does not change the other noise streams.
:func:`simulate_runs` simulates several runs at once, one generator each, with the same results
as :func:`simulate` run by run (what differs between runs has a leading run axis).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
import math

import numpy as np
import numpy.typing as npt

from relloc_ros.core.errors import ConfigError
from relloc_ros.core.geometry import wrap_angles
from relloc_ros.sim.scenarios import VelocitySchedule

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

_NS_PER_S = 1_000_000_000
# Slack when counting how many periods fit in the duration (30 s at 100 Hz is 3000 periods
# even if 30 * 100 rounds to 2999.9999...).
_COUNT_SLACK = 1e-9


def _readonly(a: npt.NDArray[np.generic]) -> None:
    a.setflags(write=False)


def _float_tuple(name: str, value: object, length: int, *, nonnegative: bool) -> tuple[float, ...]:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ConfigError(f'{name} must be {length} numbers, got {value!r}') from err
    if arr.shape != (length,):
        raise ConfigError(f'{name} must have {length} values, got {value!r}')
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f'{name} must be finite, got {value!r}')
    if nonnegative and np.any(arr < 0.0):
        raise ConfigError(f'{name} must be non-negative (variances), got {value!r}')
    return tuple(float(v) for v in arr)


def _positive(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(f'{name} must be a number, got {value!r}')
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise ConfigError(f'{name} must be positive and finite, got {value!r}')
    return v


@dataclass(frozen=True)
class SimConfig:
    """Settings of one simulated run.

    Attributes:
        duration_s: length of the run (s), > 0.
        odom_rate_hz: odometry rate of both robots (Hz), > 0; also the truth integration step.
        sighting_rate_hz: rate of the relative position / range-bearing sightings (Hz), > 0.
        process_noise: (4,) continuous-time noise density on the target's body twist
            [vx, vy, vz, wz] ((m/s)^2 s, (rad/s)^2 s): the paper's Q, invariant noise.
        position_noise: (3,) variances of the relative position sensor (m^2), l's frame.
        range_bearing_noise: (3,) variances of range (m^2), azimuth (rad^2), elevation (rad^2).
        local_odom_noise: (4,) per-sample variances of the local robot's reported twist
            ((m/s)^2, (rad/s)^2).
        target_odom_noise: (4,) per-sample variances of the target's reported twist.
        initial_state: (4,) true relative pose [x, y, z, theta] at t = 0 (m, rad).
        target_odom_offset_s: shift of the target's odometry stamps (s),
            0 <= offset < 1 / odom_rate_hz.
        start_ns: stamp of t = 0 (int ns); 1 s by default, since a zero stamp means "unset".

    Raises:
        ConfigError: naming the field, on a wrong length, a non-finite value, a negative
            variance, a non-positive rate or duration, or an offset outside one period.
    """

    duration_s: float = 30.0
    odom_rate_hz: float = 100.0
    sighting_rate_hz: float = 20.0
    process_noise: tuple[float, ...] = (5e-3, 1e-5, 1e-5, 2e-2)
    position_noise: tuple[float, ...] = (0.05, 0.05, 0.05)
    range_bearing_noise: tuple[float, ...] = (0.01, 0.0025, 0.0025)
    local_odom_noise: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    target_odom_noise: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    initial_state: tuple[float, ...] = (2.0, 0.0, 0.5, 0.0)
    target_odom_offset_s: float = 0.0
    start_ns: int = 1_000_000_000

    def __post_init__(self) -> None:
        """Validate every field and normalize sequences to tuples of floats."""
        for name in ('duration_s', 'odom_rate_hz', 'sighting_rate_hz'):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))
        for name, length, nonneg in (
                ('process_noise', 4, True), ('position_noise', 3, True),
                ('range_bearing_noise', 3, True), ('local_odom_noise', 4, True),
                ('target_odom_noise', 4, True), ('initial_state', 4, False)):
            object.__setattr__(
                self, name, _float_tuple(name, getattr(self, name), length, nonnegative=nonneg))
        offset = self.target_odom_offset_s
        if isinstance(offset, bool) or not isinstance(
                offset, (int, float, np.integer, np.floating)):
            raise ConfigError(f'target_odom_offset_s must be a number, got {offset!r}')
        period = 1.0 / self.odom_rate_hz
        if not (math.isfinite(float(offset)) and 0.0 <= float(offset) < period):
            raise ConfigError(
                f'target_odom_offset_s must be in [0, 1/odom_rate_hz = {period}) s, '
                f'got {offset!r}')
        object.__setattr__(self, 'target_odom_offset_s', float(offset))
        start = self.start_ns
        if isinstance(start, bool) or not isinstance(start, (int, np.integer)):
            raise ConfigError(f'start_ns must be an integer (ns), got {start!r}')
        object.__setattr__(self, 'start_ns', int(start))


@dataclass(frozen=True, eq=False)
class OdomSeries:
    """One robot's odometry.

    Attributes:
        stamps_ns: (N,) int64 sample stamps (ns), ascending.
        twist: (N, 4) reported body twist [vx, vy, vz, wz] (m/s, rad/s, the robot's body
            frame), held over [stamps_ns[k], stamps_ns[k + 1]).
        variance: (4,) per-sample variance of the reported twist ((m/s)^2, (rad/s)^2).
    """

    stamps_ns: IntArray
    twist: FloatArray
    variance: FloatArray


@dataclass(frozen=True, eq=False)
class SimResult:
    """Output of :func:`simulate`. Every array is read-only.

    Attributes:
        local_odom: the local robot's odometry.
        target_odom: the target robot's odometry.
        sighting_stamps_ns: (M,) int64 sighting stamps (ns).
        position: (M, 3) measured relative position of i in l's frame (m).
        range_bearing: (M, 3) measured range (m), azimuth (rad, in [-pi, pi)), elevation (rad).
        truth_stamps_ns: (K,) int64 stamps (ns) of the ground truth: the local robot's odometry
            stamps and the sighting stamps, merged, sorted, without duplicates.
        truth: (K, 4) true relative pose [x, y, z, theta] (m, rad in [-pi, pi)) at those stamps.
        truth_local_world: (K, 4) true world pose [x, y, z, yaw] of robot l (yaw wrapped).
        truth_target_world: (K, 4) true world pose of robot i (yaw wrapped).
        grid_stamps_ns: (S,) int64 stamps of the integration grid (both robots' odometry
            stamps, merged); step j holds over [grid_stamps_ns[j], grid_stamps_ns[j + 1]).
        true_local_twist: (S, 4) true body twist of robot l over each grid step.
        true_target_twist: (S, 4) true body twist of robot i over each grid step (schedule plus
            process noise).
        config: the settings of the run.
        schedule: the commanded twists.
    """

    local_odom: OdomSeries
    target_odom: OdomSeries
    sighting_stamps_ns: IntArray
    position: FloatArray
    range_bearing: FloatArray
    truth_stamps_ns: IntArray
    truth: FloatArray
    truth_local_world: FloatArray
    truth_target_world: FloatArray
    grid_stamps_ns: IntArray
    true_local_twist: FloatArray
    true_target_twist: FloatArray
    config: SimConfig = field(repr=False)
    schedule: VelocitySchedule = field(repr=False)


def integrate_twist(pose: FloatArray, twist: FloatArray, dt_s: npt.ArrayLike) -> FloatArray:
    """Move world poses along exact constant-twist arcs (vectorized, broadcasting).

    With body velocity v, yaw rate w and duration t, the position change in the world frame is
    ``R(yaw) int_0^t R(w s) v ds``; its xy part is
    ``t R(yaw) [[sinc, -cosc], [cosc, sinc]] v_xy`` with ``sinc = sin(phi) / phi`` and
    ``cosc = (1 - cos(phi)) / phi``, ``phi = w t``, both evaluated without cancellation as
    w -> 0; z changes by ``v_z t``, yaw by ``phi``.

    Args:
        pose: (..., 4) world poses [x, y, z, yaw] (m, rad).
        twist: (..., 4) body twists [vx, vy, vz, wz] (m/s, rad/s), body frame at the start.
        dt_s: (...,) durations (s).

    Returns:
        (..., 4) world poses after dt_s; yaw is not wrapped (it accumulates).
    """
    pose = np.asarray(pose, dtype=np.float64)
    twist = np.asarray(twist, dtype=np.float64)
    dt = np.asarray(dt_s, dtype=np.float64)
    vx, vy, vz, w = twist[..., 0], twist[..., 1], twist[..., 2], twist[..., 3]
    yaw = pose[..., 3]
    phi = w * dt
    # np.sinc(x) = sin(pi x) / (pi x), exact at 0; (1 - cos phi) / phi = sin(phi/2) sinc(phi/2).
    sinc = np.sinc(phi / math.pi)
    cosc = np.sin(0.5 * phi) * np.sinc(phi / (2.0 * math.pi))
    bx = (sinc * vx - cosc * vy) * dt
    by = (cosc * vx + sinc * vy) * dt
    c = np.cos(yaw)
    s = np.sin(yaw)
    out = np.empty(np.broadcast_shapes(pose.shape, twist.shape, dt.shape + (4,)))
    out[..., 0] = pose[..., 0] + c * bx - s * by
    out[..., 1] = pose[..., 1] + s * bx + c * by
    out[..., 2] = pose[..., 2] + vz * dt
    out[..., 3] = yaw + phi
    return out


def relative_pose(local_world: FloatArray, target_world: FloatArray) -> FloatArray:
    """Return ``inverse(T_l) * T_i`` for 2.5D world poses.

    Args:
        local_world: (..., 4) world pose [x, y, z, yaw] of robot l (m, rad).
        target_world: (..., 4) world pose of robot i.

    Returns:
        (..., 4) pose [x, y, z, theta] of i in l's frame (m, rad in [-pi, pi)).
    """
    local_world = np.asarray(local_world, dtype=np.float64)
    target_world = np.asarray(target_world, dtype=np.float64)
    d = target_world[..., :3] - local_world[..., :3]
    c = np.cos(local_world[..., 3])
    s = np.sin(local_world[..., 3])
    out = np.empty(np.broadcast_shapes(local_world.shape, target_world.shape))
    out[..., 0] = c * d[..., 0] + s * d[..., 1]
    out[..., 1] = -s * d[..., 0] + c * d[..., 1]
    out[..., 2] = d[..., 2]
    out[..., 3] = wrap_angles(target_world[..., 3] - local_world[..., 3])
    return out


def range_bearing_of(p: FloatArray) -> FloatArray:
    """Return ``h(p) = (|p|, atan2(y, x), atan2(z, sqrt(x^2 + y^2)))``.

    Args:
        p: (..., 3) positions in the observer's frame (m).

    Returns:
        (..., 3) range (m), azimuth (rad, in (-pi, pi]), elevation (rad, in [-pi/2, pi/2]).
    """
    p = np.asarray(p, dtype=np.float64)
    rho = np.hypot(p[..., 0], p[..., 1])
    out = np.empty(p.shape)
    out[..., 0] = np.sqrt(rho * rho + p[..., 2] * p[..., 2])
    out[..., 1] = np.arctan2(p[..., 1], p[..., 0])
    out[..., 2] = np.arctan2(p[..., 2], rho)
    return out


def _stamps(start_ns: int, count: int, rate_hz: float, first: int, offset_s: float) -> IntArray:
    k = np.arange(first, count + 1, dtype=np.float64)
    return start_ns + np.round((k / rate_hz + offset_s) * _NS_PER_S).astype(np.int64)


def _integrate(start: FloatArray, twists: FloatArray, dt_s: FloatArray) -> FloatArray:
    """World poses at every grid point (..., S, 4) from grid step twists (..., S, 4), dt (S-1,).

    Leading axes are independent runs (simulate_runs).
    """
    increments = integrate_twist(np.zeros(4), twists[..., :-1, :], dt_s)
    lead = twists.shape[:-2]
    yaw = start[3] + np.concatenate([np.zeros(lead + (1,)),
                                     np.cumsum(twists[..., :-1, 3] * dt_s, axis=-1)], axis=-1)
    c = np.cos(yaw[..., :-1])
    s = np.sin(yaw[..., :-1])
    dxy = np.stack([c * increments[..., 0] - s * increments[..., 1],
                    s * increments[..., 0] + c * increments[..., 1],
                    increments[..., 2]], axis=-1)
    poses = np.empty(twists.shape)
    poses[..., :3] = start[:3] + np.concatenate([np.zeros(lead + (1, 3)),
                                                 np.cumsum(dxy, axis=-2)], axis=-2)
    poses[..., 3] = yaw
    return poses


def _held_rows(stamps_ns: IntArray, grid_ns: IntArray) -> npt.NDArray[np.intp]:
    """Index of each robot's latest stamp at or before each grid stamp (0 before the first)."""
    rows = np.searchsorted(stamps_ns, grid_ns, side='right') - 1
    return np.asarray(np.maximum(rows, 0), dtype=np.intp)


def simulate(schedule: VelocitySchedule, config: SimConfig,
             rng: np.random.Generator) -> SimResult:
    """Simulate both robots' truth, odometry and the sightings of the target.

    Args:
        schedule: the twists both robots are commanded to hold.
        config: noise levels, rates, duration, initial relative pose, stamps.
        rng: the source of every random number (e.g. ``np.random.default_rng(seed)``).

    Returns:
        The odometry, sightings and ground truth (see :class:`SimResult`).
    """
    return simulate_runs(schedule, config, [rng])[0]


def simulate_runs(schedule: VelocitySchedule, config: SimConfig,
                  rngs: Sequence[np.random.Generator]) -> list[SimResult]:
    """Simulate several runs at once: run r is exactly ``simulate(schedule, config, rngs[r])``.

    The runs share their stamps, the commanded twists and the local robot's truth; what
    differs (each generator's draws, taken as simulate takes them, the target's truth, the
    sightings, the reported twists) is computed with a leading run axis. Arrays shared by the
    runs are shared by their SimResults (all read-only).

    Args:
        schedule: the twists both robots are commanded to hold.
        config: noise levels, rates, duration, initial relative pose, stamps.
        rngs: one generator per run.

    Returns:
        One SimResult per generator, in order.
    """
    cfg = config
    n = len(rngs)
    start = cfg.start_ns
    n_odom = int(math.floor(cfg.duration_s * cfg.odom_rate_hz + _COUNT_SLACK))
    n_sight = int(math.floor(cfg.duration_s * cfg.sighting_rate_hz + _COUNT_SLACK))
    local_ns = _stamps(start, n_odom, cfg.odom_rate_hz, 0, 0.0)
    target_ns = _stamps(start, n_odom, cfg.odom_rate_hz, 0, cfg.target_odom_offset_s)
    sight_ns = _stamps(start, n_sight, cfg.sighting_rate_hz, 1, 0.0)
    grid_ns = np.union1d(local_ns, target_ns)

    # Commanded twists at each robot's own stamps (zero-order hold forward).
    local_cmd, _ = schedule.sample((local_ns - start) / _NS_PER_S)
    _, target_cmd = schedule.sample((target_ns - start) / _NS_PER_S)

    # Random numbers, always the same amount in the same order, per run.
    q = np.asarray(cfg.process_noise)
    z_process = np.empty((n, grid_ns.size, 4))
    z_local = np.empty((n, local_ns.size, 4))
    z_target = np.empty((n, target_ns.size, 4))
    z_position = np.empty((n, sight_ns.size, 3))
    z_rb = np.empty((n, sight_ns.size, 3))
    for r, rng in enumerate(rngs):
        for z in (z_process, z_local, z_target, z_position, z_rb):
            rng.standard_normal(out=z[r])

    # True twists over each grid step. The last grid point has no next one: its noise is
    # scaled with the nominal period (it only matters for evaluations beyond the last stamp).
    period = 1.0 / cfg.odom_rate_hz
    dt_grid = np.diff(grid_ns) / _NS_PER_S
    dt_noise = np.concatenate([dt_grid, [period]])
    true_local = local_cmd[_held_rows(local_ns, grid_ns)]
    true_target = target_cmd[_held_rows(target_ns, grid_ns)]
    if grid_ns[0] < target_ns[0]:
        # Before the target's first sample (an offset): hold the schedule's first row.
        before = grid_ns < target_ns[0]
        true_target[before] = schedule.target[0]
    true_target = true_target + z_process * np.sqrt(q / dt_noise[:, None])

    init = np.asarray(cfg.initial_state)
    local_grid = _integrate(np.zeros(4), true_local, dt_grid)
    target_grid = _integrate(init, true_target, dt_grid)

    def poses_at(query_ns: IntArray) -> tuple[FloatArray, FloatArray]:
        j = _held_rows(grid_ns, query_ns)
        tau = (query_ns - grid_ns[j]) / _NS_PER_S
        local, target = local_grid[j], target_grid[:, j]
        # at a grid stamp (tau = 0) the arc adds nothing: the grid pose as it is
        off = np.flatnonzero(tau != 0.0)
        if off.size:
            jo = j[off]
            local[off] = integrate_twist(local[off], true_local[jo], tau[off])
            target[:, off] = integrate_twist(target[:, off], true_target[:, jo], tau[off])
        return local, target

    # Sightings: exact true relative pose at the sighting stamps.
    sl, st = poses_at(sight_ns)
    rel_sight = relative_pose(sl, st)
    position = rel_sight[..., :3] + z_position * np.sqrt(np.asarray(cfg.position_noise))
    rb = range_bearing_of(rel_sight[..., :3]) \
        + z_rb * np.sqrt(np.asarray(cfg.range_bearing_noise))
    rb[..., 1] = wrap_angles(rb[..., 1])

    # Ground truth at the local odometry stamps and the sighting stamps.
    truth_ns = np.union1d(local_ns, sight_ns)
    tl, tt = poses_at(truth_ns)
    truth = relative_pose(tl, tt)
    tl[:, 3] = wrap_angles(tl[:, 3])
    tt[..., 3] = wrap_angles(tt[..., 3])

    local_var = np.asarray(cfg.local_odom_noise)
    target_var = np.asarray(cfg.target_odom_noise)
    local_twist = local_cmd + z_local * np.sqrt(local_var)
    target_twist = target_cmd + z_target * np.sqrt(target_var)

    arrays: Sequence[npt.NDArray[np.generic]] = (
        local_ns, local_var, target_ns, target_var, sight_ns, truth_ns, tl, grid_ns, true_local,
        local_twist, target_twist, position, rb, truth, tt, true_target)
    for a in arrays:
        _readonly(a)
    return [SimResult(
        local_odom=OdomSeries(local_ns, local_twist[r], local_var),
        target_odom=OdomSeries(target_ns, target_twist[r], target_var),
        sighting_stamps_ns=sight_ns, position=position[r], range_bearing=rb[r],
        truth_stamps_ns=truth_ns, truth=truth[r], truth_local_world=tl,
        truth_target_world=tt[r], grid_stamps_ns=grid_ns, true_local_twist=true_local,
        true_target_twist=true_target[r], config=cfg, schedule=schedule) for r in range(n)]
