"""Dryden turbulence (MIL-F-8785C, low altitude): pure, seeded, one generator per vehicle.

Parameters below 1000 ft (docs/references.md; h in feet, W20 the wind at 20 ft):
    L_w = h,   L_u = L_v = h / (0.177 + 0.000823 h)^1.2
    sigma_w = 0.1 W20,   sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4
    W20 = 15 / 30 / 45 kt for light / moderate / severe.
h is clamped to the model's range, 10..1000 ft.

Shaping filters (Beard & McLain's form; Va the airspeed):
    H_u = sigma_u sqrt(2 Va / (pi L_u)) / (s + Va/L_u)
    H_v = sigma_v sqrt(3 Va / (pi L_v)) (s + Va/(sqrt(3) L_v)) / (s + Va/L_v)^2,  H_w alike.
Driven by white noise of (two-sided) intensity pi, their outputs have variance sigma^2
and the Dryden correlation functions of the spec:
    R_u(xi) = sigma_u^2 exp(-xi/L_u),   R_v(xi) = sigma_v^2 exp(-xi/L_v) (1 - xi/(2 L_v))
with xi = Va * tau the distance flown (Taylor's frozen field).

Discretisation: exact, not Euler and not a ZOH of sampled noise. Each filter is written in
a state scaled so its stationary covariance is the identity; then the step depends only
on h = Va dt / L, the distance flown in correlation lengths:
    u (first order):  z' = e^-h z + sqrt(1 - e^-2h) n,            u = sigma_u z
    v, w (double pole a = Va/L, controllable form x1' = x2, x2' = -a^2 x1 - 2a x2 + noise,
          scaled z1 = 2 a^1.5 x1, z2 = 2 a^0.5 x2):
        z' = M z + chol(I - M M^T) n,   M = e^-h [[1 + h, h], [-h, 1 - h]]
        v = sigma_v (z1 + sqrt(3) z2) / 2
(M is exp(A dt) of the continuous filter in the scaled state; tests build it the other
way, with scipy's expm and Van Loan's integral.) Because the scaled state is stationary
at any airspeed, a vehicle that speeds up or slows down changes the turbulence's time
scale, never its variance: "velocity-dependent" in the sense of the spec.

Axes (the choice this module makes, see ``to_ned``): u along the vehicle's horizontal
flight path (its air-relative course), v horizontal to its right, w down. The low-altitude
spec aligns u with the mean wind; for a formation flying into or with the mean wind the
two coincide, and tying u to the flight path keeps the longitudinal scale where the
aircraft samples the field. Each vehicle has its own independent generator: the field is
not correlated across the formation (10 m apart at L_u = 263 m it would be, strongly), so
this is the harder case for relative position keeping.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

FT_M = 0.3048
KT_MPS = 1852.0 / 3600.0
W20_KT = {"light": 15.0, "moderate": 30.0, "severe": 45.0}
H_MIN_FT, H_MAX_FT = 10.0, 1000.0
SQRT3 = math.sqrt(3.0)


@dataclass(frozen=True)
class DrydenParams:
    """Floats, or arrays of one value per vehicle."""
    sigma_u_mps: float | np.ndarray
    sigma_v_mps: float | np.ndarray
    sigma_w_mps: float | np.ndarray
    l_u_m: float | np.ndarray
    l_v_m: float | np.ndarray
    l_w_m: float | np.ndarray


def mil_f_8785c_low_altitude(alt_agl_m, severity: str) -> DrydenParams:
    """The spec's sigmas and scale lengths at a height above ground, SI units (floats, or
    arrays for an array of heights)."""
    if severity not in W20_KT:
        raise ValueError(f"severity {severity!r}: expected one of {', '.join(W20_KT)}")
    h_arr = np.clip(np.asarray(alt_agl_m, dtype=float) / FT_M, H_MIN_FT, H_MAX_FT)
    h: float | np.ndarray = float(h_arr) if h_arr.ndim == 0 else h_arr
    k = 0.177 + 0.000823 * h
    l_uv = h / k ** 1.2 * FT_M
    sigma_w = 0.1 * W20_KT[severity] * KT_MPS
    sigma_uv = sigma_w / k ** 0.4
    return DrydenParams(sigma_uv, sigma_uv, sigma_w, l_uv, l_uv, h * FT_M)


def first_order_step(h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(phi, noise gain) of the scaled first-order filter for steps of h lengths."""
    phi = np.exp(-h)
    return phi, np.sqrt(np.maximum(-np.expm1(-2.0 * h), 0.0))


