"""6-DOF rigid-body dynamics of a fixed-wing MAV (compiled with numba).

State vector of one vehicle, ``x`` (length N_STATE):

    PN PE PD      position in the scenario's NED frame, m
    U V W         velocity over ground in body axes, m/s
    Q0 Q1 Q2 Q3   attitude quaternion, scalar first, body -> NED (messages.frames)
    P Q R         body rates, rad/s
    THRUST        propeller thrust, N (first-order motor lag)

Inputs held over a step: surfaces ``[aileron, elevator, rudder]`` in rad (already position-
and rate-limited by sitl.actuators), the thrust command in N, the wind in NED (m/s) and the
air density. Aerodynamics follow Beard & McLain, "Small Unmanned Aircraft" ch. 4 (stall
blend, induced drag); the rigid-body equations are their (3.14)-(3.17) with the Gamma
terms precomputed in sitl.airframe. Forces act at the centre of gravity; thrust along +x.

Every function here is plain arithmetic on floats and small arrays so that it compiles with
``numba.njit`` and can also be called directly from Python and tests.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from messages.frames import G_MPS2

PN, PE, PD, U, V, W, Q0, Q1, Q2, Q3, P, Q, R, THRUST = range(14)
N_STATE = 14
AILERON, ELEVATOR, RUDDER = range(3)

# Sea-level ISA (ICAO Doc 7488): troposphere lapse rate and exponent g/(R*L) - 1.
_RHO0_KGM3 = 1.225
_T0_K = 288.15
_LAPSE_KPM = 0.0065
_DENSITY_EXPONENT = 4.2558797
_MIN_AIRSPEED_MPS = 0.5  # below this the aero coefficients have no meaning


@njit(cache=True)
def isa_density(alt_amsl_m):
    """ISA troposphere density, kg/m^3; held at the limits outside -500..11000 m."""
    h = min(max(alt_amsl_m, -500.0), 11000.0)
    return _RHO0_KGM3 * (1.0 - _LAPSE_KPM * h / _T0_K) ** _DENSITY_EXPONENT


@njit(cache=True)
def dcm_body_to_ned(q0, q1, q2, q3):
    """Scalar twin of messages.frames.dcm_body_to_ned."""
    r = np.empty((3, 3))
    r[0, 0] = 1 - 2 * (q2 * q2 + q3 * q3)
    r[0, 1] = 2 * (q1 * q2 - q0 * q3)
    r[0, 2] = 2 * (q1 * q3 + q0 * q2)
    r[1, 0] = 2 * (q1 * q2 + q0 * q3)
    r[1, 1] = 1 - 2 * (q1 * q1 + q3 * q3)
    r[1, 2] = 2 * (q2 * q3 - q0 * q1)
    r[2, 0] = 2 * (q1 * q3 - q0 * q2)
    r[2, 1] = 2 * (q2 * q3 + q0 * q1)
    r[2, 2] = 1 - 2 * (q1 * q1 + q2 * q2)
    return r


@njit(cache=True)
def euler_from_quat(q0, q1, q2, q3):
    """(roll, pitch, yaw), 3-2-1, twin of messages.frames.euler_from_quat."""
    roll = math.atan2(2 * (q0 * q1 + q2 * q3), 1 - 2 * (q1 * q1 + q2 * q2))
    pitch = math.asin(min(1.0, max(-1.0, 2 * (q0 * q2 - q1 * q3))))
    yaw = math.atan2(2 * (q0 * q3 + q1 * q2), 1 - 2 * (q2 * q2 + q3 * q3))
    return roll, pitch, yaw


@njit(cache=True)
def air_data(x, wind_ned):
    """Airspeed (m/s), angle of attack and sideslip (rad) and the body air velocity."""
    rot = dcm_body_to_ned(x[Q0], x[Q1], x[Q2], x[Q3])
    # Air-relative velocity in body axes: ground velocity minus wind rotated into body.
    ur = x[U] - (rot[0, 0] * wind_ned[0] + rot[1, 0] * wind_ned[1] + rot[2, 0] * wind_ned[2])
    vr = x[V] - (rot[0, 1] * wind_ned[0] + rot[1, 1] * wind_ned[1] + rot[2, 1] * wind_ned[2])
    wr = x[W] - (rot[0, 2] * wind_ned[0] + rot[1, 2] * wind_ned[1] + rot[2, 2] * wind_ned[2])
    va = math.sqrt(ur * ur + vr * vr + wr * wr)
    alpha = math.atan2(wr, ur)
    beta = math.asin(vr / va) if va > 1e-9 else 0.0
    return va, alpha, beta


@njit(cache=True)
def lift_drag_coefficients(af, alpha):
    """C_L, C_D of the clean wing at alpha: linear lift blended into a flat plate past stall
    (Beard & McLain 4.9-4.10), so |C_L| stays bounded; drag is parasitic plus induced,
    C_L^2/(pi e AR), blending into the flat plate's 2 sin^2(alpha)."""
    m, a0 = af.stall_blend_m, af.stall_alpha0_rad
    e_minus = math.exp(-m * (alpha - a0))
    e_plus = math.exp(m * (alpha + a0))
    sigma = (1.0 + e_minus + e_plus) / ((1.0 + e_minus) * (1.0 + e_plus))
    cl_linear = af.c_l_0 + af.c_l_alpha * alpha
    sa = math.sin(alpha)
    flat_plate_cl = 2.0 * math.copysign(1.0, alpha) * sa * sa * math.cos(alpha)
    cl = (1.0 - sigma) * cl_linear + sigma * flat_plate_cl
    cd = (af.c_d_p + (1.0 - sigma) * af.k_induced * cl_linear * cl_linear
          + sigma * 2.0 * sa * sa)
    return cl, cd


