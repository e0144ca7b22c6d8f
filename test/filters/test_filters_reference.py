"""The compiled kernels against the numpy reference filters, and the reference's mathematics.

filters.ekf and filters.iekf state each filter's predict and update in numpy; filters.kernels
computes them compiled. Here the kernels are held to the reference (not the other way round)
over random states, covariances, twists and durations, every process-noise mode with and
without the twists' and the dropout density, every measurement model, both range-bearing
forms of the IEKF, gated and accepted. The reference itself is checked against the models by
finite differences (transitions, input Jacobians, measurement Jacobians, the correction), so
that a sign error in either place shows.
"""
from __future__ import annotations

from collections.abc import Callable
import math
from types import ModuleType

import numpy as np
import numpy.typing as npt
import pytest
from relloc_ros.core import geometry, models
from relloc_ros.core.config import MeasurementModel, ProcessNoiseMode
from relloc_ros.core.errors import MeasurementError
from relloc_ros.filters import ekf, iekf, kernels
from relloc_ros.filters.kalman import ProcessNoise, UpdateResult
from shared_cases import numeric_jacobian

FloatArray = npt.NDArray[np.float64]
POS = MeasurementModel.POSITION
RB = MeasurementModel.RANGE_BEARING
REC = MeasurementModel.RECIPROCAL
FILTERS: dict[str, tuple[ModuleType, int]] = {'ekf': (ekf, kernels.EKF_KIND),
                                              'iekf': (iekf, kernels.IEKF_KIND)}
MODE_CODES = {ProcessNoiseMode.FIXED: kernels.FIXED, ProcessNoiseMode.ODOMETRY: kernels.ODOMETRY,
              ProcessNoiseMode.AUTO: kernels.AUTO}
MODEL_CODES = {POS: kernels.POSITION, RB: kernels.RANGE_BEARING, REC: kernels.RECIPROCAL}
#: (filter, model, direct): every measurement model, both IEKF range-bearing forms.
UPDATE_CASES = [('ekf', POS, False), ('ekf', RB, False), ('ekf', REC, False),
                ('iekf', POS, False), ('iekf', RB, False), ('iekf', RB, True),
                ('iekf', REC, False)]
#: The kernels and the reference agree to this (absolute and relative).
TOL = 1e-12


def noise_settings(mode: ProcessNoiseMode) -> ProcessNoise:
    """Return Q and Q_floor with every entry distinct, so that a misplaced one shows."""
    return ProcessNoise(np.diag([5e-3, 1e-3, 1e-5, 2e-2]), np.diag([1e-3, 2e-4, 3e-5, 4e-3]),
                        mode)


def random_state(rng: np.random.Generator) -> FloatArray:
    """Return a state with a horizontal range >= 0.3 m and any heading (some near +-pi)."""
    while True:
        x = np.array([*rng.normal(0.0, 3.0, 3), rng.uniform(-math.pi, math.pi)])
        if rng.uniform() < 0.1:
            x[3] = math.copysign(math.pi - rng.uniform(0.0, 1e-3), x[3])
        if math.hypot(x[0], x[1]) > 0.3:
            return x


def random_covariance(rng: np.random.Generator, scale: float = 1.0) -> FloatArray:
    """Return a random symmetric positive definite 4x4 matrix (eigenvalues >= 0.01 scale)."""
    a = rng.normal(size=(4, 4))
    p = scale * (0.3 * a @ a.T + 0.01 * np.eye(4))
    return 0.5 * (p + p.T)


def random_twists(rng: np.random.Generator) -> FloatArray:
    """Return twists (8,): some with a zero yaw rate (the arcs' series branch), some fast."""
    u = rng.normal(0.0, 0.7, 8)
    if rng.uniform() < 0.15:
        u[models.U_WL] = 0.0
    if rng.uniform() < 0.15:
        u[models.U_WI] = 0.0
    if rng.uniform() < 0.1:
        u[models.U_WI] = rng.choice([-1.0, 1.0]) * 3.0
    return u


