"""What the EKF and the IEKF share: the update's algebra, the process noise, the interface.

Both filters keep a state estimate ``x_hat`` (4,) = [x, y, z, theta] and a covariance ``P``
(4, 4) of their own error coordinates (linear error for the EKF, invariant error for the IEKF;
each module says which). Each filter supplies the linearization of each measurement in its
error coordinates, ``(nu, H, N)`` with ``nu ~ H xi + noise``, ``noise ~ N(0, N)``, and how a
correction ``d = K nu`` moves the estimate. The update is then the same for both,
:func:`kalman_update`::

    (1) S   = H P H^T + N                        innovation covariance
    (2) NIS = nu^T S^-1 nu                       gate: reject when NIS > gate (gate <= 0: none)
    (3) K   = P H^T S^-1                         gain
    (4) d   = K nu                               correction, applied by the filter
    (5) P   = (I - K H) P (I - K H)^T + K N K^T  Joseph form, then symmetrized

So is the form of the discrete process noise over a step dt, :func:`discrete_process_noise`,
with ``G`` (4, 8) the twists' Jacobian and ``M`` (4, 4) the map from the target's frame, both
in the filter's error coordinates (each module gives its own)::

    Qd = M Q M^T dt                                fixed density Q, target frame
    Qd = G diag(q_u) G^T dt + M Q_floor M^T dt     from the twists' noise density q_u
    Qd += G diag(q_drop) G^T dt                    unmeasured twists (dropout), in every mode

the second when :func:`uses_odometry_noise` (ODOMETRY: a density is given; AUTO: both robots'
blocks of q_u have an entry > 0). ``M = G[:, 4:8]``: the fixed density is noise on the
target's own twist.

These numpy functions, with each filter module's ``predict``, ``linearize`` and ``update``,
are the reference; filters.kernels computes the same compiled (test_filters_reference.py holds
them equal to 1e-12), and RelativeFilter runs the kernels. The many-step and batched
predictions stay in numpy (filters.segments; a test holds them to the single steps).
"""
from __future__ import annotations

import abc
import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from relloc_ros.core import models
from relloc_ros.core.config import EstimatorConfig, MeasurementModel, ProcessNoiseMode
from relloc_ros.core.errors import MeasurementError
from relloc_ros.core.geometry import rot_z, wrap_angle
from relloc_ros.filters import kernels

FloatArray = npt.NDArray[np.float64]

#: Passed for a density that is absent (writable: numba dispatches read-only arrays slower;
#: the kernels never write it).
_ZERO8 = np.zeros(8)
#: The kernels' code of each process-noise mode and of each measurement model.
MODE_CODES = {ProcessNoiseMode.FIXED: kernels.FIXED, ProcessNoiseMode.ODOMETRY: kernels.ODOMETRY,
              ProcessNoiseMode.AUTO: kernels.AUTO}
#: (dt, u, q, q_floor, mode, density, has_density, dropout, has_dropout) of the kernels.
_KernelRows = tuple[FloatArray, FloatArray, FloatArray, FloatArray, int, FloatArray, bool,
                    FloatArray, bool]
MODEL_CODES = {MeasurementModel.POSITION: kernels.POSITION,
               MeasurementModel.RANGE_BEARING: kernels.RANGE_BEARING,
               MeasurementModel.RECIPROCAL: kernels.RECIPROCAL}


class UpdateResult(NamedTuple):
    """What one measurement update did.

    Attributes:
        accepted: False when the gate rejected the measurement (the estimate is unchanged).
        innovation: (m,) the innovation in the filter's measurement coordinates.
        innovation_covariance: (m, m) S.
        nis: normalized innovation squared, ``nu^T S^-1 nu`` (chi-square, m dof, if
            consistent).
        gain: (4, m) Kalman gain in the filter's error coordinates (zeros when rejected).
    """

    accepted: bool
    innovation: FloatArray
    innovation_covariance: FloatArray
    nis: float
    gain: FloatArray


