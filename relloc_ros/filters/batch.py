"""N copies of one filter stepped together over shared inputs: the runs of a Monte Carlo study.

The runs of a study share their stamps and their twists (one schedule, odometry without noise)
and differ only in their starts and their sightings. Without twist noise densities (the fixed
density ``process_noise`` in every step, what ``relloc mc`` uses), a filter's prediction from a
start to the next sighting is then one map shared by every run, seen from each run's heading,
and the updates are batched over the runs (numpy over the run axis, batched ``@`` on (N, 4, 4)
arrays). :class:`BatchFilter` computes what N separate IEKF or EKF objects (filters.iekf,
filters.ekf) fed the same steps compute, equal to rounding (a test checks 1e-9).

Symbols
    N runs; x = [p, theta] (4,) a run's state; P_l its local-frame covariance (of
    [p - p_hat, wrap(theta - theta_hat)]); T(theta) = diag(R(theta), 1); R_hat = R(theta_hat).
    ``B = T(theta_hat)^T P_l T(theta_hat)``: the covariance in the frame of the run's own
    heading estimate; the IEKF's error covariance (module iekf), the EKF's local one turned.
    A segment: the K prediction steps from a start (the filter's start or an update) to the
    next update; after k of them the robots' composite displacements (filters.segments) are
    D_l(k), psi_l(k), D_i(k), psi_i(k), the same in every run.

Prediction, both filters (exact composites, filters.segments)::

    x_k = D_l(k)^-1 x_0 D_i(k)
    B_k = Phi_k (B_0 + C_k) Phi_k^T,   Phi_k = [[R(-psi_i), R(-psi_i) S(e3) D_i(k)], [0, 1]]

``C_k = sum_{j<=k} Phi_o(j)^-1 Q_o,j Phi_o(j)^-T`` (segments.accumulated_noise) is the noise
accumulated by a copy of the filter started at the origin (p = 0, theta = 0), from that copy's
composite transitions Phi_o and step noises Q_o (the filter's own ``_composite_transition`` and
``_step_noises``). Phi_k and C_k are the same in every run; only B_0 and x_0 are per run.

Why. IEKF: its transition (Phi_o = Phi_k) and step noise Q dt do not depend on the state, so B
is its error covariance propagated as iekf does. EKF: S(e3) commutes with rotations about z,
so its transition from x_0 is ``T(theta_0) Phi_o(k) T(theta_0)^T`` with
``Phi_o(k) = [[R(-psi_l), R(-psi_l) S(e3) D_i], [0, 1]]``, and its step noise at heading
theta_{j-1} = theta_0 + (the origin copy's heading) is ``T(theta_0) Q_o,j T(theta_0)^T``. Both
give ``P_l,k = W_k (B_0 + C_k) W_k^T`` with::

    W_k = [[R(a_k), R(a_k) S(e3) D_i(k)], [0, 1]],   a_k = theta_0 - psi_l(k)

(IEKF: W_k = T(theta_k) Phi_k; EKF: W_k = T(theta_0) Phi_o(k)), and ``T(theta_k)^T W_k = Phi_k``
since theta_k = theta_0 + psi_i - psi_l. Between updates the samples are therefore
``P_l,k = W_k (B_0 + C_k) W_k^T`` (:func:`start_frame_covariances`), and the NEES of a
local-frame error e is ``e^T P_l^-1 e = y^T (B_0 + C_k)^-1 y`` with ``y = W_k^-1 e``
(:func:`start_frame_sample_errors`, :func:`quadratic_inverse4`): no P_l formed.

Update, in each run's heading frame (kalman.RelativeFilter.update's algebra, S^-1 in closed
form)::

    (1) S = H B H^T + N     (2) NIS = nu^T S^-1 nu, gate     (3) K = B H^T S^-1
    (4) d = K nu:  p_hat <- p_hat + R_hat d_p,  theta_hat <- theta_hat + d_theta
    (5) Joseph form, then symmetrized
    (6) EKF only: B <- R(d_theta)^T B R(d_theta) (over x, y); its own gain T(theta_hat) K
        (times R_hat^T for a turned position innovation)

with the IEKF's (nu, H, N) (module iekf): position and converted range-bearing
``E = R_hat^T (y - p_hat)``, ``H = [I3, 0]``, ``N = R_hat^T R R_hat``; direct range-bearing
``nu = z - h(p_hat)``, ``H = [J_rb_p R_hat, 0]``. The EKF's own update (local frame:
``nu = y - p_hat``, H = [I3, 0], or ``nu = z - h(p_hat)``, H = [J_rb_p, 0]; ekf) is the same
seen from its heading: its S, K, correction and Joseph form are the above turned by
T(theta_hat). Afterwards its covariance stays put in the local frame while its heading moves
by d_theta, which turns B: step (6), the EKF's dependence on its own estimate.

Shared covariance. For the IEKF with position sightings whose noise is turn-invariant
(R_xx = R_yy and no x-y coupling, so ``R_hat^T R R_hat = R``), the same turn-invariant start
covariance in every run and no gate, B, S and K are the same in every run (the invariance of
the paper's section III): one row is kept and broadcast (:attr:`BatchFilter.shared`).
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import numpy.typing as npt

from relloc_ros.core import models
from relloc_ros.core.config import (EstimatorConfig, FilterKind, MeasurementModel,
                                    RangeBearingForm)
from relloc_ros.core.errors import MeasurementError
from relloc_ros.core.geometry import wrap_angles
from relloc_ros.filters import segments
from relloc_ros.filters.ekf import EKF
from relloc_ros.filters.iekf import IEKF
from relloc_ros.filters.kalman import RelativeFilter

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: H of a position innovation in either filter's error coordinates: [I3, 0].
H_POSITION = np.hstack([np.eye(3), np.zeros((3, 1))])
H_POSITION.setflags(write=False)


def wrap_exact(theta: FloatArray) -> FloatArray:
    """Element-wise geometry.wrap_angle: angles in [-pi, pi) are returned as they are."""
    inside = (theta >= -math.pi) & (theta < math.pi)
    return np.where(inside, theta, wrap_angles(theta))


# --- vectorized measurement models (models.*, one row per run) --------------------------------

def range_bearing_rows(p: FloatArray) -> FloatArray:
    """Vectorized models.range_bearing: (..., 3) positions (m) to [r, azimuth, elevation]."""
    rho = np.hypot(p[..., 0], p[..., 1])
    out = np.empty(p.shape)
    out[..., models.IRANGE] = np.sqrt(rho * rho + p[..., 2] ** 2)
    out[..., models.IAZIMUTH] = np.arctan2(p[..., 1], p[..., 0])
    out[..., models.IELEVATION] = np.arctan2(p[..., 2], rho)
    return out


def J_rb_p_rows(p: FloatArray) -> FloatArray:
    """Vectorized models.J_rb_p: (..., 3, 3) Jacobians of range-bearing w.r.t. position.

    Raises:
        MeasurementError: a horizontal range below models.MIN_HORIZONTAL_RANGE (as J_rb_p).
    """
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    rho2 = x * x + y * y
    rho = np.sqrt(rho2)
    if np.any(rho < models.MIN_HORIZONTAL_RANGE):
        raise MeasurementError('range-bearing undefined at a horizontal range below '
                               f'{models.MIN_HORIZONTAL_RANGE:g} m (target overhead)')
    r2 = rho2 + z * z
    r = np.sqrt(r2)
    j = np.empty(p.shape + (3,))
    j[..., 0, 0], j[..., 0, 1], j[..., 0, 2] = x / r, y / r, z / r
    j[..., 1, 0], j[..., 1, 1], j[..., 1, 2] = -y / rho2, x / rho2, 0.0
    j[..., 2, 0], j[..., 2, 1] = -x * z / (rho * r2), -y * z / (rho * r2)
    j[..., 2, 2] = rho / r2
    return j


def converted_position_rows(z: FloatArray,
                            noise: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Vectorized models.converted_position: (y_p (..., 3), R_p = J R J^T (..., 3, 3)).

    ``y_p = r [cos b cos a, cos b sin a, sin b]``; J = models.J_position_rb at z.
    """
    r, a, b = z[..., models.IRANGE], z[..., models.IAZIMUTH], z[..., models.IELEVATION]
    ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
    y = np.stack([r * cb * ca, r * cb * sa, r * sb], axis=-1)
    j = np.empty(z.shape + (3,))
    j[..., 0, 0], j[..., 0, 1], j[..., 0, 2] = cb * ca, -r * cb * sa, -r * sb * ca
    j[..., 1, 0], j[..., 1, 1], j[..., 1, 2] = cb * sa, r * cb * ca, -r * sb * sa
    j[..., 2, 0], j[..., 2, 1], j[..., 2, 2] = sb, 0.0, r * cb
    return y, j @ noise @ np.swapaxes(j, -1, -2)


