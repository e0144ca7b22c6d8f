"""A node under load over DDS, and the figures read from it: loss, CPU, memory, latency, lag.

Used by ``relloc bench --only node`` and by test/ros/test_ros_overload.py. No rclpy here: the
node and the load generator (relloc_ros.bench.load) are separate processes started with
``python -m``; this module samples their /proc entries and reads the load generator's JSON
record.

Figures
    loss        per input topic, published (the load's count) minus received (the last status
                on /diagnostics: 'local/odom received', 'target/odom received',
                'sightings received', counted by the node as its callbacks run).
    CPU         (utime + stime) of the node process from /proc/PID/stat over the wall time of
                the load's measured part (after its warm-up), as a fraction of one core
                (sampled every SAMPLE_PERIOD_S, between the samples just inside that part).
    memory      VmRSS from /proc/PID/status, same samples.
    sightings in an estimate
                The load publishes a constant sighting z and zero twists, and the node runs
                with zero process noise (:data:`LATENCY_PARAMETERS`): the estimate's covariance
                then depends only on the number n of sightings fused so far (for the default
                IEKF, converted range-bearing, started from the first sighting: P_xx = R_xx /
                n). :func:`reference_variances` runs the core estimator on n = 1, 2, ...
                sightings with the same config, and each received estimate's x variance is
                matched to its n (:func:`sightings_included`); the match is checked (relative
                error below MATCH_TOLERANCE). Sightings of one publisher arrive in order, so an
                estimate that includes n of them includes the first n received.
    latency     for sighting j (stamp S_j = its publication time, system clock) of the measured
                part (after the load's warm-up): the first estimate with n >= j; latency =
                that estimate's arrival at the load's observer (the reception timestamp of
                its middleware, which does not wait for the observer's callback) minus S_j
                (``to the stamp``: its stamp, the node's tick time, minus S_j; ``to the
                callback``: when the observer's callback ran; ``to sent``: its source
                timestamp, when the node's middleware sent it). When sightings are lost, the j-th
                received is a later one than the j-th published, so the latencies then come out
                too long, never too short.
    lag         for each estimate, the stamp of the newest sighting published before its stamp
                minus that of the newest one it includes (the n-th published: too long, never
                too short, when some were lost): how far the estimate's content is behind.
"""
from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
import contextlib
import dataclasses
import fcntl
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any, IO

