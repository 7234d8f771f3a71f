"""The SITL's attitude mode (roll, pitch, throttle held; sitl.autopilot): hand-worked
physics. Every step checks the paper's surface limits (+-15 deg, 50 deg/s)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from messages.distribution import DEFAULT_AIRFRAME, DEFAULT_AUTOPILOT
from sitl.airframe import load_airframe
from sitl.autopilot import load_autopilot
from sitl.fleet import Commands, Fleet, InitialCondition
from sitl.modes import Mode
from sitl.trim import trim_level

DT = 0.005
G = 9.80665
SURFACE_MAX = math.radians(15.0)
RATE_MAX = math.radians(50.0)


@pytest.fixture(scope="module")
def parts():
    return load_airframe(DEFAULT_AIRFRAME), load_autopilot(DEFAULT_AUTOPILOT)


def fleet_at_trim(parts):
    af, ap = parts
    fleet = Fleet(af, ap, [InitialCondition(np.array([0.0, 0.0, -100.0]), 15.0)])
    cmd = Commands.for_fleet(fleet)
    cmd.mode[:] = Mode.ATTITUDE
    return fleet, cmd


def fly(fleet, cmd, seconds, record=None):
    prev = fleet.surfaces_rad.copy()
    for _ in range(int(round(seconds / DT))):
        fleet.step(cmd, DT)
        s = fleet.surfaces_rad
        assert np.all(np.abs(s) <= SURFACE_MAX + 1e-12)
        assert np.all(np.abs(s - prev) <= RATE_MAX * DT + 1e-12)
        prev = s.copy()
        if record is not None:
            record.append((fleet.time_s, *fleet.euler_rad[0], fleet.altitude_m[0],
                           fleet.airspeed_mps[0]))
    return np.array(record) if record is not None else None


def test_level_trim_attitude_and_throttle_hold_height_and_speed(parts):
    # The 6-DOF trim at 100 m (least squares on the full model) gives pitch = alpha and
    # a throttle; held by the attitude loop for 30 s, height and speed stay put.
    af, _ = parts
    trim = trim_level(af, 15.0, alt_amsl_m=100.0)
    fleet, cmd = fleet_at_trim(parts)
    cmd.attitude[0] = [0.0, trim.alpha_rad, trim.throttle]
    rec = fly(fleet, cmd, 30.0, [])
    assert np.max(np.abs(rec[:, 4] - 100.0)) < 0.5
    assert np.max(np.abs(rec[:, 5] - 15.0)) < 0.1
    assert np.max(np.abs(rec[:, 1])) < math.radians(0.1)


def test_a_held_bank_turns_at_g_tan_phi_over_v(parts):
    fleet, cmd = fleet_at_trim(parts)
    cmd.attitude[0, 0] = math.radians(30.0)
    fly(fleet, cmd, 10.0)                            # roll in, settle
    rec = fly(fleet, cmd, 10.0, [])
    assert np.max(np.abs(np.degrees(rec[:, 1]) - 30.0)) < 0.2
    yaw = np.unwrap(rec[:, 3])
    rate = (yaw[-1] - yaw[0]) / (rec[-1, 0] - rec[0, 0])
    v = rec[:, 5].mean()
    # Coordinated level-ish turn: psi_dot = g tan(phi) / V (0.3855 rad/s at 15 m/s).
    assert rate == pytest.approx(G * math.tan(math.radians(30.0)) / v, rel=0.01)


def test_a_pitch_step_is_a_first_order_lag_of_pitch_tau(parts):
    fleet, cmd = fleet_at_trim(parts)
    theta0 = float(fleet.euler_rad[0, 1])
    step = math.radians(5.0)
    cmd.attitude[0, 1] = theta0 + step
    cmd.attitude[0, 2] = 0.6                         # enough power not to run out of speed
    rec = fly(fleet, cmd, 3.0, [])
    rise = (rec[:, 2] - theta0) / step
    t63 = rec[np.argmax(rise >= 1 - math.exp(-1)), 0]
    # pitch_tau_s = 0.5 (configs/autopilot.toml), plus the normal force loop's ~0.1 s.
    assert 0.4 <= t63 <= 0.8
    assert rise.max() < 1.15                         # no large overshoot
    assert abs(rise[-1] - 1.0) < 0.05


def test_roll_beyond_the_bank_limit_stops_at_it(parts):
    fleet, cmd = fleet_at_trim(parts)
    cmd.attitude[0, 0] = math.radians(70.0)
    rec = fly(fleet, cmd, 5.0, [])
    assert np.degrees(rec[:, 1]).max() < 45.0 + 1.5
    assert np.degrees(rec[-1, 1]) == pytest.approx(45.0, abs=0.5)


def test_throttle_is_thrust_directly_and_disarmed_is_none(parts):
    fleet, cmd = fleet_at_trim(parts)
    cmd.attitude[0, 2] = 1.0
    fly(fleet, cmd, 0.05)
    assert fleet.thrust_cmd_n[0] == pytest.approx(3.2)     # the paper's T_max
    cmd.attitude[0, 2] = 1.7                               # beyond full: full
    fly(fleet, cmd, 0.05)
    assert fleet.thrust_cmd_n[0] == pytest.approx(3.2)
    cmd.armed[0] = False
    fly(fleet, cmd, 0.05)
    assert fleet.thrust_cmd_n[0] == 0.0


def test_a_non_finite_attitude_is_counted_and_flown_level(parts):
    fleet, cmd = fleet_at_trim(parts)
    cmd.attitude[0, 0] = math.radians(30.0)
    fly(fleet, cmd, 3.0)
    cmd.attitude[0] = [math.nan, 0.0, 0.3]
    fly(fleet, cmd, 4.0)
    assert fleet.rejected_commands > 0
    assert abs(fleet.euler_rad[0, 0]) < math.radians(1.0)
    assert np.all(np.isfinite(fleet.x))