def assert_state_close(a: FloatArray, b: FloatArray) -> None:
    """Assert positions equal to TOL, headings to TOL after wrapping the difference."""
    np.testing.assert_allclose(a[:3], b[:3], rtol=TOL, atol=TOL)
    assert abs(geometry.wrap_angle(float(a[3] - b[3]))) < TOL


def boxminus(x: FloatArray, x_hat: FloatArray) -> FloatArray:
    """Return the EKF's error of x from x_hat: [p - p_hat, wrap(theta - theta_hat)]."""
    return np.r_[x[:3] - x_hat[:3], geometry.wrap_angle(float(x[3] - x_hat[3]))]


def invariant_error(x: FloatArray, x_hat: FloatArray) -> FloatArray:
    """Return xi = x_hat^-1 x, the IEKF's error: [R_hat^T (p - p_hat), wrap(theta - theta_hat)]."""
    r = geometry.rot_z(float(x_hat[3]))
    return np.r_[r.T @ (x[:3] - x_hat[:3]), geometry.wrap_angle(float(x[3] - x_hat[3]))]


def retract(x_hat: FloatArray, xi: FloatArray) -> FloatArray:
    """Return the state whose invariant error from x_hat is xi."""
    return np.r_[x_hat[:3] + geometry.rot_z(float(x_hat[3])) @ xi[:3], x_hat[3] + xi[3]]


#: Per filter: its error of x from x_hat, and the state at error e from x_hat.
ERRORS: dict[str, tuple[Callable[[FloatArray, FloatArray], FloatArray],
                        Callable[[FloatArray, FloatArray], FloatArray]]] = {
    'ekf': (boxminus, lambda x_hat, e: x_hat + e), 'iekf': (invariant_error, retract)}


def observe(model: MeasurementModel, x: FloatArray) -> FloatArray:
    """Return the noise-free sighting of the true state x."""
    if model is RB:
        return models.range_bearing(x[:3])
    if model is REC:
        return models.range_bearing(models.reciprocal_position(x))
    return x[:3].copy()


def kernel_predict(kind: int, x: FloatArray, p: FloatArray, u: FloatArray, dt: float,
                   noise: ProcessNoise, u_density: FloatArray | None,
                   dropout_density: FloatArray | None) -> tuple[FloatArray, FloatArray]:
    """Run kernels.predict on copies of x and p."""
    x_k, p_k = x.copy(), p.copy()
    kernels.predict(kind, x_k, p_k, u, dt, noise.density, noise.floor, MODE_CODES[noise.mode],
                    np.zeros(8) if u_density is None else u_density, u_density is not None,
                    np.zeros(8) if dropout_density is None else dropout_density,
                    dropout_density is not None)
    return x_k, p_k


def kernel_update(kind: int, x: FloatArray, p: FloatArray, model: MeasurementModel,
                  direct: bool, z: FloatArray, noise: FloatArray,
                  gate: float) -> tuple[int, float, FloatArray, FloatArray, FloatArray,
                                        FloatArray, FloatArray]:
    """Run kernels.update on copies: return (outcome, nis, nu, S, K, x, P)."""
    x_k, p_k = x.copy(), p.copy()
    nu, s, k = np.empty(3), np.empty((3, 3)), np.zeros((4, 3))
    outcome, nis = kernels.update(kind, x_k, p_k, MODEL_CODES[model], direct, z, noise, gate,
                                  nu, s, k)
    return outcome, nis, nu, s, k, x_k, p_k


def reference_update(name: str, x: FloatArray, p: FloatArray, model: MeasurementModel,
                     direct: bool, z: FloatArray, noise: FloatArray,
                     gate: float) -> tuple[FloatArray, FloatArray, UpdateResult]:
    if name == 'ekf':
        return ekf.update(x, p, model, z, noise, gate)
    return iekf.update(x, p, model, z, noise, gate, direct=direct)