def wrap_bearing_rows(nu: FloatArray) -> FloatArray:
    """Wrap the azimuth and elevation columns of (..., 3) innovations in place; return them."""
    nu[..., models.IAZIMUTH:] = wrap_exact(nu[..., models.IAZIMUTH:])
    return nu


def inverse_sym3(s: FloatArray) -> FloatArray:
    """Inverse of symmetric (..., 3, 3) matrices by the adjugate, ``adj(S) / det(S)``."""
    a, b, c = s[..., 0, 0], s[..., 0, 1], s[..., 0, 2]
    d, e, f = s[..., 1, 1], s[..., 1, 2], s[..., 2, 2]
    c00, c01, c02 = d * f - e * e, c * e - b * f, b * e - c * d
    c11, c12, c22 = a * f - c * c, b * c - a * e, a * d - b * b
    det = a * c00 + b * c01 + c * c02
    out = np.empty(s.shape)
    out[..., 0, 0], out[..., 1, 1], out[..., 2, 2] = c00, c11, c22
    out[..., 0, 1] = out[..., 1, 0] = c01
    out[..., 0, 2] = out[..., 2, 0] = c02
    out[..., 1, 2] = out[..., 2, 1] = c12
    return np.asarray(out / det[..., None, None], dtype=np.float64)


