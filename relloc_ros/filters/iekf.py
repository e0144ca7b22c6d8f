"""Invariant EKF for 2.5D relative localization (De Silva et al. 2014, section III).

Symbols
    x = [x, y, z, theta]: target position p in the local frame (m), relative heading (rad),
    in that order (models.IX, IY, IZ, ITHETA), an element of the group SE(2) x R acting by
    eq. 5. u = [v_l, w_l, v_i, w_i] (8,): each robot's body velocity (m/s) and yaw rate
    (rad/s). ``R_hat = R(theta_hat)``, ``T = diag(R_hat, 1)``, S(e3) the skew matrix of the
    vertical axis, ``Delta = (d, psi)`` a robot's arc over dt (geometry.arc_increment).
    Jacobians ``J_<out>_<in>`` as in core.models.

State and error
    Error: invariant, true minus estimate, in the estimate's frame (the paper's eta is its
    negative; the linear model is the same)::

        xi_p = R(theta_hat)^T (p - p_hat),   xi_theta = theta - theta_hat

    i.e. ``xi = x_hat^-1 * x`` on the group. P is the covariance of xi; the local-frame
    covariance is ``P_l = T P T^T``, ``T = diag(R(theta_hat), 1)``.

Error dynamics
    With x' = Delta_l^-1 x Delta_i for both the truth and the estimate (models.propagate), the
    error obeys ``xi' = Delta_i^-1 xi Delta_i``: it depends only on the target's own motion
    (the invariants v_i, w_i), never on the state. Linearized, in continuous time::

        A = [[-w_i S(e3), S(e3) v_i], [0, 0]]

    and exactly over a step, with the target's arc Delta_i = (d_i, psi_i)::

        Phi = [[R(-psi_i), R(-psi_i) S(e3) d_i], [0, 1]]      (= expm(A dt))

Prediction over dt with u = [v_l, w_l, v_i, w_i] held, :func:`predict`::

    (1) Phi from the target's arc (above), :func:`transition`
    (2) x_hat <- propagate(x_hat, u, dt) = (R(-psi_l) (p_hat + R_hat d_i - d_l),
                                            theta_hat + psi_i - psi_l)
    (3) Qd (kalman.discrete_process_noise) with G = T^T df/du (models.J_f_u) at x_hat before
        the step and M = I: the density Q enters as invariant noise (M(x) = R(theta)), so it
        is expressed in the target's frame and used as it is, Qd = Q dt; or, from the twists'
        noise density q_u, Qd = T^T J_f_u diag(q_u) J_f_u^T T dt + Q_floor dt; and in every
        mode Qd += T^T J_f_u diag(q_drop) J_f_u^T T dt for twists not measured (dropout)
    (4) P <- Phi P Phi^T + Qd, symmetrized

Updates, :func:`update` (:func:`linearize`, then kalman.kalman_update: S, NIS and the gate,
K, Joseph form; R_hat = R(theta_hat))
    position (eq. 2): the innovation in the invariant frame is exactly linear in xi_p::

        E = R_hat^T (y_p - p_hat) = xi_p + R_hat^T nu_p,   H = [I3, 0],  N = R_hat^T R R_hat

    range-bearing, 'converted' (the paper's): y_p = polar(z), R = J R_rb J^T, then as above
    (models.converted_position).
    range-bearing, 'direct': nu = z - h(p_hat) (angles wrapped), since
    ``p = p_hat + R_hat xi_p``, ``H = [dh/dp(p_hat) R_hat, 0]``, N = R_rb.
    reciprocal (the target's sighting of the local robot, z = h(q), q = R(theta)^T (-p)):
    ``q = R(-xi_theta) (q_hat - xi_p)``, so ``H = dh/dq(q_hat) [-I3, -S(e3) q_hat]``, N = R_rb;
    the heading enters linearly through the azimuth, which is what makes it informative.
    correction d = K nu: ``p_hat <- p_hat + R_hat d_p``, ``theta_hat <- theta_hat + d_theta``
    (wrapped; the paper's first-order correction).

The functions here are the reference in numpy; filters.kernels computes the same compiled and
the class :class:`IEKF` runs the kernels.
"""
from __future__ import annotations

import numpy as np
import numpy.typing as npt

from relloc_ros.core import models
from relloc_ros.core.config import EstimatorConfig, MeasurementModel, RangeBearingForm
from relloc_ros.core.geometry import arc_increment, rot_z, S_E3, wrap_angle
from relloc_ros.filters import kernels, segments
from relloc_ros.filters.kalman import (checked_sighting, discrete_process_noise, heading_frame,
                                       kalman_update, ProcessNoise, range_bearing_innovation,
                                       RelativeFilter, UpdateResult)

FloatArray = npt.NDArray[np.float64]


def transition(u: FloatArray, dt: float) -> FloatArray:
    """Return Phi (4, 4) over dt from the target's arc alone: it does not depend on the state.

    ``Phi = [[R(-psi_i), R(-psi_i) S(e3) d_i], [0, 1]] = expm(A dt)`` (module docstring).
    """
    d_i, psi_i = arc_increment(u[4:8], dt)  # the target's twist [v_i, w_i]
    r = rot_z(-psi_i)
    Phi = np.eye(4)
    Phi[:3, :3] = r
    Phi[:3, models.ITHETA] = r @ (S_E3 @ d_i)
    return Phi


