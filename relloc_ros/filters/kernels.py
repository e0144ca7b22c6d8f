"""Compiled single-step kernels of the filters: one predict, one update, in place.

The filters (iekf.py, ekf.py, kalman.py) state the mathematics; this module is that same
mathematics written out over 4x4 and 3x3 arrays with loops, compiled by numba, because at this
size numpy's per-call overhead (about 1 us per operation, some 40 operations per step) is the
whole cost. Symbols as in the filters: x = [p, theta], P the error covariance (the IEKF's in the
invariant frame, the EKF's in the local frame), u = [v_l, w_l, v_i, w_i], ``R = R(theta_hat)``,
``T = diag(R, 1)``, Phi/F the discrete transition, G = df/du (models.J_f_u).

Two loops over those steps are compiled too: many predictions (predict_steps, for
RelativeFilter.predict_many) and one prediction cut at the dropout onsets inside it
(predict_through_dropouts, for estimator.engine, whose time line runs these kernels).

With ``NUMBA_DISABLE_JIT=1`` the same functions run as plain Python (for debugging).
The tests check every kernel against the numpy models (models.py) and finite differences
through the filters.
"""
from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from relloc_ros.core import geometry
from relloc_ros.core.compiled import jit
from relloc_ros.core.models import MIN_HORIZONTAL_RANGE

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
Int8Array = npt.NDArray[np.int8]

#: Filter kinds and measurement models as the kernels number them.
IEKF_KIND, EKF_KIND = 0, 1
POSITION, RANGE_BEARING, RECIPROCAL = 0, 1, 2
#: Process-noise modes (config.ProcessNoiseMode): fixed, odometry, auto.
FIXED, ODOMETRY, AUTO = 0, 1, 2
#: Update outcomes.
ACCEPTED, GATED, UNDEFINED, SINGULAR, NON_FINITE = 0, 1, 2, 3, 4


#: geometry.wrap_angle, compiled: wrap an angle to [-pi, pi).
wrap = jit(geometry.wrap_angle)
_arc = jit(geometry.arc)


@jit
def arc(u: FloatArray, off: int, dt: float) -> tuple[float, float, float, float]:
    """Return geometry.arc of the twist u[off:off + 4]: (dx, dy, dz, dpsi)."""
    return _arc(u[off], u[off + 1], u[off + 2], u[off + 3], dt)


@jit
def abat(a: FloatArray, b: FloatArray, out: FloatArray) -> None:
    """Write a b a^T (square a, b, n x n) into out, exactly symmetric."""
    n = a.shape[0]
    ab = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            s = 0.0
            for k in range(n):
                s += a[i, k] * b[k, j]
            ab[i, j] = s
    for i in range(n):
        for j in range(i, n):
            s = 0.0
            for k in range(n):
                s += ab[i, k] * a[j, k]
            out[i, j] = s
            out[j, i] = s


@jit
def _input_noise(g: FloatArray, density: FloatArray, dt: float, out: FloatArray) -> None:
    """Add G diag(density) G^T dt (G (4, 8)) to out."""
    for i in range(4):
        for j in range(i, 4):
            s = 0.0
            for k in range(8):
                s += g[i, k] * density[k] * g[j, k]
            s *= dt
            out[i, j] += s
            if j != i:
                out[j, i] += s


@jit
def error_input_jacobian(kind: int, x: FloatArray) -> FloatArray:
    """G in the filter's error coordinates: J_f_u (EKF) or T^T J_f_u (IEKF), (4, 8).

    J_f_u = [[-I3, -S(e3) p, R, 0], [0, -1, 0, 1]]; T^T J_f_u = [[-R^T, -R^T S(e3) p, I3, 0],
    [0, -1, 0, 1]].
    """
    c, s = math.cos(x[3]), math.sin(x[3])
    g = np.zeros((4, 8))
    # -S(e3) p = [y, -x, 0]
    sp0, sp1 = x[1], -x[0]
    if kind == EKF_KIND:
        g[0, 0] = -1.0
        g[1, 1] = -1.0
        g[2, 2] = -1.0
        g[0, 3] = sp0
        g[1, 3] = sp1
        g[0, 4], g[0, 5] = c, -s
        g[1, 4], g[1, 5] = s, c
        g[2, 6] = 1.0
    else:
        g[0, 0], g[0, 1] = -c, -s
        g[1, 0], g[1, 1] = s, -c
        g[2, 2] = -1.0
        g[0, 3] = c * sp0 + s * sp1
        g[1, 3] = -s * sp0 + c * sp1
        g[0, 4] = 1.0
        g[1, 5] = 1.0
        g[2, 6] = 1.0
    g[3, 3] = -1.0
    g[3, 7] = 1.0
    return g


