"""A team of robots for team mode: everyone's odometry, every sighting between them, the truth.

Each robot r drives its own circle: a commanded body twist ``(v_r, 0, 0, w_r)`` held for the
whole run, drawn from the seed (speed ``v_r`` in SPEED_RANGE, yaw rate ``|w_r|`` in
YAW_RATE_RANGE, either sign), from a start pose drawn in a disc of ``arena_radius``. Its true
twist is the commanded one plus white noise of density ``process_noise`` (per grid step of dt,
a draw of variance ``q / dt``), integrated along exact arcs (sim.simulate.integrate_twist);
its odometry reports the commanded twist, stamped on the common grid (``odom_rate_hz``).

Every ``1 / sighting_rate_hz`` each robot O looks at each other robot T: T is visible when its
true position in O's frame is within ``max_range`` and within half of ``field_of_view`` of O's
heading (azimuth); a visible robot is sighted with probability ``1 - miss_probability``, as
``z = h(q) + noise``, h the range, azimuth and elevation (sim.simulate.range_bearing_of) and
the noise Gaussian with the variances ``range_bearing_noise``. Sightings are stamped on grid
stamps, so the truth is exact at them.

Pure numpy, seeded: the same config and generator give the same team.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import numpy.typing as npt

from relloc_ros.core.errors import ConfigError
from relloc_ros.sim.simulate import integrate_twist, range_bearing_of, relative_pose

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: Commanded forward speeds (m/s) and yaw-rate magnitudes (rad/s) the robots are drawn from.
SPEED_RANGE = (0.2, 0.5)
YAW_RATE_RANGE = (0.1, 0.4)


@dataclasses.dataclass(frozen=True)
class TeamSimConfig:
    """Settings of a team run (module docstring).

    Attributes:
        robots: team size N, >= 2.
        duration_s: length of the run (s), > 0.
        odom_rate_hz: odometry rate of every robot (Hz); also the integration grid.
        sighting_rate_hz: how often each robot looks at the others (Hz); a divisor of the
            odometry rate (the sightings fall on grid stamps).
        field_of_view: full horizontal angle of each robot's sensor (rad), in (0, 2 pi].
        max_range: farthest sighting (m), > 0.
        miss_probability: chance a visible robot is not sighted, in [0, 1).
        range_bearing_noise: (3,) variances of range (m^2), azimuth and elevation (rad^2).
        process_noise: (4,) noise density of every robot's true body twist ((m/s)^2 s,
            (rad/s)^2 s) about its commanded (and reported) one.
        arena_radius: the start positions are drawn in a disc of this radius (m).
        height_spread: the robots' heights are drawn in [-h, h] (m).
        start_ns: stamp of t = 0.
    """

    robots: int = 4
    duration_s: float = 60.0
    odom_rate_hz: float = 50.0
    sighting_rate_hz: float = 5.0
    field_of_view: float = 2.0 * math.pi / 3.0
    max_range: float = 6.0
    miss_probability: float = 0.2
    range_bearing_noise: tuple[float, ...] = (0.01, 0.0025, 0.0025)
    process_noise: tuple[float, ...] = (5e-3, 1e-5, 1e-5, 2e-2)
    arena_radius: float = 3.0
    height_spread: float = 0.3
    start_ns: int = 1_000_000_000

    def __post_init__(self) -> None:
        """Check every field.

        Raises:
            ConfigError: naming the first bad field.
        """
        if isinstance(self.robots, bool) or not isinstance(self.robots, int) or \
                not 2 <= self.robots <= 64:
            raise ConfigError(f'robots: an integer in 2..64, got {self.robots!r}')
        for name in ('duration_s', 'odom_rate_hz', 'sighting_rate_hz', 'field_of_view',
                     'max_range', 'arena_radius'):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ConfigError(f'{name}: a positive number, got {value!r}')
        if self.field_of_view > 2.0 * math.pi + 1e-12:
            raise ConfigError(f'field_of_view: at most 2 pi, got {self.field_of_view}')
        if not 0.0 <= self.miss_probability < 1.0:
            raise ConfigError(f'miss_probability: in [0, 1), got {self.miss_probability}')
        if not 0.0 <= self.height_spread < math.inf:
            raise ConfigError(f'height_spread: a number >= 0, got {self.height_spread}')
        ratio = self.odom_rate_hz / self.sighting_rate_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ConfigError(f'sighting_rate_hz ({self.sighting_rate_hz:g}) must divide '
                              f'odom_rate_hz ({self.odom_rate_hz:g})')
        for name, length in (('range_bearing_noise', 3), ('process_noise', 4)):
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.shape != (length,) or not np.all(np.isfinite(value)) or np.any(value < 0):
                raise ConfigError(f'{name}: {length} numbers >= 0, got {getattr(self, name)!r}')


@dataclasses.dataclass(frozen=True, eq=False)
class TeamSimResult:
    """What a team run produced.

    Attributes:
        stamps_ns: (S,) the grid: every robot's odometry stamps.
        odometry: (N, S, 4) each robot's reported body twist [vx, vy, vz, wz] from each stamp.
        world: (N, S, 4) each robot's true world pose [x, y, z, yaw] at each stamp.
        sighting_stamps_ns: (M,) stamps of the sightings (grid stamps), ascending.
        observer: (M,) who saw; target: (M,) whom.
        z: (M, 3) range (m), azimuth, elevation (rad) of the target in the observer's frame.
        config: the settings.
    """

    stamps_ns: IntArray
    odometry: FloatArray
    world: FloatArray
    sighting_stamps_ns: IntArray
    observer: IntArray
    target: IntArray
    z: FloatArray
    config: TeamSimConfig

    def relative(self, local: int, target: int) -> FloatArray:
        """Return (S, 4) the true pose of target in local's frame at every grid stamp."""
        return relative_pose(self.world[local], self.world[target])

    def index(self, stamp_ns: int) -> int:
        """Return the grid row of a stamp on the grid."""
        row = int(np.searchsorted(self.stamps_ns, stamp_ns))
        if row >= self.stamps_ns.size or self.stamps_ns[row] != stamp_ns:
            raise ConfigError(f'{stamp_ns} is not a grid stamp')
        return row


