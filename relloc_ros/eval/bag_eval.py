"""Offline evaluation of the estimator on a bag, through the node's per-tick code path.

The node buffers each message as it arrives and, on every timer tick at ``frequency`` Hz,
calls ``RelativeEstimator.advance(now)`` and publishes ``estimate_at(now)``. Offline, a bag's
log times stand in for arrival times: ticks fall at ``t0 + k / frequency`` from the first
message, each tick first hands over every message logged up to it, in log-time order, then
advances and records the estimate. The recorded estimates are scored against
``/ground_truth/relative_pose`` interpolated at the estimate stamps (when the bag has it).

``--estimate-topic`` scores an estimator's recorded output instead (e.g. a node's
``/relative_pose`` recorded while the bag played), with the same metrics.

A scoring window (``--skip S``, ``--until U``: :class:`Window`) keeps only the estimates
stamped from S to U seconds after the bag's first message (its log time: the time line of the
offline ticks, and of a recorder on the node's clock), to leave the convergence out. The
scored rows can be written out for other tools (:mod:`relloc_ros.eval.export`).
"""
from __future__ import annotations

import dataclasses
import math
import os
import time
from typing import Any

import numpy as np
import numpy.typing as npt
from relloc_ros.core.config import EstimatorConfig, MeasurementModel
from relloc_ros.core.errors import BagError, ConfigError
from relloc_ros.dataio import cdr, conversions, mcap
from relloc_ros.dataio.bags import BagReader, TOPIC_TYPES
from relloc_ros.estimator import consistency
from relloc_ros.estimator.timeline import Robot
from relloc_ros.eval import export, metrics
from relloc_ros.eval.replay import (InputEvents, merge_inputs, ODOMETRY, RECIPROCAL, replay,
                                    replay_many, RunTrace, scored_trace, SIGHTING, Trace)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

TRUTH_TOPIC = '/ground_truth/relative_pose'
#: The target's sightings of the local robot (used when use_reciprocal is on).
RECIPROCAL_TOPIC = '/target/range_bearing'
#: Where one topic's messages lie: (buffer, offsets, lengths, log times, file order).
_Segment = tuple[npt.NDArray[np.uint8], IntArray, IntArray, IntArray, IntArray]
_SIGHTING_TOPICS = {MeasurementModel.RANGE_BEARING: '/range_bearing',
                    MeasurementModel.POSITION: '/relative_position'}


@dataclasses.dataclass(frozen=True, eq=False)
class BagData:
    """What the evaluation needs from a bag, decoded once.

    Attributes:
        inputs: odometry and sightings of one measurement model, in log-time order.
        truth_ns, truth: ground truth stamps (K,) and poses (K, 4); empty when absent.
        messages: number of messages read (all topics the evaluation uses).
        ignored: topic -> count of messages on topics the evaluation does not use.
        start_ns: log time of the bag's first message (any topic).
    """

    inputs: InputEvents
    truth_ns: IntArray
    truth: FloatArray
    messages: int
    ignored: dict[str, int]
    start_ns: int = 0


@dataclasses.dataclass(frozen=True)
class Window:
    """The span of a run that is scored: from skip_s to until_s after the bag's first message.

    Attributes:
        skip_s: seconds left out at the start (0: from the first message).
        until_s: seconds after the first message where scoring ends (None: the end).
    """

    skip_s: float = 0.0
    until_s: float | None = None

    def __post_init__(self) -> None:
        """Check the bounds.

        Raises:
            ConfigError: a negative or non-finite skip, or an end not after the skip.
        """
        if not math.isfinite(self.skip_s) or self.skip_s < 0.0:
            raise ConfigError(f'--skip must be a finite number >= 0, got {self.skip_s:g}')
        if self.until_s is not None and (not math.isfinite(self.until_s)
                                         or self.until_s <= self.skip_s):
            raise ConfigError(f'--until ({self.until_s:g} s) must be after --skip '
                              f'({self.skip_s:g} s)')

    @property
    def whole(self) -> bool:
        """Whether the window is the whole run."""
        return self.skip_s == 0.0 and self.until_s is None

    def mask(self, stamps_ns: IntArray, start_ns: int) -> npt.NDArray[np.bool_]:
        """Return which stamps lie in the window, for a run whose first message is start_ns."""
        inside = stamps_ns >= start_ns + int(round(self.skip_s * 1e9))
        if self.until_s is not None:
            inside &= stamps_ns <= start_ns + int(round(self.until_s * 1e9))
        return np.asarray(inside, dtype=np.bool_)

    def as_list(self) -> list[float | None]:
        """Return the window as ``relloc eval --json`` reports it: [skip_s, until_s]."""
        return [self.skip_s, self.until_s]


