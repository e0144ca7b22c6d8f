"""Figures in the style of the paper (matplotlib, Agg backend, PNG files).

Fig. 3 / 7: position and heading error of each filter with its 3-sigma bound, log scale.
Fig. 4 / 6 / 8: the gains of each filter against time.
Gains are plotted in each filter's own error coordinates (the IEKF's in the estimate's frame,
where they settle on permanent trajectories). For a 4x3 gain K the curves are
K_x = K[0, 0], K_y = K[1, 1], K_z = K[2, 2] and K_theta = K[3, 1] (heading from the lateral
innovation, the heading's main coupling).
"""
from __future__ import annotations

from collections.abc import Mapping
import math
from typing import Any

import numpy as np

from relloc_ros.eval.montecarlo import RunTrace

GAIN_ENTRIES = (('K_x', 0, 0), ('K_y', 1, 1), ('K_z', 2, 2), ('K_theta', 3, 1))


def _pyplot() -> Any:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def plot_errors_and_gains(traces: Mapping[str, RunTrace], path: str, title: str = '') -> None:
    """Write one PNG: errors with 3-sigma (top two rows) and gains (one panel per filter).

    Args:
        traces: label -> one run of that filter (all over the same simulated data).
        path: output PNG path.
        title: figure title.
    """
    plt = _pyplot()
    n = len(traces)
    fig = plt.figure(figsize=(12, 8 + 2.5 * math.ceil(n / 2)))
    grid = fig.add_gridspec(2 + math.ceil(n / 2), 2)
    ax_p = fig.add_subplot(grid[0, :])
    ax_h = fig.add_subplot(grid[1, :], sharex=ax_p)
    colors = plt.rcParams['axes.prop_cycle'].by_key()['color']
    for k, (label, tr) in enumerate(traces.items()):
        t = (tr.stamps_ns - tr.stamps_ns[0]) * 1e-9
        err = tr.errors
        pos_err = np.linalg.norm(err[:, :3], axis=1)
        pos_3s = 3.0 * np.sqrt(np.trace(tr.covariance[:, :3, :3], axis1=1, axis2=2))
        head_err = np.degrees(np.abs(err[:, 3]))
        head_3s = np.degrees(3.0 * np.sqrt(tr.covariance[:, 3, 3]))
        c = colors[k % len(colors)]
        ax_p.semilogy(t, np.maximum(pos_err, 1e-6), color=c, label=f'|error| {label}')
        ax_p.semilogy(t, pos_3s, color=c, ls='--', label=f'3 sigma {label}')
        ax_h.semilogy(t, np.maximum(head_err, 1e-6), color=c, label=f'|error| {label}')
        ax_h.semilogy(t, head_3s, color=c, ls='--', label=f'3 sigma {label}')
        ax_g = fig.add_subplot(grid[2 + k // 2, k % 2], sharex=ax_p)
        tg = (tr.gain_stamps_ns - tr.stamps_ns[0]) * 1e-9
        for name, i, j in GAIN_ENTRIES:
            if tr.gains.shape[0]:
                ax_g.plot(tg, tr.gains[:, i, j], label=name)
        ax_g.set_title(f'gains: {label}')
        ax_g.set_xlabel('time (s)')
        ax_g.legend(fontsize='small', ncol=4)
        ax_g.grid(True, alpha=0.3)
    ax_p.set_ylabel('position error (m)')
    ax_h.set_ylabel('heading error (deg)')
    ax_h.set_xlabel('time (s)')
    for ax in (ax_p, ax_h):
        ax.legend(fontsize='small', ncol=max(1, n))
        ax.grid(True, which='both', alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
