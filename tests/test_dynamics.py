"""Rigid-body checks of sitl.dynamics against physics worked out by hand."""
from __future__ import annotations

import math

import numpy as np

from messages.frames import G_MPS2, dcm_body_to_ned, euler_from_quat, quat_from_euler
from sitl import dynamics as d
from sitl.airframe import airframe_record

DT = 0.005
NO_WIND = np.zeros(3)
CENTRED = np.zeros(3)


def _free_body(pos, vel_body, quat, rates):
    x = np.zeros(d.N_STATE)
    x[d.PN:d.PD + 1] = pos
    x[d.U:d.W + 1] = vel_body
    x[d.Q0:d.Q3 + 1] = quat
    x[d.P:d.R + 1] = rates
    return x


def _run_free(x, af_rec, seconds, dt=DT):
    for _ in range(int(round(seconds / dt))):
        x = d.rk4_step(x, CENTRED, 0.0, NO_WIND, 1.225, af_rec, dt, False)
    return x


def test_free_fall_is_exactly_g(airframe):
    # Dropped from rest with aero and thrust off: d = g t^2 / 2, v = g t (RK4 is exact
    # for constant acceleration).
    rec = airframe_record(airframe)[0]
    x = _run_free(_free_body([0, 0, -1000.0], [0, 0, 0], [1, 0, 0, 0], [0, 0, 0]), rec, 10.0)
    assert abs(x[d.PD] - (-1000.0 + 0.5 * G_MPS2 * 100.0)) < 1e-9
    assert abs(x[d.W] - G_MPS2 * 10.0) < 1e-10
    assert abs(x[d.PN]) < 1e-12 and abs(x[d.PE]) < 1e-12


def test_tumbling_body_centre_of_mass_still_falls_at_g(airframe):
    # A spinning body's CG falls as a point mass: NED velocity g t, whatever the rotation.
    rec = airframe_record(airframe)[0]
    q = quat_from_euler(0.3, -0.2, 1.0)
    v_body = dcm_body_to_ned(q).T @ np.array([5.0, -2.0, 1.0])
    x = _run_free(_free_body([0, 0, 0], v_body, q, [2.0, -1.0, 3.0]), rec, 5.0)
    v_ned = dcm_body_to_ned(x[d.Q0:d.Q3 + 1]) @ x[d.U:d.W + 1]
    np.testing.assert_allclose(v_ned, [5.0, -2.0, 1.0 + G_MPS2 * 5.0], atol=1e-7)
    np.testing.assert_allclose(x[d.PN:d.PD + 1], [25.0, -10.0, 5.0 + 0.5 * G_MPS2 * 25.0],
                               atol=1e-7)


def test_torque_free_spin_conserves_angular_momentum_with_ixz(airframe):
    # H = R(q) J w is constant in NED for a torque-free body; J built here from the
    # paper's numbers, including the product of inertia Ixz = 2.1e-4 kg m^2.
    rec = airframe_record(airframe)[0]
    inertia = np.array([[0.002, 0.0, -2.1e-4], [0.0, 0.008, 0.0], [-2.1e-4, 0.0, 0.01]])
    x0 = _free_body([0, 0, 0], [0, 0, 0], quat_from_euler(0.1, 0.2, 0.3), [3.0, 1.0, -2.0])
    h0 = dcm_body_to_ned(x0[d.Q0:d.Q3 + 1]) @ inertia @ x0[d.P:d.R + 1]
    e0 = 0.5 * x0[d.P:d.R + 1] @ inertia @ x0[d.P:d.R + 1]
    x = _run_free(x0, rec, 10.0)
    w = x[d.P:d.R + 1]
    h = dcm_body_to_ned(x[d.Q0:d.Q3 + 1]) @ inertia @ w
    assert np.linalg.norm(h - h0) / np.linalg.norm(h0) < 1e-9
    assert abs(0.5 * w @ inertia @ w - e0) / e0 < 1e-9
    # ...and the spin really is not about a principal axis (so the test has teeth).
    assert np.linalg.norm(w - x0[d.P:d.R + 1]) > 0.1


def test_kernel_frames_match_the_shared_conventions():
    for roll, pitch, yaw in [(0.1, -0.4, 2.5), (-1.2, 0.7, -3.0), (0.0, 0.0, 0.0)]:
        q = quat_from_euler(roll, pitch, yaw)
        np.testing.assert_allclose(d.dcm_body_to_ned(*q), dcm_body_to_ned(q), atol=1e-15)
        np.testing.assert_allclose(d.euler_from_quat(*q), (roll, pitch, yaw), atol=1e-12)
        np.testing.assert_allclose(euler_from_quat(q), (roll, pitch, yaw), atol=1e-12)
    # Body x of a 90 deg yaw points east; body z of a level body points down.
    r = dcm_body_to_ned(quat_from_euler(0.0, 0.0, math.pi / 2))
    np.testing.assert_allclose(r @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(dcm_body_to_ned(quat_from_euler(0, 0, 0)) @ [0, 0, 1], [0, 0, 1])


def test_isa_density():
    # ICAO standard atmosphere: 1.225 kg/m^3 at sea level, 1.1117 at 1000 m.
    assert d.isa_density(0.0) == 1.225
    assert abs(d.isa_density(1000.0) - 1.1117) < 1e-4


def test_lift_stalls_and_is_bounded(airframe):
    rec = airframe_record(airframe)[0]
    alphas = np.radians(np.linspace(-180, 180, 3601))
    cls = np.array([d.lift_drag_coefficients(rec, a)[0] for a in alphas])
    cds = np.array([d.lift_drag_coefficients(rec, a)[1] for a in alphas])
    # Linear region: C_L0 + C_La a (0.23 + 3.959 * 0.1 = 0.6259 at 0.1 rad).
    assert abs(d.lift_drag_coefficients(rec, 0.1)[0] - 0.6259) < 1e-3
    # Bounded and past the peak it falls: a real stall, not an ever-growing line.
    assert np.max(np.abs(cls)) < 2.0
    peak = alphas[np.argmax(cls)]
    assert math.radians(15) < peak < math.radians(30)
    assert d.lift_drag_coefficients(rec, math.radians(40))[0] < 0.7 * np.max(cls)
    # Drag includes the induced part: C_D(C_L) - C_Dp = C_L^2 / (pi e AR) near trim.
    cl, cd = d.lift_drag_coefficients(rec, 0.05)
    ar = 0.61 ** 2 / 0.089
    assert abs(cd - (0.043 + cl ** 2 / (math.pi * 0.9 * ar))) < 1e-9
    assert np.all(cds > 0)