def second_order_step(h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(M, L) per step, shapes (n, 2, 2): z' = M z + L n with L L^T = I - M M^T."""
    h = np.asarray(h, dtype=float)
    e = np.exp(-h)
    m = np.empty(h.shape + (2, 2))
    m[..., 0, 0] = e * (1.0 + h)
    m[..., 0, 1] = e * h
    m[..., 1, 0] = -e * h
    m[..., 1, 1] = e * (1.0 - h)
    e2 = e * e
    # I - M M^T written out; 1 - e2 via expm1 to keep the small-h digits.
    one_minus_e2 = -np.expm1(-2.0 * h)
    q11 = one_minus_e2 - e2 * (2.0 * h + 2.0 * h * h)
    q12 = e2 * 2.0 * h * h
    q22 = one_minus_e2 + e2 * (2.0 * h - 2.0 * h * h)
    l11 = np.sqrt(np.maximum(q11, 0.0))
    l21 = np.divide(q12, l11, out=np.zeros_like(q12), where=l11 > 0.0)
    l22 = np.sqrt(np.maximum(q22 - l21 * l21, 0.0))
    chol = np.zeros_like(m)
    chol[..., 0, 0] = l11
    chol[..., 1, 0] = l21
    chol[..., 1, 1] = l22
    return m, chol


class DrydenTurbulence:
    """n independent Dryden gust generators.

    ``params`` is a DrydenParams (fixed), or a severity ("light", "moderate", "severe"):
    then each ``step`` takes the spec's parameters at each vehicle's height
    (``alt_agl_m``); the scaled state is stationary at any parameters, so a change of
    height changes the gust's scale, not its state. ``step(airspeed_mps, dt_s,
    alt_agl_m)`` returns the gust now, (n, 3) as (u, v, w) in turbulence axes (module
    docstring), then advances the filters by dt_s at that airspeed. Starts in the
    stationary distribution: no warm-up transient.
    """

    def __init__(self, params: DrydenParams | str, n: int, rng: np.random.Generator):
        self.severity = params if isinstance(params, str) else None
        if isinstance(params, str):
            params = mil_f_8785c_low_altitude(np.full(n, 100.0), params)
        self.params: DrydenParams = params
        self.n = n
        self.rng = rng
        self._zu = rng.standard_normal(n)
        self._zv = rng.standard_normal((n, 2))
        self._zw = rng.standard_normal((n, 2))

    def current(self) -> np.ndarray:
        p = self.params
        out = np.empty((self.n, 3))
        out[:, 0] = p.sigma_u_mps * self._zu
        out[:, 1] = p.sigma_v_mps * 0.5 * (self._zv[:, 0] + SQRT3 * self._zv[:, 1])
        out[:, 2] = p.sigma_w_mps * 0.5 * (self._zw[:, 0] + SQRT3 * self._zw[:, 1])
        return out

    def step(self, airspeed_mps, dt_s: float, alt_agl_m=None) -> np.ndarray:
        if self.severity is not None and alt_agl_m is not None:
            self.params = mil_f_8785c_low_altitude(alt_agl_m, self.severity)
        gust = self.current()
        va = np.maximum(np.broadcast_to(np.asarray(airspeed_mps, dtype=float), (self.n,)), 0.0)
        p = self.params
        phi, g = first_order_step(va * dt_s / p.l_u_m)
        self._zu = phi * self._zu + g * self.rng.standard_normal(self.n)
        for attr, length in (("_zv", p.l_v_m), ("_zw", p.l_w_m)):
            m, chol = second_order_step(va * dt_s / length)
            z = getattr(self, attr)
            noise = self.rng.standard_normal((self.n, 2))
            setattr(self, attr, np.einsum("nij,nj->ni", m, z) + np.einsum("nij,nj->ni", chol, noise))
        return gust


def to_ned(gust_uvw: np.ndarray, course_rad: np.ndarray) -> np.ndarray:
    """Turbulence axes (u along the course, v to the right, w down) to NED."""
    c, s = np.cos(course_rad), np.sin(course_rad)
    u, v, w = gust_uvw[:, 0], gust_uvw[:, 1], gust_uvw[:, 2]
    return np.column_stack([u * c - v * s, u * s + v * c, w])
