"""Invariant EKF for 2.5D relative localization (De Silva et al. 2014, section III).

State and error
    x = [x, y, z, theta]: target position in the local frame (m), relative heading (rad), an
    element of the group SE(2) x R acting by eq. 5.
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

Prediction over dt with u = [v_l, w_l, v_i, w_i] held::

    (1) Phi from the target's arc (above)
    (2) x_hat <- propagate(x_hat, u, dt)
    (3) Qd = Q dt: the density Q enters as invariant noise (M(x) = R(theta)), so it is
        expressed in the target's frame and used as it is; or, from the twists' noise,
        Qd = T^T G Q_u G^T T dt + Q_floor dt with G = df/du at x_hat (models.J_f_u)
    (4) P <- Phi P Phi^T + Qd

Updates (kalman.RelativeFilter.update does the algebra; R_hat = R(theta_hat))
    position (eq. 2): the innovation in the invariant frame is exactly linear in xi_p::

        E = R_hat^T (y_p - p_hat) = xi_p + R_hat^T nu_p,   H = [I3, 0],  N = R_hat^T R R_hat

    range-bearing, 'converted' (the paper's): y_p = polar(z), R = J R_rb J^T, then as above.
    range-bearing, 'direct': nu = z - h(p_hat) (angles wrapped), since
    ``p = p_hat + R_hat xi_p``, ``H = [dh/dp(p_hat) R_hat, 0]``, N = R_rb.
    reciprocal (the target's sighting of the local robot, z = h(q), q = R(theta)^T (-p)):
    ``q = R(-xi_theta) (q_hat - xi_p)``, so ``H = dh/dq(q_hat) [-I3, -S(e3) q_hat]``, N = R_rb;
    the heading enters linearly through the azimuth, which is what makes it informative.
    correction d = K nu: ``p_hat <- p_hat + R_hat d_p``, ``theta_hat <- theta_hat + d_theta``
    (the paper's first-order correction).
"""
from __future__ import annotations

import numpy as np
import numpy.typing as npt

from relloc_ros.core import kernels, models, segments
from relloc_ros.core.config import EstimatorConfig, RangeBearingForm
from relloc_ros.core.geometry import arc_increment, rot_z, S_E3, wrap_angle
from relloc_ros.core.kalman import heading_frame, RelativeFilter

FloatArray = npt.NDArray[np.float64]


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
        """Phi = expm(A dt) in closed form from the target's arc over dt (module docstring)."""
        d_i, psi_i = arc_increment(u[4:8], dt)
        r = rot_z(-psi_i)
        phi = np.eye(4)
        phi[:3, :3] = r
        phi[:3, models.ITHETA] = r @ (S_E3 @ d_i)
        return phi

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