@jit
def odometry_noise_applies(mode: int, density: FloatArray) -> bool:
    """Tell whether a step's process noise comes from the twists' noise density (8,).

    ODOMETRY: always; AUTO: when both robots' blocks have an entry > 0; FIXED: never
    (kalman.uses_odometry_noise).
    """
    if mode == FIXED:
        return False
    if mode == ODOMETRY:
        return True
    left = right = False
    for k in range(4):
        left = left or density[k] > 0.0
        right = right or density[4 + k] > 0.0
    return left and right


@jit
def _propagate(x: FloatArray, rdx: float, rdy: float, dlx: float, dly: float, dlz: float,
               psil: float, diz: float, psii: float) -> None:
    """Set x to (R(-psi_l) (p + R d_i - d_l), theta + psi_i - psi_l), given R d_i and arcs."""
    px, py, pz = x[0] + rdx - dlx, x[1] + rdy - dly, x[2] + diz - dlz
    cl, sl = math.cos(psil), math.sin(psil)
    x[0] = cl * px + sl * py
    x[1] = -sl * px + cl * py
    x[2] = pz
    x[3] = wrap(x[3] + psii - psil)


@jit
def propagate_state(x: FloatArray, u: FloatArray, dt: float) -> None:
    """Predict the state alone over dt with u held (models.propagate), in place on x (4,).

    The same arithmetic as :func:`predict`'s step (2); the scheduled observer's prediction.
    """
    c, s = math.cos(x[3]), math.sin(x[3])
    dlx, dly, dlz, psil = arc(u, 0, dt)
    dix, diy, diz, psii = arc(u, 4, dt)
    _propagate(x, c * dix - s * diy, s * dix + c * diy, dlx, dly, dlz, psil, diz, psii)


@jit
def transition(kind: int, dix: float, diy: float, rdx: float, rdy: float, psil: float,
               psii: float, phi: FloatArray) -> None:
    """Write the error transition of a step into phi (4, 4), an identity on entry.

    IEKF ``Phi = [[R(-psi_i), R(-psi_i) S(e3) d_i], [0, 1]]``; EKF
    ``F = [[R(-psi_l), R(-psi_l) S(e3) R d_i], [0, 1]]``, d_i = (dix, diy, .) the target's arc
    in its frame, R d_i = (rdx, rdy, .) in the local frame, psi_l and psi_i the two turns.
    """
    if kind == IEKF_KIND:
        cr, sr, ax, ay = math.cos(psii), -math.sin(psii), -diy, dix  # S(e3) d_i
    else:
        cr, sr, ax, ay = math.cos(psil), -math.sin(psil), -rdy, rdx  # S(e3) R d_i
    phi[0, 0], phi[0, 1], phi[1, 0], phi[1, 1] = cr, -sr, sr, cr
    phi[0, 3], phi[1, 3] = cr * ax - sr * ay, sr * ax + cr * ay


@jit
def process_noise(kind: int, g: FloatArray, c: float, s: float, dt: float, q: FloatArray,
                  q_floor: FloatArray, use_odo: bool, density: FloatArray, has_dropout: bool,
                  dropout: FloatArray, out: FloatArray) -> None:
    """Add one step's discrete process noise Qd to out (4, 4), not symmetrized.

    Qd = G diag(density) G^T dt (with the odometry's noise) + G diag(dropout) G^T dt (a dropout)
    + the fixed density over dt: q_floor with the odometry's noise, q without, in the target
    frame, so rotated by the heading (c, s = cos, sin of theta) for the EKF's error and taken
    as it is for the IEKF's.

    Args:
        kind: IEKF_KIND or EKF_KIND.
        g: (4, 8) error_input_jacobian at the estimate (read when use_odo or has_dropout).
        c: cos of the heading.
        s: sin of the heading.
        dt: duration (s).
        q: (4, 4) fixed density.
        q_floor: (4, 4) density added to the odometry noise.
        use_odo: whether the odometry's noise applies.
        density: (8,) twist noise density.
        has_dropout: whether dropout applies.
        dropout: (8,) density of unmeasured twists.
        out: (4, 4) added to.
    """
    if use_odo:
        _input_noise(g, density, dt, out)
    if has_dropout:
        _input_noise(g, dropout, dt, out)
    fixed = q_floor if use_odo else q
    if kind == IEKF_KIND:
        for i in range(4):
            for j in range(4):
                out[i, j] += fixed[i, j] * dt
    else:
        m = np.eye(4)
        m[0, 0], m[0, 1], m[1, 0], m[1, 1] = c, -s, s, c
        mq = np.empty((4, 4))
        abat(m, fixed, mq)
        for i in range(4):
            for j in range(4):
                out[i, j] += mq[i, j] * dt


