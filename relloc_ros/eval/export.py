"""Trajectory files for other tools: TUM trajectories and a CSV with the covariance.

``relloc eval --export DIR`` writes, for each filter (or recorded estimate topic) of a bag, the
scored estimates and the ground truth at the same stamps:

    LABEL.tum          estimates, TUM format: ``timestamp x y z qx qy qz qw`` per line
    LABEL.truth.tum    the ground truth interpolated at the same stamps (bags with truth)
    LABEL.csv          stamp, estimate, truth and the 16 entries of the 4x4 covariance

TUM is the format of evo (``evo_ape tum LABEL.truth.tum LABEL.tum``) and most SLAM tools:
seconds with nanosecond digits, a position and a unit quaternion. The state here is planar in
heading, so the quaternion is a rotation about z by the relative heading theta:
``(qx, qy, qz, qw) = (0, 0, sin(theta/2), cos(theta/2))``. Both files carry exactly the rows
``relloc eval`` scores (its window, inside the truth's time span), so evo's APE of the
translation part, without alignment, is ``relloc eval``'s position RMSE.

The covariance is the local-frame covariance of ``(x, y, z, theta)`` as published (row-major,
``cov_<row><col>`` with rows and columns x, y, z, theta).
"""
from __future__ import annotations

import os
from pathlib import Path
import re

import numpy as np
import numpy.typing as npt
from relloc_ros.core.errors import ConfigError
from relloc_ros.dataio import conversions

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: State components, in the order of the estimate's columns.
STATE_NAMES = ('x', 'y', 'z', 'theta')
#: Header of the covariance CSV.
CSV_COLUMNS = (('stamp_s',) + STATE_NAMES + tuple(f'true_{n}' for n in STATE_NAMES)
               + tuple(f'cov_{a}_{b}' for a in STATE_NAMES for b in STATE_NAMES))


def tum_text(stamps_ns: IntArray, poses: FloatArray) -> str:
    """Return TUM trajectory lines ``timestamp x y z qx qy qz qw`` for (N,) stamps, (N, 4) poses.

    The timestamp is in seconds with all nine digits of the nanoseconds; positions and the
    quaternion with 17 significant digits (a float64 written and read back unchanged).
    """
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    p = np.asarray(poses, dtype=np.float64).reshape(-1, 4)
    if stamps.shape != (p.shape[0],):
        raise ConfigError(f'tum_text: {stamps.size} stamps for {p.shape[0]} poses')
    lines = []
    for t, (x, y, z, theta) in zip(stamps.tolist(), p.tolist()):
        sec, ns = divmod(t, 1_000_000_000)
        _, _, qz, qw = conversions.yaw_to_quaternion(theta)
        lines.append(f'{sec}.{ns:09d} {x:.17g} {y:.17g} {z:.17g} 0 0 {qz:.17g} {qw:.17g}')
    return ''.join(line + '\n' for line in lines)


def read_tum(path: str | os.PathLike[str]) -> tuple[IntArray, FloatArray]:
    """Read a TUM trajectory file back (:func:`read_tum_text`).

    Raises:
        ConfigError: a line that is not eight numbers.
    """
    return read_tum_text(Path(path).read_text(), str(path))


def read_tum_text(text: str, name: str = 'TUM text') -> tuple[IntArray, FloatArray]:
    """Read TUM lines: (N,) stamps (ns) and (N, 4) poses (heading from the quaternion).

    Raises:
        ConfigError: a line that is not eight numbers (named by ``name`` and its number).
    """
    stamps, poses = [], []
    for k, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.startswith('#'):
            continue
        fields = line.split()
        try:
            if len(fields) != 8:
                raise ValueError(f'expected 8 numbers, got {len(fields)}')
            sec, _, frac = fields[0].partition('.')
            stamp = int(sec) * 1_000_000_000 + int((frac + '000000000')[:9])
            x, y, z, qx, qy, qz, qw = map(float, fields[1:])
        except ValueError as err:
            raise ConfigError(f'{name}:{k}: {err}') from err
        stamps.append(stamp)
        poses.append((x, y, z, conversions.quaternion_to_yaw(qx, qy, qz, qw)))
    return np.array(stamps, dtype=np.int64), np.array(poses, dtype=np.float64).reshape(-1, 4)


def csv_text(stamps_ns: IntArray, estimate: FloatArray, covariance: FloatArray,
             truth: FloatArray | None) -> str:
    """Return the covariance CSV (header :data:`CSV_COLUMNS`); no truth: its columns empty."""
    n = np.asarray(stamps_ns).size
    est = np.asarray(estimate, dtype=np.float64).reshape(n, 4)
    cov = np.asarray(covariance, dtype=np.float64).reshape(n, 16)
    rows = [','.join(CSV_COLUMNS)]
    for k, t in enumerate(np.asarray(stamps_ns, dtype=np.int64).tolist()):
        sec, ns = divmod(t, 1_000_000_000)
        true = ([''] * 4 if truth is None
                else [format(v, '.17g') for v in np.asarray(truth)[k].tolist()])
        rows.append(','.join([f'{sec}.{ns:09d}', *(format(v, '.17g') for v in est[k].tolist()),
                              *true, *(format(v, '.17g') for v in cov[k].tolist())]))
    return '\n'.join(rows) + '\n'


def file_label(label: str) -> str:
    """Return a label usable as a file name (a topic's slashes and the like replaced by _)."""
    safe = re.sub(r'[^A-Za-z0-9._-]+', '_', label).strip('_.')
    return safe or 'estimate'


def export_run(directory: str | os.PathLike[str], label: str, stamps_ns: IntArray,
               estimate: FloatArray, covariance: FloatArray,
               truth: FloatArray | None) -> list[Path]:
    """Write LABEL.tum, LABEL.truth.tum (when there is truth) and LABEL.csv into directory.

    Args:
        directory: created when missing.
        label: the filter's label (made file-safe by :func:`file_label`).
        stamps_ns: (N,) stamps of the rows.
        estimate: (N, 4) estimates, local frame.
        covariance: (N, 4, 4) their covariances.
        truth: (N, 4) the ground truth at the same stamps, or None.

    Returns:
        The files written.
    """
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    name = file_label(label)
    written = [out / f'{name}.tum']
    written[0].write_text(tum_text(stamps_ns, estimate))
    if truth is not None:
        written.append(out / f'{name}.truth.tum')
        written[-1].write_text(tum_text(stamps_ns, truth))
    written.append(out / f'{name}.csv')
    written[-1].write_text(csv_text(stamps_ns, estimate, covariance, truth))
    return written