def _joined(parts: list[IntArray]) -> IntArray:
    """Concatenate int64 arrays (none: an empty one)."""
    return np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)


def load_bag(path: str | os.PathLike[str], model: MeasurementModel) -> BagData:
    """Decode the inputs of one measurement model and the ground truth from a bag.

    Raises:
        BagError: unreadable bag, or a bag without odometry or sightings for the model.
    """
    sighting_topic = _SIGHTING_TOPICS[model]
    used = {'/local/odom', '/target/odom', sighting_topic, RECIPROCAL_TOPIC, TRUTH_TOPIC}
    # per topic, where its messages' bytes are: (buffer, offsets, lengths, log times, order)
    segments: dict[str, list[_Segment]] = {t: [] for t in used}
    ignored: dict[str, int] = {}
    count = 0
    with BagReader(path) as reader:
        info = reader.info()
        start_ns = info.start_ns
        for topic, (msgtype, n) in info.topics.items():
            if topic in used and msgtype != TOPIC_TYPES[topic]:
                raise BagError(f'{path}: {topic} has type {msgtype}, expected '
                               f'{TOPIC_TYPES[topic]}')
            if topic not in used:
                ignored[topic] = n
        files = mcap.bag_files(path)
        try:
            scanned = None if files is None else mcap.scan(files, used)
        except (OSError, mcap.McapError) as err:
            raise BagError(f'{path}: bag is corrupt or truncated: {err}') from err
        if scanned is None:  # compressed or sqlite3: rosbags reads it
            read: dict[str, tuple[list[bytes], list[int], list[int]]] = {
                t: ([], [], []) for t in used}
            for topic, _, t, data in reader.raw(used):
                datas, logs, seqs = read[topic]
                datas.append(data)
                logs.append(t)
                seqs.append(count)
                count += 1
            for topic, (datas, logs, seqs) in read.items():
                segments[topic].append((*cdr.packed(datas), np.array(logs, dtype=np.int64),
                                        np.array(seqs, dtype=np.int64)))
        else:
            for found in scanned:
                for topic, msgs in found.items():
                    segments[topic].append((msgs.buffer, msgs.offsets, msgs.lengths,
                                            msgs.log_ns, msgs.order))
                    count += msgs.offsets.size
    # The needed fields are read from the serialized bytes, all messages of a topic at once
    # (dataio.cdr.columns_at): the layouts are the contract's, checked above; full
    # deserialization would cost more than the filter.
    # each topic's file order, over its segments
    seq = {t: _joined([s[4] for s in segments[t]]) for t in used}
    present = {t for t in used if seq[t].size}

    def decode(topic: str, layout: Any) -> tuple[IntArray, FloatArray, IntArray]:
        stamps, values = [], []
        for base, offsets, lengths, logs, _ in segments[topic]:
            try:
                s, v = cdr.columns_at(base, offsets, lengths, layout)
            except cdr.ColumnError as err:
                raise BagError(f'{path}: cannot decode a message on {topic} at '
                               f'{logs[err.index]} ns: {err}') from err
            stamps.append(s)
            values.append(v)
        return (np.concatenate(stamps), np.concatenate(values),
                _joined([s_[3] for s_ in segments[topic]]))

    parts: list[tuple[IntArray, int, int, IntArray, FloatArray, FloatArray]] = []
    order: list[IntArray] = []
    for topic, robot in (('/local/odom', Robot.LOCAL), ('/target/odom', Robot.TARGET)):
        if topic in present:
            stamps, v, t_log = decode(topic, cdr.odometry_layout)
            var = v[:, 4:8].copy()
            var[~np.any(var != 0.0, axis=1)] = math.nan  # no variance in the message
            parts.append((t_log, ODOMETRY, int(robot), stamps, v[:, :4], var))
            order.append(seq[topic])
    for topic, kind in ((sighting_topic, SIGHTING), (RECIPROCAL_TOPIC, RECIPROCAL)):
        if topic in present:
            stamps, v, t_log = decode(topic, cdr.vector3_stamped_layout)
            parts.append((t_log, kind, -1, stamps, v,
                          np.full((stamps.size, 4), math.nan)))
            order.append(seq[topic])
    if not any(k == ODOMETRY for _, k, *_ in parts):
        raise BagError(f'{path}: no odometry on /local/odom or /target/odom')
    if not any(k == SIGHTING for _, k, *_ in parts):
        raise BagError(f'{path}: no sightings on {sighting_topic} (measurement_model '
                       f'{model.value})')
    # the bag's order: by log time, ties in file order (as rosbags reads it)
    log_all = np.concatenate([p[0] for p in parts])
    rank = np.empty(log_all.size, dtype=np.int64)
    rank[mcap.merge_order(log_all, np.concatenate(order))] = np.arange(log_all.size)
    bounds = np.cumsum([0] + [p[0].size for p in parts])
    inputs = merge_inputs(parts, model, [rank[a:b] for a, b in zip(bounds[:-1], bounds[1:])])
    truth_ns, truth = np.zeros(0, dtype=np.int64), np.zeros((0, 4))
    if TRUTH_TOPIC in present:
        stamps, pose, _ = decode(TRUTH_TOPIC, cdr.pose_stamped_layout)
        by_stamp = np.argsort(stamps, kind='stable')
        qx, qy, qz, qw = pose[:, 3], pose[:, 4], pose[:, 5], pose[:, 6]
        # conversions.quaternion_to_yaw over the rows (math.atan2: the same to the last bit)
        yaw = np.array(list(map(math.atan2, (2.0 * (qw * qz + qx * qy)).tolist(),
                                (1.0 - 2.0 * (qy * qy + qz * qz)).tolist())))
        truth_ns = stamps[by_stamp]
        truth = np.column_stack([pose[:, :3], yaw])[by_stamp]
    return BagData(inputs, truth_ns, truth, count, ignored, int(start_ns))


