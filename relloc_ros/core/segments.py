"""Many prediction steps at once: the filters' predict over a run of odometry samples, vectorized.

Between two sightings the filter only predicts, sample after sample. Each step holds both
twists over dt_k (exact arcs, models.propagate), and the composite of K steps is again a pair
of rigid motions, one per robot: with D_l(0, k) and D_i(0, k) the robots' cumulative
displacements (position in the robot's frame at step 0, heading change),

    x_k = D_l(0, k)^-1 * x_0 * D_i(0, k)                       (state, exact)

and the product of the step transitions is the transition of the composite map, of the form
``Phi(k, 0) = [[R(a_k), R(a_k) S(e3) c_k], [0, 1]]`` (iekf: a = -psi_i, c = d_i, the target's
composite; ekf: a = -psi_l, c = R(theta_0) d_i, the Jacobian of the composite map at x_0).
The covariance recursion ``P_k = Phi_k P_{k-1} Phi_k^T + Q_k`` then unrolls to

    P_k = Phi(k, 0) [P_0 + sum_{j<=k} Phi(j, 0)^-1 Q_j Phi(j, 0)^-T] Phi(k, 0)^T

with ``Phi(j, 0)^-1 = [[R(-a_j), -S(e3) c_j], [0, 1]]``: a cumulative sum. Q_j is each
filter's step noise at x_{j-1} (the same as its predict), evaluated for all steps at once.
The result equals the step-by-step predict to rounding (a test checks 1e-9).
"""
from __future__ import annotations

import numpy as np
import numpy.typing as npt
from relloc_ros.core.geometry import wrap_angles

FloatArray = npt.NDArray[np.float64]


def arcs(twists: FloatArray, dt: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Vectorized geometry.arc_increment: displacements (K, 3) and yaw changes (K,)."""
    vx, vy, vz, w = twists[:, 0], twists[:, 1], twists[:, 2], twists[:, 3]
    phi = w * dt
    small = np.abs(phi) < 1e-6
    safe = np.where(small, 1.0, phi)
    a = np.where(small, 1.0 - phi * phi / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 * phi - phi ** 3 / 24.0, (1.0 - np.cos(safe)) / safe)
    d = np.stack([(a * vx - b * vy) * dt, (b * vx + a * vy) * dt, vz * dt], axis=1)
    return d, phi


def cumulative(d: FloatArray, psi: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Compose K step displacements: (D (K, 3), Psi (K,)) with D_k = sum_j R(Psi_{j-1}) d_j."""
    psi_cum = np.cumsum(psi)
    before = psi_cum - psi
    c, s = np.cos(before), np.sin(before)
    rotated = np.stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1], d[:, 2]], axis=1)
    return np.cumsum(rotated, axis=0), psi_cum


def rotate(a: FloatArray, v: FloatArray) -> FloatArray:
    """Rotate vectors v (K, 3) about z by angles a (K,)."""
    c, s = np.cos(a), np.sin(a)
    return np.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1], v[:, 2]], axis=1)


def skew_e3(v: FloatArray) -> FloatArray:
    """S(e3) v for vectors v (K, 3): (-v_y, v_x, 0)."""
    return np.stack([-v[:, 1], v[:, 0], np.zeros(v.shape[0])], axis=1)


def rotations(a: FloatArray) -> FloatArray:
    """(K, 3, 3) rotations about z by angles a (K,)."""
    c, s = np.cos(a), np.sin(a)
    r = np.zeros((a.size, 3, 3))
    r[:, 0, 0] = c
    r[:, 0, 1] = -s
    r[:, 1, 0] = s
    r[:, 1, 1] = c
    r[:, 2, 2] = 1.0
    return r


def composite_states(x0: FloatArray, dl: FloatArray, psil: FloatArray, di: FloatArray,
                     psii: FloatArray) -> FloatArray:
    """States x_k = D_l(0, k)^-1 x_0 D_i(0, k) for the cumulative displacements (K, 4)."""
    x0 = np.asarray(x0)
    x, y, z, th = x0[..., 0], x0[..., 1], x0[..., 2], x0[..., 3]
    c0, s0 = np.cos(th), np.sin(th)
    q = np.empty_like(di)
    q[:, 0] = x + c0 * di[:, 0] - s0 * di[:, 1] - dl[:, 0]
    q[:, 1] = y + s0 * di[:, 0] + c0 * di[:, 1] - dl[:, 1]
    q[:, 2] = z + di[:, 2] - dl[:, 2]
    p = rotate(-psil, q)
    out = np.empty((psil.size, 4))
    out[:, :3] = p
    out[:, 3] = wrap_angles(th + psii - psil)
    return out


def propagate_covariance(p0: FloatArray, a: FloatArray, c: FloatArray,
                         q: FloatArray) -> FloatArray:
    """P_k for all k from P_0 (4, 4), the composite transitions (a, c) and step noises q.

    Args:
        p0: (4, 4) covariance before the first step.
        a: (K,) rotation angles of Phi(k, 0).
        c: (K, 3) vectors of Phi(k, 0) = [[R(a), R(a) S(e3) c], [0, 1]].
        q: (K, 4, 4) noise added at each step.

    Returns:
        (K, 4, 4) covariances after each step, symmetrized.
    """
    k = a.size
    phi_inv = np.zeros((k, 4, 4))
    phi_inv[:, :3, :3] = rotations(-a)
    phi_inv[:, :3, 3] = -skew_e3(c)
    phi_inv[:, 3, 3] = 1.0
    m = phi_inv @ q @ np.transpose(phi_inv, (0, 2, 1))
    acc = np.cumsum(m, axis=0) + p0
    phi = transitions(a, c)
    p = phi @ acc @ np.transpose(phi, (0, 2, 1))
    return np.asarray(0.5 * (p + np.transpose(p, (0, 2, 1))), dtype=np.float64)


def transitions(a: FloatArray, c: FloatArray) -> FloatArray:
    """(K, 4, 4) Phi = [[R(a), R(a) S(e3) c], [0, 1]]."""
    phi = np.zeros((a.size, 4, 4))
    r = rotations(a)
    phi[:, :3, :3] = r
    phi[:, :3, 3] = (r @ skew_e3(c)[:, :, None])[:, :, 0]
    phi[:, 3, 3] = 1.0
    return phi


def step_covariance(p: FloatArray, a: FloatArray, c: FloatArray, q: FloatArray) -> FloatArray:
    """One step from each row: Phi P Phi^T + Q, symmetrized (K, 4, 4)."""
    phi = transitions(a, c)
    out = phi @ p @ np.transpose(phi, (0, 2, 1)) + q
    return np.asarray(0.5 * (out + np.transpose(out, (0, 2, 1))), dtype=np.float64)


def input_jacobians(states: FloatArray, u: FloatArray) -> FloatArray:
    """Vectorized models.J_f_u: (K, 4, 8) at states (K, 4) (u does not enter)."""
    del u
    k = states.shape[0]
    g = np.zeros((k, 4, 8))
    g[:, 0, 0] = g[:, 1, 1] = g[:, 2, 2] = -1.0
    g[:, :3, 3] = -skew_e3(states[:, :3])
    g[:, :3, 4:7] = rotations(states[:, 3])
    g[:, 3, 3] = -1.0
    g[:, 3, 7] = 1.0
    return g


def heading_frames(theta: FloatArray) -> FloatArray:
    """(K, 4, 4) T = diag(R(theta), 1)."""
    t = np.zeros((theta.size, 4, 4))
    t[:, :3, :3] = rotations(theta)
    t[:, 3, 3] = 1.0
    return t