import numpy as np
import numpy.typing as npt
from relloc_ros.core.config import EstimatorConfig, MeasurementModel

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: Where the lock files reserving ROS domain ids live (the same as test/ros/conftest.py's, so
#: a benchmark and a test run never share a domain).
LOCK_DIR = Path(tempfile.gettempdir()) / 'relloc_ros_test_domains'
#: Domain ids the benchmark tries (the tests start from 100 + 2 (pid % 50)).
BENCH_DOMAIN_IDS = range(200, 233)
#: Seconds between /proc samples.
SAMPLE_PERIOD_S = 0.2
#: Seconds a process gets to exit after SIGINT, then after SIGTERM.
STOP_TIMEOUT_S = 10.0
#: Largest relative mismatch between an estimate's x variance and the reference for its n.
MATCH_TOLERANCE = 1e-6
#: Seconds of slow load before the measured part (the load's ``warmup``).
WARMUP_S = 3.0
#: Seconds after the load's end within which estimates are still read (the drain sends none).
AFTER_LOAD_S = 0.5
#: estimator_node parameters that make the covariance count the sightings (module docstring):
#: zero process noise, and a sensor_timeout long enough that the core's dropout model (which
#: grows the covariance of a robot silent for sensor_timeout) never sets in, even when the
#: node drops a second of odometry.
LATENCY_PARAMETERS: dict[str, Any] = {'process_noise': [0.0, 0.0, 0.0, 0.0],
                                      'process_noise_mode': 'fixed', 'sensor_timeout': 30.0}
#: The status names of the node and of the baseline on /diagnostics.
ESTIMATOR_STATUS = 'estimator_node: relative localization'
BARE_STATUS = 'bare_subscriber: received'
#: Load topic -> the node's 'received' key.
RECEIVED_KEYS = {'local/odom': 'local/odom received', 'target/odom': 'target/odom received',
                 'range_bearing': 'sightings received'}
#: Team mode: the load's counts -> the 'received' keys (of the node's team status and the
#: bare subscriber's), and the team estimator's status name.
TEAM_RECEIVED_KEYS = {'odometry': 'odometry received', 'sightings': 'sightings received'}
TEAM_STATUS = 'estimator_node: team'
#: Team mode: the estimator's parameters besides the team (the zero process noise and the
#: long sensor_timeout of LATENCY_PARAMETERS, so that nothing changes with the load).
TEAM_NODE_PARAMETERS: dict[str, Any] = {**LATENCY_PARAMETERS, 'robot_name': 'robot1'}
_NS = 1_000_000_000


class LoadRunError(RuntimeError):
    """A load run did not complete (a process failed or timed out); the message says which."""


# --- ROS domains and processes ---

def reserve_domain_id(candidates: Sequence[int] = BENCH_DOMAIN_IDS) -> tuple[int, IO[bytes]]:
    """Return a free domain id and the open lock file that reserves it until closed.

    An explicit ``RELLOC_BENCH_DOMAIN_ID`` in the environment is used as it is (and locked).

    Raises:
        LoadRunError: every candidate is locked by another run.
    """
    forced = os.environ.get('RELLOC_BENCH_DOMAIN_ID')
    LOCK_DIR.mkdir(exist_ok=True)
    for domain_id in ([int(forced)] if forced else candidates):
        lock = open(LOCK_DIR / f'{domain_id}.lock', 'wb')
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()
            continue
        return domain_id, lock
    raise LoadRunError(f'no free ROS domain id among {list(candidates)}')


def ros_env(domain_id: int, executor: str | None = None) -> dict[str, str]:
    """Environment of a node process: its domain, localhost discovery, its executor."""
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1', RCUTILS_COLORIZED_OUTPUT='0')
    env.pop('ROS_STATIC_PEERS', None)
    env.pop('ROS_LOCALHOST_ONLY', None)
    if executor is not None:
        env['RELLOC_EXECUTOR'] = executor
    return env


def param_arg(name: str, value: Any) -> str:
    """Format ``name:=value`` for ``--ros-args -p`` (doubles keep their point, lists as YAML)."""
    def one(v: Any) -> str:
        if isinstance(v, bool):
            return 'true' if v else 'false'
        if isinstance(v, float):
            return repr(v)
        return str(v)
    if isinstance(value, (list, tuple)):
        return f'{name}:=[{",".join(one(v) for v in value)}]'
    return f'{name}:={one(value)}'


def ros_args(params: Mapping[str, Any]) -> list[str]:
    """Return ``-p name:=value`` for every parameter."""
    out: list[str] = []
    for name, value in params.items():
        out += ['-p', param_arg(name, value)]
    return out


#: The package of each process this module starts: the node under test, or a load tool.
NODE_PACKAGES = {'estimator_node': 'ros', 'sim_node': 'ros', 'load': 'bench',
                 'bare_subscriber': 'bench'}


def node_command(module: str, params: Mapping[str, Any]) -> list[str]:
    """Return the command of ``python -m relloc_ros.<package>.<module> --ros-args -p ...``."""
    return [sys.executable, '-m', f'relloc_ros.{NODE_PACKAGES[module]}.{module}', '--ros-args',
            *ros_args(params)]


def stop_process(proc: subprocess.Popen[bytes]) -> int:
    """Stop a process with SIGINT, then SIGTERM if it lingers (never SIGKILL); return its code.

    Raises:
        LoadRunError: it outlived SIGTERM too (it is left running).
    """
    for sig in (signal.SIGINT, signal.SIGTERM):
        if proc.poll() is not None:
            break
        proc.send_signal(sig)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=STOP_TIMEOUT_S)
    code = proc.poll()
    if code is None:
        raise LoadRunError(f'pid {proc.pid} ignored SIGINT and SIGTERM')
    return code


# --- /proc sampling ---