def reference_linearize(name: str, x: FloatArray, model: MeasurementModel, direct: bool,
                        z: FloatArray,
                        noise: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    if name == 'ekf':
        return ekf.linearize(x, model, z, noise)
    return iekf.linearize(x, model, z, noise, direct=direct)


# --- the kernels against the reference -------------------------------------------------------


@pytest.mark.parametrize('name', ['ekf', 'iekf'])
@pytest.mark.parametrize('mode', list(ProcessNoiseMode))
@pytest.mark.parametrize('with_density', [False, True])
@pytest.mark.parametrize('with_dropout', [False, True])
def test_kernel_predict_equals_the_reference(name: str, mode: ProcessNoiseMode,
                                             with_density: bool, with_dropout: bool) -> None:
    """kernels.predict against ekf.predict / iekf.predict: state and covariance to 1e-12."""
    ref, kind = FILTERS[name]
    noise = noise_settings(mode)
    rng = np.random.default_rng([11, kind, list(ProcessNoiseMode).index(mode),
                                 int(with_density), int(with_dropout)])
    fallback = 0
    for _ in range(150):
        x, p = random_state(rng), random_covariance(rng)
        u = random_twists(rng)
        dt = float(rng.choice([rng.uniform(1e-4, 0.05), rng.uniform(0.05, 1.5)]))
        dens = np.abs(rng.normal(0.0, 0.05, 8)) if with_density else None
        if dens is not None and rng.uniform() < 0.3:
            robot = int(rng.integers(0, 2))
            dens[4 * robot:4 * robot + 4] = 0.0  # one robot's block zero: auto falls back
            fallback += 1
        drop = np.abs(rng.normal(0.0, 0.2, 8)) if with_dropout else None
        x0, p0 = x.copy(), p.copy()
        x_ref, p_ref = ref.predict(x, p, u, dt, noise, dens, drop)
        np.testing.assert_array_equal(x, x0)  # the reference does not modify its inputs
        np.testing.assert_array_equal(p, p0)
        x_k, p_k = kernel_predict(kind, x, p, u, dt, noise, dens, drop)
        assert_state_close(x_k, x_ref)
        np.testing.assert_allclose(p_k, p_ref, rtol=TOL, atol=TOL)
        np.testing.assert_array_equal(p_ref, p_ref.T)
        assert np.all(np.linalg.eigvalsh(p_ref) > 0.0)
    assert fallback > 0 or not with_density


@pytest.mark.parametrize('name,model,direct', UPDATE_CASES)
@pytest.mark.parametrize('gate', [0.0, 7.81])
def test_kernel_update_equals_the_reference(name: str, model: MeasurementModel, direct: bool,
                                            gate: float) -> None:
    """kernels.update against ekf.update / iekf.update: outcome, nu, S, NIS, K, x, P.

    The truth is drawn from the covariance, and a quarter of the sightings are off by 2 m in
    range (or position), so that with the gate some are rejected; without it all pass.
    """
    ref, kind = FILTERS[name]
    _, apply_error = ERRORS[name]
    rng = np.random.default_rng([23, kind, MODEL_CODES[model], int(direct), int(gate)])
    noise = np.diag([0.01, 0.002, 0.003])
    outcomes = set()
    for _ in range(150):
        x_hat, p = random_state(rng), random_covariance(rng, 0.1)
        x_true = apply_error(x_hat, rng.multivariate_normal(np.zeros(4), p))
        z = observe(model, x_true) + rng.multivariate_normal(np.zeros(3), noise)
        if rng.uniform() < 0.25:
            z[0] += 2.0
        if model is not POS:
            z[1:] = [geometry.wrap_angle(float(a)) for a in z[1:]]
        try:
            x_ref, p_ref, res = reference_update(name, x_hat, p, model, direct, z, noise, gate)
        except MeasurementError:
            # only where the kernel finds it undefined as well (a sighting overhead)
            assert kernel_update(kind, x_hat, p, model, direct, z, noise, gate)[0] \
                == kernels.UNDEFINED
            continue
        outcome, nis, nu, s, k, x_k, p_k = kernel_update(kind, x_hat, p, model, direct, z,
                                                         noise, gate)
        outcomes.add(outcome)
        assert outcome == (kernels.ACCEPTED if res.accepted else kernels.GATED)
        assert nis == pytest.approx(res.nis, rel=TOL, abs=TOL)
        np.testing.assert_allclose(nu, res.innovation, rtol=TOL, atol=TOL)
        np.testing.assert_allclose(s, res.innovation_covariance, rtol=TOL, atol=TOL)
        np.testing.assert_allclose(k, res.gain, rtol=TOL, atol=TOL)
        assert_state_close(x_k, x_ref)
        np.testing.assert_allclose(p_k, p_ref, rtol=TOL, atol=TOL)
        np.testing.assert_array_equal(p_ref, p_ref.T)
        if not res.accepted:
            assert res.nis > gate > 0.0
            np.testing.assert_array_equal(x_ref, x_hat)
            np.testing.assert_array_equal(p_ref, p)
            np.testing.assert_array_equal(res.gain, np.zeros((4, 3)))
            np.testing.assert_array_equal(x_k, x_hat)  # the kernel leaves them too
            np.testing.assert_array_equal(p_k, p)
    expected = {kernels.ACCEPTED, kernels.GATED} if gate > 0.0 else {kernels.ACCEPTED}
    assert outcomes == expected


@pytest.mark.parametrize('name,model,direct', UPDATE_CASES)
def test_kernel_linearize_equals_the_reference(name: str, model: MeasurementModel,
                                               direct: bool) -> None:
    """kernels.linearize against ekf.linearize / iekf.linearize: (nu, H, N)."""
    _, kind = FILTERS[name]
    rng = np.random.default_rng([31, kind, MODEL_CODES[model], int(direct)])
    for _ in range(100):
        x_hat = random_state(rng)
        z = observe(model, random_state(rng))
        a = rng.normal(size=(3, 3)) * 0.05
        noise = a @ a.T + 1e-3 * np.eye(3)
        nu, h, n = np.empty(3), np.empty((3, 4)), np.empty((3, 3))
        assert kernels.linearize(kind, x_hat, MODEL_CODES[model], direct, z, noise, nu, h, n)
        nu_ref, h_ref, n_ref = reference_linearize(name, x_hat, model, direct, z, noise)
        np.testing.assert_allclose(nu, nu_ref, rtol=TOL, atol=TOL)
        np.testing.assert_allclose(h, h_ref, rtol=TOL, atol=TOL)
        np.testing.assert_allclose(n, n_ref, rtol=TOL, atol=TOL)


@pytest.mark.parametrize('name,model,direct', UPDATE_CASES)
def test_kernel_and_reference_refuse_the_same_sightings(name: str, model: MeasurementModel,
                                                        direct: bool) -> None:
    """Both refuse the same sightings: not finite, a singular S, an undefined azimuth.

    Not finite: NON_FINITE / MeasurementError; S = 0: SINGULAR, the estimate left; the target
    overhead: UNDEFINED where the model needs the azimuth at the estimate (direct
    range-bearing, reciprocal), else accepted by both.
    """
    _, kind = FILTERS[name]
    x_hat, p, noise = np.array([2.0, 1.0, 0.3, 0.4]), 0.1 * np.eye(4), 0.01 * np.eye(3)
    z = observe(model, x_hat)
    bad = z.copy()
    bad[1] = math.nan
    assert kernel_update(kind, x_hat, p, model, direct, bad, noise, 0.0)[0] == kernels.NON_FINITE
    with pytest.raises(MeasurementError):
        reference_update(name, x_hat, p, model, direct, bad, noise, 0.0)
    # a zero innovation covariance
    outcome, _, _, _, _, x_k, p_k = kernel_update(kind, x_hat, np.zeros((4, 4)), model, direct,
                                                  z, np.zeros((3, 3)), 0.0)
    assert outcome == kernels.SINGULAR
    np.testing.assert_array_equal(x_k, x_hat)
    with pytest.raises(MeasurementError):
        reference_update(name, x_hat, np.zeros((4, 4)), model, direct, z, np.zeros((3, 3)), 0.0)
    # the target overhead (reciprocal: the local robot overhead of the target)
    over = np.array([0.0, 0.0, 1.5, 0.4])
    z_over = np.array([1.5, 0.0, math.pi / 2]) if model is not POS else over[:3]
    outcome = kernel_update(kind, over, p, model, direct, z_over, noise, 0.0)[0]
    undefined = model is REC or (model is RB and (direct or name == 'ekf'))
    assert outcome == (kernels.UNDEFINED if undefined else kernels.ACCEPTED)
    if undefined:
        with pytest.raises(MeasurementError):
            reference_update(name, over, p, model, direct, z_over, noise, 0.0)
    else:
        assert reference_update(name, over, p, model, direct, z_over, noise, 0.0)[2].accepted


# --- the reference against the models (a sign error shows here) ------------------------------


def test_ekf_transition_is_the_jacobian_of_propagate() -> None:
    """F = d propagate / dx by central differences of the local error, and F depends on x."""
    rng = np.random.default_rng(41)
    for _ in range(40):
        x, u = random_state(rng), random_twists(rng)
        dt = float(rng.uniform(0.01, 1.5))
        x_next = models.propagate(x, u, dt)
        numeric = numeric_jacobian(lambda e: boxminus(models.propagate(x + e, u, dt), x_next),
                                   np.zeros(4))
        np.testing.assert_allclose(ekf.transition(x, u, dt), numeric, atol=1e-7)
    x, u = random_state(rng), np.array([0.5, 0.1, 0.0, -0.5, 0.5, -0.2, 0.1, 0.5])
    other = x + np.array([0.0, 0.0, 0.0, 1.0])
    assert np.max(np.abs(ekf.transition(x, u, 0.5) - ekf.transition(other, u, 0.5))) > 0.1


def test_iekf_transition_is_the_invariant_error_propagation_and_state_free() -> None:
    """Phi = d xi' / d xi of the exact step, the same at every estimate (invariance).

    ``xi' = propagate(x_hat)^-1 * propagate(x_hat * xi)`` differentiated numerically at several
    estimates: all equal to iekf.transition(u, dt), which takes no state.
    """
    rng = np.random.default_rng(43)
    for _ in range(15):
        u = random_twists(rng)
        dt = float(rng.uniform(0.01, 1.5))
        phi = iekf.transition(u, dt)
        estimates = [random_state(rng) for _ in range(4)]
        for x_hat in estimates:
            x_next = models.propagate(x_hat, u, dt)
            numeric = numeric_jacobian(
                lambda xi: invariant_error(models.propagate(retract(x_hat, xi), u, dt), x_next),
                np.zeros(4))
            np.testing.assert_allclose(phi, numeric, atol=1e-7)


@pytest.mark.parametrize('name', ['ekf', 'iekf'])
def test_input_jacobian_is_the_error_response_to_twist_noise(name: str) -> None:
    """G: an error w on the twists over a short dt moves the filter's error by G w dt.

    Differentiates the error of ``propagate(x, u + w, dt)`` from ``propagate(x, u, dt)`` with
    respect to w, divided by dt; G at x before the step is its limit (first order in dt).
    """
    ref, _ = FILTERS[name]
    error, _ = ERRORS[name]
    rng = np.random.default_rng(47)
    dt = 1e-5
    for _ in range(30):
        x, u = random_state(rng), random_twists(rng)
        x_next = models.propagate(x, u, dt)
        numeric = numeric_jacobian(
            lambda w: error(models.propagate(x, u + w, dt), x_next) / dt, np.zeros(8), eps=1e-4)
        np.testing.assert_allclose(ref.input_jacobian(x, u), numeric, atol=1e-3)


@pytest.mark.parametrize('name', ['ekf', 'iekf'])
def test_fixed_density_is_noise_on_the_target_twist(name: str) -> None:
    """Q in the target's frame is the twist density [0, 0, 0, 0, diag Q] through G."""
    ref, _ = FILTERS[name]
    rng = np.random.default_rng(53)
    fixed = noise_settings(ProcessNoiseMode.FIXED)
    odometry = ProcessNoise(fixed.density, np.zeros((4, 4)), ProcessNoiseMode.ODOMETRY)
    for _ in range(30):
        x, u, dt = random_state(rng), random_twists(rng), float(rng.uniform(1e-3, 1.0))
        density = np.r_[np.zeros(4), np.diag(fixed.density)]
        np.testing.assert_allclose(ref.process_noise(x, u, dt, fixed),
                                   ref.process_noise(x, u, dt, odometry, density),
                                   rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize('name', ['ekf', 'iekf'])
def test_process_noise_modes(name: str) -> None:
    """Which density each mode uses; the dropout density adds G diag(q_drop) G^T dt in all."""
    ref, _ = FILTERS[name]
    x, u, dt = np.array([4.0, -1.0, 0.2, 0.8]), np.full(8, 0.3), 0.1
    both = np.full(8, 1e-2)
    local_only = np.r_[np.full(4, 1e-2), np.zeros(4)]
    drop = np.r_[np.zeros(4), np.full(4, 0.5)]
    g = ref.input_jacobian(x, u)
    settings = {m: noise_settings(m) for m in ProcessNoiseMode}
    fixed = ref.process_noise(x, u, dt, settings[ProcessNoiseMode.FIXED])
    odo = ref.process_noise(x, u, dt, settings[ProcessNoiseMode.ODOMETRY], both)
    assert not np.allclose(fixed, odo)
    # FIXED ignores the twists' density; without one, every mode is FIXED
    for m in ProcessNoiseMode:
        np.testing.assert_array_equal(ref.process_noise(x, u, dt, settings[m]), fixed)
    np.testing.assert_array_equal(
        ref.process_noise(x, u, dt, settings[ProcessNoiseMode.FIXED], both), fixed)
    # AUTO: the twists' noise when both robots' blocks are > 0, else the fixed density
    auto = settings[ProcessNoiseMode.AUTO]
    np.testing.assert_array_equal(ref.process_noise(x, u, dt, auto, both), odo)
    np.testing.assert_array_equal(ref.process_noise(x, u, dt, auto, local_only), fixed)
    np.testing.assert_allclose(
        ref.process_noise(x, u, dt, settings[ProcessNoiseMode.ODOMETRY], local_only),
        (g * local_only) @ g.T * dt + ref.process_noise(
            x, u, dt, ProcessNoise(auto.floor, auto.floor, ProcessNoiseMode.FIXED)),
        rtol=1e-12, atol=1e-18)
    # the dropout density, in every mode
    for m, dens in [(ProcessNoiseMode.FIXED, both), (ProcessNoiseMode.ODOMETRY, both),
                    (ProcessNoiseMode.AUTO, local_only)]:
        without = ref.process_noise(x, u, dt, settings[m], dens)
        np.testing.assert_allclose(ref.process_noise(x, u, dt, settings[m], dens, drop),
                                   without + (g * drop) @ g.T * dt, rtol=1e-12, atol=1e-18)


@pytest.mark.parametrize('name,model,direct', UPDATE_CASES)
def test_reference_h_is_the_numerical_innovation_jacobian(name: str, model: MeasurementModel,
                                                          direct: bool) -> None:
    """H: the innovation as a function of the filter's error, by central differences."""
    _, apply_error = ERRORS[name]
    rng = np.random.default_rng([59, MODEL_CODES[model], int(direct), int(name == 'ekf')])
    noise = np.diag([0.01, 0.002, 0.003])
    for _ in range(20):
        x_hat = random_state(rng)

        def innovation(e: FloatArray) -> FloatArray:
            z = observe(model, apply_error(x_hat, e))
            return reference_linearize(name, x_hat, model, direct, z, noise)[0]
        nu0, h, _ = reference_linearize(name, x_hat, model, direct, observe(model, x_hat), noise)
        np.testing.assert_allclose(nu0, 0.0, atol=1e-12)
        np.testing.assert_allclose(h, numeric_jacobian(innovation, np.zeros(4)), atol=1e-6)


@pytest.mark.parametrize('name,model,direct', UPDATE_CASES)
def test_the_correction_moves_the_estimate_by_k_nu_in_the_error_coordinates(
        name: str, model: MeasurementModel, direct: bool) -> None:
    """After an accepted update the error of the new estimate from the old is d = K nu.

    The EKF adds d in the local frame; the IEKF moves p_hat by R_hat d_p (invariant frame).
    The Joseph form equals (I - K H) P for the optimal gain.
    """
    error, apply_error = ERRORS[name]
    rng = np.random.default_rng([61, MODEL_CODES[model], int(direct), int(name == 'ekf')])
    noise = np.diag([0.01, 0.002, 0.003])
    for _ in range(20):
        x_hat, p = random_state(rng), random_covariance(rng, 0.1)
        z = observe(model, apply_error(x_hat, rng.multivariate_normal(np.zeros(4), p)))
        x_new, p_new, res = reference_update(name, x_hat, p, model, direct, z, noise, 0.0)
        assert res.accepted
        np.testing.assert_allclose(error(x_new, x_hat), res.gain @ res.innovation, atol=1e-12)
        _, h, _ = reference_linearize(name, x_hat, model, direct, z, noise)
        np.testing.assert_allclose(p_new, (np.eye(4) - res.gain @ h) @ p, atol=1e-10)
        np.testing.assert_allclose(res.gain, p @ h.T @ np.linalg.inv(res.innovation_covariance),
                                   atol=1e-10)


def test_iekf_covariance_prediction_does_not_depend_on_the_state() -> None:
    """With the fixed density the IEKF's predicted P is the same at any estimate; not the EKF's."""
    rng = np.random.default_rng(67)
    noise = noise_settings(ProcessNoiseMode.FIXED)
    p, u = random_covariance(rng), np.array([0.5, 0.1, 0.0, -0.5, 0.5, -0.2, 0.1, 0.5])
    a, b = random_state(rng), random_state(rng)
    np.testing.assert_allclose(iekf.predict(a, p, u, 0.3, noise)[1],
                               iekf.predict(b, p, u, 0.3, noise)[1], rtol=1e-14, atol=1e-15)
    assert np.max(np.abs(ekf.predict(a, p, u, 0.3, noise)[1]
                         - ekf.predict(b, p, u, 0.3, noise)[1])) > 1e-3


@pytest.mark.parametrize('name', ['ekf', 'iekf'])
def test_the_classes_run_the_reference(name: str) -> None:
    """EKF / IEKF (the kernels) through a run of predicts and updates equal the reference."""
    from relloc_ros.core.config import EstimatorConfig
    from relloc_ros.estimator.timeline import make_filter
    ref, _ = FILTERS[name]
    cfg = EstimatorConfig(filter=name, range_bearing_form='direct', gate_threshold=9.0,
                          process_noise_mode='auto')
    f = make_filter(cfg)
    noise = ProcessNoise.from_config(cfg)
    rng = np.random.default_rng(71)
    truth = np.array([3.0, 1.0, 0.2, 0.4])
    f.reset(truth + np.array([0.3, -0.2, 0.0, 0.1]), np.diag([0.5, 0.5, 0.1, 0.2]))
    x, p = f.state, f.error_covariance
    for step in range(60):
        u, dens = random_twists(rng) * 0.3, np.abs(rng.normal(0.0, 1e-3, 8))
        f.predict(0.05, u, dens)
        x, p = ref.predict(x, p, u, 0.05, noise, dens)
        truth = models.propagate(truth, u, 0.05)
        model = (RB, REC)[step % 2]
        z = observe(model, truth) + rng.normal(0.0, 0.01, 3)
        res = f.update(model, z)
        r = cfg.range_bearing_noise_matrix()
        if name == 'ekf':
            x, p, res_ref = ekf.update(x, p, model, z, r, cfg.gate_threshold)
        else:
            x, p, res_ref = iekf.update(x, p, model, z, r, cfg.gate_threshold, direct=True)
        assert res.accepted == res_ref.accepted
        assert_state_close(f.state, x)
        np.testing.assert_allclose(f.error_covariance, p, rtol=1e-10, atol=TOL)