@jit
def predict(kind: int, x: FloatArray, p: FloatArray, u: FloatArray, dt: float, q: FloatArray,
            q_floor: FloatArray, mode: int, density: FloatArray, has_density: bool,
            dropout: FloatArray, has_dropout: bool) -> None:
    """One prediction over dt with u held, in place on x (4,) and P (4, 4).

    Args:
        kind: IEKF_KIND or EKF_KIND.
        x: (4,) state, overwritten.
        p: (4, 4) error covariance, overwritten.
        u: (8,) twists held over the step.
        dt: duration (s), > 0.
        q: (4, 4) fixed density, target frame (diagonal).
        q_floor: (4, 4) density added to the odometry noise, target frame (diagonal).
        mode: FIXED, ODOMETRY or AUTO (odometry noise when both density blocks are > 0).
        density: (8,) twist noise density.
        has_density: whether density is given (else the fixed density in every mode).
        dropout: (8,) density of unmeasured twists.
        has_dropout: whether dropout is given; it enters in every mode.
    """
    theta = x[3]
    c, s = math.cos(theta), math.sin(theta)
    dlx, dly, dlz, psil = arc(u, 0, dt)
    dix, diy, diz, psii = arc(u, 4, dt)
    use_odo = has_density and odometry_noise_applies(mode, density)
    # (1) the transition
    rdx, rdy = c * dix - s * diy, s * dix + c * diy  # R d_i
    phi = np.eye(4)
    transition(kind, dix, diy, rdx, rdy, psil, psii, phi)
    # (3) process noise, linearized at the estimate before the step
    qd = np.zeros((4, 4))
    g = error_input_jacobian(kind, x)
    process_noise(kind, g, c, s, dt, q, q_floor, use_odo, density, has_dropout, dropout, qd)
    # (2) x <- propagate(x, u, dt) = (R(-psi_l) (p + R d_i - d_l), theta + psi_i - psi_l)
    _propagate(x, rdx, rdy, dlx, dly, dlz, psil, diz, psii)
    # (4) P <- Phi P Phi^T + Qd, symmetric
    pp = np.empty((4, 4))
    abat(phi, p, pp)
    for i in range(4):
        for j in range(4):
            p[i, j] = pp[i, j] + 0.5 * (qd[i, j] + qd[j, i])


@jit
def range_bearing(px: float, py: float, pz: float) -> tuple[float, float, float]:
    """Return models.range_bearing of the position (px, py, pz): range, azimuth, elevation."""
    rho = math.hypot(px, py)
    return math.sqrt(rho * rho + pz * pz), math.atan2(py, px), math.atan2(pz, rho)


@jit
def j_rb_p(px: float, py: float, pz: float, out: FloatArray) -> bool:
    """models.J_rb_p into out (3, 3); False where the azimuth is undefined."""
    rho2 = px * px + py * py
    rho = math.sqrt(rho2)
    if rho < MIN_HORIZONTAL_RANGE:
        return False
    r2 = rho2 + pz * pz
    r = math.sqrt(r2)
    out[0, 0], out[0, 1], out[0, 2] = px / r, py / r, pz / r
    out[1, 0], out[1, 1], out[1, 2] = -py / rho2, px / rho2, 0.0
    out[2, 0], out[2, 1], out[2, 2] = -px * pz / (rho * r2), -py * pz / (rho * r2), rho / r2
    return True


@jit
def _polar(z: FloatArray) -> tuple[float, float, float]:
    """Return polar(z) = r [cos b cos a, cos b sin a, sin b] of z = [r, a, b]."""
    r_, a_, b_ = z[0], z[1], z[2]
    cb = math.cos(b_)
    return r_ * cb * math.cos(a_), r_ * cb * math.sin(a_), r_ * math.sin(b_)


@jit
def _invariant_innovation(x: FloatArray, y0: float, y1: float, y2: float, c: float, s: float,
                          nu: FloatArray) -> None:
    """Write the IEKF's position innovation E = R_hat^T (y - p_hat) into nu (3,)."""
    ex, ey, ez = y0 - x[0], y1 - x[1], y2 - x[2]
    nu[0], nu[1], nu[2] = c * ex + s * ey, -s * ex + c * ey, ez


@jit
def polar_position(z: FloatArray, noise: FloatArray, y: FloatArray, r: FloatArray) -> None:
    """models.converted_position: y = polar(z) (3,) and R_p = J R J^T (3, 3), J at z.

    ``y = r [cos b cos a, cos b sin a, sin b]`` of z = [r, a, b]; J = models.J_position_rb.
    """
    r_, a_, b_ = z[0], z[1], z[2]
    ca, sa, cb, sb = math.cos(a_), math.sin(a_), math.cos(b_), math.sin(b_)
    y[0], y[1], y[2] = _polar(z)
    jac = np.empty((3, 3))
    jac[0, 0], jac[0, 1], jac[0, 2] = cb * ca, -r_ * cb * sa, -r_ * sb * ca
    jac[1, 0], jac[1, 1], jac[1, 2] = cb * sa, r_ * cb * ca, -r_ * sb * sa
    jac[2, 0], jac[2, 1], jac[2, 2] = sb, 0.0, r_ * cb
    abat(jac, noise, r)