@njit(cache=True)
def forces_moments(x, surfaces, wind_ned, rho, af):
    """Aerodynamic + thrust force (N) and moment (N m) in body axes, gravity excluded."""
    va, alpha, beta = air_data(x, wind_ned)
    fx, fy, fz = x[THRUST], 0.0, 0.0
    mx, my, mz = 0.0, 0.0, 0.0
    if va > _MIN_AIRSPEED_MPS:
        da, de, dr = surfaces[AILERON], surfaces[ELEVATOR], surfaces[RUDDER]
        qbar_s = 0.5 * rho * va * va * af.area_m2
        b2v = af.span_m / (2.0 * va)
        c2v = af.chord_m / (2.0 * va)
        p, q, r = x[P], x[Q], x[R]
        cl, cd = lift_drag_coefficients(af, alpha)
        cl += af.c_l_q * c2v * q + af.c_l_delta_e * de
        cd += af.c_d_q * c2v * q + af.c_d_delta_e * abs(de)
        lift, drag = qbar_s * cl, qbar_s * cd
        ca, sa = math.cos(alpha), math.sin(alpha)
        fx += -drag * ca + lift * sa
        fz += -drag * sa - lift * ca
        fy += qbar_s * (af.c_y_0 + af.c_y_beta * beta + af.c_y_p * b2v * p + af.c_y_r * b2v * r
                        + af.c_y_delta_a * da + af.c_y_delta_r * dr)
        mx = qbar_s * af.span_m * (af.c_ell_0 + af.c_ell_beta * beta + af.c_ell_p * b2v * p
                                   + af.c_ell_r * b2v * r + af.c_ell_delta_a * da
                                   + af.c_ell_delta_r * dr)
        my = qbar_s * af.chord_m * (af.c_m_0 + af.c_m_alpha * alpha + af.c_m_q * c2v * q
                                    + af.c_m_delta_e * de)
        mz = qbar_s * af.span_m * (af.c_n_0 + af.c_n_beta * beta + af.c_n_p * b2v * p
                                   + af.c_n_r * b2v * r + af.c_n_delta_a * da
                                   + af.c_n_delta_r * dr)
    return fx, fy, fz, mx, my, mz