def rotated_to_frame(m: FloatArray, theta: FloatArray | None = None,
                     cos_sin: tuple[FloatArray, FloatArray] | None = None) -> FloatArray:
    """``R(theta)^T M R(theta)`` of symmetric (..., n, n) M, n = 3 or 4, element-wise.

    R(theta) turns the x, y rows and columns only (for n = 4 this is T(theta)^T M T(theta)):
    with c, s = cos, sin theta and a, b, d = M_xx, M_xy, M_yy::

        M'_xx = c^2 a + 2 c s b + s^2 d,   M'_yy = s^2 a - 2 c s b + c^2 d,
        M'_xy = c s (d - a) + (c^2 - s^2) b,
        M'_xj = c M_xj + s M_yj,   M'_yj = c M_yj - s M_xj   (j = z, theta), the rest as is.

    Args:
        m: (..., n, n) symmetric matrices.
        theta: (...,) angles (rad), or None with cos_sin.
        cos_sin: (cos theta, sin theta) instead of theta, when already known.

    Returns:
        (..., n, n) the rotated matrices, exactly symmetric.
    """
    if cos_sin is None:
        if theta is None:
            raise ValueError('rotated_to_frame needs theta or cos_sin')
        cos_sin = np.cos(theta), np.sin(theta)
    c, s = cos_sin
    cc, ss, cs = c * c, s * s, c * s
    out = np.empty(np.shape(c) + m.shape[-2:])
    out[...] = m
    a, b, d = m[..., 0, 0], m[..., 0, 1], m[..., 1, 1]
    out[..., 0, 0] = cc * a + 2.0 * cs * b + ss * d
    out[..., 1, 1] = ss * a - 2.0 * cs * b + cc * d
    out[..., 0, 1] = out[..., 1, 0] = cs * (d - a) + (cc - ss) * b
    m0, m1 = m[..., 0, 2:], m[..., 1, 2:]
    c, s = c[..., None], s[..., None]
    out[..., 0, 2:] = out[..., 2:, 0] = c * m0 + s * m1
    out[..., 1, 2:] = out[..., 2:, 1] = c * m1 - s * m0
    return out