def cpu_seconds(pid: int) -> float:
    """User plus system CPU time (s) of a process, from /proc/PID/stat."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def rss_kib(pid: int) -> int:
    """Resident memory (VmRSS, KiB) of a process, from /proc/PID/status."""
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1])
    raise LoadRunError(f'no VmRSS in /proc/{pid}/status')


@dataclasses.dataclass(frozen=True)
class ProcSample:
    """One sample of a process: system clock (ns), CPU seconds so far, VmRSS (KiB)."""

    wall_ns: int
    cpu_s: float
    rss_kib: int


class ProcSampler:
    """Samples a process's CPU time and resident memory every ``period`` s, in a thread."""

    def __init__(self, pid: int, period: float = SAMPLE_PERIOD_S) -> None:
        """Start sampling pid."""
        self.pid = pid
        self.samples: list[ProcSample] = []
        self._period = period
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            with contextlib.suppress(OSError, LoadRunError, ValueError, IndexError):
                self.samples.append(ProcSample(time.time_ns(), cpu_seconds(self.pid),
                                               rss_kib(self.pid)))
            if self._stop.wait(self._period):
                return

    def stop(self) -> list[ProcSample]:
        """Stop sampling; return the samples."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        return self.samples


def window(samples: Sequence[ProcSample], start_ns: int, end_ns: int) -> list[ProcSample]:
    """Return the samples taken in [start_ns, end_ns]."""
    return [s for s in samples if start_ns <= s.wall_ns <= end_ns]


def cpu_share(samples: Sequence[ProcSample], start_ns: int, end_ns: int) -> float:
    """CPU time over wall time between the first and last samples inside the window (cores).

    Raises:
        LoadRunError: fewer than two samples in the window.
    """
    inside = window(samples, start_ns, end_ns)
    if len(inside) < 2:
        raise LoadRunError(f'{len(inside)} /proc sample(s) in the load window')
    first, last = inside[0], inside[-1]
    return (last.cpu_s - first.cpu_s) / ((last.wall_ns - first.wall_ns) / _NS)


# --- one run: a node, the load, the record ---

@dataclasses.dataclass(frozen=True)
class LoadRun:
    """What one run under load gave: the load's record and the node's /proc samples."""

    record: dict[str, Any]
    samples: list[ProcSample]
    node_exit: int
    load_samples: list[ProcSample] = dataclasses.field(default_factory=list)

    @property
    def start_ns(self) -> int:
        """System-clock time at which the measured load started (after the warm-up)."""
        return int(self.record['measure_start_ns'])

    @property
    def end_ns(self) -> int:
        """System-clock time at which the load ended."""
        return int(self.record['end_ns'])

    def cpu(self) -> float:
        """Return the node's CPU use over the measured load (fraction of one core)."""
        return cpu_share(self.samples, self.start_ns, self.end_ns)

    def load_cpu(self) -> float:
        """Return the load generator's CPU use over the measured load (fraction of a core)."""
        return cpu_share(self.load_samples, self.start_ns, self.end_ns)


def load_parameters(odom_rate: float, sighting_rate: float, duration: float,
                    output: Path, observe_estimate: bool = True,
                    warmup: float = WARMUP_S) -> dict[str, Any]:
    """Return the load generator's parameters."""
    return {'odom_rate': float(odom_rate), 'sighting_rate': float(sighting_rate),
            'duration': float(duration), 'warmup': float(warmup), 'output': str(output),
            'observe_estimate': observe_estimate}


