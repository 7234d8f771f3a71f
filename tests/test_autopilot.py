"""The BTT autopilot flies acceleration commands (paper (24)-(28)); numbers from physics.

Every test steps at the physics rate and checks the surfaces on every step: never beyond
+-15 deg, never faster than 50 deg/s (the paper's limits).
"""
from __future__ import annotations

import math
from dataclasses import asdict

import numpy as np
import pytest

from messages.frames import G_MPS2
from sitl import autopilot as apm
from sitl.design import design_gains
from sitl.fleet import Commands
from sitl.modes import Mode

DT = 0.005
SURFACE_MAX = math.radians(15.0)
RATE_MAX = math.radians(50.0)


class Flight:
    """Steps a fleet at the physics rate and records what the tests look at."""

    def __init__(self, fleet):
        self.fleet = fleet
        self.cmd = Commands.for_fleet(fleet)
        self.t, self.rows = [], []

    def fly(self, seconds, command=None):
        prev = self.fleet.surfaces_rad.copy()
        for _ in range(int(round(seconds / DT))):
            if command is not None:
                self.cmd.mode[:] = Mode.OFFBOARD
                self.cmd.accel_ned_mps2[:] = command(self.fleet)
            self.fleet.step(self.cmd, DT)
            s = self.fleet.surfaces_rad
            assert np.all(np.abs(s) <= SURFACE_MAX + 1e-12), s
            assert np.all(np.abs(s - prev) <= RATE_MAX * DT + 1e-12), (s - prev) / DT
            assert np.all(np.isfinite(self.fleet.x))
            prev = s.copy()
            f = self.fleet
            self.t.append(f.time_s)
            self.rows.append(np.concatenate([f.pos_ned_m[0], f.vel_ned_mps[0], f.euler_rad[0],
                                             [f.airspeed_mps[0], f.beta_rad[0], f.altitude_m[0],
                                              f.throttle[0]]]))

    def series(self):
        a = np.array(self.rows)
        return dict(t=np.array(self.t), pos=a[:, 0:3], vel=a[:, 3:6], roll=a[:, 6],
                    airspeed=a[:, 9], beta=a[:, 10], alt=a[:, 11], throttle=a[:, 12])


def lateral(a_mps2):
    """a_mps2 to the right of the horizontal velocity, normal to it."""
    def command(fleet):
        v = fleet.vel_ned_mps[0]
        h = np.hypot(v[0], v[1])
        return np.array([-v[1] / h, v[0] / h, 0.0]) * a_mps2
    return command


def _circle_radius(xy):
    # Least-squares circle: x^2 + y^2 = 2 a x + 2 b y + c.
    a = np.c_[2 * xy, np.ones(len(xy))]
    (cx, cy, c), *_ = np.linalg.lstsq(a, (xy ** 2).sum(axis=1), rcond=None)
    return math.sqrt(c + cx ** 2 + cy ** 2)


def test_lateral_3mps2_gives_a_coordinated_turn(make_fleet):
    flight = Flight(make_fleet(1))
    flight.fly(2.0)  # hold first: straight and level
    t_cmd = flight.fleet.time_s
    flight.fly(40.0, lateral(3.0))
    s = flight.series()
    after = s["t"] > t_cmd
    steady = s["t"] > t_cmd + 5.0
    v = np.mean(s["airspeed"][steady])
    # Radius V^2 / a; bank atan(a / g) = 17.01 deg.
    assert abs(_circle_radius(s["pos"][steady, :2]) / (v ** 2 / 3.0) - 1.0) < 0.05
    bank = math.degrees(math.atan(3.0 / G_MPS2))
    assert np.all(np.abs(np.degrees(s["roll"][steady]) - bank) < 1.0)
    assert np.max(np.abs(np.degrees(s["beta"][after]))) < 2.0
    assert np.max(np.abs(s["alt"][after] - 100.0)) < 2.0
    assert np.max(np.abs(s["airspeed"][after] - 15.0)) < 0.5
    # The roll to the bank settles within 5 % in under 1.5 s.
    outside = np.abs(np.degrees(s["roll"][after]) - bank) > 0.05 * bank
    last_outside = s["t"][after][outside][-1] - t_cmd
    assert last_outside < 1.5
    # Turning right: heading increases.
    assert np.degrees(s["roll"][steady]).mean() > 0


def test_vertical_half_g_step_tracked_to_90_percent_within_1s(make_fleet):
    flight = Flight(make_fleet(1))
    step = 0.5 * G_MPS2
    flight.fly(2.0, lambda f: np.array([0.0, 0.0, -step]))  # upward, NED z is down
    s = flight.series()
    # Vertical acceleration over ground, from the velocity history (central differences).
    a_up = -np.gradient(s["vel"][:, 2], s["t"])
    # From 1 s on, while the thrust still has margin to hold the climb, at least 90 %.
    late = (s["t"] >= 1.0) & (s["throttle"] < 0.999)
    assert late.sum() > 20
    assert np.all(a_up[late] > 0.9 * step)
    assert np.all(a_up[late] < 1.1 * step)
    assert np.max(a_up) < 1.2 * step


