"""The joint filter of team mode: every teammate relative to the local robot, one covariance.

State
    n targets T_0 .. T_{n-1}, each with the single-pair state x_j = [p_j (3), theta_j] of
    target j in the local robot L's frame (filters.iekf, filters.ekf), stacked:
    ``X = [x_0, ..., x_{n-1}]`` (4n,). P (4n, 4n) is the covariance of the stacked error, each
    block in its filter's coordinates: the IEKF's invariant error
    ``xi_j = [R(theta_hat_j)^T (p_j - p_hat_j), theta_j - theta_hat_j]``, or the EKF's linear
    error ``e_j = [p_j - p_hat_j, theta_j - theta_hat_j]``. With one target every function here
    is the single-pair filter's (tested to 1e-9).

Inputs
    ``u_l`` (4,) = [v_l, w_l], L's twist; ``u_t`` (n, 4), each target's twist. Noise densities
    (and dropout densities) are stacked the same way: ``q = [q_l (4), q_0 (4), ...]`` (4 + 4n,).

Prediction over dt (:func:`predict`)
    Each block moves as the single pair does, ``x_j <- propagate(x_j, [u_l, u_j], dt)``, and
    its error as the single filter's: ``Phi = blockdiag(Phi_j)`` (IEKF: the target's arc alone,
    so A is block-diagonal and free of the state; EKF: F_j at x_hat_j). The noise couples the
    blocks: L's twist moves every target's relative pose, so its noise enters every block
    through the same four numbers. With ``G`` (4n, 4 + 4n), whose block row j is the single
    filter's G_j = [G_j,l | G_j,i] (filters.iekf.input_jacobian, filters.ekf.input_jacobian)
    with G_j,l in the L columns and G_j,i in target j's columns::

        Qd = G_o diag(q) G_o^T dt + blockdiag_j(M_j Q~_j M_j^T) dt + G diag(q_drop) G^T dt

    where G_o is G with the rows of the blocks that do not take their noise from the twists
    zeroed (kalman.uses_odometry_noise of [q_l, q_j], block by block), ``Q~_j`` the noise floor
    for a block that does and the fixed density Q for one that does not, ``M_j`` the map from
    target j's frame (IEKF: I; EKF: T_j = diag(R(theta_hat_j), 1)). The off-diagonal blocks
    ``G_j,l diag(q_l) G_k,l^T dt`` are the correlation L's odometry noise leaves between two
    targets; a dropout of L's odometry couples every block the same way.

Sightings (:func:`linearize`), observer O and target T, each L or a target index
    The sighting is O's range, azimuth and elevation of T, in O's frame, z = h(q) with::

        q = R(theta_O)^T (p_T - p_O)         (p_L = 0, theta_L = 0)

    - L -> T (direct): the single filter's linearization (position, range-bearing in either
      form), in T's block;
    - T -> L (reciprocal): the single filter's reciprocal linearization, in T's block;
    - K -> T between two teammates couples blocks K and T. Writing each block's true pose
      from its estimate and error (IEKF: ``p = p_hat + R_hat xi_p``, ``theta = theta_hat +
      xi_theta``; EKF: ``p = p_hat + e_p``) and keeping the first order (with
      ``R(-a) v = v - a S(e3) v`` for a small a)::

          IEKF: dq = -xi_p,K - S(e3) q_hat xi_theta,K + R_hat_K^T R_hat_T xi_p,T
                H_K = J_rb(q_hat) [-I3, -S(e3) q_hat],  H_T = J_rb(q_hat) [R_hat_K^T R_hat_T, 0]
          EKF:  dq = -R_hat_K^T e_p,K - S(e3) q_hat e_theta,K + R_hat_K^T e_p,T
                H_K = J_rb(q_hat) [-R_hat_K^T, -S(e3) q_hat],  H_T = J_rb(q_hat) [R_hat_K^T, 0]

      with ``q_hat = R_hat_K^T (p_hat_T - p_hat_K)``. With T = L (p_T = 0) H_K is the reciprocal
      row, and with K = L H_T is the direct one: the three cases are one formula. The
      innovation is ``z - h(q_hat)`` (angles wrapped), N = R_rb; in the converted form (the
      IEKF's default for L's own sightings) it is ``polar(z) - q_hat`` with the same H without
      J_rb and ``N = J R_rb J^T``.

The update is kalman.kalman_update on the whole state (the Joseph form over 4n), and the
correction ``d = K nu`` (4n,) moves each block as its filter moves one target
(filters.iekf.correct, filters.ekf.correct).

Transport after a teammate's sighting (:func:`transport_matrix`)
    A sighting by a teammate (T -> L or K -> T) is the same for every rotation of the whole team
    about L (``p_j -> R(d) p_j``, ``theta_j -> theta_j + d`` for all j): its H annihilates that
    orbit's direction at the estimate, ``(S(e3) p_hat_j, 1)`` per block in L's frame, so the
    update keeps the information along it there. The correction moves the estimate, and the
    direction with it; left in the blocks' own coordinates, P's weak direction stays where the
    orbit was, and repeated small corrections read information on the rotation that no such
    sighting carries. In the error ``xi_j = [e_p - S(e3) p_hat_j e_theta, e_theta]`` (e the
    local-frame error) the orbit is ``(0, 1)`` at every estimate, so P is carried to the new
    estimate keeping xi's covariance: ``P <- G P G^T``, ``G = blockdiag(G_j)``, EKF
    ``G_j = A_j = [[I3, S(e3) dp_j], [0, 1]]`` with ``dp_j = p_hat_j,new - p_hat_j,old``, IEKF
    ``G_j = T_j,new^T A_j T_j,old`` (``T = diag(R(theta_hat), 1)``). L's own sightings see the
    rotation and are left as they are.

These are the reference in numpy of the team filter.
"""
from __future__ import annotations