def tick_times(data: BagData, frequency: float) -> IntArray:
    """Return the node's tick times over the bag: every 1/frequency from the first arrival."""
    period = int(round(1e9 / frequency))
    t0, end = int(data.inputs.arrival_ns[0]), int(data.inputs.arrival_ns[-1])
    return t0 + period * np.arange((end - t0) // period + 1, dtype=np.int64)


def run_on_bag(data: BagData, config: EstimatorConfig) -> Trace:
    """Run one filter over decoded bag data, tick by tick as the node does."""
    return replay(data.inputs, config, tick_times(data, config.frequency))


def run_all_on_bag(data: BagData, configs: list[EstimatorConfig]) -> list[Trace]:
    """Run several filters over decoded bag data, those that tick alike side by side."""
    out: list[Trace | None] = [None] * len(configs)
    by_rate: dict[float, list[int]] = {}
    for k, cfg in enumerate(configs):
        by_rate.setdefault(cfg.frequency, []).append(k)
    for rate, members in by_rate.items():
        traces = replay_many(data.inputs, [configs[k] for k in members], tick_times(data, rate))
        for k, trace in zip(members, traces):
            out[k] = trace
    return [t for t in out if t is not None]


def load_truth(path: str | os.PathLike[str]) -> tuple[IntArray, FloatArray]:
    """Read the ground truth (stamps (K,), poses (K, 4)) from a bag; empty when absent."""
    with BagReader(path) as reader:
        rows = [conversions.pose_from_msg(m) for _, _, m in reader.messages([TRUTH_TOPIC])]
    stamps = np.array([r[0] for r in rows], dtype=np.int64)
    order = np.argsort(stamps, kind='stable')
    return stamps[order], np.array([r[1] for r in rows]).reshape(-1, 4)[order]


def load_estimates(path: str | os.PathLike[str],
                   topic: str) -> tuple[IntArray, FloatArray, FloatArray]:
    """Read an estimator's recorded output (PoseWithCovarianceStamped) from a bag.

    Raises:
        BagError: the topic is missing or not a PoseWithCovarianceStamped.
    """
    with BagReader(path) as reader:
        info = reader.info()
        if topic not in info.topics:
            raise BagError(f'{path}: no topic {topic}; topics: {", ".join(sorted(info.topics))}')
        if info.topics[topic][0] != TOPIC_TYPES['/relative_pose']:
            raise BagError(f'{path}: {topic} is a {info.topics[topic][0]}, expected '
                           f'{TOPIC_TYPES["/relative_pose"]}')
        rows = [(conversions.pose_from_msg(m), conversions.covariance_from_msg(m))
                for _, _, m in reader.messages([topic])]
    stamps = np.array([r[0][0] for r in rows], dtype=np.int64)
    order = np.argsort(stamps, kind='stable')
    return (stamps[order], np.array([r[0][1] for r in rows]).reshape(-1, 4)[order],
            np.array([r[1] for r in rows]).reshape(-1, 4, 4)[order])


def bag_start_ns(path: str | os.PathLike[str]) -> int:
    """Return the log time (ns) of a bag's first message, the origin of a scoring window."""
    with BagReader(path) as reader:
        return int(reader.info().start_ns)


@dataclasses.dataclass(frozen=True, eq=False)
class ScoredRows:
    """The rows of a run that are scored: inside the window and, with truth, inside its span.

    Attributes:
        stamps_ns: (N,) estimate stamps.
        estimate: (N, 4) estimates, local frame.
        covariance: (N, 4, 4) their covariances.
        truth: (N, 4) the ground truth interpolated at the stamps; None without ground truth.
    """

    stamps_ns: IntArray
    estimate: FloatArray
    covariance: FloatArray
    truth: FloatArray | None


def scored_rows(stamps_ns: IntArray, estimate: FloatArray, covariance: FloatArray,
                truth_ns: IntArray, truth: FloatArray, window: Window = Window(),
                start_ns: int = 0) -> ScoredRows:
    """Select the rows :func:`score` scores (and ``--export`` writes).

    Args:
        stamps_ns: (N,) stamps of the run's estimates.
        estimate: (N, 4) the estimates.
        covariance: (N, 4, 4) their covariances.
        truth_ns: (K,) ground truth stamps; fewer than 2: no ground truth.
        truth: (K, 4) ground truth poses.
        window: the scoring window, relative to start_ns.
        start_ns: log time of the bag's first message.
    """
    keep = window.mask(stamps_ns, start_ns)
    ref = None
    if truth_ns.size >= 2:
        full = metrics.interpolate_truth(stamps_ns, truth_ns, truth)
        keep &= ~np.isnan(full[:, 0])
        ref = full[keep]
    return ScoredRows(stamps_ns[keep], estimate[keep], covariance[keep], ref)


def score(stamps_ns: IntArray, estimate: FloatArray, covariance: FloatArray,
          truth_ns: IntArray, truth: FloatArray, window: Window = Window(),
          start_ns: int = 0) -> dict[str, Any]:
    """Score estimates against the ground truth interpolated at their stamps.

    Args:
        stamps_ns: (N,) stamps of the run's estimates.
        estimate: (N, 4) the estimates.
        covariance: (N, 4, 4) their covariances.
        truth_ns: (K,) ground truth stamps.
        truth: (K, 4) ground truth poses.
        window: only the estimates stamped inside it (relative to start_ns) are scored.
        start_ns: log time of the bag's first message.

    Returns:
        position_rmse_m, heading_rmse_deg, nees_mean (dof 4), nees_in_95 (fraction below the
        95% chi-square quantile), scored (estimates inside the window and the truth's time
        span); None for every figure when there is no ground truth or no row to score.
    """
    return score_rows(scored_rows(stamps_ns, estimate, covariance, truth_ns, truth, window,
                                  start_ns))


def score_rows(rows: ScoredRows) -> dict[str, Any]:
    """Score rows selected by :func:`scored_rows` (the figures of :func:`score`)."""
    if rows.truth is None or rows.stamps_ns.size == 0:
        return {'position_rmse_m': None, 'heading_rmse_deg': None, 'nees_mean': None,
                'nees_in_95': None, 'scored': 0}
    err = metrics.state_errors(rows.truth, rows.estimate)
    nees = metrics.nees(err, rows.covariance)
    return {'position_rmse_m': metrics.position_rmse(err),
            'heading_rmse_deg': math.degrees(metrics.heading_rmse(err)),
            'nees_mean': float(np.mean(nees)),
            'nees_in_95': metrics.fraction_inside(nees, 4, 0.95),
            'scored': int(rows.stamps_ns.size)}


def run_self_check(trace: Trace, config: EstimatorConfig, window: Window = Window(),
                   start_ns: int = 0) -> consistency.SelfCheck:
    """Return the self-check of a run (estimator.consistency), over the scoring window.

    Every sighting whose innovation was computed counts (accepted and gated, local and
    reciprocal), in windows of ``config.nis_window`` sightings, with the node's alarm rule
    (``config.nis_alarm_windows``): the NIS, and the P-scale Z of their scores over the last
    ``config.pscale_window`` of them.
    """
    stamps = (trace.nis_stamps_ns if trace.nis_stamps_ns is not None
              else np.zeros(0, dtype=np.int64))
    nis = trace.all_nis if trace.all_nis is not None else np.zeros(0)
    scores = (trace.all_score if trace.all_score is not None
              else np.full((nis.size, 2), np.nan))
    keep = window.mask(stamps, start_ns)
    return consistency.self_check(stamps[keep], nis[keep], config.nis_window,
                                  config.nis_alarm_windows, scores=scores[keep],
                                  pscale_window=config.pscale_window)


def evaluate(path: str | os.PathLike[str], configs: dict[str, EstimatorConfig],
             estimate_topic: str | None = None, keep_traces: bool = False,
             window: Window = Window(),
             export_dir: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """Run (or score) every configuration on a bag; the result of ``relloc eval --json``.

    Args:
        path: the bag.
        configs: label -> filter configuration (with estimate_topic: one label, its name).
        estimate_topic: score this recorded PoseWithCovarianceStamped topic instead.
        keep_traces: also return what the plots need.
        window: the scoring window.
        export_dir: write each label's scored rows there (:func:`export.export_run`).

    Returns:
        ``{"<label>": {position_rmse_m, heading_rmse_deg, nees_mean, nees_in_95, scored,
        updates, self_check, ...}, "messages": N, "seconds": s, "has_ground_truth": bool,
        "window_s": [skip_s, until_s]}`` (self_check: :func:`run_self_check`, the filters run
        here only); with export_dir also ``"exported": [file, ...]``; with keep_traces also
        ``"traces": {label: RunTrace}`` (where there is ground truth) and ``"self_checks":
        {label: SelfCheck}``, or ``"recorded": (truth_ns, truth, stamps, estimate,
        covariance)`` (estimate_topic).
    """
    traces: dict[str, RunTrace] = {}
    checks: dict[str, consistency.SelfCheck] = {}
    out: dict[str, Any] = {}
    exported: list[str] = []
    start = time.perf_counter()
    has_truth = False
    cache: dict[MeasurementModel, BagData] = {}

    def finish(label: str, stamps: IntArray, est: FloatArray, cov: FloatArray,
               truth_ns: IntArray, truth: FloatArray, start_ns: int) -> dict[str, Any]:
        rows = scored_rows(stamps, est, cov, truth_ns, truth, window, start_ns)
        if export_dir is not None:
            exported.extend(str(f) for f in export.export_run(
                export_dir, label, rows.stamps_ns, rows.estimate, rows.covariance, rows.truth))
        return score_rows(rows)

    if estimate_topic is not None:
        truth_ns, truth = load_truth(path)
        stamps, est, cov = load_estimates(path, estimate_topic)
        label = next(iter(configs), 'estimate')
        out[label] = {**finish(label, stamps, est, cov, truth_ns, truth, bag_start_ns(path)),
                      'updates': None, 'estimates': int(stamps.size)}
        if keep_traces:
            out['recorded'] = (truth_ns, truth, stamps, est, cov)
        has_truth = truth_ns.size >= 2
        messages = int(stamps.size + truth_ns.size)
    else:
        labels = list(configs)
        for model in dict.fromkeys(cfg.measurement_model for cfg in configs.values()):
            cache[model] = load_bag(path, model)
        runs: dict[str, Trace] = {}
        for model, data in cache.items():
            mine = [label for label in labels if configs[label].measurement_model is model]
            runs.update(zip(mine, run_all_on_bag(data, [configs[label] for label in mine])))
        for label, cfg in configs.items():
            data = cache[cfg.measurement_model]
            has_truth = data.truth_ns.size >= 2
            trace = runs[label]
            if keep_traces and data.truth_ns.size >= 2:
                traces[label] = scored_trace(trace, data.truth_ns, data.truth)
            check = run_self_check(trace, cfg, window, data.start_ns)
            if keep_traces:
                checks[label] = check
            out[label] = {**finish(label, trace.stamps_ns, trace.estimate, trace.covariance,
                                   data.truth_ns, data.truth, data.start_ns),
                          'updates': trace.updates, 'rejected': trace.rejected,
                          'estimates': int(trace.stamps_ns.size),
                          'self_check': check.as_dict(per_window=True)}
        messages = sum(d.messages for d in cache.values())
        if keep_traces:
            out['traces'] = traces
            out['self_checks'] = checks
    out['messages'] = messages
    out['seconds'] = time.perf_counter() - start
    out['has_ground_truth'] = has_truth
    out['window_s'] = window.as_list()
    if export_dir is not None:
        out['exported'] = exported
    return out
