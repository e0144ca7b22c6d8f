"""Compiled loops of filter steps for ``relloc bench``: the IEKF's and the scheduled observer's.

A step is one prediction over dt with the twists held, then one update with a sighting: for
the IEKF kernels.predict and kernels.update (state and covariance), for the scheduled observer
kernels.propagate_state, the gain and S^-1 from the table (kernels.schedule_gain as the engine
reads it, or kernels.schedule_lookup at every step) and kernels.scheduled_update (state
only). Both loops run in compiled code, so the time per step is the steps' own cost, without
Python's call overhead (which the Python-level filter_step rows include).
"""
from __future__ import annotations

import numpy as np
import numpy.typing as npt
from relloc_ros.core.compiled import jit
from relloc_ros.filters import kernels

FloatArray = npt.NDArray[np.float64]


@jit
def iekf_steps(x: FloatArray, p: FloatArray, dt: FloatArray, u: FloatArray, z: FloatArray,
               model: int, q: FloatArray, noise: FloatArray, states: FloatArray) -> None:
    """Run K IEKF steps (dt (K,), u (K, 8), z (K, 3)) from (x, P); write each state (K, 4)."""
    nu, s, k = np.empty(3), np.empty((3, 3)), np.zeros((4, 3))
    zero8 = np.zeros(8)
    for i in range(dt.shape[0]):
        kernels.predict(kernels.IEKF_KIND, x, p, u[i], dt[i], q, q, kernels.FIXED, zero8,
                        False, zero8, False)
        kernels.update(kernels.IEKF_KIND, x, p, model, False, z[i], noise, 0.0, nu, s, k)
        states[i] = x


@jit
def scheduled_steps(x: FloatArray, dt: FloatArray, u: FloatArray, z: FloatArray, model: int,
                    noise: FloatArray, table: FloatArray, period: float, reuse: bool,
                    states: FloatArray) -> int:
    """Run K scheduled-observer steps from x; write each state; return the lookups missed.

    With reuse the gain comes from kernels.schedule_gain (read again only when the twist,
    period or range has moved, as the engine does), else from a fresh lookup every step.
    """
    nu = np.empty(3)
    cache = np.zeros(kernels.CACHE_SIZE)
    row = cache[6:]
    where = np.empty(5)
    missed = 0
    for i in range(dt.shape[0]):
        kernels.propagate_state(x, u[i], dt[i])
        where[0], where[1], where[2], where[3] = u[i, 4], u[i, 5], u[i, 7], period
        where[4] = z[i, 0] if model == kernels.RANGE_BEARING else 0.0
        ok = kernels.schedule_gain(table, where, cache) if reuse else \
            kernels.schedule_lookup(table, where, kernels.T_GAIN, 21, row)
        if ok:
            kernels.scheduled_update(x, model, z[i], noise, 0.0, row, nu)
        else:
            missed += 1
        states[i] = x
    return missed
