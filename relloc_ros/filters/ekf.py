"""Extended Kalman filter for 2.5D relative localization (De Silva et al. 2014, section II-B).

Symbols
    x = [x, y, z, theta]: target position p in the local frame (m), relative heading (rad),
    in that order (models.IX, IY, IZ, ITHETA). u = [v_l, w_l, v_i, w_i] (8,): each robot's
    body velocity (m/s) and yaw rate (rad/s). ``R = R(theta_hat)``, ``T = diag(R, 1)``,
    S(e3) the skew matrix of the vertical axis, ``Delta = (d, psi)`` a robot's arc over dt
    (geometry.arc_increment). Jacobians ``J_<out>_<in>`` as in core.models.

State and error
    Error: linear, true minus estimate, in the local frame:
    ``e = [p - p_hat, wrap(theta - theta_hat)]``; P is its covariance, already local.

Prediction over dt with the twists u held (models.propagate is exact), :func:`predict`::

    (1) F  = d propagate / dx at x_hat = [[R(-psi_l), R(-psi_l) S(e3) R d_i], [0, 1]]
             (I + A dt to first order, A = [[-w_l S(e3), S(e3) R v_i], [0, 0]] (eq. 1):
             A depends on theta_hat, so the gains never settle)
    (2) x_hat <- propagate(x_hat, u, dt) = (R(-psi_l) (p_hat + R d_i - d_l),
                                            theta_hat + psi_i - psi_l)
    (3) Qd (kalman.discrete_process_noise) with G = df/du = models.J_f_u at x_hat and
        M = T, both before the step:
        Qd = T Q T^T dt, the fixed density Q in the target's frame; or from the twists'
        noise density q_u, Qd = G diag(q_u) G^T dt + T Q_floor T^T dt; and in every mode
        Qd += G diag(q_drop) G^T dt for twists not measured (dropout)
    (4) P  <- F P F^T + Qd, symmetrized

Updates, :func:`update` (:func:`linearize`, then kalman.kalman_update: S, NIS and the gate,
K, Joseph form)
    position (eq. 2):        nu = y - p_hat,           H = [I3, 0],         N = R_y
    range-bearing (eq. 10):  nu = z - h(p_hat) (angles wrapped), H = [dh/dp, 0], N = R_rb
                             (always linearized directly: the 'converted' form is the IEKF's)
    reciprocal:              nu = z - h(q_hat), q = R(theta)^T (-p),
                             H = dh/dq [-R^T, -S(e3) q_hat] (models.J_q_x), N = R_rb
    correction d = K nu:     x_hat <- x_hat + d, heading wrapped

The functions here are the reference in numpy; filters.kernels computes the same compiled and
the class :class:`EKF` runs the kernels.
"""
from __future__ import annotations

import numpy as np
import numpy.typing as npt

from relloc_ros.core import models
from relloc_ros.core.config import MeasurementModel
from relloc_ros.core.geometry import wrap_angle
from relloc_ros.filters import kernels, segments
from relloc_ros.filters.kalman import (checked_sighting, discrete_process_noise, heading_frame,
                                       kalman_update, ProcessNoise, range_bearing_innovation,
                                       RelativeFilter, UpdateResult)

FloatArray = npt.NDArray[np.float64]


def transition(x: FloatArray, u: FloatArray, dt: float) -> FloatArray:
    """Return F (4, 4) = d propagate / dx at x over dt (models.J_propagate_x); it depends on x."""
    return models.J_propagate_x(x, u, dt)


def input_jacobian(x: FloatArray, u: FloatArray) -> FloatArray:
    """Return G (4, 8) = df/du at x (models.J_f_u): the twists' noise in the local error."""
    return models.J_f_u(x, u)


def process_noise(x: FloatArray, u: FloatArray, dt: float, noise: ProcessNoise,
                  u_density: FloatArray | None = None,
                  dropout_density: FloatArray | None = None) -> FloatArray:
    """Return the discrete process noise Qd (4, 4) of a step from x, local frame (step 3).

    Args:
        x: (4,) estimate before the step.
        u: (8,) twists held over the step.
        dt: duration (s).
        noise: Q, Q_floor (target frame) and the mode.
        u_density: (8,) noise density of u, or None.
        dropout_density: (8,) density of unmeasured twists, or None (enters in every mode).
    """
    J_e_u = input_jacobian(x, u)
    J_e_w = heading_frame(float(x[models.ITHETA]))  # = J_e_u[:, 4:8]
    return discrete_process_noise(J_e_u, J_e_w, dt, noise, u_density, dropout_density)