from enum import Enum

import numpy as np
import numpy.typing as npt

from relloc_ros.core import models
from relloc_ros.core.config import MeasurementModel
from relloc_ros.core.errors import ConfigError
from relloc_ros.core.geometry import rot_z, S_E3
from relloc_ros.filters import ekf, iekf
from relloc_ros.filters.kalman import (checked_sighting, heading_frame, kalman_update,
                                       ProcessNoise, range_bearing_innovation, UpdateResult,
                                       uses_odometry_noise)

FloatArray = npt.NDArray[np.float64]

#: The local robot, as an observer or a target of a sighting (targets are 0 .. n-1).
LOCAL = -1


class Kind(Enum):
    """Which error coordinates the blocks use: the paper's invariant error, or the linear one."""

    IEKF = 'iekf'
    EKF = 'ekf'


def _states(xs: FloatArray) -> FloatArray:
    """Return the stacked state as (n, 4) rows."""
    x = np.asarray(xs, dtype=np.float64)
    if x.ndim != 1 or x.size == 0 or x.size % 4:
        raise ConfigError(f'a joint state has 4 numbers per target, got shape {x.shape}')
    return x.reshape(-1, 4)


def _pair_input(u_l: FloatArray, u_t: FloatArray, j: int) -> FloatArray:
    """Return the single pair's u (8,) = [v_l, w_l, v_j, w_j] of target j."""
    return np.concatenate([u_l, u_t[j]])


def transition(kind: Kind, xs: FloatArray, u_l: FloatArray, u_t: FloatArray,
               dt: float) -> FloatArray:
    """Return Phi (4n, 4n) = blockdiag of each target's single-filter transition over dt."""
    x = _states(xs)
    n = x.shape[0]
    phi = np.zeros((4 * n, 4 * n))
    for j in range(n):
        u = _pair_input(u_l, u_t, j)
        phi[4 * j:4 * j + 4, 4 * j:4 * j + 4] = (iekf.transition(u, dt) if kind is Kind.IEKF
                                                 else ekf.transition(x[j], u, dt))
    return phi


