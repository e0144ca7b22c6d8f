"""Extended Kalman filter for 2.5D relative localization (De Silva et al. 2014, section II-B).

State and error
    x = [x, y, z, theta]: target position in the local frame (m), relative heading (rad).
    Error: linear, true minus estimate, in the local frame:
    ``e = [p - p_hat, wrap(theta - theta_hat)]``; P is its covariance, already local.

Prediction over dt with the twists u = [v_l, w_l, v_i, w_i] held (models.propagate is exact)::

    (1) F  = d propagate / dx at x_hat = [[R(-psi_l), R(-psi_l) S(e3) R(theta_hat) d_i], [0, 1]]
             (I + A dt to first order, A = [[-w_l S(e3), S(e3) R(theta_hat) v_i], [0, 0]]:
             A depends on theta_hat, so the gains never settle)
    (2) x_hat <- propagate(x_hat, u, dt)
    (3) Qd = M Q M^T dt, M = diag(R(theta_hat), 1), the fixed density Q in the target's
             frame; or from the twists' noise: Qd = G Q_u G^T dt + M Q_floor M^T dt with
             G = df/du (models.J_f_u) and Q_u the twists' noise density
    (4) P  <- F P F^T + Qd

Updates (kalman.RelativeFilter.update does the algebra)
    position (eq. 2):        nu = y - p_hat,           H = [I3, 0],         N = R
    range-bearing (eq. 10):  nu = z - h(p_hat) (angles wrapped), H = [dh/dp, 0], N = R
    reciprocal:              nu = z - h(q_hat), q = R(theta)^T (-p),
                             H = dh/dq [-R(theta_hat)^T, -S(e3) q_hat], N = R
    correction:              x_hat <- x_hat + K nu, heading wrapped
"""
from __future__ import annotations

import numpy as np
import numpy.typing as npt

from relloc_ros.core import kernels, models, segments
from relloc_ros.core.geometry import wrap_angle
from relloc_ros.core.kalman import RelativeFilter

FloatArray = npt.NDArray[np.float64]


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
