"""sitl.turbulence: the MIL-F-8785C numbers, the exact discretisation built a second way,
and the generator's statistics against the spec's correlation functions."""
from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sl

from sitl.turbulence import (
    DrydenParams,
    DrydenTurbulence,
    mil_f_8785c_low_altitude,
    second_order_step,
    to_ned,
)

# xdist: the module-scoped run is made once, on one worker
pytestmark = pytest.mark.xdist_group("turbulence")


@pytest.mark.parametrize("severity,sigma_w,sigma_u", [("light", 0.77, 1.06),
                                                      ("moderate", 1.54, 2.13),
                                                      ("severe", 2.31, 3.19)])
def test_spec_parameters_at_100_m(severity, sigma_w, sigma_u):
    # docs/references.md, worked from the spec's formulas: at 100 m (328 ft) L_u = L_v = 263 m,
    # L_w = 100 m; sigma_w = 0.1 W20 (15/30/45 kt), sigma_u = sigma_w / 0.447^0.4.
    p = mil_f_8785c_low_altitude(100.0, severity)
    assert p.l_u_m == pytest.approx(263.0, abs=0.5) and p.l_v_m == p.l_u_m
    assert p.l_w_m == pytest.approx(100.0, abs=1e-9)
    assert p.sigma_w_mps == pytest.approx(sigma_w, abs=0.006)
    assert p.sigma_u_mps == pytest.approx(sigma_u, abs=0.006) and p.sigma_v_mps == p.sigma_u_mps


def test_height_is_clamped_to_the_low_altitude_range():
    assert mil_f_8785c_low_altitude(1.0, "light") == mil_f_8785c_low_altitude(3.048, "light")
    with pytest.raises(ValueError):
        mil_f_8785c_low_altitude(100.0, "gale")


@pytest.mark.parametrize("a,dt", [(0.057, 0.02), (0.15, 0.02), (0.3, 1.0), (2.0, 0.5)])
def test_second_order_step_is_the_exact_discretisation(a, dt):
    # The continuous filter (s + a/sqrt3)/(s + a)^2 in controllable form, unit-intensity
    # noise: exp(A dt) and Van Loan's process covariance, then the module's scaling
    # S = diag(2 a^1.5, 2 a^0.5) that makes the stationary covariance the identity.
    A = np.array([[0.0, 1.0], [-a * a, -2.0 * a]])
    B = np.array([[0.0], [1.0]])
    S = np.diag([2.0 * a ** 1.5, 2.0 * a ** 0.5])
    phi = sl.expm(A * dt)
    big = sl.expm(np.block([[-A, B @ B.T], [np.zeros((2, 2)), A.T]]) * dt)
    qd = big[2:, 2:].T @ big[:2, 2:]
    m, chol = second_order_step(np.array([a * dt]))
    np.testing.assert_allclose(m[0], S @ phi @ np.linalg.inv(S), atol=1e-12)
    np.testing.assert_allclose(chol[0] @ chol[0].T, S @ qd @ S.T, atol=1e-10)
    p = sl.solve_continuous_lyapunov(A, -B @ B.T)
    np.testing.assert_allclose(S @ p @ S.T, np.eye(2), atol=1e-10)
    # The spec's H_v gain sigma sqrt(3a/pi) (a/sqrt3, 1) on x, driven by intensity pi
    # (x scaled by sqrt(pi)), is the module's output map sigma (1/2, sqrt3/2) on z.
    c_spec = math.sqrt(3.0 * a / math.pi) * np.array([a / math.sqrt(3.0), 1.0])
    np.testing.assert_allclose(c_spec * math.sqrt(math.pi) @ np.linalg.inv(S),
                               [0.5, math.sqrt(3.0) / 2.0], atol=1e-12)


def _autocorr(x: np.ndarray, lag: int) -> float:
    """Normalised autocorrelation at one lag, pooled over columns (independent runs).
    The process has zero mean by definition; removing each run's own sample mean would
    bias every lag low by about 2 tau / T, which adds up in an integral scale."""
    return float(np.sum(x[:-lag] * x[lag:]) / np.sum(x * x) * len(x) / (len(x) - lag))


