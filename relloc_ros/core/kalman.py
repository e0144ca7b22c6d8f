"""What the EKF and the IEKF share: the update step, its result, and the filter interface.

Both filters keep a state estimate ``x_hat`` (4,) = [x, y, z, theta] and a covariance ``P``
(4, 4) of their own error coordinates (linear error for the EKF, invariant error for the IEKF;
each module says which). A subclass supplies the linearization of each measurement in its
error coordinates, ``(nu, H, N)`` with ``nu ~ H xi + noise``, ``noise ~ N(0, N)``, and how a
correction ``d = K nu`` moves the estimate. The update is then the same for both (written
out in core.kernels, compiled, as is the single prediction step; the many-step and batched
predictions stay in numpy, core.segments, and a test holds the two to 1e-12)::

    (1) S   = H P H^T + N                        innovation covariance
    (2) NIS = nu^T S^-1 nu                       gate: reject when NIS > threshold
    (3) K   = P H^T S^-1                         gain
    (4) d   = K nu                               correction, applied by the subclass
    (5) P   = (I - K H) P (I - K H)^T + K N K^T  Joseph form, then symmetrized
"""
from __future__ import annotations

import abc
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from relloc_ros.core import kernels, models
from relloc_ros.core.config import EstimatorConfig, MeasurementModel, ProcessNoiseMode
from relloc_ros.core.errors import MeasurementError
from relloc_ros.core.geometry import rot_z, wrap_angle

FloatArray = npt.NDArray[np.float64]

#: Passed for a density that is absent (writable: numba dispatches read-only arrays slower;
#: the kernels never write it).
_ZERO8 = np.zeros(8)
_MODE_CODES = {ProcessNoiseMode.FIXED: kernels.FIXED, ProcessNoiseMode.ODOMETRY: kernels.ODOMETRY,
               ProcessNoiseMode.AUTO: kernels.AUTO}
#: (dt, u, q, q_floor, mode, density, has_density, dropout, has_dropout) of the kernels.
_KernelRows = tuple[FloatArray, FloatArray, FloatArray, FloatArray, int, FloatArray, bool,
                    FloatArray, bool]