def input_jacobian(kind: Kind, xs: FloatArray, u_l: FloatArray,
                   u_t: FloatArray) -> FloatArray:
    """Return G (4n, 4 + 4n): block row j holds G_j's L columns at 0:4, its own at 4 + 4j."""
    x = _states(xs)
    n = x.shape[0]
    g = np.zeros((4 * n, 4 + 4 * n))
    for j in range(n):
        u = _pair_input(u_l, u_t, j)
        g_j = (iekf.input_jacobian(x[j], u) if kind is Kind.IEKF
               else ekf.input_jacobian(x[j], u))
        g[4 * j:4 * j + 4, 0:4] = g_j[:, 0:4]
        g[4 * j:4 * j + 4, 4 + 4 * j:8 + 4 * j] = g_j[:, 4:8]
    return g


def process_noise(kind: Kind, xs: FloatArray, u_l: FloatArray, u_t: FloatArray, dt: float,
                  noise: ProcessNoise, u_density: FloatArray | None = None,
                  dropout_density: FloatArray | None = None) -> FloatArray:
    """Return the joint discrete process noise Qd (4n, 4n) of a step (module docstring).

    Args:
        kind: the blocks' error coordinates.
        xs: (4n,) stacked estimate before the step.
        u_l: (4,) L's twist.
        u_t: (n, 4) the targets' twists.
        dt: duration (s).
        noise: Q, Q_floor (each target's frame) and the mode, the same for every target.
        u_density: (4 + 4n,) noise density of [u_l, u_0, ...], or None.
        dropout_density: (4 + 4n,) density of the twists not measured, or None.
    """
    x = _states(xs)
    n = x.shape[0]
    g = input_jacobian(kind, xs, u_l, u_t)
    qd = np.zeros((4 * n, 4 * n))
    g_odo = np.zeros_like(g)
    for j in range(n):
        rows = slice(4 * j, 4 * j + 4)
        pair = (None if u_density is None
                else np.concatenate([u_density[0:4], u_density[4 + 4 * j:8 + 4 * j]]))
        m = np.eye(4) if kind is Kind.IEKF else heading_frame(float(x[j, 3]))
        if uses_odometry_noise(noise.mode, pair):
            g_odo[rows] = g[rows]
            qd[rows, rows] += m @ noise.floor @ m.T * dt
        else:
            qd[rows, rows] += m @ noise.density @ m.T * dt
    if u_density is not None and np.any(g_odo):
        qd += (g_odo * u_density) @ g_odo.T * dt
    if dropout_density is not None:
        qd += (g * dropout_density) @ g.T * dt
    return np.asarray(0.5 * (qd + qd.T), dtype=np.float64)