def test_normal_channel_lag_is_the_configured_one(make_fleet, autopilot_params):
    # The BTT roll-in compensation leans on normal_lag_s: the 63 % rise time of the
    # normal specific force after a step in the command (here 1 m/s^2 upward).
    flight = Flight(make_fleet(1))
    n0 = -flight.fleet.accel_body_mps2[0, 2]     # trimmed: about g
    n = []
    for _ in range(60):
        flight.fly(DT, lambda f: np.array([0.0, 0.0, -1.0]))
        n.append(-flight.fleet.accel_body_mps2[0, 2])
    flight.fly(1.0, lambda f: np.array([0.0, 0.0, -1.0]))
    n_end = -flight.fleet.accel_body_mps2[0, 2]
    assert abs(n0 - G_MPS2) < 0.1 and abs(n_end - n0 - 1.0) < 0.1
    frac = (np.array(n) - n0) / (n_end - n0)
    t63 = (np.flatnonzero(frac >= 1 - math.exp(-1))[0] + 1) * DT
    assert abs(t63 - autopilot_params.normal_lag_s) <= 0.02


def test_axial_1mps2_raises_airspeed_at_1mps2_until_thrust_saturates(make_fleet):
    flight = Flight(make_fleet(1))

    def along(fleet):
        v = fleet.vel_ned_mps[0]
        return np.array([v[0], v[1], 0.0]) / np.hypot(v[0], v[1])
    flight.fly(25.0, along)
    s = flight.series()
    unsaturated = s["throttle"] < 0.999
    # Airspeed slope over 1 s windows while thrust has margin.
    t, va = s["t"], s["airspeed"]
    windows = 0
    for t0 in np.arange(0.5, 25.0, 1.0):
        w = (t >= t0) & (t <= t0 + 1.0)
        if not unsaturated[w].all():
            break
        slope = np.polyfit(t[w], va[w], 1)[0]
        assert abs(slope - 1.0) < 0.1, (t0, slope)
        windows += 1
    assert windows >= 5
    # Thrust does saturate eventually and the acceleration then falls below the command:
    # at 3.2 N the drag balance caps the speed.
    assert not unsaturated[-1]
    late = t > t[-1] - 1.0
    assert np.polyfit(t[late], va[late], 1)[0] < 0.9


def test_commands_beyond_the_airframe_are_limited(make_fleet, autopilot_params):
    flight = Flight(make_fleet(1))
    flight.fly(6.0, lateral(100.0))
    s = flight.series()
    limit = autopilot_params.bank_max_deg
    # The bank goes to the limit and stays there; a max-rate roll overshoots it briefly.
    assert np.max(np.abs(np.degrees(s["roll"]))) < limit + 5.0
    steady = s["t"] > 3.0
    assert np.all(np.abs(np.degrees(s["roll"][steady]) - limit) < 1.0)
    assert np.all(np.abs(s["alt"] - 100.0) < 5.0)
    flight.fly(1.0, lambda f: np.array([np.nan, 0.0, 0.0]))
    flight.fly(1.0, lambda f: np.array([np.inf, -np.inf, 1e300]))
    assert flight.fleet.rejected_commands == int(round(2.0 / DT))
    assert np.all(np.isfinite(flight.fleet.x))


def test_hold_flies_wings_level_at_altitude_and_speed(make_fleet):
    flight = Flight(make_fleet(1))
    flight.fly(3.0, lateral(4.0))   # get it banked and off its altitude
    flight.cmd.mode[:] = Mode.HOLD
    flight.cmd.hold_alt_m[:] = 110.0
    flight.cmd.hold_speed_mps[:] = 16.0
    flight.fly(30.0)
    s = flight.series()
    assert abs(s["alt"][-1] - 110.0) < 0.5
    assert abs(s["airspeed"][-1] - 16.0) < 0.2
    assert abs(math.degrees(s["roll"][-1])) < 1.0


def test_same_inputs_give_bit_identical_outputs(make_fleet):
    runs = []
    for _ in range(2):
        flight = Flight(make_fleet(3))
        flight.fly(3.0, lateral(2.0))
        runs.append(flight.fleet.x.copy())
    assert np.array_equal(runs[0], runs[1])


def test_n_vehicles_step_as_n_single_vehicles(make_fleet, airframe, autopilot_params):
    from sitl.fleet import Fleet, InitialCondition
    many = Flight(make_fleet(3))
    many.fly(2.0, lateral(2.0))
    for i in range(3):
        one = Flight(Fleet(airframe, autopilot_params,
                           [InitialCondition(np.array([0.0, 50.0 * i, -100.0]), 15.0, 0.0)]))
        one.fly(2.0, lateral(2.0))
        assert np.array_equal(one.fleet.x[0], many.fleet.x[i])


def test_btt_conversion_by_hand():
    # Level body, command 3 m/s^2 east: a_comp = [0, 3, -g]; (27) d_phi = atan(3/g),
    # (28) a_B = -hypot(3, g) (a pull).
    rot = np.eye(3)
    a_x, d_phi, a_b = apm.btt_command(0.0, 3.0, 0.0, rot)
    assert a_x == 0.0
    assert abs(d_phi - math.atan2(3.0, G_MPS2)) < 1e-12
    assert abs(a_b + math.hypot(3.0, G_MPS2)) < 1e-12
    # A push of 2 g down: a_comp z = +g > 0, so no inversion: d_phi = atan(-a_y/a_z).
    a_x, d_phi, a_b = apm.btt_command(0.0, 1.0, 2 * G_MPS2, rot)
    assert abs(d_phi - math.atan(-1.0 / G_MPS2)) < 1e-12 and a_b > 0


def test_config_gains_are_the_designed_ones(airframe, autopilot_params):
    designed = design_gains(airframe)
    config = asdict(autopilot_params)
    for key, value in designed.items():
        if not key.startswith("_"):
            assert config[key] == pytest.approx(value, rel=5e-4), key