@njit(cache=True)
def derivatives(x, surfaces, thrust_cmd_n, wind_ned, rho, af, aero_on):
    """dx/dt. ``aero_on`` False removes aerodynamics and thrust (free rigid body tests)."""
    dx = np.zeros(N_STATE)
    q0, q1, q2, q3 = x[Q0], x[Q1], x[Q2], x[Q3]
    u, v, w, p, q, r = x[U], x[V], x[W], x[P], x[Q], x[R]
    rot = dcm_body_to_ned(q0, q1, q2, q3)
    dx[PN] = rot[0, 0] * u + rot[0, 1] * v + rot[0, 2] * w
    dx[PE] = rot[1, 0] * u + rot[1, 1] * v + rot[1, 2] * w
    dx[PD] = rot[2, 0] * u + rot[2, 1] * v + rot[2, 2] * w
    if aero_on:
        fx, fy, fz, mx, my, mz = forces_moments(x, surfaces, wind_ned, rho, af)
    else:
        fx, fy, fz, mx, my, mz = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    # Gravity in body axes: R^T [0, 0, g].
    inv_m = 1.0 / af.mass_kg
    dx[U] = r * v - q * w + G_MPS2 * rot[2, 0] + fx * inv_m
    dx[V] = p * w - r * u + G_MPS2 * rot[2, 1] + fy * inv_m
    dx[W] = q * u - p * v + G_MPS2 * rot[2, 2] + fz * inv_m
    # Quaternion kinematics q_dot = 1/2 q (x) [0, p, q, r], with a constraint-restoring
    # term that pulls |q| back to 1 without changing its direction.
    k = 1.0 - (q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    dx[Q0] = 0.5 * (-q1 * p - q2 * q - q3 * r) + k * q0
    dx[Q1] = 0.5 * (q0 * p + q2 * r - q3 * q) + k * q1
    dx[Q2] = 0.5 * (q0 * q - q1 * r + q3 * p) + k * q2
    dx[Q3] = 0.5 * (q0 * r + q1 * q - q2 * p) + k * q3
    # Euler's equations with the Jxz product of inertia (Beard & McLain 3.17).
    dx[P] = af.gamma1 * p * q - af.gamma2 * q * r + af.gamma3 * mx + af.gamma4 * mz
    dx[Q] = af.gamma5 * p * r - af.gamma6 * (p * p - r * r) + my / af.iyy_kgm2
    dx[R] = af.gamma7 * p * q - af.gamma1 * q * r + af.gamma4 * mx + af.gamma8 * mz
    if aero_on:
        dx[THRUST] = (thrust_cmd_n - x[THRUST]) / af.motor_tau_s
    return dx


@njit(cache=True)
def rk4_step(x, surfaces, thrust_cmd_n, wind_ned, rho, af, dt, aero_on):
    """One classical Runge-Kutta step; inputs are held (zero-order hold) over dt."""
    k1 = derivatives(x, surfaces, thrust_cmd_n, wind_ned, rho, af, aero_on)
    k2 = derivatives(x + 0.5 * dt * k1, surfaces, thrust_cmd_n, wind_ned, rho, af, aero_on)
    k3 = derivatives(x + 0.5 * dt * k2, surfaces, thrust_cmd_n, wind_ned, rho, af, aero_on)
    k4 = derivatives(x + dt * k3, surfaces, thrust_cmd_n, wind_ned, rho, af, aero_on)
    out = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    norm = math.sqrt(out[Q0] ** 2 + out[Q1] ** 2 + out[Q2] ** 2 + out[Q3] ** 2)
    for j in range(Q0, Q3 + 1):
        out[j] /= norm
    return out


@njit(cache=True)
def specific_force_body(x, surfaces, wind_ned, rho, af):
    """What an accelerometer at the CG reads, m/s^2 (aero + thrust over mass)."""
    fx, fy, fz, _, _, _ = forces_moments(x, surfaces, wind_ned, rho, af)
    inv_m = 1.0 / af.mass_kg
    return fx * inv_m, fy * inv_m, fz * inv_m