def input_jacobian(x: FloatArray, u: FloatArray) -> FloatArray:
    """Return G (4, 8) = T^T df/du at x: the twists' noise in the invariant error."""
    return heading_frame(float(x[models.ITHETA])).T @ models.J_f_u(x, u)


def process_noise(x: FloatArray, u: FloatArray, dt: float, noise: ProcessNoise,
                  u_density: FloatArray | None = None,
                  dropout_density: FloatArray | None = None) -> FloatArray:
    """Return the discrete process noise Qd (4, 4) of a step from x, invariant frame (step 3).

    Args:
        x: (4,) estimate before the step.
        u: (8,) twists held over the step.
        dt: duration (s).
        noise: Q, Q_floor (target frame) and the mode.
        u_density: (8,) noise density of u, or None.
        dropout_density: (8,) density of unmeasured twists, or None (enters in every mode).
    """
    # M = I: the target's frame is the invariant error's (= G[:, 4:8] = T^T T)
    return discrete_process_noise(input_jacobian(x, u), np.eye(4), dt, noise, u_density,
                                  dropout_density)


def predict(x: FloatArray, p: FloatArray, u: FloatArray, dt: float, noise: ProcessNoise,
            u_density: FloatArray | None = None,
            dropout_density: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
    """One IEKF prediction, steps (1)-(4) of the module docstring; the inputs are not modified.

    Args:
        x: (4,) estimate [x, y, z, theta] (m, rad), local frame.
        p: (4, 4) covariance of the invariant error xi (the estimate's frame).
        u: (8,) twists [v_l, w_l, v_i, w_i] held over the step, each robot's body frame.
        dt: duration (s); dt <= 0 changes nothing (as IEKF.predict).
        noise: Q, Q_floor and the mode.
        u_density: (8,) noise density of u, or None when the twists carry none.
        dropout_density: (8,) density of unmeasured twists, or None.

    Returns:
        (x (4,), P (4, 4)) after the step.
    """
    if dt <= 0.0:
        return np.array(x, dtype=np.float64), np.array(p, dtype=np.float64)
    # (1) Phi from the target's arc
    Phi = transition(u, dt)
    # (2) x_hat <- propagate(x_hat, u, dt)
    x_next = models.propagate(x, u, dt)
    # (3) Qd at x_hat before the step
    qd = process_noise(x, u, dt, noise, u_density, dropout_density)
    # (4) P <- Phi P Phi^T + Qd, symmetrized
    p_next = Phi @ p @ Phi.T + qd
    return x_next, 0.5 * (p_next + p_next.T)


def linearize(x: FloatArray, model: MeasurementModel, z: FloatArray, noise: FloatArray,
              direct: bool = False) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Return (nu (3,), H (3, 4), N (3, 3)) of a sighting at x, in the invariant error.

    Args:
        x: (4,) estimate.
        model: the sensor.
        z: (3,) position (m, local frame) or [range (m), azimuth, elevation (rad)] (for
            RECIPROCAL: of the local robot, in the target's frame).
        noise: (3, 3) covariance of z.
        direct: range-bearing linearized directly (RangeBearingForm.DIRECT), else converted
            to a position (the paper's); the other models do not depend on it.

    Raises:
        MeasurementError: the model is undefined at the estimate (target overhead: direct
            range-bearing and reciprocal).
    """
    r_hat = rot_z(float(x[models.ITHETA]))
    H = np.zeros((3, 4))
    if model is MeasurementModel.RECIPROCAL:
        # nu = z - h(q_hat), H = J_rb_p(q_hat) [-I3, -S(e3) q_hat]
        q_hat = models.reciprocal_position(x)
        J_q_xi = np.zeros((3, 4))
        J_q_xi[:, :3] = -np.eye(3)
        J_q_xi[:, models.ITHETA] = -(S_E3 @ q_hat)
        H = models.J_rb_p(q_hat) @ J_q_xi
        nu = range_bearing_innovation(z, models.range_bearing(q_hat))
        return nu, H, np.array(noise, np.float64)
    if model is MeasurementModel.RANGE_BEARING and direct:
        # nu = z - h(p_hat), H = [J_rb_p(p_hat) R_hat, 0]
        H[:, :3] = models.J_rb_p(x[:3]) @ r_hat
        nu = range_bearing_innovation(z, models.range_bearing(x[:3]))
        return nu, H, np.array(noise, np.float64)
    if model is MeasurementModel.RANGE_BEARING:
        # converted: y_p = polar(z), R_y = J R_rb J^T (J at the measurement)
        y, r_y = models.converted_position(z, noise)
    else:
        y, r_y = np.asarray(z[:3], dtype=np.float64), np.asarray(noise, dtype=np.float64)
    # E = R_hat^T (y - p_hat), H = [I3, 0], N = R_hat^T R_y R_hat
    H[:, :3] = np.eye(3)
    return r_hat.T @ (y - x[:3]), H, r_hat.T @ r_y @ r_hat


def correct(x: FloatArray, d: FloatArray) -> FloatArray:
    """Return the estimate moved by d (4,) in its own frame: p_hat + R_hat d_p, theta + d_theta."""
    theta = float(x[models.ITHETA])
    out = np.empty(4)
    out[:3] = x[:3] + rot_z(theta) @ d[:3]
    out[models.ITHETA] = wrap_angle(theta + float(d[models.ITHETA]))
    return out


def update(x: FloatArray, p: FloatArray, model: MeasurementModel, z: FloatArray,
           noise: FloatArray, gate: float,
           direct: bool = False) -> tuple[FloatArray, FloatArray, UpdateResult]:
    """Fuse one sighting, as the module docstring says; the inputs are not modified.

    Args:
        x: (4,) estimate; p: (4, 4) covariance of the invariant error.
        model: the sensor; z: (3,) the sighting; noise: (3, 3) its covariance.
        gate: reject when NIS > gate; gate <= 0 accepts every sighting.
        direct: the range-bearing form (see :func:`linearize`).

    Returns:
        (x, P, result): unchanged copies of x and p when the gate rejects.

    Raises:
        MeasurementError: z not 3 finite numbers, the model undefined at the estimate, or S
            singular.
    """
    z = checked_sighting(z)
    nu, H, N = linearize(x, model, z, noise, direct)
    # (1)-(5) S, NIS and the gate, K, d = K nu, Joseph form
    d, p_next, result = kalman_update(p, nu, H, N, gate)
    if not result.accepted:
        return np.array(x, dtype=np.float64), p_next, result
    # p_hat <- p_hat + R_hat d_p, theta_hat <- theta_hat + d_theta
    return correct(x, d), p_next, result


class IEKF(RelativeFilter):
    """The paper's invariant EKF (section III); see the module docstring for the equations."""

    _KIND = kernels.IEKF_KIND

    def __init__(self, config: EstimatorConfig) -> None:
        """Create the filter; the range-bearing form comes from the config."""
        self._direct = config.range_bearing_form is RangeBearingForm.DIRECT
        super().__init__(config)

    @property
    def covariance(self) -> FloatArray:
        """(4, 4) covariance in the local frame, ``T P T^T`` (exactly symmetric)."""
        t = heading_frame(float(self._x[models.ITHETA]))
        p = t @ self._p @ t.T
        return 0.5 * (p + p.T)

    def reset(self, x: FloatArray, covariance_local: FloatArray) -> None:
        """Restart at x (4,) with covariance (4, 4) in the local frame (stored as T^T P T)."""
        self._x = np.array(x, dtype=np.float64)
        self._x[models.ITHETA] = wrap_angle(float(self._x[models.ITHETA]))
        t = heading_frame(float(self._x[models.ITHETA]))
        self._set_covariance(t.T @ np.asarray(covariance_local, dtype=np.float64) @ t)
        self._gain = np.zeros((4, 3))

    @staticmethod
    def system_matrix(x: FloatArray, u: FloatArray) -> FloatArray:
        """Return A = [[-w_i S(e3), S(e3) v_i], [0, 0]]: the invariants only, x unused."""
        del x
        a = np.zeros((4, 4))
        a[:3, :3] = -u[models.U_WI] * S_E3
        a[:3, models.ITHETA] = S_E3 @ u[models.U_VI]
        return a

    @staticmethod
    def transition_matrix(u: FloatArray, dt: float) -> FloatArray:
        """Phi = expm(A dt) in closed form from the target's arc over dt (:func:`transition`)."""
        return transition(u, dt)

    def _composite_transition(self, x0: FloatArray, psi_l: FloatArray, d_i: FloatArray,
                              psi_i: FloatArray) -> tuple[FloatArray, FloatArray]:
        # Phi(k, 0) = [[R(-psi_i), R(-psi_i) S(e3) d_i], [0, 1]]: the target's composite only.
        return -psi_i, d_i

    def _step_noises(self, before: FloatArray, u: FloatArray, u_density: FloatArray | None,
                     dt: FloatArray) -> FloatArray:
        q = self._q[None, :, :] * dt[:, None, None]
        odo = self._odometry_mask(u_density, dt.size)
        if np.any(odo):
            assert u_density is not None
            g = (np.transpose(segments.heading_frames(before[odo, 3]), (0, 2, 1))
                 @ segments.input_jacobians(before[odo], u[odo]))
            q[odo] = ((g * u_density[odo][:, None, :]) @ np.transpose(g, (0, 2, 1))
                      + self._q_floor[None, :, :]) * dt[odo, None, None]
        return q

    def local_covariances(self, states: FloatArray, error_covariances: FloatArray) -> FloatArray:
        """Return T P T^T for each row (K, 4, 4), T = diag(R(theta_k), 1)."""
        t = segments.heading_frames(states[:, 3])
        p = t @ error_covariances @ np.transpose(t, (0, 2, 1))
        return np.asarray(0.5 * (p + np.transpose(p, (0, 2, 1))))