@jit
def linearize(kind: int, x: FloatArray, model: int, direct: bool, z: FloatArray,
              noise: FloatArray, nu: FloatArray, h: FloatArray, n: FloatArray) -> bool:
    """Write the filters' linearization into nu (3,), H (3, 4), N (3, 3); False if undefined.

    IEKF: position E = R^T (y - p_hat), H = [I3, 0], N = R^T R_z R ('converted' range-bearing:
    y, R_z from the polar conversion, J R_rb J^T); direct range-bearing nu = z - h(p_hat),
    H = [J_rb_p(p_hat) R, 0]; reciprocal nu = z - h(q_hat), H = J_rb_p(q_hat) [-I3, -S(e3) q_hat].
    EKF: position nu = y - p_hat, H = [I3, 0]; range-bearing H = [J_rb_p(p_hat), 0];
    reciprocal H = J_rb_p(q) J_q_x. Angles of range-bearing innovations wrapped.
    """
    c, s = math.cos(x[3]), math.sin(x[3])
    for i in range(3):
        for b in range(4):
            h[i, b] = 0.0
    jac = np.empty((3, 3))
    if model == RECIPROCAL:
        # q = R^T (-p); dq/dp = -R^T, dq/dtheta = -S(e3) q
        qx, qy, qz = -(c * x[0] + s * x[1]), -(-s * x[0] + c * x[1]), -x[2]
        if not j_rb_p(qx, qy, qz, jac):
            return False
        hq = np.zeros((3, 4))
        if kind == IEKF_KIND:
            hq[0, 0] = hq[1, 1] = hq[2, 2] = -1.0
        else:
            hq[0, 0], hq[0, 1], hq[1, 0], hq[1, 1], hq[2, 2] = -c, -s, s, -c, -1.0
        hq[0, 3], hq[1, 3] = qy, -qx
        for a in range(3):
            for b in range(4):
                acc = 0.0
                for k in range(3):
                    acc += jac[a, k] * hq[k, b]
                h[a, b] = acc
        r_, az, el = range_bearing(qx, qy, qz)
        nu[0], nu[1], nu[2] = z[0] - r_, wrap(z[1] - az), wrap(z[2] - el)
        n[:, :] = noise
        return True
    if model == RANGE_BEARING and (direct or kind == EKF_KIND):
        if not j_rb_p(x[0], x[1], x[2], jac):
            return False
        for a in range(3):
            if kind == IEKF_KIND:  # J R
                h[a, 0] = jac[a, 0] * c + jac[a, 1] * s
                h[a, 1] = -jac[a, 0] * s + jac[a, 1] * c
            else:
                h[a, 0], h[a, 1] = jac[a, 0], jac[a, 1]
            h[a, 2] = jac[a, 2]
        r_, az, el = range_bearing(x[0], x[1], x[2])
        nu[0], nu[1], nu[2] = z[0] - r_, wrap(z[1] - az), wrap(z[2] - el)
        n[:, :] = noise
        return True
    y = np.empty(3)
    rz = np.empty((3, 3))
    if model == RANGE_BEARING:
        # the paper's conversion: y = polar(z), R_z = J R_rb J^T (J at the measurement)
        polar_position(z, noise, y, rz)
    else:
        y[:] = z
        rz[:, :] = noise
    h[0, 0] = h[1, 1] = h[2, 2] = 1.0
    ex, ey, ez = y[0] - x[0], y[1] - x[1], y[2] - x[2]
    if kind == IEKF_KIND:
        _invariant_innovation(x, y[0], y[1], y[2], c, s, nu)
        rt = np.eye(3)
        rt[0, 0], rt[0, 1], rt[1, 0], rt[1, 1] = c, s, -s, c
        abat(rt, rz, n)
    else:
        nu[0], nu[1], nu[2] = ex, ey, ez
        n[:, :] = rz
    return True


@jit
def cholesky_solve(s: FloatArray, rhs: FloatArray) -> bool:
    """Overwrite rhs (3, m) with S^-1 rhs, S (3, 3) symmetric positive definite.

    Returns False when S is not positive definite (or not finite).
    """
    el = np.zeros((3, 3))
    for i in range(3):
        for j in range(i + 1):
            acc = s[i, j]
            for k in range(j):
                acc -= el[i, k] * el[j, k]
            if i == j:
                if not acc > 0.0:
                    return False
                el[i, i] = math.sqrt(acc)
            else:
                el[i, j] = acc / el[j, j]
    m = rhs.shape[1]
    for c in range(m):
        # L y = b, then L^T x = y
        for i in range(3):
            acc = rhs[i, c]
            for k in range(i):
                acc -= el[i, k] * rhs[k, c]
            rhs[i, c] = acc / el[i, i]
        for i in range(2, -1, -1):
            acc = rhs[i, c]
            for k in range(i + 1, 3):
                acc -= el[k, i] * rhs[k, c]
            rhs[i, c] = acc / el[i, i]
    return True