def turn_invariant(m: FloatArray) -> bool:
    """Whether ``R(theta)^T M R(theta) = M`` for every turn about z: an isotropic x-y block.

    Args:
        m: (n, n) symmetric, n = 3 or 4: M_xx = M_yy, and M_xy and the x, y rows' other
            entries zero.
    """
    return bool(m[0, 0] == m[1, 1] and m[0, 1] == 0.0 and np.all(m[0:2, 2:] == 0.0))


def quadratic_inverse4(a: FloatArray, y: FloatArray) -> FloatArray:
    """``y^T A^-1 y`` for symmetric positive definite A, component axes first.

    Cholesky ``A = L L^T`` unrolled element-wise, then ``|L^-1 y|^2`` (no inverse formed).

    Args:
        a: (4, 4, ...) the matrices, entry (i, j) in ``a[i, j]``; only i >= j is read.
        y: (4, ...) the vectors.

    Returns:
        (...,) the quadratic forms.
    """
    sq = np.sqrt
    l00 = sq(a[0, 0])
    l10, l20, l30 = a[1, 0] / l00, a[2, 0] / l00, a[3, 0] / l00
    l11 = sq(a[1, 1] - l10 * l10)
    l21 = (a[2, 1] - l20 * l10) / l11
    l31 = (a[3, 1] - l30 * l10) / l11
    l22 = sq(a[2, 2] - l20 * l20 - l21 * l21)
    l32 = (a[3, 2] - l30 * l20 - l31 * l21) / l22
    l33 = sq(a[3, 3] - l30 * l30 - l31 * l31 - l32 * l32)
    w0 = y[0] / l00
    w1 = (y[1] - l10 * w0) / l11
    w2 = (y[2] - l20 * w0 - l21 * w1) / l22
    w3 = (y[3] - l30 * w0 - l31 * w1 - l32 * w2) / l33
    return np.asarray(w0 * w0 + w1 * w1 + w2 * w2 + w3 * w3, dtype=np.float64)


# --- the shared prediction -------------------------------------------------------------------

@dataclasses.dataclass(frozen=True, eq=False)
class Composite:
    """Composites of prediction steps from a start, seen by a copy started at the origin.

    Every array has the same leading shape (...,) (e.g. (segments, steps)); index it like an
    array (``comp[s, k]``) to pick some.

    Attributes:
        d_l, d_i: (..., 3) the robots' composite displacements D_l, D_i (m, each robot's frame
            at the start).
        psi_l, psi_i: (...,) their composite yaw changes (rad, not wrapped).
        noise: (..., 4, 4) C, the accumulated step noise in the start frame (module docstring).
    """

    d_l: FloatArray
    psi_l: FloatArray
    d_i: FloatArray
    psi_i: FloatArray
    noise: FloatArray

    def __getitem__(self, index: Any) -> Composite:
        """Pick composites by an index into the leading axes."""
        return Composite(self.d_l[index], self.psi_l[index], self.d_i[index],
                         self.psi_i[index], self.noise[index])


@dataclasses.dataclass(frozen=True, eq=False)
class BatchUpdate:
    """What one batched update did, per run (kalman.UpdateResult, one row per run).

    Attributes:
        accepted: (N,) False where the gate rejected the sighting (that run is unchanged).
        nis: (N,) the normalized innovation squared.
        gain: (N, 4, 3) the gains in the filter's own error coordinates (computed also where
            the gate rejected; UpdateResult has zeros there).
    """

    accepted: BoolArray
    nis: FloatArray
    gain: FloatArray


def start_frame_states(x0: FloatArray, comp: Composite) -> FloatArray:
    """States (..., 4) after the composites from starts x0 (..., 4) (broadcast)."""
    return segments.composite_states(x0, comp.d_l, comp.psi_l, comp.d_i, comp.psi_i)