class RelativeFilter(abc.ABC):
    """Common interface of the EKF and the IEKF; construct with a validated config.

    Steps write into the state and covariance arrays; ``copy.copy`` of a filter copies them,
    so the copy is an independent filter.
    """

    #: kernels.IEKF_KIND or kernels.EKF_KIND.
    _KIND: int
    #: Whether range-bearing sightings are linearized directly (the IEKF's option).
    _direct = False

    def __init__(self, config: EstimatorConfig) -> None:
        """Create the filter at ``config.initial_state`` with ``config.initial_covariance``."""
        self._config = config
        self._q = np.diag(config.process_noise)
        self._q_floor = np.diag(config.process_noise_floor)
        self._r_position = config.position_noise_matrix()
        self._r_range_bearing = config.range_bearing_noise_matrix()
        self._gate = config.gate_threshold
        self._mode = config.process_noise_mode
        self._mode_code = MODE_CODES[config.process_noise_mode]
        self._x = np.array(config.initial_state, dtype=np.float64)
        self._x[models.ITHETA] = wrap_angle(float(self._x[models.ITHETA]))
        self._p = np.zeros((4, 4))
        self._gain = np.zeros((4, 3))
        self.reset(self._x, np.diag(config.initial_covariance))

    @property
    def config(self) -> EstimatorConfig:
        """Return the configuration the filter was built with."""
        return self._config

    @property
    def state(self) -> FloatArray:
        """(4,) estimate [x, y, z, theta] in the local frame (a copy)."""
        return self._x.copy()

    @property
    def error_covariance(self) -> FloatArray:
        """(4, 4) covariance in the filter's own error coordinates (a copy)."""
        return self._p.copy()

    @property
    def gain(self) -> FloatArray:
        """(4, m) the gain of the last accepted update, in the filter's error coordinates."""
        return self._gain.copy()

    @property
    @abc.abstractmethod
    def covariance(self) -> FloatArray:
        """(4, 4) covariance of ``[p - p_hat, wrap(theta - theta_hat)]`` in the local frame."""

    @abc.abstractmethod
    def reset(self, x: FloatArray, covariance_local: FloatArray) -> None:
        """Restart at state x (4,) with covariance (4, 4) given in the local frame."""

    @staticmethod
    @abc.abstractmethod
    def system_matrix(x: FloatArray, u: FloatArray) -> FloatArray:
        """(4, 4) continuous-time A of the linearized error dynamics at (x, u)."""

    def __copy__(self) -> RelativeFilter:
        """Return an independent filter in the same state (the arrays copied)."""
        other = object.__new__(type(self))
        other.__dict__.update(self.__dict__)
        other._x, other._p, other._gain = self._x.copy(), self._p.copy(), self._gain.copy()
        return other

    def predict(self, dt: float, u: FloatArray, u_density: FloatArray | None = None,
                dropout_density: FloatArray | None = None) -> None:
        """Propagate over dt seconds with the twists u (8,) held constant.

        The subclass's module docstring gives the steps; filters.kernels.predict computes them.

        Args:
            dt: duration (s), >= 0.
            u: (8,) [v_l, w_l, v_i, w_i] (m/s, rad/s), each robot's body frame.
            u_density: (8,) noise density of u (variance of a twist sample times the sample
                period, (m/s)^2 s and (rad/s)^2 s), or None when the twists carry none.
            dropout_density: (8,) noise density of twists that are not measured at all (a
                robot whose odometry stopped, estimator.timeline), or None. Unlike u_density it
                enters in every process_noise_mode: ``Qd += G diag(dropout_density) G^T dt``.
        """
        if dt <= 0.0:
            return
        kernels.predict(self._KIND, self._x, self._p, np.asarray(u, dtype=np.float64),
                        float(dt), self._q, self._q_floor, self._mode_code,
                        _ZERO8 if u_density is None else np.asarray(u_density, np.float64),
                        u_density is not None,
                        _ZERO8 if dropout_density is None
                        else np.asarray(dropout_density, np.float64),
                        dropout_density is not None)

    def linearize(self, model: MeasurementModel, z: FloatArray,
                  noise: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Linearize a measurement at the current estimate, in the filter's error coordinates.

        The subclass's module docstring gives (nu, H, N) per model; filters.kernels.linearize
        computes them.

        Args:
            model: the sensor.
            z: (3,) the measurement.
            noise: (3, 3) its covariance.

        Returns:
            (nu, H, N): innovation (3,), Jacobian (3, 4) of the innovation with respect to
            the error, and the innovation's noise covariance (3, 3).

        Raises:
            MeasurementError: the model is undefined at the estimate (target overhead).
        """
        nu, h, n = np.empty(3), np.empty((3, 4)), np.empty((3, 3))
        if not kernels.linearize(self._KIND, self._x, MODEL_CODES[model], self._direct,
                                 np.asarray(z, dtype=np.float64),
                                 np.asarray(noise, dtype=np.float64), nu, h, n):
            raise MeasurementError('range-bearing undefined at the estimate (target overhead)')
        return nu, h, n

    def update(self, model: MeasurementModel, z: FloatArray,
               noise: FloatArray | None = None) -> UpdateResult:
        """Fuse one sighting.

        Args:
            model: which sensor produced z.
            z: (3,) relative position (m, local frame) or [range (m), azimuth, elevation (rad)]
                (for RECIPROCAL: of the local robot, in the target's frame).
            noise: (3, 3) covariance of z; None takes position_noise or measurement_noise of
                the config.

        Raises:
            MeasurementError: z is not a finite 3-vector, or the model is undefined there.
        """
        z = np.asarray(z, dtype=np.float64)
        if z.shape != (3,):
            raise MeasurementError(f'a sighting must be 3 finite numbers, got {z!r}')
        if noise is None:
            noise = (self._r_position if model is MeasurementModel.POSITION
                     else self._r_range_bearing)
        # (1)-(5) in filters.kernels.update; x and P change only when accepted
        nu, sm, k = np.empty(3), np.empty((3, 3)), np.zeros((4, 3))
        outcome, nis = kernels.update(self._KIND, self._x, self._p, MODEL_CODES[model],
                                      self._direct, z, np.asarray(noise, dtype=np.float64),
                                      self._gate, nu, sm, k)
        if outcome == kernels.NON_FINITE:
            raise MeasurementError(f'a sighting must be 3 finite numbers, got {z!r}')
        if outcome == kernels.UNDEFINED:
            raise MeasurementError('range-bearing undefined at the estimate (target overhead)')
        if outcome == kernels.SINGULAR:
            raise MeasurementError('innovation covariance is singular')
        if outcome == kernels.GATED:
            return UpdateResult(False, nu, sm, nis, k)
        self._gain = k  # a new array each update: sharing it with the result is safe
        return UpdateResult(True, nu, sm, nis, k)

    def predict_many(self, dt: FloatArray, u: FloatArray, u_density: FloatArray | None = None,
                     dropout_density: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
        """Run K predict steps in one call (filters.kernels.predict_steps): K calls of predict.

        Args:
            dt: (K,) step durations (s), >= 0.
            u: (K, 8) inputs held over each step.
            u_density: (K, 8) their noise densities, or None.
            dropout_density: (K, 8) densities of unmeasured twists (see predict), or None.

        Returns:
            (states (K, 4), error covariances (K, 4, 4)) after each step, in the filter's own
            error coordinates; the filter is left after the last step.
        """
        k = int(np.shape(dt)[0])
        states, covs = np.empty((k, 4)), np.empty((k, 4, 4))
        args = self._rows(dt, u, u_density, dropout_density)
        kernels.predict_steps(self._KIND, self._x, self._p, *args, states, covs)
        return states, covs

    def _rows(self, dt: FloatArray, u: FloatArray, u_density: FloatArray | None,
              dropout_density: FloatArray | None) -> _KernelRows:
        """Return the many-step kernels' arguments after (x, P), as C-contiguous arrays."""
        k = int(np.shape(dt)[0])
        none = np.zeros((k, 8))
        return (np.ascontiguousarray(dt, dtype=np.float64),
                np.ascontiguousarray(u, dtype=np.float64), self._q, self._q_floor,
                self._mode_code,
                none if u_density is None else np.ascontiguousarray(u_density, np.float64),
                u_density is not None,
                none if dropout_density is None
                else np.ascontiguousarray(dropout_density, np.float64),
                dropout_density is not None)

    @abc.abstractmethod
    def _composite_transition(self, x0: FloatArray, psi_l: FloatArray, d_i: FloatArray,
                              psi_i: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Return (a (K,), c (K, 3)) of Phi(k, 0) for cumulative displacements (segments)."""

    @abc.abstractmethod
    def _step_noises(self, before: FloatArray, u: FloatArray, u_density: FloatArray | None,
                     dt: FloatArray) -> FloatArray:
        """(K, 4, 4) process noise of each step, from the states at the steps' starts."""

    @abc.abstractmethod
    def local_covariances(self, states: FloatArray, error_covariances: FloatArray) -> FloatArray:
        """Convert (K, 4, 4) error covariances at states (K, 4) to the local frame."""

    def _odometry_mask(self, u_density: FloatArray | None, k: int) -> npt.NDArray[np.bool_]:
        """Per step: whether its process noise comes from the twists (as predict decides)."""
        if self._mode is ProcessNoiseMode.FIXED or u_density is None:
            return np.zeros(k, dtype=bool)
        if self._mode is ProcessNoiseMode.ODOMETRY:
            return np.ones(k, dtype=bool)
        return np.asarray(np.any(u_density[:, 0:4] > 0.0, axis=1)
                          & np.any(u_density[:, 4:8] > 0.0, axis=1))

    def _set_covariance(self, p: FloatArray) -> None:
        self._p = 0.5 * (p + p.T)


def heading_frame(theta: float) -> FloatArray:
    """``T = diag(R(theta), 1)``: maps an error in the target's frame into the local frame."""
    t = np.eye(4)
    t[:3, :3] = rot_z(theta)
    return t


class ProcessNoise(NamedTuple):
    """The process-noise settings of a prediction (config: process_noise, its floor and mode).

    Attributes:
        density: (4, 4) Q, the fixed density of the target's motion in the target's frame
            (diagonal; m^2/s for position, rad^2/s for heading).
        floor: (4, 4) Q_floor, added to the noise from the twists, target frame (diagonal).
        mode: which of the two a prediction uses (:func:`uses_odometry_noise`).
    """

    density: FloatArray
    floor: FloatArray
    mode: ProcessNoiseMode

    @classmethod
    def from_config(cls, config: EstimatorConfig) -> ProcessNoise:
        """Return the settings of config (the same matrices RelativeFilter uses)."""
        return cls(np.diag(config.process_noise), np.diag(config.process_noise_floor),
                   config.process_noise_mode)


def uses_odometry_noise(mode: ProcessNoiseMode, u_density: FloatArray | None) -> bool:
    """Whether a prediction takes its noise from the twists rather than the fixed density.

    FIXED: never. ODOMETRY: whenever a density is given. AUTO: when both robots' blocks of
    the density, ``u_density[0:4]`` (local) and ``u_density[4:8]`` (target), have an entry > 0.

    Args:
        mode: the configured mode.
        u_density: (8,) noise density of the twists, or None when they carry none.
    """
    if u_density is None or mode is ProcessNoiseMode.FIXED:
        return False
    if mode is ProcessNoiseMode.ODOMETRY:
        return True
    return bool(np.any(u_density[0:4] > 0.0) and np.any(u_density[4:8] > 0.0))


def discrete_process_noise(J_e_u: FloatArray, J_e_w: FloatArray, dt: float,
                           noise: ProcessNoise, u_density: FloatArray | None = None,
                           dropout_density: FloatArray | None = None) -> FloatArray:
    """Return the discrete process noise Qd (4, 4) of one step (module docstring).

    Args:
        J_e_u: (4, 8) G, the error's rate with respect to the twists u, in the filter's error
            coordinates, at the estimate before the step.
        J_e_w: (4, 4) M, the same for noise w on the target's motion in its own frame.
        dt: duration (s).
        noise: Q, Q_floor and the mode.
        u_density: (8,) noise density of the twists ((m/s)^2 s, (rad/s)^2 s), or None.
        dropout_density: (8,) density of twists not measured at all, or None; it enters in
            every mode.

    Returns:
        Qd, symmetric.
    """
    if uses_odometry_noise(noise.mode, u_density):
        assert u_density is not None
        # Qd = G diag(q_u) G^T dt + M Q_floor M^T dt
        qd = ((J_e_u * u_density) @ J_e_u.T + J_e_w @ noise.floor @ J_e_w.T) * dt
    else:
        # Qd = M Q M^T dt
        qd = J_e_w @ noise.density @ J_e_w.T * dt
    if dropout_density is not None:
        # Qd += G diag(q_drop) G^T dt
        qd = qd + (J_e_u * dropout_density) @ J_e_u.T * dt
    return np.asarray(0.5 * (qd + qd.T), dtype=np.float64)


def range_bearing_innovation(z: FloatArray, z_hat: FloatArray) -> FloatArray:
    """Return ``nu = z - z_hat`` of two [range, azimuth, elevation] (3,), the angles wrapped."""
    return np.array([z[models.IRANGE] - z_hat[models.IRANGE],
                     wrap_angle(float(z[models.IAZIMUTH] - z_hat[models.IAZIMUTH])),
                     wrap_angle(float(z[models.IELEVATION] - z_hat[models.IELEVATION]))])


def checked_sighting(z: FloatArray) -> FloatArray:
    """Return z as a (3,) float array.

    Raises:
        MeasurementError: z is not 3 finite numbers.
    """
    out = np.array(z, dtype=np.float64)
    if out.shape != (3,) or not np.all(np.isfinite(out)):
        raise MeasurementError(f'a sighting must be 3 finite numbers, got {z!r}')
    return out


def kalman_update(p: FloatArray, nu: FloatArray, H: FloatArray, N: FloatArray,
                  gate: float) -> tuple[FloatArray, FloatArray, UpdateResult]:
    """Run steps (1)-(5) of the module docstring, in the filter's error coordinates.

    Args:
        p: (n, n) error covariance before the update (not modified): n = 4 for one target,
            4 per target for the joint filter (filters.joint).
        nu: (m,) innovation; H: (m, n) its Jacobian with respect to the error; N: (m, m) its
            noise covariance (the filter's linearization).
        gate: reject when NIS > gate; gate <= 0 accepts every measurement.

    Returns:
        (d (n,), P (n, n), result): the correction ``d = K nu`` and the covariance after the
        update; when gated, d = 0, P a copy of p, result.accepted False and the gain zeros.

    Raises:
        MeasurementError: S is not positive definite (or not finite).
    """
    m, n = nu.shape[0], p.shape[0]
    # (1) S = H P H^T + N
    s = H @ p @ H.T + N
    try:
        np.linalg.cholesky(s)
    except np.linalg.LinAlgError as err:
        raise MeasurementError('innovation covariance is singular') from err
    # (2) NIS = nu^T S^-1 nu; the gate
    nis = float(nu @ np.linalg.solve(s, nu))
    if not math.isfinite(nis):
        raise MeasurementError('innovation covariance is singular')
    if gate > 0.0 and nis > gate:
        return np.zeros(n), p.copy(), UpdateResult(False, nu.copy(), s, nis, np.zeros((n, m)))
    # (3) K = P H^T S^-1 = (S^-1 H P)^T (S and P symmetric)
    k = np.asarray(np.linalg.solve(s, H @ p).T, dtype=np.float64)
    # (4) d = K nu
    d = k @ nu
    # (5) P = (I - K H) P (I - K H)^T + K N K^T, symmetrized
    i_kh = np.eye(n) - k @ H
    p_new = i_kh @ p @ i_kh.T + k @ N @ k.T
    return d, 0.5 * (p_new + p_new.T), UpdateResult(True, nu.copy(), s, nis, k)
