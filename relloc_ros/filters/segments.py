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

Shapes: the step axis is the last axis of angles and durations (K,) and the one before the
components of vectors (K, 3) and matrices (K, 4, 4); any leading axes (..., K) are independent
rows (filters.batch composes many segments at once that way). The cumulative functions run along
the step axis.
"""
from __future__ import annotations

import numpy as np
import numpy.typing as npt
from relloc_ros.core.geometry import wrap_angles

FloatArray = npt.NDArray[np.float64]


def arcs(twists: FloatArray, dt: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Vectorized geometry.arc_increment: displacements (..., 3) and yaw changes (...,).

    Args:
        twists: (..., 4) body twists [vx, vy, vz, wz] (m/s, rad/s).
        dt: (...,) durations (s).
    """
    vx, vy, vz, w = twists[..., 0], twists[..., 1], twists[..., 2], twists[..., 3]
    phi = w * dt
    small = np.abs(phi) < 1e-6
    safe = np.where(small, 1.0, phi)
    a = np.where(small, 1.0 - phi * phi / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 * phi - phi ** 3 / 24.0, (1.0 - np.cos(safe)) / safe)
    d = np.stack([(a * vx - b * vy) * dt, (b * vx + a * vy) * dt, vz * dt], axis=-1)
    return d, phi


def cumulative(d: FloatArray, psi: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Compose K steps: (D (..., K, 3), Psi (..., K)) with D_k = sum_j R(Psi_{j-1}) d_j."""
    psi_cum = np.cumsum(psi, axis=-1)
    before = psi_cum - psi
    return np.cumsum(rotate(before, d), axis=-2), psi_cum


def rotate(a: FloatArray, v: FloatArray) -> FloatArray:
    """Rotate vectors v (..., 3) about z by angles a (...,) (broadcasting)."""
    c, s = np.cos(a), np.sin(a)
    x, y = v[..., 0], v[..., 1]
    out = np.empty(np.broadcast_shapes(np.shape(a), v.shape[:-1]) + (3,))
    out[..., 0] = c * x - s * y
    out[..., 1] = s * x + c * y
    out[..., 2] = v[..., 2]
    return out


def skew_e3(v: FloatArray) -> FloatArray:
    """S(e3) v for vectors v (..., 3): (-v_y, v_x, 0)."""
    return np.stack([-v[..., 1], v[..., 0], np.zeros(v.shape[:-1])], axis=-1)


def rotations(a: FloatArray) -> FloatArray:
    """(..., 3, 3) rotations about z by angles a (...,)."""
    c, s = np.cos(a), np.sin(a)
    r = np.zeros(np.shape(a) + (3, 3))
    r[..., 0, 0] = c
    r[..., 0, 1] = -s
    r[..., 1, 0] = s
    r[..., 1, 1] = c
    r[..., 2, 2] = 1.0
    return r


def composite_states(x0: FloatArray, dl: FloatArray, psil: FloatArray, di: FloatArray,
                     psii: FloatArray) -> FloatArray:
    """States x_k = D_l(0, k)^-1 x_0 D_i(0, k) for the cumulative displacements.

    Args:
        x0: (..., 4) start states; dl, di: (..., 3) and psil, psii: (...,) the composites
            (all broadcast together).

    Returns:
        (..., 4) states, heading wrapped.
    """
    x0 = np.asarray(x0)
    x, y, z, th = x0[..., 0], x0[..., 1], x0[..., 2], x0[..., 3]
    c0, s0 = np.cos(th), np.sin(th)
    shape = np.broadcast_shapes(th.shape, psil.shape, psii.shape, dl.shape[:-1], di.shape[:-1])
    q = np.empty(shape + (3,))
    q[..., 0] = x + c0 * di[..., 0] - s0 * di[..., 1] - dl[..., 0]
    q[..., 1] = y + s0 * di[..., 0] + c0 * di[..., 1] - dl[..., 1]
    q[..., 2] = z + di[..., 2] - dl[..., 2]
    p = rotate(-psil, q)
    out = np.empty(shape + (4,))
    out[..., :3] = p
    out[..., 3] = wrap_angles(th + psii - psil)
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
    acc = accumulated_noise(a, c, q) + p0
    phi = transitions(a, c)
    p = phi @ acc @ np.swapaxes(phi, -1, -2)
    return np.asarray(0.5 * (p + np.swapaxes(p, -1, -2)), dtype=np.float64)


def accumulated_noise(a: FloatArray, c: FloatArray, q: FloatArray) -> FloatArray:
    """``sum_{j<=k} Phi(j, 0)^-1 Q_j Phi(j, 0)^-T`` for every k, along the step axis.

    Args:
        a: (..., K) rotation angles of Phi(k, 0).
        c: (..., K, 3) its vectors, Phi(k, 0) = [[R(a), R(a) S(e3) c], [0, 1]].
        q: (..., K, 4, 4) noise added at each step.

    Returns:
        (..., K, 4, 4) the cumulative sums; ``P_k = Phi(k, 0) (P_0 + sum) Phi(k, 0)^T``.
    """
    phi_inv = inverse_transitions(a, c)
    m = phi_inv @ q @ np.swapaxes(phi_inv, -1, -2)
    return np.asarray(np.cumsum(m, axis=-3), dtype=np.float64)


def inverse_transitions(a: FloatArray, c: FloatArray) -> FloatArray:
    """(..., 4, 4) Phi^-1 = [[R(-a), -S(e3) c], [0, 1]] of Phi = [[R(a), R(a) S(e3) c], [0, 1]]."""
    phi_inv = np.zeros(np.shape(a) + (4, 4))
    phi_inv[..., :3, :3] = rotations(-a)
    phi_inv[..., :3, 3] = -skew_e3(c)
    phi_inv[..., 3, 3] = 1.0
    return phi_inv


def transitions(a: FloatArray, c: FloatArray) -> FloatArray:
    """(..., 4, 4) Phi = [[R(a), R(a) S(e3) c], [0, 1]] for angles a (...,), vectors c (..., 3)."""
    phi = np.zeros(np.broadcast_shapes(np.shape(a), c.shape[:-1]) + (4, 4))
    r = rotations(a)
    phi[..., :3, :3] = r
    phi[..., :3, 3] = (r @ skew_e3(c)[..., None])[..., 0]
    phi[..., 3, 3] = 1.0
    return phi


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
    """(..., 4, 4) T = diag(R(theta), 1) for angles theta (...,)."""
    t = np.zeros(np.shape(theta) + (4, 4))
    t[..., :3, :3] = rotations(theta)
    t[..., 3, 3] = 1.0
    return t