def start_frame_transitions(theta0: FloatArray, comp: Composite) -> FloatArray:
    """W_k (..., 4, 4) of runs starting at headings theta0 (module docstring)."""
    return segments.transitions(theta0 - comp.psi_l, comp.d_i)


def start_frame_covariances(theta0: FloatArray, b: FloatArray, comp: Composite) -> FloatArray:
    """Local-frame covariances ``W (B + C) W^T`` (..., 4, 4), symmetrized.

    Args:
        theta0: (...,) start headings (rad).
        b: (..., 4, 4) start-frame covariances B.
        comp: the composites from those starts (broadcast with theta0).
    """
    w = start_frame_transitions(theta0, comp)
    p = w @ (b + comp.noise) @ np.swapaxes(w, -1, -2)
    return np.asarray(0.5 * (p + np.swapaxes(p, -1, -2)), dtype=np.float64)


def start_frame_sample_errors(x0: FloatArray, cos_sin0: FloatArray, comp: Composite,
                              truth: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Local-frame errors at samples and their start-frame form ``y = W^-1 e``, component-first.

    The estimate at a sample is the composite map of its segment's start (start_frame_states),
    written out with the start's cos, sin given (sines and cosines cost more than the rest)::

        q = p_0 + R(theta_0) D_i - D_l,   p = R(-psi_l) q,   theta = theta_0 + psi_i - psi_l
        e = [p_true - p, wrap(theta_true - theta)]
        y = W^-1 e = [R(-a) e_p - S(e3) D_i e_theta, e_theta],   a = theta_0 - psi_l

    Args:
        x0: (S, 4, N) the samples' segment starts (components first, N runs).
        cos_sin0: (S, 2, N) cos and sin of their headings.
        comp: (S,) the samples' composites from those starts.
        truth: (S, N, 4) the true states.

    Returns:
        (e, y): (4, S, N) each.
    """
    c0, s0 = cos_sin0[:, 0], cos_sin0[:, 1]
    dl, di = comp.d_l[:, :, None], comp.d_i[:, :, None]
    cp, sp = np.cos(comp.psi_l)[:, None], np.sin(comp.psi_l)[:, None]
    qx = x0[:, 0] + c0 * di[:, 0] - s0 * di[:, 1] - dl[:, 0]
    qy = x0[:, 1] + s0 * di[:, 0] + c0 * di[:, 1] - dl[:, 1]
    e = np.empty((4,) + c0.shape)
    e[0] = truth[..., 0] - (cp * qx + sp * qy)
    e[1] = truth[..., 1] - (cp * qy - sp * qx)
    e[2] = truth[..., 2] - (x0[:, 2] + di[:, 2] - dl[:, 2])
    e[3] = wrap_angles(truth[..., 3] - (x0[:, 3] + (comp.psi_i - comp.psi_l)[:, None]))
    ca, sa = c0 * cp + s0 * sp, s0 * cp - c0 * sp
    y = np.empty_like(e)
    y[0] = ca * e[0] + sa * e[1] + di[:, 1] * e[3]
    y[1] = ca * e[1] - sa * e[0] - di[:, 0] * e[3]
    y[2] = e[2]
    y[3] = e[3]
    return e, y


class BatchFilter:
    """N filters of one configuration stepped together over shared steps (module docstring).

    Each run's covariance is kept in the frame of its own heading estimate, ``B = T(theta)^T
    P_l T(theta)`` (the IEKF's error covariance; for the EKF its local one, turned). The
    prediction is that of RelativeFilter.predict without twist noise densities (u_density
    None: the density ``process_noise`` in every process_noise_mode) and without dropouts; the
    caller checks that this is what the per-run path does. Steps replace the arrays rather than
    writing into them.
    """

    def __init__(self, config: EstimatorConfig, x0: FloatArray, p0_local: FloatArray) -> None:
        """Start N runs at states x0 (N, 4) with local-frame covariances p0_local (N, 4, 4)."""
        self._config = config
        self._invariant = config.filter is FilterKind.IEKF
        # the EKF linearizes range-bearing directly; the IEKF as its config says
        self._direct = (not self._invariant
                        or config.range_bearing_form is RangeBearingForm.DIRECT)
        self._kalman: RelativeFilter = IEKF(config) if self._invariant else EKF(config)
        self._r_position = config.position_noise_matrix()
        self._r_range_bearing = config.range_bearing_noise_matrix()
        self._gate = config.gate_threshold
        x = np.array(x0, dtype=np.float64)
        p0 = np.asarray(p0_local, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != 4 or p0.shape != (x.shape[0], 4, 4):
            raise MeasurementError(f'starts must be (N, 4) and (N, 4, 4), got {x.shape} and '
                                   f'{p0.shape}')
        x[:, models.ITHETA] = wrap_exact(x[:, models.ITHETA])
        self._x = x
        # One covariance for all runs (module docstring): the IEKF's does not depend on the
        # estimate; with the same turn-invariant start, turn-invariant position noise and no
        # gate it is the same in every run.
        self._shared = bool(self._invariant and self._gate <= 0.0
                            and config.measurement_model is MeasurementModel.POSITION
                            and turn_invariant(self._r_position) and turn_invariant(p0[0])
                            and np.all(p0 == p0[:1]))
        # B = T^T P_l T (= P_l when turn-invariant)
        p = p0[:1] if self._shared else rotated_to_frame(p0, x[:, models.ITHETA])
        self._b = _symmetrized(p)

    @property
    def runs(self) -> int:
        """Return the number of runs N."""
        return int(self._x.shape[0])

    @property
    def state(self) -> FloatArray:
        """(N, 4) estimates [x, y, z, theta] in the local frame (a copy)."""
        return self._x.copy()

    @property
    def shared(self) -> bool:
        """Whether all runs share one covariance (module docstring)."""
        return self._shared

    @property
    def error_covariance(self) -> FloatArray:
        """(N, 4, 4) covariances in the filter's own error coordinates (IEKF: B, EKF: P_l)."""
        b = np.broadcast_to(self._b, (self.runs, 4, 4))
        return np.array(b) if self._invariant else self.covariance

    @property
    def covariance(self) -> FloatArray:
        """(N, 4, 4) local-frame covariances, ``T(theta) B T(theta)^T``."""
        return rotated_to_frame(np.broadcast_to(self._b, (self.runs, 4, 4)),
                                -self._x[:, models.ITHETA])

    def start_frame_covariance(self) -> FloatArray:
        """(N, 4, 4) B at the current states (module docstring); (1, 4, 4) when shared."""
        return self._b

    def composites(self, dt: FloatArray, u: FloatArray) -> Composite:
        """Composites along the last step axis of rows of steps, each from its own start.

        Args:
            dt: (..., K) step durations (s), >= 0 (zero-length steps change nothing).
            u: (..., K, 8) the twists held over each step.

        Returns:
            (..., K) composites after 1..K steps (this filter's noise C).
        """
        k = self._kalman
        d_l, psi_l = segments.cumulative(*segments.arcs(u[..., 0:4], dt))
        d_i, psi_i = segments.cumulative(*segments.arcs(u[..., 4:8], dt))
        origin = np.zeros(4)
        states = segments.composite_states(origin, d_l, psi_l, d_i, psi_i)
        before = np.concatenate([np.zeros(dt.shape[:-1] + (1, 4)), states[..., :-1, :]],
                                axis=-2)
        # the origin copy's step noise at its state before each step (no twist densities)
        q = k._step_noises(before.reshape(-1, 4), u.reshape(-1, 8), None,
                           dt.reshape(-1)).reshape(dt.shape + (4, 4))
        a, c = k._composite_transition(origin, psi_l, d_i, psi_i)
        return Composite(d_l, psi_l, d_i, psi_i, segments.accumulated_noise(a, c, q))

    @staticmethod
    def transitions(comp: Composite) -> FloatArray:
        """Return ``Phi = [[R(-psi_i), R(-psi_i) S(e3) D_i], [0, 1]]`` (..., 4, 4) of composites.

        It carries B over a segment for every run of either filter (module docstring).
        """
        return segments.transitions(-comp.psi_i, comp.d_i)

    def predict(self, comp: Composite, phi: FloatArray | None = None) -> None:
        """Predict every run over the steps whose composite ``comp`` (leading shape ()) is.

        The composite is counted from the current states: call this once between updates.
        ``phi`` may give :meth:`transitions` of comp, computed beforehand.
        """
        # (1) the states: exact composite motion, x = D_l^-1 x0 D_i
        self._x = start_frame_states(self._x, comp)
        # (2) B <- Phi (B + C) Phi^T in the frame of the predicted heading (module docstring)
        phi = self.transitions(comp) if phi is None else phi
        self._b = _symmetrized(phi @ (self._b + comp.noise) @ np.ascontiguousarray(phi.T))

    def update(self, model: MeasurementModel, z: FloatArray,
               noise: FloatArray | None = None) -> BatchUpdate:
        """Fuse one sighting per run, as RelativeFilter.update does in each.

        The update runs in the frame of each run's heading estimate (module docstring): the
        IEKF's equations, for the EKF too, whose covariance then turns by the heading
        correction.

        Args:
            model: POSITION or RANGE_BEARING (RECIPROCAL is not batched).
            z: (N, 3) the runs' sightings.
            noise: (3, 3) their covariance; None takes the config's.

        Raises:
            MeasurementError: a reciprocal model, a range-bearing model undefined at some
                estimate, or a singular innovation covariance (the per-run filter raises there
                too, and its estimator counts an invalid sighting: not batched).
        """
        if model is MeasurementModel.RECIPROCAL:
            raise MeasurementError('reciprocal sightings are not batched')
        if noise is None:
            noise = (self._r_position if model is MeasurementModel.POSITION
                     else self._r_range_bearing)
        if self._shared and not (model is MeasurementModel.POSITION and turn_invariant(noise)):
            self._b = np.repeat(self._b, self.runs, axis=0)  # no longer the same in every run
            self._shared = False
        theta = self._x[:, models.ITHETA]
        cos_sin = np.cos(theta), np.sin(theta)
        nu, h, n = self._linearize(model, np.asarray(z, dtype=np.float64), noise, cos_sin)
        b = self._b
        if h is None:
            # H = [I3, 0]: B H^T and H B H^T are blocks of B
            ph_t = np.ascontiguousarray(b[:, :, :3])
            hph_t = b[:, :3, :3]
        else:
            ph_t = b @ _transposed(h)
            hph_t = h @ ph_t
        # (1) S = H B H^T + N
        s = hph_t + n
        # (2) NIS = nu^T S^-1 nu, gate
        s_inv = inverse_sym3(s)
        w = (s_inv @ nu[:, :, None])[:, :, 0]
        nis = nu[:, 0] * w[:, 0] + nu[:, 1] * w[:, 1] + nu[:, 2] * w[:, 2]
        if not np.all(np.isfinite(nis)):
            raise MeasurementError('innovation covariance is singular')
        accepted = (np.ones(nis.shape, dtype=bool) if self._gate <= 0.0
                    else np.asarray(nis <= self._gate))
        # (3) K = B H^T S^-1
        k = ph_t @ s_inv
        # (4) d = K nu: p_hat <- p_hat + R_hat d_p, theta_hat <- theta_hat + d_theta
        d = (k @ nu[:, :, None])[:, :, 0]
        x = np.empty_like(self._x)
        x[:, :3] = self._x[:, :3] + _turned(d[:, :3], *cos_sin)
        x[:, models.ITHETA] = wrap_exact(theta + d[:, models.ITHETA])
        # (5) Joseph form; with M = (I - K H) B it is (I - K H) B (I - K H)^T + K N K^T
        #     = M + (K N - M H^T) K^T (no optimal-gain identity used), then symmetrized
        if h is None:
            m = b - k @ b[:, :3, :]
            mh_t = m[:, :, :3]
        else:
            m = b - (k @ h) @ b
            mh_t = m @ _transposed(h)
        b_new = _symmetrized(m + (k @ n - mh_t) @ _transposed(k))
        if not self._invariant:
            # (6) EKF: its error is local, so in the new heading's frame B turns by d_theta;
            #     its own gain is T(theta) K, times R(theta)^T for a turned (position)
            #     innovation
            b_new = rotated_to_frame(b_new, d[:, models.ITHETA])
            k = _local_gain(k, *cos_sin, columns=h is None)
        if np.all(accepted):
            self._x, self._b = x, b_new
        else:
            self._x = np.where(accepted[:, None], x, self._x)
            self._b = np.where(accepted[:, None, None], b_new, b)
        return BatchUpdate(accepted, nis, np.broadcast_to(k, (self.runs, 4, 3)))

    def _linearize(self, model: MeasurementModel, z: FloatArray, noise: FloatArray,
                   cos_sin: tuple[FloatArray, FloatArray]
                   ) -> tuple[FloatArray, FloatArray | None, FloatArray]:
        """(nu (N, 3), H (N, 3, 4) or None for [I3, 0], N): the IEKF's linearize, batched.

        For the EKF the same in its heading's frame: its position innovation y - p_hat turned
        by R_hat^T, its range-bearing H = [J_rb_p, 0] T(theta_hat) (the direct form).
        """
        p_hat = self._x[:, :3]
        c, s = cos_sin
        if model is MeasurementModel.RANGE_BEARING and self._direct:
            # nu = z - h(p_hat), H = [J_rb_p R_hat, 0], N = R
            h = np.zeros((z.shape[0], 3, 4))
            h[:, :, :3] = _times_rotation(J_rb_p_rows(p_hat), c, s)
            return wrap_bearing_rows(z - range_bearing_rows(p_hat)), h, noise
        if model is MeasurementModel.RANGE_BEARING:
            z, noise = converted_position_rows(z, noise)
        # E = R_hat^T (y - p_hat), H = [I3, 0], N = R_hat^T R R_hat (= R when turn-invariant)
        nu = _turned(z - p_hat, c, -s)
        return nu, None, (noise if noise.ndim == 2 and turn_invariant(noise)
                          else rotated_to_frame(noise, cos_sin=(c, s)))


def _turned(v: FloatArray, c: FloatArray, s: FloatArray) -> FloatArray:
    """Vectors v (N, 3) turned about z by the angles with cosines c and sines s (N,)."""
    out = np.empty_like(v)
    out[:, 0] = c * v[:, 0] - s * v[:, 1]
    out[:, 1] = s * v[:, 0] + c * v[:, 1]
    out[:, 2] = v[:, 2]
    return out


def _times_rotation(m: FloatArray, c: FloatArray, s: FloatArray) -> FloatArray:
    """``M R`` of (N, n, 3) M, R = R(theta) about z given its cos c and sin s (N,)."""
    out = np.array(m, dtype=np.float64)
    c3, s3 = c[:, None], s[:, None]
    out[:, :, 0] = c3 * m[:, :, 0] + s3 * m[:, :, 1]
    out[:, :, 1] = c3 * m[:, :, 1] - s3 * m[:, :, 0]
    return out


def _local_gain(k: FloatArray, c: FloatArray, s: FloatArray, columns: bool) -> FloatArray:
    """``T(theta) K`` (N, 4, 3), times ``R(theta)^T`` when ``columns`` (given cos, sin)."""
    out = _times_rotation(k, c, -s) if columns else np.array(k, dtype=np.float64)
    r0, r1 = out[:, 0, :].copy(), out[:, 1, :].copy()
    c3, s3 = c[:, None], s[:, None]
    out[:, 0, :] = c3 * r0 - s3 * r1
    out[:, 1, :] = s3 * r0 + c3 * r1
    return out


def _transposed(a: FloatArray) -> FloatArray:
    """Swap the last two axes into a new contiguous array (batched @ is slow on views)."""
    return np.ascontiguousarray(np.swapaxes(a, -1, -2))


def _symmetrized(p: FloatArray) -> FloatArray:
    return np.asarray(0.5 * (p + np.swapaxes(p, -1, -2)), dtype=np.float64)
