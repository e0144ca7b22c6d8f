"""Odometry dropout: what the estimator assumes about a robot whose odometry has stopped.

Model
    Robot k's last odometry sample is stamped s_k (before its first sample: the filter's start
    stamp). Until ``t_k = s_k + sensor_timeout`` its last twist u_k is held, as always. From
    t_k on its twist is unknown: the prediction uses a twist of zero (the robot is assumed to
    have stopped, which is what a driver watchdog does), and the twist error is an unknown
    constant with covariance ``Sigma_k = diag(dropout_twist_variance + u_k^2)``, so the last
    reported twist lies within one sigma. An unknown constant twist integrates to an error
    whose variance grows as ``Sigma_k tau^2`` with tau = t - t_k (not linearly, as white
    noise would): over a step [a, b] the increment ``Sigma_k ((b - t_k)^2 - (a - t_k)^2)`` is
    the white-noise density ``Sigma_k (tau_a + tau_b)`` held over b - a, which the filters add
    in every process-noise mode (RelativeFilter.predict's ``dropout_density``), through the
    same input Jacobian G = df/du as the odometry noise. The first sample after the gap ends
    the dropout; the covariance then shrinks with the next sightings.

A prediction step that contains a t_k is cut there. The engine cuts it compiled
(filters.kernels.predict_through_dropouts, through estimator.engine.predict_span);
:func:`substeps` gives the same pieces in numpy for many steps at once, the reference the
engine's tests hold it to.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: Robots per estimator, and twist components per robot.
ROBOTS = 2
TWIST = 4


@dataclasses.dataclass(frozen=True, eq=False)
class Substeps:
    """Prediction pieces of K steps, in time order (step by step).

    Attributes:
        owner: (M,) index of the step each piece belongs to (non-decreasing).
        dt: (M,) durations (s).
        u: (M, 8) twists to predict with (zero for a robot in dropout).
        dropout_density: (M, 8) densities of the unknown twists (zero outside dropouts).
        last: (K,) index of each step's last piece.
    """

    owner: IntArray
    dt: FloatArray
    u: FloatArray
    dropout_density: FloatArray
    last: IntArray


def needs_cut(b_ns: IntArray, onset_ns: IntArray) -> bool:
    """Whether any step ending at b reaches a dropout (some onset before b, or before its start).

    Args:
        b_ns: (K,) step ends (ns).
        onset_ns: (K, 2) each robot's dropout onset t_k as seen at the step's start (ns).
    """
    return bool(np.any(onset_ns < b_ns[:, None]))


def substeps(a_ns: IntArray, b_ns: IntArray, onset_ns: IntArray, u: FloatArray,
             variance: FloatArray) -> Substeps:
    """Cut K steps at the dropout onsets inside them and set each piece's twist and noise.

    Args:
        a_ns: (K,) step starts (ns).
        b_ns: (K,) step ends (ns), b >= a.
        onset_ns: (K, 2) dropout onset t_k of each robot as seen at the step's start (ns).
        u: (K, 8) the held twists (the last reported ones).
        variance: (4,) dropout_twist_variance ((m/s)^2, (rad/s)^2).

    Returns:
        The pieces (module docstring); a step without an onset inside is one piece.
    """
    a = np.asarray(a_ns, dtype=np.int64)
    b = np.asarray(b_ns, dtype=np.int64)
    onset = np.asarray(onset_ns, dtype=np.int64)
    inside = (onset > a[:, None]) & (onset < b[:, None])
    bounds = np.sort(np.column_stack([a, np.where(inside, onset, b[:, None]), b]), axis=1)
    starts, ends = bounds[:, :-1], bounds[:, 1:]
    keep = ends > starts
    keep[:, 0] = True  # every step has a first piece, even of zero length
    owner = np.repeat(np.arange(a.size), keep.sum(axis=1))
    s, e = starts[keep], ends[keep]
    held = u[owner]
    pieces_u = held.copy()
    dens = np.zeros_like(held)
    for k in range(ROBOTS):
        on = onset[owner, k]
        lost = on <= s
        if np.any(lost):
            block = slice(TWIST * k, TWIST * k + TWIST)
            sigma = variance[None, :] + held[lost, block] ** 2
            # Sigma_k (tau_a + tau_b): the constant unknown twist's variance growth, per second
            dens[lost, block] = sigma * ((s[lost] - on[lost]) + (e[lost] - on[lost]))[:, None] \
                * 1e-9
            pieces_u[lost, block] = 0.0
    last = np.cumsum(keep.sum(axis=1)) - 1
    return Substeps(owner, (e - s) * 1e-9, pieces_u, dens, last)