@pytest.fixture(scope="module")
def moderate_sample():
    """256 vehicles at 15 m/s for 700 s, sampled every 0.1 s (the discretisation is
    exact, so the step size does not change the statistics)."""
    params = mil_f_8785c_low_altitude(100.0, "moderate")
    gen = DrydenTurbulence(params, 256, np.random.default_rng(7))
    dt = 0.1
    out = np.array([gen.step(15.0, dt) for _ in range(7000)])    # (time, vehicle, 3)
    return params, dt, out


def test_standard_deviations_match_the_spec(moderate_sample):
    p, _, g = moderate_sample
    for axis, sigma in ((0, p.sigma_u_mps), (1, p.sigma_v_mps), (2, p.sigma_w_mps)):
        assert np.std(g[:, :, axis]) == pytest.approx(sigma, rel=0.05)
        assert abs(np.mean(g[:, :, axis])) < 0.05 * sigma


def test_correlation_follows_the_dryden_functions(moderate_sample):
    # R_u(xi)/sigma^2 = exp(-xi/L): at xi = L, 1/e = 0.368; the integral scale is L.
    # R_v(xi)/sigma^2 = exp(-xi/L) (1 - xi/(2L)): 0.184 at xi = L, zero at xi = 2L.
    p, dt, g = moderate_sample
    va = 15.0
    lag_u = round(p.l_u_m / va / dt)
    assert _autocorr(g[:, :, 0], lag_u) == pytest.approx(math.exp(-1.0), abs=0.04)
    lag_v = round(p.l_v_m / va / dt)
    assert _autocorr(g[:, :, 1], lag_v) == pytest.approx(0.5 * math.exp(-1.0), abs=0.04)
    assert abs(_autocorr(g[:, :, 1], 2 * lag_v)) < 0.04
    lag_w = round(p.l_w_m / va / dt)
    assert _autocorr(g[:, :, 2], lag_w) == pytest.approx(0.5 * math.exp(-1.0), abs=0.04)
    assert abs(_autocorr(g[:, :, 2], 2 * lag_w)) < 0.04
    # Integral scale of u from the sampled autocorrelation, in metres: L_u.
    lags = np.arange(1, 6 * lag_u, 5)
    r = np.array([_autocorr(g[:, :, 0], int(k)) for k in lags])
    scale_m = float(np.trapezoid(np.concatenate([[1.0], r]), np.concatenate([[0], lags])) * dt * va)
    assert scale_m == pytest.approx(p.l_u_m * (1 - math.exp(-6.0)), rel=0.12)


def test_faster_flight_shortens_the_time_scale_not_the_variance():
    # Frozen field: the correlation is a function of distance flown, xi = Va tau. At
    # 30 m/s the u correlation at tau = L/30 is 1/e, as it is at tau = L/15 at 15 m/s.
    p = DrydenParams(1.0, 1.0, 1.0, 100.0, 100.0, 100.0)
    gen = DrydenTurbulence(p, 256, np.random.default_rng(3))
    dt = 0.1
    g = np.array([gen.step(30.0, dt) for _ in range(3000)])
    assert _autocorr(g[:, :, 0], round(100.0 / 30.0 / dt)) == pytest.approx(math.exp(-1), abs=0.04)
    assert np.std(g[:, :, 0]) == pytest.approx(1.0, rel=0.05)


def test_seeded_and_axes():
    p = mil_f_8785c_low_altitude(100.0, "light")
    a = DrydenTurbulence(p, 3, np.random.default_rng(11))
    b = DrydenTurbulence(p, 3, np.random.default_rng(11))
    for _ in range(10):
        np.testing.assert_array_equal(a.step(15.0, 0.02), b.step(15.0, 0.02))
    # u along the course, v to its right, w down: flying east (course 90 deg), u is +E
    # and v (right of east) is +S.
    ned = to_ned(np.array([[1.0, 2.0, 3.0]]), np.array([math.pi / 2]))
    np.testing.assert_allclose(ned, [[-2.0, 1.0, 3.0]], atol=1e-12)