def run_under_load(module: str, node_params: Mapping[str, Any], load_params: Mapping[str, Any],
                   domain_id: int, log_dir: Path, executor: str | None = None) -> LoadRun:
    """Start a node (node_command), run the load against it, stop it; return all.

    Raises:
        LoadRunError: the node died, or the load failed or did not finish in time.
    """
    name = f'{module}-{executor or "default"}'
    output = Path(load_params['output'])
    output.unlink(missing_ok=True)
    env = ros_env(domain_id, executor)
    timeout = float(load_params['duration']) + 90.0
    with open(log_dir / f'{name}.log', 'wb') as node_log, \
            open(log_dir / f'load-{name}.log', 'wb') as load_log:
        node = subprocess.Popen(node_command(module, node_params), env=env,
                                stdin=subprocess.DEVNULL, stdout=node_log,
                                stderr=subprocess.STDOUT)
        sampler = ProcSampler(node.pid)
        load = load_sampler = None
        try:
            load = subprocess.Popen(node_command('load', load_params), env=env,
                                    stdin=subprocess.DEVNULL, stdout=load_log,
                                    stderr=subprocess.STDOUT)
            load_sampler = ProcSampler(load.pid)
            try:
                load_code = load.wait(timeout=timeout)
            except subprocess.TimeoutExpired as err:
                raise LoadRunError(f'the load did not finish within {timeout:g} s') from err
        finally:
            samples = sampler.stop()
            load_samples = [] if load_sampler is None else load_sampler.stop()
            if load is not None:
                stop_process(load)
            alive = node.poll() is None
            node_exit = stop_process(node)
    if not alive:
        raise LoadRunError(f'{module} exited with code {node_exit} during the run; see '
                           f'{log_dir / f"{name}.log"}')
    if load_code != 0 or not output.exists():
        raise LoadRunError(f'the load exited with code {load_code}; see '
                           f'{log_dir / f"load-{name}.log"}')
    with open(output, encoding='utf-8') as f:
        record = json.load(f)
    return LoadRun(record, samples, node_exit, load_samples)


@contextlib.contextmanager
def reserved_domain() -> Iterator[int]:
    """Reserve a domain id for the duration of the block (see :func:`reserve_domain_id`)."""
    domain_id, lock = reserve_domain_id()
    with lock:
        yield domain_id


# --- figures from the record ---

def last_values(record: Mapping[str, Any], status_name: str) -> dict[str, str]:
    """Return the key/values of the last status of that name (empty if none came)."""
    values: dict[str, str] = {}
    for status in record['statuses']:
        if status['name'] == status_name:
            values = dict(status['values'])
    return values


def statuses(record: Mapping[str, Any], status_name: str) -> list[dict[str, Any]]:
    """Return every status of that name, in arrival order."""
    return [s for s in record['statuses'] if s['name'] == status_name]


def received_counts(record: Mapping[str, Any], status_name: str,
                    keys: Mapping[str, str] = RECEIVED_KEYS) -> dict[str, tuple[int, int]]:
    """Per input topic (or count): (published, received by the node, from its last status)."""
    values = last_values(record, status_name)
    return {topic: (int(record['published'][topic]), int(values.get(key, 0)))
            for topic, key in keys.items()}


def reference_variances(config: EstimatorConfig, z: Sequence[float], count: int) -> FloatArray:
    """Return the x variance after n = 1 .. count identical sightings z (core estimator).

    The sightings are 1 ms apart, each just after a zero-twist odometry sample of both robots
    (as the load sends: no robot is ever silent); with zero process noise the result does not
    depend on their times (module docstring).
    """
    from relloc_ros.estimator.timeline import RelativeEstimator, Robot
    est = RelativeEstimator(config)
    zz = np.asarray(z, dtype=np.float64)
    zero = np.zeros(4)
    out = np.empty(count)
    t = _NS
    for n in range(count):
        t += 1_000_000
        est.add_odometry(Robot.LOCAL, t - 1000, zero)
        est.add_odometry(Robot.TARGET, t - 1000, zero)
        est.add_sighting(t, zz, MeasurementModel.RANGE_BEARING)
        est.advance(t)
        e = est.estimate()
        out[n] = np.nan if e is None else e.covariance[0, 0]
    return out


@dataclasses.dataclass(frozen=True)
class Estimates:
    """The estimates received, in arrival order, with the sightings each includes.

    Attributes:
        arrival_ns: when each reached the load's observer (system clock): the middleware's
            reception timestamp (the callback time in records without one).
        stamp_ns: its header stamp (the node's tick time).
        included: how many sightings it includes (n; 0 when it matched none).
        mismatch: the largest relative mismatch of a matched variance.
        unmatched: how many estimates matched no n.
        taken_ns: when the observer's callback ran (system clock), after arrival_ns.
        sent_ns: when the node's middleware sent it (its source timestamp; arrival_ns in
            records without one).
    """

    arrival_ns: IntArray
    stamp_ns: IntArray
    included: IntArray
    mismatch: float
    unmatched: int
    taken_ns: IntArray
    sent_ns: IntArray