def predict(x: FloatArray, p: FloatArray, u: FloatArray, dt: float, noise: ProcessNoise,
            u_density: FloatArray | None = None,
            dropout_density: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
    """One EKF prediction, steps (1)-(4) of the module docstring; the inputs are not modified.

    Args:
        x: (4,) estimate [x, y, z, theta] (m, rad), local frame.
        p: (4, 4) covariance of the linear error, local frame.
        u: (8,) twists [v_l, w_l, v_i, w_i] held over the step, each robot's body frame.
        dt: duration (s); dt <= 0 changes nothing (as EKF.predict).
        noise: Q, Q_floor and the mode.
        u_density: (8,) noise density of u, or None when the twists carry none.
        dropout_density: (8,) density of unmeasured twists, or None.

    Returns:
        (x (4,), P (4, 4)) after the step.
    """
    if dt <= 0.0:
        return np.array(x, dtype=np.float64), np.array(p, dtype=np.float64)
    # (1) F = d propagate / dx at x_hat, and (2) x_hat <- propagate(x_hat, u, dt)
    x_next, F = models.propagate_with_jacobian(x, u, dt)
    # (3) Qd at x_hat before the step
    qd = process_noise(x, u, dt, noise, u_density, dropout_density)
    # (4) P <- F P F^T + Qd, symmetrized
    p_next = F @ p @ F.T + qd
    return x_next, 0.5 * (p_next + p_next.T)


def linearize(x: FloatArray, model: MeasurementModel, z: FloatArray,
              noise: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Return (nu (3,), H (3, 4), N (3, 3)) of a sighting at x, in the local error.

    Args:
        x: (4,) estimate.
        model: the sensor.
        z: (3,) position (m, local frame) or [range (m), azimuth, elevation (rad)] (for
            RECIPROCAL: of the local robot, in the target's frame).
        noise: (3, 3) covariance of z.

    Raises:
        MeasurementError: range-bearing undefined at the estimate (target overhead).
    """
    H = np.zeros((3, 4))
    if model is MeasurementModel.POSITION:
        # nu = y - p_hat, H = [I3, 0]
        H[:, :3] = np.eye(3)
        return np.asarray(z[:3] - x[:3], dtype=np.float64), H, np.array(noise, np.float64)
    if model is MeasurementModel.RANGE_BEARING:
        # nu = z - h(p_hat), H = [J_rb_p(p_hat), 0]
        H[:, :3] = models.J_rb_p(x[:3])
        nu = range_bearing_innovation(z, models.range_bearing(x[:3]))
        return nu, H, np.array(noise, np.float64)
    # reciprocal: nu = z - h(q_hat), H = J_rb_p(q_hat) J_q_x, J_q_x = [-R^T, -S(e3) q_hat]
    q_hat = models.reciprocal_position(x)
    H = models.J_rb_p(q_hat) @ models.J_q_x(x)
    nu = range_bearing_innovation(z, models.range_bearing(q_hat))
    return nu, H, np.array(noise, np.float64)


def correct(x: FloatArray, d: FloatArray) -> FloatArray:
    """Return x_hat + d (4,), heading wrapped: the EKF's error is additive in the local frame."""
    out = np.asarray(x + d, dtype=np.float64)
    out[models.ITHETA] = wrap_angle(float(x[models.ITHETA] + d[models.ITHETA]))
    return out


def update(x: FloatArray, p: FloatArray, model: MeasurementModel, z: FloatArray,
           noise: FloatArray, gate: float) -> tuple[FloatArray, FloatArray, UpdateResult]:
    """Fuse one sighting, as the module docstring says; the inputs are not modified.

    Args:
        x: (4,) estimate; p: (4, 4) covariance, local frame.
        model: the sensor; z: (3,) the sighting; noise: (3, 3) its covariance.
        gate: reject when NIS > gate; gate <= 0 accepts every sighting.

    Returns:
        (x, P, result): unchanged copies of x and p when the gate rejects.

    Raises:
        MeasurementError: z not 3 finite numbers, the model undefined at the estimate, or S
            singular.
    """
    z = checked_sighting(z)
    nu, H, N = linearize(x, model, z, noise)
    # (1)-(5) S, NIS and the gate, K, d = K nu, Joseph form
    d, p_next, result = kalman_update(p, nu, H, N, gate)
    if not result.accepted:
        return np.array(x, dtype=np.float64), p_next, result
    # x_hat <- x_hat + d
    return correct(x, d), p_next, result


class EKF(RelativeFilter):
    """The paper's EKF (section II-B); see the module docstring for the equations."""

    _KIND = kernels.EKF_KIND

    @property
    def covariance(self) -> FloatArray:
        """(4, 4) covariance in the local frame (the EKF's own error coordinates)."""
        return self._p.copy()

    def reset(self, x: FloatArray, covariance_local: FloatArray) -> None:
        """Restart at x (4,) with covariance (4, 4) in the local frame."""
        self._x = np.array(x, dtype=np.float64)
        self._x[models.ITHETA] = wrap_angle(float(self._x[models.ITHETA]))
        self._set_covariance(np.array(covariance_local, dtype=np.float64))
        self._gain = np.zeros((4, 3))

    @staticmethod
    def system_matrix(x: FloatArray, u: FloatArray) -> FloatArray:
        """Return A = df/dx at (x, u); it depends on the heading estimate."""
        return models.J_f_x(x, u)

    def _composite_transition(self, x0: FloatArray, psi_l: FloatArray, d_i: FloatArray,
                              psi_i: FloatArray) -> tuple[FloatArray, FloatArray]:
        # The Jacobian at x0 of the composite map: [[R(-psi_l), R(-psi_l) S(e3) R(theta_0) d_i],
        # [0, 1]] (the product of the step Jacobians along the estimate, by the chain rule).
        del psi_i
        theta0 = np.broadcast_to(np.asarray(x0)[..., models.ITHETA], psi_l.shape)
        return -psi_l, segments.rotate(theta0, d_i)

    def _step_noises(self, before: FloatArray, u: FloatArray, u_density: FloatArray | None,
                     dt: FloatArray) -> FloatArray:
        m = segments.heading_frames(before[:, 3])
        mt = np.transpose(m, (0, 2, 1))
        q = m @ self._q @ mt * dt[:, None, None]
        odo = self._odometry_mask(u_density, dt.size)
        if np.any(odo):
            assert u_density is not None
            g = segments.input_jacobians(before[odo], u[odo])
            mo = m[odo]
            q[odo] = ((g * u_density[odo][:, None, :]) @ np.transpose(g, (0, 2, 1))
                      + mo @ self._q_floor @ mt[odo]) \
                * dt[odo, None, None]
        return np.asarray(q, dtype=np.float64)

    def local_covariances(self, states: FloatArray, error_covariances: FloatArray) -> FloatArray:
        """Return the covariances as they are: the EKF's error is already local."""
        del states
        return error_covariances