@jit
def scale_score(nu: FloatArray, s: FloatArray, m: FloatArray, out: FloatArray) -> bool:
    """Write the score and information of the scale of H P H^T at a = 1 into out (2,).

    The innovation nu (3,) is modelled as N(0, S(a)), ``S(a) = a M + N``, M = H P H^T (3, 3),
    S = S(1) (3, 3). The derivative of its log-likelihood at a = 1 and the Fisher information
    there are::

        g = (nu^T S^-1 M S^-1 nu - tr(S^-1 M)) / 2,    I = tr(S^-1 M S^-1 M) / 2

    (estimator.consistency sums them over sightings). Returns False (out NaN) when S is not
    positive definite.
    """
    rhs = np.empty((3, 4))
    for a in range(3):
        rhs[a, 0] = nu[a]
        for b in range(3):
            rhs[a, 1 + b] = m[a, b]
    if not cholesky_solve(s, rhs):
        out[0] = out[1] = math.nan
        return False
    quad = trace = trace2 = 0.0
    for a in range(3):
        trace += rhs[a, 1 + a]
        for b in range(3):
            quad += rhs[a, 0] * m[a, b] * rhs[b, 0]
            trace2 += rhs[a, 1 + b] * rhs[b, 1 + a]
    out[0] = 0.5 * (quad - trace)
    out[1] = 0.5 * trace2
    return True


@jit
def p_ht(p: FloatArray, h: FloatArray, out: FloatArray) -> None:
    """Write P H^T (P (4, 4), H (3, 4)) into out (4, 3)."""
    for a in range(4):
        for b in range(3):
            acc = 0.0
            for c in range(4):
                acc += p[a, c] * h[b, c]
            out[a, b] = acc


@jit
def scale_score_at(kind: int, x: FloatArray, p: FloatArray, model: int, direct: bool,
                   z: FloatArray, noise: FloatArray, out: FloatArray) -> bool:
    """Write :func:`scale_score` of one sighting at the prior (x, P) it updates, into out (2,).

    Linearizes as :func:`update` does (:func:`linearize`: nu, H and N in the filter's own
    measurement coordinates, so N is the sighting's covariance rotated or converted as the
    filter has it), with M = H P H^T and S = M + N. Returns False (out NaN) when the
    linearization is undefined or S not positive definite.
    """
    nu, h, n = np.empty(3), np.empty((3, 4)), np.empty((3, 3))
    if not linearize(kind, x, model, direct, z, noise, nu, h, n):
        out[0] = out[1] = math.nan
        return False
    ph_t, m, s = np.empty((4, 3)), np.empty((3, 3)), np.empty((3, 3))
    p_ht(p, h, ph_t)
    for a in range(3):
        for b in range(3):
            acc = 0.0
            for c in range(4):
                acc += h[a, c] * ph_t[c, b]
            m[a, b] = acc
            s[a, b] = n[a, b] + acc
    return scale_score(nu, s, m, out)


@jit
def correct(kind: int, x: FloatArray, k: FloatArray, nu: FloatArray) -> None:
    """Apply d = K nu (K (4, 3)) to x: IEKF ``p += R_hat d_p``, EKF ``p += d_p``; theta too."""
    d0 = k[0, 0] * nu[0] + k[0, 1] * nu[1] + k[0, 2] * nu[2]
    d1 = k[1, 0] * nu[0] + k[1, 1] * nu[1] + k[1, 2] * nu[2]
    d2 = k[2, 0] * nu[0] + k[2, 1] * nu[1] + k[2, 2] * nu[2]
    d3 = k[3, 0] * nu[0] + k[3, 1] * nu[1] + k[3, 2] * nu[2]
    if kind == IEKF_KIND:
        c_, s_ = math.cos(x[3]), math.sin(x[3])
        x[0] += c_ * d0 - s_ * d1
        x[1] += s_ * d0 + c_ * d1
        x[2] += d2
    else:
        x[0] += d0
        x[1] += d1
        x[2] += d2
    x[3] = wrap(x[3] + d3)