def sightings_included(record: Mapping[str, Any], config: EstimatorConfig) -> Estimates:
    """Match each estimate's x variance to the number of sightings it includes.

    Only the estimates stamped up to AFTER_LOAD_S after the load's end are kept (the drain
    sends no odometry).
    """
    last = int(record['end_ns']) + int(AFTER_LOAD_S * _NS)
    kept = [e for e in record['estimates'] if int(e[1]) <= last]
    var = np.asarray([e[2] for e in kept], dtype=np.float64)
    arrival = np.asarray([e[0] for e in kept], dtype=np.int64)
    stamp = np.asarray([e[1] for e in kept], dtype=np.int64)
    taken = np.asarray([e[3] if len(e) > 3 else e[0] for e in kept], dtype=np.int64)
    sent = np.asarray([e[4] if len(e) > 4 and e[4] else e[0] for e in kept], dtype=np.int64)
    count = len(record['sighting_stamps_ns'])
    ref = reference_variances(config, record['parameters']['sighting'], max(count, 1))
    if not np.all(np.diff(ref) < 0.0):
        raise LoadRunError('the reference variances do not decrease with n: the node config '
                           'does not make the covariance count the sightings')
    # ref decreases with n: search the increasing reversed copy, take the nearer neighbour
    rev = ref[::-1]
    k = np.clip(np.searchsorted(rev, var), 1, rev.size - 1) if rev.size > 1 else np.zeros(
        var.size, dtype=np.int64)
    nearer = np.where(np.abs(rev[k - 1] - var) < np.abs(rev[k] - var), k - 1, k) \
        if rev.size > 1 else k
    rel = np.abs(rev[nearer] - var) / rev[nearer]
    ok = rel <= MATCH_TOLERANCE
    included = np.where(ok, rev.size - nearer, 0).astype(np.int64)
    return Estimates(arrival, stamp, included, float(rel[ok].max()) if ok.any() else 0.0,
                     int((~ok).sum()), taken, sent)


@dataclasses.dataclass(frozen=True)
class Latency:
    """Per sighting included in some estimate: publication to the first estimate including it.

    Attributes:
        to_arrival_s: to that estimate's arrival at the observer (s).
        to_stamp_s: to that estimate's stamp, the node's tick time (s).
        never: sightings no received estimate included.
        to_taken_s: to the observer's callback on that estimate (s).
        to_sent_s: to the node's sending it (s).
    """

    to_arrival_s: FloatArray
    to_stamp_s: FloatArray
    never: int
    to_taken_s: FloatArray
    to_sent_s: FloatArray


def latencies(record: Mapping[str, Any], estimates: Estimates) -> Latency:
    """Latency of every sighting (module docstring)."""
    stamps = np.asarray(record['sighting_stamps_ns'], dtype=np.int64)
    # the first estimate including sighting j (1-based) is the first with n >= j
    reached = np.maximum.accumulate(estimates.included) if estimates.included.size else \
        np.zeros(0, dtype=np.int64)
    first = np.searchsorted(reached, np.arange(1, stamps.size + 1), side='left')
    measured = stamps >= int(record.get('measure_start_ns', record['start_ns']))
    seen = (first < reached.size) & measured
    k = first[seen]
    return Latency(((estimates.arrival_ns[k] - stamps[seen]) * 1e-9).astype(np.float64),
                   ((estimates.stamp_ns[k] - stamps[seen]) * 1e-9).astype(np.float64),
                   int((~seen & measured).sum()),
                   ((estimates.taken_ns[k] - stamps[seen]) * 1e-9).astype(np.float64),
                   ((estimates.sent_ns[k] - stamps[seen]) * 1e-9).astype(np.float64))


def content_lag(record: Mapping[str, Any], estimates: Estimates) -> FloatArray:
    """Per estimate of the measured part: how far behind its sightings are (s).

    The stamp of the newest sighting published before the estimate's stamp minus that of the
    newest one it includes: about one sighting period while the node keeps up, growing without
    bound if it falls behind.
    """
    stamps = np.asarray(record['sighting_stamps_ns'], dtype=np.int64)
    start = int(record.get('measure_start_ns', record['start_ns']))
    has = (estimates.included > 0) & (estimates.stamp_ns >= start)
    newest_in = stamps[np.minimum(estimates.included[has], stamps.size) - 1]
    newest_out = stamps[np.searchsorted(stamps, estimates.stamp_ns[has], side='right') - 1]
    return np.asarray((newest_out - newest_in) * 1e-9, dtype=np.float64)