def predict(kind: Kind, xs: FloatArray, p: FloatArray, u_l: FloatArray, u_t: FloatArray,
            dt: float, noise: ProcessNoise, u_density: FloatArray | None = None,
            dropout_density: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
    """One joint prediction; the inputs are not modified.

    Args:
        kind: the blocks' error coordinates.
        xs: (4n,) stacked estimate, L's frame.
        p: (4n, 4n) covariance of the stacked error.
        u_l: (4,) L's twist, held over the step.
        u_t: (n, 4) the targets' twists, held over the step.
        dt: duration (s); dt <= 0 changes nothing.
        noise: Q, Q_floor and the mode.
        u_density: (4 + 4n,) noise density of the twists, or None.
        dropout_density: (4 + 4n,) density of unmeasured twists, or None.

    Returns:
        (X (4n,), P (4n, 4n)) after the step.
    """
    x = _states(xs)
    u_l = np.asarray(u_l, dtype=np.float64)
    u_t = np.asarray(u_t, dtype=np.float64).reshape(x.shape[0], 4)
    if dt <= 0.0:
        return x.reshape(-1).copy(), np.array(p, dtype=np.float64)
    phi = transition(kind, xs, u_l, u_t, dt)
    qd = process_noise(kind, xs, u_l, u_t, dt, noise, u_density, dropout_density)
    nxt = np.concatenate([models.propagate(x[j], _pair_input(u_l, u_t, j), dt)
                          for j in range(x.shape[0])])
    p_next = phi @ p @ phi.T + qd
    return nxt, 0.5 * (p_next + p_next.T)


def _pose(x: FloatArray, who: int) -> tuple[FloatArray, float]:
    """Return (p, theta) of a robot in L's frame: L itself at the origin."""
    if who == LOCAL:
        return np.zeros(3), 0.0
    return x[who, :3], float(x[who, 3])


def relative_position(xs: FloatArray, observer: int, target: int) -> FloatArray:
    """Return q = R(theta_O)^T (p_T - p_O): the target in the observer's frame (m)."""
    x = _states(xs)
    p_o, th_o = _pose(x, observer)
    p_t, _ = _pose(x, target)
    return np.asarray(rot_z(th_o).T @ (p_t - p_o), dtype=np.float64)


def position_jacobian(kind: Kind, xs: FloatArray, observer: int, target: int) -> FloatArray:
    """Return dq/d(error) (3, 4n) of :func:`relative_position` (module docstring)."""
    x = _states(xs)
    n = x.shape[0]
    q = relative_position(xs, observer, target)
    r_o = rot_z(_pose(x, observer)[1])
    j = np.zeros((3, 4 * n))
    if observer != LOCAL:
        cols = slice(4 * observer, 4 * observer + 3)
        j[:, cols] = -np.eye(3) if kind is Kind.IEKF else -r_o.T
        j[:, 4 * observer + 3] = -(S_E3 @ q)
    if target != LOCAL:
        cols = slice(4 * target, 4 * target + 3)
        r_t = rot_z(float(x[target, 3]))
        j[:, cols] = r_o.T @ r_t if kind is Kind.IEKF else r_o.T
    return j


def _check_pair(n: int, observer: int, target: int) -> None:
    for who in (observer, target):
        if who != LOCAL and not 0 <= who < n:
            raise ConfigError(f'no target {who} in a joint state of {n} targets')
    if observer == target:
        raise ConfigError('a robot does not sight itself')


def linearize(kind: Kind, xs: FloatArray, observer: int, target: int, z: FloatArray,
              noise: FloatArray, model: MeasurementModel = MeasurementModel.RANGE_BEARING,
              direct: bool = True) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Return (nu (3,), H (3, 4n), N (3, 3)) of observer's sighting of target.

    Args:
        kind: the blocks' error coordinates.
        xs: (4n,) stacked estimate.
        observer: LOCAL or a target index.
        target: LOCAL or a target index, not the observer.
        z: (3,) range, azimuth, elevation of the target in the observer's frame (or, for
            L's own position sightings, the position).
        noise: (3, 3) covariance of z.
        model: L's own sightings: POSITION or RANGE_BEARING (others are range-bearing).
        direct: range-bearing linearized directly, else converted to a position first.

    Raises:
        ConfigError: an index out of range, or a robot sighting itself.
        MeasurementError: the sighting is undefined at the estimate (directly overhead).
    """
    x = _states(xs)
    n = x.shape[0]
    _check_pair(n, observer, target)
    H = np.zeros((3, 4 * n))
    if observer == LOCAL or target == LOCAL:
        # the single pair's own linearizations, in the target's block
        j = target if observer == LOCAL else observer
        pair_model = model if observer == LOCAL else MeasurementModel.RECIPROCAL
        if kind is Kind.IEKF:
            nu, h, big_n = iekf.linearize(x[j], pair_model, z, noise, direct)
        else:
            nu, h, big_n = ekf.linearize(x[j], pair_model, z, noise)
        H[:, 4 * j:4 * j + 4] = h
        return nu, H, big_n
    q_hat = relative_position(xs, observer, target)
    j_q = position_jacobian(kind, xs, observer, target)
    if direct or kind is Kind.EKF:
        # nu = z - h(q_hat), H = J_rb(q_hat) dq/dxi, N = R_rb
        nu = range_bearing_innovation(z, models.range_bearing(q_hat))
        return nu, models.J_rb_p(q_hat) @ j_q, np.array(noise, dtype=np.float64)
    # converted: nu = polar(z) - q_hat, H = dq/dxi, N = J R_rb J^T
    y, r_y = models.converted_position(z, noise)
    return y - q_hat, j_q, r_y


def correct(kind: Kind, xs: FloatArray, d: FloatArray) -> FloatArray:
    """Return the stacked estimate moved by d (4n,), block by block as its filter moves it."""
    x = _states(xs)
    fix = iekf.correct if kind is Kind.IEKF else ekf.correct
    return np.concatenate([fix(x[j], d[4 * j:4 * j + 4]) for j in range(x.shape[0])])


def transport_matrix(kind: Kind, xs_old: FloatArray, xs_new: FloatArray) -> FloatArray:
    """Return G (4n, 4n) carrying P from xs_old to xs_new (module docstring, Transport)."""
    old, new = _states(xs_old), _states(xs_new)
    n = old.shape[0]
    g = np.eye(4 * n)
    for j in range(n):
        a = np.eye(4)
        a[:3, 3] = S_E3 @ (new[j, :3] - old[j, :3])
        if kind is Kind.IEKF:
            a = heading_frame(float(new[j, 3])).T @ a @ heading_frame(float(old[j, 3]))
        g[4 * j:4 * j + 4, 4 * j:4 * j + 4] = a
    return g


def update(kind: Kind, xs: FloatArray, p: FloatArray, observer: int, target: int,
           z: FloatArray, noise: FloatArray, gate: float,
           model: MeasurementModel = MeasurementModel.RANGE_BEARING,
           direct: bool = True,
           transport: bool = True) -> tuple[FloatArray, FloatArray, UpdateResult]:
    """Fuse one sighting of the team into the joint estimate; the inputs are not modified.

    Args:
        kind: the blocks' error coordinates.
        xs: (4n,) stacked estimate.
        p: (4n, 4n) its error covariance.
        observer: LOCAL or a target index.
        target: LOCAL or a target index, not the observer.
        z: (3,) the sighting.
        noise: (3, 3) its covariance.
        gate: reject when NIS > gate; gate <= 0 accepts every sighting.
        model: L's own sightings: POSITION or RANGE_BEARING.
        direct: range-bearing linearized directly, else converted (see :func:`linearize`).
        transport: after a teammate's sighting (observer not L), carry P to the corrected
            estimate (:func:`transport_matrix`).

    Returns:
        (X, P, result): unchanged copies when the gate rejects; result.gain is (4n, 3).

    Raises:
        ConfigError: an index out of range, or a robot sighting itself.
        MeasurementError: z not 3 finite numbers, the sighting undefined at the estimate, or
            S singular.
    """
    z = checked_sighting(z)
    nu, H, big_n = linearize(kind, xs, observer, target, z, noise, model, direct)
    d, p_next, result = kalman_update(np.asarray(p, dtype=np.float64), nu, H, big_n, gate)
    if not result.accepted:
        return _states(xs).reshape(-1).copy(), p_next, result
    x_next = correct(kind, xs, d)
    if transport and observer != LOCAL:
        g = transport_matrix(kind, xs, x_next)
        p_next = g @ p_next @ g.T
        p_next = 0.5 * (p_next + p_next.T)
    return x_next, p_next, result


def local_covariance(kind: Kind, xs: FloatArray, p: FloatArray) -> FloatArray:
    """Return the covariance (4n, 4n) of the stacked state in L's frame (IEKF: T P T^T)."""
    x = _states(xs)
    if kind is Kind.EKF:
        return np.array(p, dtype=np.float64)
    t = np.zeros_like(np.asarray(p, dtype=np.float64))
    for j in range(x.shape[0]):
        t[4 * j:4 * j + 4, 4 * j:4 * j + 4] = heading_frame(float(x[j, 3]))
    out = t @ p @ t.T
    return np.asarray(0.5 * (out + out.T), dtype=np.float64)