def simulate_team(config: TeamSimConfig, rng: np.random.Generator) -> TeamSimResult:
    """Simulate a team (module docstring).

    Args:
        config: the settings.
        rng: the source of every random number.
    """
    n = config.robots
    steps = int(round(config.duration_s * config.odom_rate_hz)) + 1
    dt = 1.0 / config.odom_rate_hz
    stamps = config.start_ns + np.round(np.arange(steps) * dt * 1e9).astype(np.int64)
    speed = rng.uniform(*SPEED_RANGE, n)
    yaw_rate = rng.uniform(*YAW_RATE_RANGE, n) * rng.choice([-1.0, 1.0], n)
    commanded = np.zeros((n, 4))
    commanded[:, 0], commanded[:, 3] = speed, yaw_rate
    radius = config.arena_radius * np.sqrt(rng.uniform(0.0, 1.0, n))
    angle = rng.uniform(-math.pi, math.pi, n)
    start = np.column_stack([radius * np.cos(angle), radius * np.sin(angle),
                             rng.uniform(-config.height_spread, config.height_spread, n),
                             rng.uniform(-math.pi, math.pi, n)])
    q = np.asarray(config.process_noise, dtype=np.float64)
    true = commanded[:, None, :] + rng.normal(size=(n, steps - 1, 4)) * np.sqrt(q / dt)
    world = np.empty((n, steps, 4))
    world[:, 0] = start
    for k in range(steps - 1):
        world[:, k + 1] = integrate_twist(world[:, k], true[:, k], dt)
    odometry = np.repeat(commanded[:, None, :], steps, axis=1)
    every = int(round(config.odom_rate_hz / config.sighting_rate_hz))
    rows = np.arange(every, steps, every)
    sd = np.sqrt(np.asarray(config.range_bearing_noise, dtype=np.float64))
    s_ns, s_obs, s_tgt, s_z = [], [], [], []
    half = 0.5 * config.field_of_view
    for k in rows.tolist():
        for o in range(n):
            for t in range(n):
                if o == t:
                    continue
                h = range_bearing_of(relative_pose(world[o, k], world[t, k])[:3])
                if h[0] > config.max_range or abs(h[1]) > half:
                    continue
                if rng.uniform() < config.miss_probability:
                    continue
                s_ns.append(int(stamps[k]))
                s_obs.append(o)
                s_tgt.append(t)
                s_z.append(h + rng.normal(size=3) * sd)
    return TeamSimResult(stamps, odometry, world, np.array(s_ns, dtype=np.int64),
                         np.array(s_obs, dtype=np.int64), np.array(s_tgt, dtype=np.int64),
                         np.array(s_z, dtype=np.float64).reshape(-1, 3), config)