def node_config(params: Mapping[str, Any]) -> EstimatorConfig:
    """Return the estimator config the node runs with, from the parameters it was given."""
    return EstimatorConfig.from_mapping(dict(params))


# --- the node benchmark's measurements ---

@dataclasses.dataclass(frozen=True)
class NodeFigures:
    """One node (estimator or bare subscriber) under one load, with one executor.

    Attributes:
        cpu: the node's CPU over the load (fraction of one core).
        load_cpu: the load generator's CPU (fraction of one core).
        received: per input topic, (published, received).
        missed_ticks: the estimator's 'missed ticks' (None for the bare subscriber).
        latency: per sighting (None for the bare subscriber).
        estimates: the estimates matched (None for the bare subscriber).
        status: the node's last status on /diagnostics.
        record: the load's whole record.
    """

    cpu: float
    load_cpu: float
    received: dict[str, tuple[int, int]]
    missed_ticks: int | None
    latency: Latency | None
    estimates: Estimates | None
    status: dict[str, str]
    record: dict[str, Any]

    @property
    def lost(self) -> int:
        """Messages published and not received, over all input topics."""
        return sum(max(p - r, 0) for p, r in self.received.values())

    @property
    def received_share(self) -> float:
        """Messages received over messages published, all input topics."""
        published = sum(p for p, _ in self.received.values())
        return sum(r for _, r in self.received.values()) / max(published, 1)


def measure(module: str, odom_rate: float, sighting_rate: float, duration: float,
            domain_id: int, log_dir: Path, executor: str | None = None,
            node_params: Mapping[str, Any] | None = None) -> NodeFigures:
    """Run ``estimator_node`` (with LATENCY_PARAMETERS) or ``bare_subscriber`` under a load.

    Raises:
        LoadRunError: the run failed.
    """
    estimator = module == 'estimator_node'
    params = dict(LATENCY_PARAMETERS if estimator else {})
    params.update(node_params or {})
    load = load_parameters(odom_rate, sighting_rate, duration,
                           log_dir / f'{module}-{executor or "default"}.json', estimator)
    run = run_under_load(module, params, load, domain_id, log_dir, executor)
    status = last_values(run.record, ESTIMATOR_STATUS if estimator else BARE_STATUS)
    latency = estimates = None
    missed = None
    if estimator:
        estimates = sightings_included(run.record, node_config(params))
        latency = latencies(run.record, estimates)
        missed = int(status.get('missed ticks', 0))
    return NodeFigures(run.cpu(), run.load_cpu(),
                       received_counts(run.record, ESTIMATOR_STATUS if estimator
                                       else BARE_STATUS),
                       missed, latency, estimates, status, run.record)


def measure_team(module: str, team_size: int, odom_rate: float, sighting_rate: float,
                 duration: float, domain_id: int, log_dir: Path) -> NodeFigures:
    """Run ``estimator_node`` in team mode (as robot1) or ``bare_subscriber`` under a team load.

    The load: team_size odometries at odom_rate, every sighting topic at sighting_rate. The
    estimator runs with TEAM_NODE_PARAMETERS; latency is not read (NodeFigures' latency,
    estimates and missed_ticks are None).

    Raises:
        LoadRunError: the run failed.
    """
    estimator = module == 'estimator_node'
    team = [f'robot{k + 1}' for k in range(team_size)]
    params: dict[str, Any] = ({**TEAM_NODE_PARAMETERS, 'team': team} if estimator
                              else {'team_size': team_size})
    load = {**load_parameters(odom_rate, sighting_rate, duration,
                              log_dir / f'{module}-team{team_size}.json', False),
            'team_size': team_size}
    run = run_under_load(module, params, load, domain_id, log_dir)
    name = TEAM_STATUS if estimator else BARE_STATUS
    return NodeFigures(run.cpu(), run.load_cpu(),
                       received_counts(run.record, name, TEAM_RECEIVED_KEYS), None, None, None,
                       last_values(run.record, name), run.record)