_MODEL_CODES = {MeasurementModel.POSITION: kernels.POSITION,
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
        self._mode_code = _MODE_CODES[config.process_noise_mode]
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

        The subclass's module docstring gives the steps; core.kernels.predict computes them.

        Args:
            dt: duration (s), >= 0.
            u: (8,) [v_l, w_l, v_i, w_i] (m/s, rad/s), each robot's body frame.
            u_density: (8,) noise density of u (variance of a twist sample times the sample
                period, (m/s)^2 s and (rad/s)^2 s), or None when the twists carry none.
            dropout_density: (8,) noise density of twists that are not measured at all (a
                robot whose odometry stopped, core.estimator), or None. Unlike u_density it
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

        The subclass's module docstring gives (nu, H, N) per model; core.kernels.linearize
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
        if not kernels.linearize(self._KIND, self._x, _MODEL_CODES[model], self._direct,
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
        # (1)-(5) in core.kernels.update; x and P change only when accepted
        nu, sm, k = np.empty(3), np.empty((3, 3)), np.zeros((4, 3))
        outcome, nis = kernels.update(self._KIND, self._x, self._p, _MODEL_CODES[model],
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
        """Run K predict steps in one call (core.kernels.predict_steps): K calls of predict.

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

    def replay_segments(self, stamps: npt.NDArray[np.int64], kinds: npt.NDArray[np.int8],
                        values: FloatArray, density: FloatArray, held: npt.NDArray[np.int64],
                        dropout: tuple[int, int, FloatArray],
                        models_of_kind: Sequence[MeasurementModel | None], own_kind: int,
                        noise_rows: FloatArray | None, reinit_after: int,
                        span: tuple[int, int, bool], slot: npt.NDArray[np.int64],
                        states: FloatArray, covariances: FloatArray,
                        status: npt.NDArray[np.int8], gains: FloatArray, nis: FloatArray,
                        tally: npt.NDArray[np.int64]) -> tuple[int, int]:
        """Step through recorded inputs: predict between sightings, fuse each with its gate.

        The filter's side of eval.replay's fast path; core.kernels.replay_segments documents
        the arguments and the result. The same kernels in the same order as predict_many over
        the odometry steps (predict_many over core.dropout.substeps where a dropout starts)
        and update on each sighting.

        Args:
            stamps: (N,) input stamps (ns).
            kinds: (N,) input kinds (int8), indices into models_of_kind.
            values: (N, 4) twists, or a sighting's 3 values then 0.
            density: (N, 4) each odometry row's noise density.
            held: (2, N) per robot, the row of its last odometry up to each row (-1: none).
            dropout: (start_ns, timeout_ns, dropout_variance (4,)) of the odometry dropouts.
            models_of_kind: per input kind, the sensor of its sightings (None: odometry).
            own_kind: the kind of the local sensor's sightings.
            noise_rows: (N, 3, 3) each sighting's covariance, or None for the config's.
            reinit_after: config.reinit_after_gated.
            span: (start, stop, update_start).
            slot: (N,) where each input's state is recorded (-1: not).
            states: (S, 4) recorded states, written.
            covariances: (S, 4, 4) recorded error covariances, written.
            status: (N,) each fused sighting's outcome, written.
            gains: (G, 4, 3) gains of the accepted own sightings, written.
            nis: (G,) their NIS, written.
            tally: (2,) [gains written, gated own sightings in a row], updated.
        """
        def _c(a: npt.NDArray[Any], dtype: type[np.generic]) -> npt.NDArray[Any]:
            # a as a C-contiguous, writable array of dtype (itself when it already is)
            return np.require(a, dtype, ['C_CONTIGUOUS', 'WRITEABLE'])
        codes = np.array([-1 if m is None else _MODEL_CODES[m] for m in models_of_kind],
                         dtype=np.int64)
        noise_of_kind = np.array([self._r_position if m is MeasurementModel.POSITION
                                  else self._r_range_bearing for m in models_of_kind])
        start, stop, update_start = span
        last_gain = self._gain.copy()  # a new array: an earlier UpdateResult shares the old
        # the kernel's argument types exactly (another type would compile anew, see warm_up)
        out = kernels.replay_segments(
            self._KIND, self._x, self._p, self._q, self._q_floor, self._mode_code,
            self._direct, self._gate, int(reinit_after), _c(stamps, np.int64),
            _c(kinds, np.int8), _c(values, np.float64), _c(density, np.float64),
            _c(held, np.int64), int(dropout[0]), int(dropout[1]), _c(dropout[2], np.float64),
            codes, int(own_kind), noise_of_kind,
            np.zeros((1, 3, 3)) if noise_rows is None else _c(noise_rows, np.float64),
            noise_rows is not None, int(start), int(stop), bool(update_start), slot, states,
            covariances, status, gains, nis, tally, last_gain)
        self._gain = last_gain
        return int(out[0]), int(out[1])

    def predict_rows(self, x: FloatArray, p: FloatArray, dt: FloatArray, u: FloatArray,
                     u_density: FloatArray | None,
                     dropout_density: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
        """One predict step from each of S starting points, without touching the filter.

        Args:
            x: (S, 4) states; p: (S, 4, 4) error covariances; dt: (S,) durations;
            u: (S, 8) inputs; u_density, dropout_density: (S, 8) or None.

        Returns:
            (states (S, 4), error covariances (S, 4, 4)) after the step; equal to copying the
            filter at each start and calling predict (what estimate_at does).
        """
        states = np.array(x, dtype=np.float64, order='C')
        covs = np.array(p, dtype=np.float64, order='C')
        kernels.predict_rows(self._KIND, states, covs,
                             *self._rows(dt, u, u_density, dropout_density))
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
        """Return (a (K,), c (K, 3)) of Phi(k, 0) for cumulative displacements (core.segments)."""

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