@jit
def update(kind: int, x: FloatArray, p: FloatArray, model: int, direct: bool, z: FloatArray,
           noise: FloatArray, gate: float, nu: FloatArray, s: FloatArray,
           k: FloatArray) -> tuple[int, float]:
    """Fuse one sighting in place (kalman.RelativeFilter.update): (outcome, NIS).

    Fills nu (3,), S (3, 3) and, when accepted, K (4, 3); x and P change only when accepted.
    """
    if not (math.isfinite(z[0]) and math.isfinite(z[1]) and math.isfinite(z[2])):
        return NON_FINITE, math.nan
    h = np.empty((3, 4))
    n = np.empty((3, 3))
    if not linearize(kind, x, model, direct, z, noise, nu, h, n):
        return UNDEFINED, math.nan
    # (1) S = H P H^T + N
    ph_t = np.empty((4, 3))
    p_ht(p, h, ph_t)
    for a in range(3):
        for b in range(3):
            acc = n[a, b]
            for c in range(4):
                acc += h[a, c] * ph_t[c, b]
            s[a, b] = acc
    # (2) one solve: S^-1 [nu, H P] by Cholesky (S = L L^T); NIS = nu^T S^-1 nu, gate
    rhs = np.empty((3, 5))
    for a in range(3):
        rhs[a, 0] = nu[a]
        for b in range(4):
            rhs[a, 1 + b] = ph_t[b, a]
    if not cholesky_solve(s, rhs):
        return SINGULAR, math.nan
    sol = rhs
    nis = nu[0] * sol[0, 0] + nu[1] * sol[1, 0] + nu[2] * sol[2, 0]
    if not math.isfinite(nis):
        return SINGULAR, nis
    if gate > 0.0 and nis > gate:
        return GATED, nis
    # (3) K = P H^T S^-1 = (S^-1 H P)^T
    for a in range(4):
        for b in range(3):
            k[a, b] = sol[b, 1 + a]
    # (4) d = K nu, applied on the estimate
    correct(kind, x, k, nu)
    # (5) Joseph form (I - K H) P (I - K H)^T + K N K^T, symmetric
    ikh = np.eye(4)
    for a in range(4):
        for b in range(4):
            ikh[a, b] -= k[a, 0] * h[0, b] + k[a, 1] * h[1, b] + k[a, 2] * h[2, b]
    joseph = np.empty((4, 4))
    abat(ikh, p, joseph)
    for a in range(4):
        for b in range(a, 4):
            acc = 0.0
            for i in range(3):
                for j in range(3):
                    acc += k[a, i] * n[i, j] * k[b, j]
            p[a, b] = joseph[a, b] + acc
            p[b, a] = p[a, b]
    return ACCEPTED, nis


@jit
def predict_steps(kind: int, x: FloatArray, p: FloatArray, dt: FloatArray, u: FloatArray,
                  q: FloatArray, q_floor: FloatArray, mode: int, density: FloatArray,
                  has_density: bool, dropout: FloatArray, has_dropout: bool,
                  states: FloatArray, covariances: FloatArray) -> None:
    """K predictions in sequence from (x, P), in place; the state after each into the outputs.

    dt (K,) are the durations (a step with dt <= 0 changes nothing); u, density and dropout
    are (K, 8), one row per step; states (K, 4) and covariances (K, 4, 4) are written; the
    other arguments are those of :func:`predict`.
    """
    for k in range(dt.shape[0]):
        if dt[k] > 0.0:
            predict(kind, x, p, u[k], dt[k], q, q_floor, mode, density[k], has_density,
                    dropout[k], has_dropout)
        states[k, :] = x
        covariances[k, :, :] = p


@jit
def predict_through_dropouts(kind: int, x: FloatArray, p: FloatArray, q: FloatArray,
                             q_floor: FloatArray, mode: int, a: int, b: int, on0: int,
                             on1: int, u: FloatArray, u_density: FloatArray,
                             variance: FloatArray) -> None:
    """Predict from stamp a to b (ns) cut at the dropout onsets inside (dropout.substeps).

    The pieces between a, the onsets strictly inside (a, b), and b, in time order (the first
    kept even when empty, the others when not); in each piece a robot whose onset is at or
    before the piece's start has a zero twist and the dropout density
    ``(variance + u^2) ((s - t_k) + (e - t_k))`` (per ns, times 1e-9) of the piece [s, e].
    Every piece's predict takes a dropout density (zero for a robot not lost), as
    RelativeFilter.predict_many with one.
    """
    m0 = on0 if a < on0 < b else b
    m1 = on1 if a < on1 < b else b
    bounds = (a, min(m0, m1), max(m0, m1), b)
    onsets = (on0, on1)
    piece_u = np.empty(8)
    dens = np.empty(8)
    for k in range(3):
        s, e = bounds[k], bounds[k + 1]
        if k > 0 and not e > s:
            continue
        for r in range(2):
            on = onsets[r]
            for c in range(4):
                i = 4 * r + c
                if on <= s:
                    sigma = variance[c] + u[i] * u[i]
                    dens[i] = sigma * ((s - on) + (e - on)) * 1e-9
                    piece_u[i] = 0.0
                else:
                    dens[i] = 0.0
                    piece_u[i] = u[i]
        dt = (e - s) * 1e-9
        if dt > 0.0:
            predict(kind, x, p, piece_u, dt, q, q_floor, mode, u_density, True, dens, True)


# --- the scheduled-gain observer (filters.scheduled) ---------------------------------------------

