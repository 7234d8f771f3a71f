"""Trim: an equilibrium to 1e-6 that holds for a minute with the controls fixed."""
from __future__ import annotations

import math

import numpy as np

from sitl import dynamics as d
from sitl.airframe import airframe_record
from sitl.trim import trim_level


def test_trim_at_cruise_is_an_equilibrium(airframe):
    t = trim_level(airframe, 15.0, alt_amsl_m=100.0)
    assert t.residual < 1e-6
    # Hand check: at 15 m/s, 100 m (rho 1.2133) lift must carry the weight,
    # C_L = m g / (q S) = 0.445 * 9.80665 / (0.5 * 1.2133 * 225 * 0.089) = 0.3597;
    # with C_L = 0.23 + 3.959 alpha + 0.13 de (plus thrust's share m g - L = T sin a),
    # alpha lands near 2 deg with a couple of degrees of up elevator.
    assert 1.0 < math.degrees(t.alpha_rad) < 3.0
    assert -5.0 < math.degrees(t.elevator_rad) < 0.0
    # Thrust equals drag: D = q S (C_Dp + C_L^2 / (pi e AR)) = 12.15 * (0.043 + 0.01095) = 0.656 N.
    assert abs(t.thrust_n - 0.656) < 0.02
    assert 0.0 < t.throttle < 1.0


def test_trim_holds_for_60_s_with_controls_fixed(airframe):
    t = trim_level(airframe, 15.0, alt_amsl_m=100.0)
    rec = airframe_record(airframe)[0]
    x = t.state(np.array([0.0, 0.0, -100.0]))
    wind = np.zeros(3)
    alts, speeds = [], []
    for _ in range(int(60.0 / 0.005)):
        x = d.rk4_step(x, t.surfaces_rad, t.thrust_n, wind, d.isa_density(-x[d.PD]), rec, 0.005, True)
        alts.append(-x[d.PD])
        speeds.append(math.sqrt(x[d.U] ** 2 + x[d.V] ** 2 + x[d.W] ** 2))
    assert max(abs(a - 100.0) for a in alts) < 0.5
    assert max(abs(s - 15.0) for s in speeds) < 0.1
    assert abs(x[d.PN] - 900.0) < 1.0  # 60 s at 15 m/s, due north


def test_trim_in_a_climb(airframe):
    # In a steady climb thrust carries the weight's component along the path:
    # T - D = m g sin(gamma), so T exceeds level-flight drag by about 0.445*9.81*sin(3 deg) = 0.228 N.
    level = trim_level(airframe, 15.0)
    climb = trim_level(airframe, 15.0, gamma_rad=math.radians(3.0))
    assert climb.residual < 1e-6
    assert abs((climb.thrust_n - level.thrust_n) - 0.228) < 0.01
