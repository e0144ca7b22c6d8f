"""Replay time-stamped inputs through the estimator the way the node does, and record it.

The node buffers each message as it arrives and, on each tick, calls
``RelativeEstimator.advance(now)`` and publishes ``estimate_at(now)``. :func:`replay` does the
same over recorded or simulated inputs: at each sample time it hands over every input that
arrived (``arrival_ns``) up to then, in arrival order, advances, and records the estimate
predicted to the sample time. The bag evaluation samples at the node's tick times; the Monte
Carlo study at the ground-truth stamps.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import numpy.typing as npt
from relloc_ros.core.config import EstimatorConfig, MeasurementModel
from relloc_ros.core.estimator import RelativeEstimator, Robot, SightingStatus
from relloc_ros.eval import metrics

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

ODOMETRY, SIGHTING = 0, 1


@dataclasses.dataclass(frozen=True, eq=False)
class InputEvents:
    """Inputs of one run, in arrival order.

    Attributes:
        arrival_ns: (N,) when each input arrived (a bag's log time; a simulation's stamp).
        kinds: (N,) ODOMETRY or SIGHTING.
        robots: (N,) the Robot of an odometry input, -1 for sightings.
        stamps_ns: (N,) header stamps (measurement time).
        values: (N, 4) twist [vx, vy, vz, wz], or a sighting's 3 values then 0.
        variances: (N, 4) twist variances, NaN where the input carries none.
        model: the sensor of the sightings.
    """

    arrival_ns: IntArray
    kinds: npt.NDArray[np.int8]
    robots: npt.NDArray[np.int8]
    stamps_ns: IntArray
    values: FloatArray
    variances: FloatArray
    model: MeasurementModel

    @property
    def count(self) -> int:
        """Return the number of inputs."""
        return int(self.arrival_ns.size)


@dataclasses.dataclass(frozen=True, eq=False)
class Trace:
    """What a replay recorded.

    Attributes:
        stamps_ns: (S,) sample times at which an estimate existed.
        estimate: (S, 4) estimates, local frame.
        covariance: (S, 4, 4) local-frame covariances.
        sample_index: (S,) index of each row in the requested sample times.
        gain_stamps_ns: (G,) stamps of the accepted updates.
        gains: (G, 4, 3) their gains, in the filter's error coordinates.
        nis: (G,) their normalized innovation squared.
        updates: accepted updates.
        rejected: sightings not applied (gated, stale, invalid).
        counters: the estimator's counters at the end.
    """

    stamps_ns: IntArray
    estimate: FloatArray
    covariance: FloatArray
    sample_index: npt.NDArray[np.intp]
    gain_stamps_ns: IntArray
    gains: FloatArray
    nis: FloatArray
    updates: int
    rejected: int
    counters: dict[str, int]


@dataclasses.dataclass(frozen=True, eq=False)
class RunTrace:
    """One filter over one run, with the true state at each sample (for scoring and plots).

    Attributes:
        stamps_ns: (N,) sample stamps (the ground-truth stamps once the filter has started).
        estimate: (N, 4) estimates, local frame.
        covariance: (N, 4, 4) local-frame covariances.
        truth: (N, 4) true relative poses.
        gain_stamps_ns: (G,) stamps of the accepted updates.
        gains: (G, 4, 3) gains in the filter's own error coordinates.
        nis: (G,) normalized innovation squared of the accepted updates.
        rejected: number of sightings not applied (gated, stale, invalid).
    """

    stamps_ns: IntArray
    estimate: FloatArray
    covariance: FloatArray
    truth: FloatArray
    gain_stamps_ns: IntArray
    gains: FloatArray
    nis: FloatArray
    rejected: int

    @property
    def errors(self) -> FloatArray:
        """(N, 4) true minus estimate, heading wrapped."""
        return metrics.state_errors(self.truth, self.estimate)

    @property
    def nees(self) -> FloatArray:
        """(N,) NEES of the full state (dof 4)."""
        return metrics.nees(self.errors, self.covariance)


def replay(events: InputEvents, config: EstimatorConfig, sample_ns: IntArray) -> Trace:
    """Feed the inputs to a new estimator and record its estimate at each sample time.

    Args:
        events: the inputs, in arrival order.
        config: the estimator's configuration (its measurement_model must match the inputs').
        sample_ns: (S,) ascending sample times (ns).
    """
    est = RelativeEstimator(config)
    n_samples = int(sample_ns.size)
    stamps = np.empty(n_samples, dtype=np.int64)
    xs = np.empty((n_samples, 4))
    ps = np.empty((n_samples, 4, 4))
    rows = np.empty(n_samples, dtype=np.intp)
    g_stamps: list[int] = []
    gains: list[FloatArray] = []
    nis: list[float] = []
    updates = rejected = 0
    k = i = 0
    n = events.count
    arrival, kinds, robots = events.arrival_ns, events.kinds, events.robots
    stamps_ns, values, variances = events.stamps_ns, events.values, events.variances
    model = events.model
    for j, now in enumerate(sample_ns.tolist()):
        while i < n and arrival[i] <= now:
            if kinds[i] == ODOMETRY:
                var = variances[i]
                est.add_odometry(Robot(int(robots[i])), int(stamps_ns[i]), values[i],
                                 None if math.isnan(var[0]) else var)
            else:
                est.add_sighting(int(stamps_ns[i]), values[i, :3], model)
            i += 1
        for out in est.advance(now):
            if out.status is SightingStatus.ACCEPTED and out.result is not None:
                updates += 1
                g_stamps.append(out.stamp_ns)
                gains.append(out.result.gain)
                nis.append(out.result.nis)
            elif out.status is not SightingStatus.INITIALIZED:
                rejected += 1
        e = est.estimate_at(now)
        if e is not None:
            stamps[k] = e.stamp_ns
            xs[k] = e.state
            ps[k] = e.covariance
            rows[k] = j
            k += 1
    return Trace(stamps[:k], xs[:k], ps[:k], rows[:k], np.array(g_stamps, dtype=np.int64),
                 np.array(gains).reshape(-1, 4, 3), np.array(nis), updates, rejected,
                 dict(est.counters))


def scored_trace(trace: Trace, truth_ns: IntArray, truth: FloatArray) -> RunTrace:
    """Pair a trace with the truth interpolated at its stamps (rows outside the truth dropped)."""
    ref = metrics.interpolate_truth(trace.stamps_ns, truth_ns, truth)
    ok = ~np.isnan(ref[:, 0])
    return RunTrace(trace.stamps_ns[ok], trace.estimate[ok], trace.covariance[ok], ref[ok],
                    trace.gain_stamps_ns, trace.gains, trace.nis, trace.rejected)


def _four_columns(values: FloatArray, n: int) -> FloatArray:
    """Pad (n, m <= 4) values with zero columns to (n, 4)."""
    v = np.asarray(values, dtype=np.float64).reshape(n, -1)
    out = np.zeros((n, 4))
    out[:, :v.shape[1]] = v
    return out


def merge_inputs(parts: list[tuple[IntArray, int, int, IntArray, FloatArray, FloatArray]],
                 model: MeasurementModel) -> InputEvents:
    """Merge input streams into one InputEvents in arrival order (stable for ties).

    Args:
        parts: per stream (arrival_ns (n,), kind, robot, stamps_ns (n,), values (n, 4 or 3),
            variances (n, 4), NaN where unknown).
        model: the sensor of the sightings.
    """
    arrival = np.concatenate([p[0] for p in parts]).astype(np.int64)
    kinds = np.concatenate([np.full(p[0].size, p[1], dtype=np.int8) for p in parts])
    robots = np.concatenate([np.full(p[0].size, p[2], dtype=np.int8) for p in parts])
    stamps = np.concatenate([p[3] for p in parts]).astype(np.int64)
    values = np.concatenate([_four_columns(p[4], p[0].size) for p in parts])
    variances = np.concatenate([np.asarray(p[5], dtype=np.float64).reshape(-1, 4)
                                for p in parts])
    order = np.argsort(arrival, kind='stable')
    return InputEvents(arrival[order], kinds[order], robots[order], stamps[order],
                       values[order], variances[order], model)