#: The table row (filters.scheduled.GainTable.flat): 5 axis lengths, a flag (1: the range axis
#: is ignored, position tables), each axis' values, then the entries, row-major over the axes
#: (vx, vy, w, period, range), each gain (4 x 3) | S^-1 (3 x 3) | posterior | prior (4 x 4).
TABLE_HEAD = 6
T_GAIN, T_SINV, T_POST, T_PRIOR, TABLE_ENTRY = 0, 12, 21, 37, 53
#: How far (relative) a single-valued axis' value may be from a twist, period or range.
SINGLE_AXIS_TOLERANCE = 0.1
#: How far beyond an axis' ends (relative to its span) a value counts as at the end.
EDGE_TOLERANCE = 1e-6
#: schedule_gain re-reads the table only once a coordinate has moved by more than this
#: fraction of its axis' mean spacing since the last read: the gain then differs from a fresh
#: lookup by less than that fraction of its change across a grid cell.
REUSE_FRACTION = 1e-3
#: The gain cache: valid flag | where (5) | gain (12) and S^-1 (9) read there.
CACHE_SIZE = 27


@jit
def schedule_lookup(tab: FloatArray, where: FloatArray, first: int, count: int,
                    out: FloatArray) -> bool:
    """Interpolate entries [first, first + count) of the table at where (5,), multilinearly.

    where = [vx, vy, w, period, range]; the weights are linear in vx, vy and w and in the
    square roots of the period and the range (the steady gain grows about as sqrt(T): this
    cuts the interpolation error about threefold). Returns False, out undefined, outside the
    grid: a value beyond an axis' ends (a single-valued axis: more than SINGLE_AXIS_TOLERANCE from
    its value, unless it is the ignored range axis; EDGE_TOLERANCE of the span beyond the ends
    counts as the end), or a corner without a steady state (NaN).
    GainTable.lookup is the numpy reference.
    """
    ok0, l0, t0, n0, off = _axis_point(tab, 0, TABLE_HEAD, where[0])
    ok1, l1, t1, n1, off = _axis_point(tab, 1, off, where[1])
    ok2, l2, t2, n2, off = _axis_point(tab, 2, off, where[2])
    ok3, l3, t3, n3, off = _axis_point(tab, 3, off, where[3])
    ok4, l4, t4, n4, off = _axis_point(tab, 4, off, where[4])
    if not (ok0 and ok1 and ok2 and ok3 and ok4):
        return False
    lo = (l0, l1, l2, l3, l4)
    t = (t0, t1, t2, t3, t4)
    n = (n0, n1, n2, n3, n4)
    s4 = 1
    s3 = n4
    s2 = s3 * n3
    s1 = s2 * n2
    s0 = s1 * n1
    stride = (s0, s1, s2, s3, s4)
    for e in range(count):
        out[e] = 0.0
    for c in range(32):
        weight = 1.0
        idx = 0
        for a in range(5):
            if (c >> a) & 1:
                if n[a] == 1:
                    weight = 0.0
                    break
                weight *= t[a]
                idx += (lo[a] + 1) * stride[a]
            else:
                weight *= 1.0 - t[a]
                idx += lo[a] * stride[a]
        if weight == 0.0:
            continue
        base = off + idx * TABLE_ENTRY + first
        for e in range(count):
            out[e] += weight * tab[base + e]
    for e in range(count):
        if not math.isfinite(out[e]):
            return False
    return True


@jit
def _axis_point(tab: FloatArray, a: int, off: int,
                v: float) -> tuple[bool, int, float, int, int]:
    """Locate v on axis a (its values from tab[off]), by schedule_lookup's rules.

    Returns (inside, lower index, weight of the upper point, the axis' length, the next
    axis' offset).
    """
    na = int(tab[a])
    a0 = tab[off]
    nxt = off + na
    if na == 1:
        inside = (a == 4 and tab[5] != 0.0) or abs(v - a0) <= SINGLE_AXIS_TOLERANCE * abs(a0)
        return inside, 0, 0.0, 1, nxt
    a1 = tab[off + na - 1]
    edge = EDGE_TOLERANCE * (a1 - a0)  # (a period of 0.05 s measured 0.0499999...)
    if not (a0 - edge <= v <= a1 + edge):
        return False, 0, 0.0, na, nxt
    v = min(max(v, a0), a1)
    left, right = 0, na - 1
    while right - left > 1:
        mid = (left + right) // 2
        if tab[off + mid] <= v:
            left = mid
        else:
            right = mid
    v0, v1 = tab[off + left], tab[off + left + 1]
    if a >= 3:  # period, range: in sqrt coordinates (the gain grows about as sqrt(T))
        v, v0, v1 = math.sqrt(v), math.sqrt(v0), math.sqrt(v1)
    return True, left, (v - v0) / (v1 - v0), na, nxt


