"""Figures in the style of the paper (matplotlib, Agg backend, PNG files).

Fig. 2: true and estimated trajectories of the target in the local frame.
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

from relloc_ros.estimator.consistency import SelfCheck
from relloc_ros.eval.replay import RunTrace

GAIN_ENTRIES = (('K_x', 0, 0), ('K_y', 1, 1), ('K_z', 2, 2), ('K_theta', 3, 1))


def _pyplot() -> Any:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def plot_errors_and_gains(traces: Mapping[str, RunTrace], path: str, title: str = '',
                          overlays: Mapping[str, str] | None = None) -> None:
    """Write one PNG: trajectories, errors with 3-sigma, and gains (one panel per filter).

    Args:
        traces: label -> one run of that filter (all over the same simulated data).
        path: output PNG path.
        title: figure title.
        overlays: panel label -> label of a filter whose gains are drawn dashed over that
            panel's (the scheduled observer's over the IEKF's: the paper's Fig. 4).
    """
    plt = _pyplot()
    n = len(traces)
    fig = plt.figure(figsize=(13, 9 + 3 * math.ceil(n / 2)))
    grid = fig.add_gridspec(2 + math.ceil(n / 2), 6)
    ax_xy = fig.add_subplot(grid[0:2, 0:2])
    ax_p = fig.add_subplot(grid[0, 2:])
    ax_h = fig.add_subplot(grid[1, 2:], sharex=ax_p)
    colors = plt.rcParams['axes.prop_cycle'].by_key()['color']
    for k, (label, tr) in enumerate(traces.items()):
        t = (tr.stamps_ns - tr.stamps_ns[0]) * 1e-9
        err = tr.errors
        pos_err = np.linalg.norm(err[:, :3], axis=1)
        pos_3s = 3.0 * np.sqrt(np.trace(tr.covariance[:, :3, :3], axis1=1, axis2=2))
        head_err = np.degrees(np.abs(err[:, 3]))
        head_3s = np.degrees(3.0 * np.sqrt(tr.covariance[:, 3, 3]))
        c = colors[k % len(colors)]
        if k == 0:
            ax_xy.plot(tr.truth[:, 0], tr.truth[:, 1], 'k-', lw=1.5, label='true')
        ax_xy.plot(tr.estimate[:, 0], tr.estimate[:, 1], '.', color=c, ms=1.5,
                   label=f'estimated {label}')
        ax_p.semilogy(t, np.maximum(pos_err, 1e-6), color=c, label=f'|error| {label}')
        ax_p.semilogy(t, pos_3s, color=c, ls='--', label=f'3 sigma {label}')
        ax_h.semilogy(t, np.maximum(head_err, 1e-6), color=c, label=f'|error| {label}')
        ax_h.semilogy(t, head_3s, color=c, ls='--', label=f'3 sigma {label}')
        column = 3 * (k % 2)
        ax_g = fig.add_subplot(grid[2 + k // 2, column:column + 3], sharex=ax_p)
        tg = (tr.gain_stamps_ns - tr.stamps_ns[0]) * 1e-9
        for name, i, j in GAIN_ENTRIES:
            if tr.gains.shape[0]:
                ax_g.plot(tg, tr.gains[:, i, j], label=name)
        extra = (overlays or {}).get(label)
        if extra is not None and extra in traces and traces[extra].gains.shape[0]:
            other = traces[extra]
            to = (other.gain_stamps_ns - tr.stamps_ns[0]) * 1e-9
            ax_g.set_prop_cycle(None)
            for name, i, j in GAIN_ENTRIES:
                ax_g.plot(to, other.gains[:, i, j], ls='--', lw=1.0, label=f'{name} {extra}')
        if tr.mode is not None:  # the scheduled observer: where it switched, either way
            for k_switch in np.flatnonzero(np.diff(tr.mode.astype(np.int64)) != 0):
                ax_g.axvline(t[k_switch + 1], color='0.4', ls=':', lw=1.0)
        ax_g.set_title(f'gains: {label}' + (f' (dashed: {extra})' if extra else '')
                       + (' (dotted: switches to and from the table)'
                          if tr.mode is not None else ''))
        ax_g.set_xlabel('time (s)')
        ax_g.legend(fontsize='small', ncol=4)
        ax_g.grid(True, alpha=0.3)
    ax_xy.plot([0.0], [0.0], 'k^', ms=8, label='local robot')
    ax_xy.set_xlabel('x (m), local frame')
    ax_xy.set_ylabel('y (m)')
    ax_xy.set_aspect('equal', adjustable='datalim')
    ax_xy.legend(fontsize='small')
    ax_xy.grid(True, alpha=0.3)
    ax_xy.set_title('trajectory of the target')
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


def plot_live_run(truth_ns: np.ndarray, truth: np.ndarray, est_ns: np.ndarray,
                  estimate: np.ndarray, covariance: np.ndarray, path: str,
                  title: str = '') -> None:
    """Write one PNG of a live run: trajectories in the local frame, errors with 3 sigma.

    Args:
        truth_ns: (K,) stamps of the true relative pose.
        truth: (K, 4) true relative poses.
        est_ns: (N,) stamps of the estimates.
        estimate: (N, 4) estimates, local frame.
        covariance: (N, 4, 4) their covariances.
        path: output PNG path.
        title: figure title.
    """
    from relloc_ros.eval import metrics
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.5))
    ax = axes[0]
    ax.plot(truth[:, 0], truth[:, 1], 'k-', lw=1.5, label='true')
    ax.plot(estimate[:, 0], estimate[:, 1], 'C1.', ms=2, label='estimated')
    ax.plot([0.0], [0.0], 'k^', ms=9, label='local robot')
    ax.set_xlabel('x (m), local frame')
    ax.set_ylabel('y (m)')
    ax.set_aspect('equal', adjustable='datalim')
    ax.legend()
    ax.grid(True, alpha=0.3)
    ax.set_title('target in the local frame')
    ref = metrics.interpolate_truth(est_ns, truth_ns, truth)
    ok = ~np.isnan(ref[:, 0])
    err = metrics.state_errors(ref[ok], estimate[ok])
    t = (est_ns[ok] - est_ns[0]) * 1e-9
    cov = covariance[ok]
    ax = axes[1]
    ax.semilogy(t, np.maximum(np.linalg.norm(err[:, :3], axis=1), 1e-6), 'C0',
                label='|position error| (m)')
    ax.semilogy(t, 3 * np.sqrt(np.trace(cov[:, :3, :3], axis1=1, axis2=2)), 'C0--',
                label='3 sigma (m)')
    ax.semilogy(t, np.maximum(np.degrees(np.abs(err[:, 3])), 1e-6), 'C3',
                label='|heading error| (deg)')
    ax.semilogy(t, np.degrees(3 * np.sqrt(cov[:, 3, 3])), 'C3--', label='3 sigma (deg)')
    ax.set_xlabel('time (s)')
    ax.legend(fontsize='small')
    ax.grid(True, which='both', alpha=0.3)
    ax.set_title('errors against ground truth')
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_gain_table(table: Any, path: str, speeds: tuple[float, ...] = (0.25, 0.5, 1.0)) -> None:
    """Write one PNG: the tabulated gains against the target's yaw rate, a line per speed.

    Args:
        table: a filters.scheduled.GainTable; read at vy = 0 (or its nearest value), the
            period nearest 0.05 s and the first range.
        path: output PNG path.
        speeds: forward speeds v_ix (m/s) drawn (those beyond the grid are left out).
    """
    plt = _pyplot()
    vys, periods = table.axis('vy'), table.axis('period')
    vy = min(vys, key=abs)
    period = min(periods, key=lambda p: abs(p - 0.05))
    range_m = table.axis('range')[0]
    ws = np.linspace(table.axis('w')[0], table.axis('w')[-1], 121)
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    lo, hi = table.axis('vx')[0], table.axis('vx')[-1]
    for v in speeds:
        if not lo <= v <= hi:
            continue
        rows = [table.lookup(v, vy, w, period, range_m) for w in ws]
        gains = np.array([r[0] if r is not None else np.full((4, 3), np.nan) for r in rows])
        for ax, (name, i, j) in zip(axes.ravel(), GAIN_ENTRIES):
            ax.plot(ws, gains[:, i, j], label=f'v_ix {v:g} m/s')
    for ax, (name, _, _) in zip(axes.ravel(), GAIN_ENTRIES):
        lo_y, hi_y = ax.get_ylim()
        if hi_y - lo_y < 1e-9 * max(abs(hi_y), 1e-12):  # a constant gain: no rounding noise
            mid = 0.5 * (lo_y + hi_y)
            ax.set_ylim(mid - 0.01 * abs(mid), mid + 0.01 * abs(mid))
        ax.ticklabel_format(axis='y', useOffset=False)
        ax.set_title(name)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize='small')
    for ax in axes[1]:
        ax.set_xlabel('w_i (rad/s)')
    fig.suptitle(f'steady-state IEKF gains ({table.measurement_model} sightings, period '
                 f'{period:g} s, v_iy {vy:g} m/s)')
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_self_check(checks: Mapping[str, SelfCheck], path: str, title: str = '') -> None:
    """Write one PNG: each filter's self-check, NIS above and the scale of P below.

    Top: the windowed mean NIS against its 99% chi-square band. Bottom: the P-scale Z checked
    at the end of each window (over the last pscale_window sightings) against its 99% normal
    bound.

    Args:
        checks: label -> the self-check of that filter's run (estimator.consistency).
        path: output PNG path.
        title: figure title.
    """
    plt = _pyplot()
    fig, (ax, az) = plt.subplots(2, 1, figsize=(11, 7.5), sharex=True)
    colors = plt.rcParams['axes.prop_cycle'].by_key()['color']
    t0 = min((int(c.start_ns[0]) for c in checks.values() if c.start_ns.size), default=0)
    for k, (label, c) in enumerate(checks.items()):
        if not c.means.size:
            continue
        color = colors[k % len(colors)]
        mid = 0.5 * (c.start_ns + c.end_ns)
        ax.plot((mid - t0) * 1e-9, c.means, 'o-', color=color, ms=3,
                label=f'{label}: NIS {c.nis_verdict.value}')
        az.plot((c.end_ns - t0) * 1e-9, c.pscale_z, 'o-', color=color, ms=3,
                label=f'{label}: P-scale {c.pscale_verdict.value} (self-check '
                      f'{c.verdict.value})')
    for k, c in enumerate(checks.values()):  # the bands (the same when the windows are)
        ax.axhspan(c.band[0], c.band[1], color='0.85', alpha=0.5, zorder=0,
                   label=f'99% band, {c.window} sightings' if k == 0 else None)
        az.axhspan(-c.pscale_bound, c.pscale_bound, color='0.85', alpha=0.5, zorder=0,
                   label=f'99% bound, last {c.pscale_window} sightings' if k == 0 else None)
    ax.axhline(3.0, color='0.4', ls=':', lw=1.0, label='expected (3 dof)')
    az.axhline(0.0, color='0.4', ls=':', lw=1.0)
    ax.set_yscale('log')
    az.set_xlabel('time (s)')
    ax.set_ylabel('mean NIS per window')
    az.set_ylabel('P-scale Z (< 0: P too large)')
    for a in (ax, az):
        a.legend(fontsize='small')
        a.grid(True, which='both', alpha=0.3)
    ax.set_title(title or 'self-check: NIS against its chi-square band, the scale of P')
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