@jit
def schedule_gain(tab: FloatArray, where: FloatArray, cache: FloatArray) -> bool:
    """Give the gain and S^-1 at where in cache[6:27]: the last read if still close, else read.

    Close: every coordinate within REUSE_FRACTION of its axis' mean spacing (a single-valued
    axis: of its value) of where the cache was read. Returns False outside the grid.
    """
    if cache[0] != 0.0:
        off = TABLE_HEAD
        close = True
        for a in range(5):
            na = int(tab[a])
            if na > 1:
                tol = REUSE_FRACTION * (tab[off + na - 1] - tab[off]) / (na - 1)
            elif a == 4 and tab[5] != 0.0:
                tol = math.inf
            else:
                tol = REUSE_FRACTION * abs(tab[off])
            if not abs(where[a] - cache[1 + a]) <= tol:
                close = False
                break
            off += na
        if close:
            return True
    ok = schedule_lookup(tab, where, T_GAIN, 21, cache[6:CACHE_SIZE])
    cache[0] = 1.0 if ok else 0.0
    cache[1:6] = where
    return ok


@jit
def scheduled_update(x: FloatArray, model: int, z: FloatArray, noise: FloatArray, gate: float,
                     row: FloatArray, nu: FloatArray) -> tuple[int, float]:
    """Fuse one sighting with a tabulated gain, in place on x: (outcome, NIS).

    row (21,): the interpolated gain (4 x 3) and S^-1 (3 x 3) (schedule_lookup from T_GAIN).
    The innovation is the IEKF's (:func:`linearize`'s, position or converted range-bearing,
    without H and N, which the table holds); noise is unused; NIS =
    nu^T S^-1 nu with the tabulated S; GATED leaves x as it is; else x <- x (+) K nu
    (:func:`correct`). No covariance is touched.
    """
    if not (math.isfinite(z[0]) and math.isfinite(z[1]) and math.isfinite(z[2])):
        return NON_FINITE, math.nan
    if model == RANGE_BEARING:
        y0, y1, y2 = _polar(z)
    elif model == POSITION:
        y0, y1, y2 = z[0], z[1], z[2]
    else:
        return UNDEFINED, math.nan
    _invariant_innovation(x, y0, y1, y2, math.cos(x[3]), math.sin(x[3]), nu)
    nis = 0.0
    for a in range(3):
        for b in range(3):
            nis += nu[a] * row[T_SINV + 3 * a + b] * nu[b]
    if not math.isfinite(nis):
        return SINGULAR, nis
    if gate > 0.0 and nis > gate:
        return GATED, nis
    correct(IEKF_KIND, x, row[T_GAIN:T_GAIN + 12].reshape((4, 3)), nu)
    return ACCEPTED, nis


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernels for the argument types the filters use.

    Importing this module compiles nothing: numba compiles a kernel at its first call, several
    seconds the first time on a machine and a cache load afterwards. The node calls this at
    its start (through estimator.engine.warm_up), before it takes any input, so that it never
    stalls on a first call mid-run; ``relloc warm-up`` (which ``./dev`` runs after installing)
    fills the cache once.
    """
    x, p, u, z8 = np.zeros(4), np.eye(4), np.zeros(8), np.zeros(8)
    q = np.eye(4)
    arc(u, 0, 0.01)
    predict(IEKF_KIND, x, p, u, 0.01, q, q, AUTO, z8, True, z8, True)
    nu, s, k = np.empty(3), np.empty((3, 3)), np.zeros((4, 3))
    x[0] = 1.0
    update(IEKF_KIND, x, p, RANGE_BEARING, False, np.array([1.0, 0.0, 0.0]), np.eye(3), 0.0,
           nu, s, k)
    linearize(EKF_KIND, x, POSITION, False, np.ones(3), np.eye(3), nu, np.empty((3, 4)), s)
    predict_through_dropouts(IEKF_KIND, x, p, q, q, AUTO, 0, 20, 10, 30, u, z8, np.zeros(4))
    dt, rows = np.full(2, 0.01), np.zeros((2, 8))
    predict_steps(EKF_KIND, x, p, dt, rows, q, q, FIXED, rows, False, rows, False,
                  np.empty((2, 4)), np.empty((2, 4, 4)))
    propagate_state(x, u, 0.01)
    tab = np.zeros(TABLE_HEAD + 5 + TABLE_ENTRY)
    tab[:5] = 1.0
    tab[TABLE_HEAD:TABLE_HEAD + 5] = 1.0
    out = np.empty(TABLE_ENTRY)
    schedule_lookup(tab, np.ones(5), 0, TABLE_ENTRY, out)
    schedule_gain(tab, np.ones(5), np.zeros(CACHE_SIZE))
    scheduled_update(x, POSITION, np.ones(3), np.eye(3), 0.0, out[:21], nu)
    scale_score_at(IEKF_KIND, x, p, RANGE_BEARING, False, np.array([1.0, 0.0, 0.0]), np.eye(3),
                   np.empty(2))
