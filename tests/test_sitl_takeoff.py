"""Takeoff (issue 32 part 2): ArduPlane's TAKEOFF mode and NAV_TAKEOFF, PX4's Takeoff and
MAV_CMD_NAV_TAKEOFF, from the ground: the launch wait (hand, catapult, runway), the
runway roll to the rotation speed, the climb-out and the hand-over.

The numbers are worked by hand from the physics (the paper MAV: 0.445 kg, 3.2 N of
thrust, rolling friction 0.04) and the firmware's documents (docs/references.md,
"Takeoff"), never read off the code."""
from __future__ import annotations

import math

import numpy as np
import pytest
from mission_support import HOME_LAT, HOME_LON, item, renumber
from pymavlink.dialects.v20 import common as mav
from sitl_support import AIRFRAME_TOML, AUTOPILOT_TOML

G = 9.80665
MASS_KG, THRUST_N, MU = 0.445, 3.2, 0.04
ACCEPTED = mav.MAV_RESULT_ACCEPTED


@pytest.fixture(scope="module")
def plant():
    from sitl.airframe import load_airframe
    from sitl.autopilot import load_autopilot
    return load_airframe(AIRFRAME_TOML), load_autopilot(AUTOPILOT_TOML)


class Ground:
    """One vehicle on the ground at home (heading north), its VehicleControl, and a
    lockstep loop that records what happens."""

    def __init__(self, plant, firmware, **params):
        from sitl.fleet import Commands, Fleet, InitialCondition
        from sitl.params import param_table_for
        from sitl.streams import Geo
        from sitl.vehicle_logic import VehicleControl
        self.fleet = Fleet(*plant, [InitialCondition(np.zeros(3), speed_mps=0.0,
                                                     on_ground=True)])
        self.cmd = Commands.for_fleet(self.fleet)
        self.cmd.armed[0] = False
        self.table = param_table_for(firmware, self.fleet.autopilot[0])
        for name, value in params.items():
            assert self.table.set(name, value) is None, name
        self.vc = VehicleControl(self.fleet, self.cmd, 0, self.table, firmware,
                                 origin=Geo(HOME_LAT, HOME_LON, 0.0))
        self.texts: list[tuple[float, str]] = []
        self.reached: list[int] = []
        self.rows: list[tuple] = []       # t, N, height, airspeed, pitch, on ground, landed

    @property
    def t(self) -> float:
        return self.fleet.time_s

    def run(self, until_s, stop=None, each=None):
        f = self.fleet
        while f.time_s < until_s:
            self.vc.tick(f.time_s)
            self.texts += [(f.time_s, s) for s in self.vc.texts]
            self.vc.texts.clear()
            self.reached += self.vc.reached
            self.vc.reached.clear()
            if each is not None:
                each(self)
            f.step(self.cmd, f.dt_s)
            self.rows.append((f.time_s, f.pos_ned_m[0, 0], -f.pos_ned_m[0, 2],
                              f.airspeed_mps[0], f.euler_rad[0, 1], bool(f.on_ground[0]),
                              self.vc.landed_state))
            if stop is not None and stop(self):
                return
        raise AssertionError(f"not done by {until_s} s: {self.texts[-5:]}")

    def said(self, prefix: str) -> list[tuple[float, str]]:
        return [(t, s) for t, s in self.texts if s.startswith(prefix)]


# -- the pure controller --------------------------------------------------------------
def test_roll_limits_near_the_ground_by_hand():
    from sitl.takeoff import roll_limit_arduplane_deg, roll_limit_wingtip_deg
    # LEVEL_ROLL_LIMIT 5 up to TKOFF_LVL_ALT 10, ROLL_LIMIT 45 from min(30, 50) = 30.
    assert [roll_limit_arduplane_deg(h, 10, 50, 5, 45) for h in (0, 10, 20, 30, 60)] == \
        [5, 5, 25, 45, 45]
    # A 3 m span with its wing 0.5 m up: sin(phi) = 0.5 / 1.5 on the ground.
    assert roll_limit_wingtip_deg(0.0, 3.0, 0.5, 50) == pytest.approx(19.47, abs=0.01)
    assert roll_limit_wingtip_deg(1.0, 3.0, 0.5, 50) == 50      # tip clear at any bank


def test_nav_takeoff_pitch_is_whole_degrees_and_four_when_unset():
    from sitl.takeoff import arduplane_pitch_floor_deg
    assert [arduplane_pitch_floor_deg(p) for p in (0, -3, math.nan, 12.7)] == [4, 4, 4, 12]


def _controller(firmware, **params):
    from sitl.mission_exec import ARDUPLANE_DEFAULTS, PX4_DEFAULTS
    from sitl.takeoff import Takeoff
    nav = ARDUPLANE_DEFAULTS if firmware == "ardupilot" else PX4_DEFAULTS
    return Takeoff(firmware, params, nav.__getitem__, (0.0, 0.0), 0.0, 0.0, 50.0, 15.0,
                   mode_takeoff=True)


def test_arduplane_holds_the_throttle_until_the_launch_acceleration_then_its_delay():
    t = _controller("ardupilot", TKOFF_THR_MINACC=15.0)
    dt = 0.01

    def step(k, speed):
        return t.update(k * dt, (0, 0, -1.5), (speed, 0, 0), speed, 1.5, 0, 0, True, False)
    for k in range(100):                  # held still: no launch
        assert step(k, 0.0)[2] == 0.0
    assert t.texts == []
    # A throw: +0.2 m/s a tick is 20 m/s^2 > 15; the timer runs TKOFF_THR_DELAY 2 x 0.1 s.
    speed = 0.0
    for k in range(100, 130):
        speed += 0.2 if k < 110 else 0.0
        thr = step(k, speed)[2]
        if k <= 119:
            assert thr == 0.0, k          # armed at k = 100, triggered 0.2 s later
    assert t.texts[0] == "Armed AUTO, xaccel = 20.0 m/s/s, waiting 0.2 sec"
    assert t.texts[1] == "Triggered AUTO. GPS speed = 2.0" and thr == 1.0


def test_px4_detects_a_catapult_after_fw_laun_ac_t_above_the_threshold():
    t = _controller("px4", FW_LAUN_DETCN_ON=1.0)
    dt = 1.0 / 64                         # exact in binary: the sums below are too
    speed = 0.0
    for k in range(30):
        speed += 25.0 * dt if k >= 10 else 0.0            # 25 m/s^2: below 30
        assert t.update(k * dt, (0, 0, -1), (speed, 0, 0), speed, 1.0, 0, 0, True, False)[2] == 0
    for k in range(30, 40):
        speed += 40.0 * dt                                # 40 m/s^2 from k = 30
        thr = t.update(k * dt, (0, 0, -1), (speed, 0, 0), speed, 1.0, 0, 0, True, False)[2]
        # Above the threshold for > 0.05 s: 3 ticks are 0.047 s, the fourth (k = 33) 0.0625.
        assert (thr > 0) == (k >= 33), k
    assert t.texts == ["Launch detected: enable motors (no motor delay)"]


def test_arduplane_levels_off_within_tkoff_plim_sec_of_the_target():
    t = _controller("ardupilot")          # TAKEOFF mode: floor TKOFF_LVL_PITCH 15 deg
    dt = 0.025                            # 0.125 m a tick at 5 m/s: exact heights
    k, pitches = 0, []
    while (h := 20.0 + 0.125 * k) < 47.0:
        # Climbing at 5 m/s, far below the takeoff airspeed: the pitch rests on its floor.
        pitch = t.update(k * dt, (k * 0.2, 0, -h), (10, 0, -5), 5.0, h, 0, 0, True, False)[1]
        if t.phase == "climb":            # after the 0.2 s launch delay
            pitches.append((h, math.degrees(pitch)))
        k += 1
    start = [s for s in t.texts if s.startswith("Takeoff level-off")]
    # 2 s at 5 m/s: the level-off starts 10 m below 50 m, then the floor is 15 deg
    # times the height left over those 10 m.
    assert start == ["Takeoff level-off starting at 10m"]
    for height, deg in pitches:
        if height < 39.9:
            assert deg == pytest.approx(15.0, abs=1e-9)
        elif height > 40.2:
            assert deg == pytest.approx(15.0 * (50.0 - height) / 10.0, abs=0.1)


# -- flown in lockstep ------------------------------------------------------------------
def test_arduplane_takeoff_mode_rolls_to_tkoff_rotate_spd_then_climbs_to_tkoff_alt(plant):
    g = Ground(plant, "ardupilot", TKOFF_ROTATE_SPD=10.0, TKOFF_GND_PITCH=0.0)
    assert g.vc.set_mode(1, 13, 0, 0.0) == (ACCEPTED, None) and g.vc.custom_mode == 13
    assert g.vc.arm_disarm(1, 0, 0.0)[0] == ACCEPTED
    g.run(30.0, stop=lambda g: g.vc.takeoff is None)
    rows = np.array([r[:6] for r in g.rows])
    t_trig = g.said("Triggered AUTO")[0][0]
    assert t_trig == pytest.approx(0.2, abs=0.011)        # TKOFF_THR_DELAY 2 x 0.1 s
    # The roll: level (TKOFF_GND_PITCH 0) until 10 m/s, then the nose comes up.
    rolling = rows[(rows[:, 3] < 9.5) & (rows[:, 5] > 0)]
    assert np.abs(np.degrees(rolling[:, 4])).max() < 0.5
    k = np.argmax(rows[:, 3] >= 10.0)
    # From rest at (T/m - mu g) = 6.80 m/s^2: v^2 / 2a = 7.35 m to 10 m/s; the drag (a few
    # percent) and the motor's 0.08 s lag (about 0.8 m) only lengthen it.
    assert 7.35 <= rows[k, 1] <= 7.35 * 1.1 + 0.8
    assert rows[k, 5] and np.degrees(rows[k + 200, 4]) > 5.0 # rotated within a second
    # Done within 2 m of TKOFF_ALT 50 (ModeTakeoff), then the loiter TKOFF_DIST ahead.
    assert 48.0 <= rows[-1, 2] <= 48.0 + 0.2
    assert g.vc.custom_mode == 13 and g.vc.nav.goal.kind == "circle"
    assert g.vc.nav.goal.a == pytest.approx((200.0, 0.0), abs=1e-6)
    assert g.said("Takeoff to 50m for 200.0m heading 0.0 deg")
    assert g.vc.landed_state == mav.MAV_LANDED_STATE_IN_AIR     # ArduPlane: never TAKEOFF


def test_px4_runway_takeoff_by_nav_takeoff_rotates_at_0_9_of_the_takeoff_speed(plant):
    g = Ground(plant, "px4", RWTO_TKOFF=1.0, MIS_TAKEOFF_ALT=30.0)
    nan = math.nan
    # As MAVSDK's takeoff() sends it: no position, no altitude (home + MIS_TAKEOFF_ALT).
    assert g.vc.nav_takeoff_command(nan, nan, nan, 0.0) == (ACCEPTED, None)
    assert g.vc.landed_state == mav.MAV_LANDED_STATE_TAKEOFF
    assert g.vc.arm_disarm(1, 0, 0.0)[0] == ACCEPTED
    g.run(30.0, stop=lambda g: g.vc.takeoff is None)
    rows = np.array([r[:6] for r in g.rows])
    # FW_TKO_AIRSPD unset: FW_AIRSPD_MIN 10 m/s, so RWTO_ROT_AIRSPD unset rotates at 9.
    t_rot = g.said("Takeoff airspeed reached, climbout")[0][0]
    k = np.argmax(rows[:, 0] >= t_rot)
    assert rows[k - 1, 3] <= 9.0 <= rows[k, 3] + 0.05
    # Throttle ramp over RWTO_RAMP_TIME 2 s: slower than full throttle, so > 9^2/2a.
    assert rows[k, 1] > 81.0 / (2 * (THRUST_N / MASS_KG - MU * G))
    assert rows[-1, 2] > 30.0 and not rows[-1, 5]
    assert {r[6] for r in g.rows[:-1]} == {mav.MAV_LANDED_STATE_TAKEOFF}
    assert g.vc.landed_state == mav.MAV_LANDED_STATE_IN_AIR
    assert g.vc.px4_mode.sub_mode == 3                   # Hold (AUTO_LOITER) at the end
    assert g.said("Using minimum takeoff altitude: 30.00 m")


def _throw(accel_mps2, until_s, height_m=1.5):
    """A hand launch: the thrower holds the vehicle ``height_m`` up and pushes it along
    its heading at ``accel_mps2`` until ``until_s``."""
    from sitl.dynamics import PD, U

    def each(g):
        if g.t < until_s:
            g.fleet.x[0, PD] = -height_m
            g.fleet.x[0, U] += accel_mps2 * g.fleet.dt_s
    return each


def test_arduplane_hand_launch_waits_for_tkoff_thr_minacc(plant):
    g = Ground(plant, "ardupilot", TKOFF_THR_MINACC=15.0, TKOFF_ALT=30.0)
    g.vc.set_mode(1, 13, 0, 0.0)
    g.vc.arm_disarm(1, 0, 0.0)
    g.run(3.0, stop=lambda g: g.t >= 3.0)
    assert g.fleet.throttle[0] == 0.0 and abs(g.fleet.pos_ned_m[0, 0]) < 1e-9
    assert not g.said("Armed AUTO")
    throw_end = g.t + 0.3                 # 40 m/s^2 for 0.3 s: 12 m/s out of the hand
    g.run(40.0, stop=lambda g: g.vc.takeoff is None, each=_throw(40.0, throw_end))
    t_armed = g.said("Armed AUTO")[0][0]
    assert 3.0 <= t_armed <= 3.0 + 2 * g.fleet.dt_s
    assert g.said("Triggered AUTO")[0][0] == pytest.approx(t_armed + 0.2, abs=0.011)
    assert g.rows[-1][2] >= 28.0 and not any(r[5] for r in g.rows[-1000:])


def test_px4_catapult_launch_detection_waits_for_the_acceleration(plant):
    g = Ground(plant, "px4", FW_LAUN_DETCN_ON=1.0, MIS_TAKEOFF_ALT=20.0)
    g.vc.set_mode(1, 4, 2, 0.0)           # AUTO / TAKEOFF
    g.vc.arm_disarm(1, 0, 0.0)
    g.run(3.0, stop=lambda g: g.t >= 3.0)
    assert g.fleet.throttle[0] == 0.0 and not g.said("Launch detected")
    g.run(40.0, stop=lambda g: g.vc.takeoff is None, each=_throw(40.0, g.t + 0.3))
    t_launch = g.said("Launch detected")[0][0]
    # 40 m/s^2 > FW_LAUN_AC_THLD 30 for more than FW_LAUN_AC_T 0.05 s.
    assert 3.05 <= t_launch <= 3.05 + 3 * g.fleet.dt_s
    assert g.rows[-1][2] > 20.0


def _mission(firmware, takeoff_alt=30.0, pitch=12.0):
    first = [item(0, alt=0.0)] if firmware == "ardupilot" else []    # ArduPlane's home
    return renumber(first + [item(0, mav.MAV_CMD_NAV_TAKEOFF, n=300.0, alt=takeoff_alt,
                                  p1=pitch),
                             item(0, n=600.0, e=0.0, alt=takeoff_alt)])


@pytest.mark.parametrize("firmware", ["ardupilot", "px4"])
def test_a_mission_nav_takeoff_from_the_ground_then_the_waypoint(plant, firmware):
    g = Ground(plant, firmware)
    g.vc.mission.load(_mission(firmware))
    assert g.vc.start_mission(0.0)[0] == ACCEPTED
    tk = 1 if firmware == "ardupilot" else 0
    g.run(2.0, stop=lambda g: g.t >= 2.0)
    assert g.fleet.pos_ned_m[0, 0] == 0.0          # disarmed: on the ground at home
    g.vc.arm_disarm(1, 0, g.t)
    g.run(90.0, stop=lambda g: tk + 1 in g.reached)
    assert g.reached == [tk, tk + 1]
    done = next(r for r in g.rows if r[2] > 30.0)
    assert done[1] < 300.0                        # taken off before the item's point
    if firmware == "ardupilot":
        assert g.said("Takeoff complete at 30.")
    assert g.vc.landed_state == mav.MAV_LANDED_STATE_IN_AIR


def test_refusals_and_waits_as_each_firmware_answers(plant):
    nan = math.nan
    ap = Ground(plant, "ardupilot")
    # A fixed-wing ArduPlane takes no user takeoff (only a quadplane does): FAILED.
    assert ap.vc.nav_takeoff_command(nan, nan, 40.0, 0.0)[0] == mav.MAV_RESULT_FAILED
    # TAKEOFF mode while disarmed is taken, and the vehicle waits on the ground.
    assert ap.vc.set_mode(1, 13, 0, 0.0)[0] == ACCEPTED
    ap.run(2.0, stop=lambda g: g.t >= 2.0)
    assert ap.fleet.throttle[0] == 0.0 and ap.fleet.on_ground[0]
    px = Ground(plant, "px4")
    # PX4's commander takes NAV_TAKEOFF disarmed (the mode change) and waits for arming;
    # an altitude below home + MIS_TAKEOFF_ALT is raised to it, with a critical line.
    assert px.vc.nav_takeoff_command(nan, nan, 1.0, 0.0)[0] == ACCEPTED
    assert px.vc.critical == ["Using minimum takeoff altitude: 2.50 m"]
    px.run(2.0, stop=lambda g: g.t >= 2.0)
    assert px.fleet.throttle[0] == 0.0 and px.fleet.on_ground[0]
    assert px.vc.landed_state == mav.MAV_LANDED_STATE_TAKEOFF


def test_the_ground_wound_integrators_start_the_takeoff_at_zero(plant):
    g = Ground(plant, "ardupilot")
    g.fleet.integrators[0] = 1.0                  # as a long wait on the ground leaves them
    g.vc.set_mode(1, 13, 0, 0.0)
    assert np.all(g.fleet.integrators[0] == 0.0)


def test_px4_runway_ramps_the_throttle_over_rwto_ramp_time_then_clamps_the_pitch():
    t = _controller("px4", RWTO_TKOFF=1.0, RWTO_PSP=2.0)
    out = [t.update(k * 0.25, (0, 0, 0), (0, 0, 0), 0.0, 0.0, 0, 0, True, True)
           for k in range(13)]
    # Idle 0 to RWTO_MAX_THR 1 over 2 s, linearly; the pitch is RWTO_PSP, the wings level.
    assert [round(o[2], 6) for o in out[:9]] == [k / 8 for k in range(9)]
    assert all(o[2] == 1.0 for o in out[8:])
    assert all(o[0] == 0.0 and o[1] == pytest.approx(math.radians(2.0)) for o in out)
    assert t.texts == ["Takeoff on runway"] and t.phase == "roll"


def test_arduplane_refuses_a_launch_thrown_banked_past_30_deg():
    t = _controller("ardupilot", TKOFF_THR_MINACC=10.0)
    speed, texts = 0.0, []
    for k in range(40):
        speed += 0.3                                         # 30 m/s^2 at 0.01 s a tick
        t.update(k * 0.01, (0, 0, -1.5), (speed, 0, 0), speed, 1.5, math.radians(40), 0,
                 True, False)
        texts += t.texts
        t.texts.clear()
    assert "Bad launch AUTO" in texts and t.phase == "wait"


def test_takeoff_modes_in_the_air_loiter_without_a_takeoff(plant):
    from sitl.fleet import Commands, Fleet, InitialCondition
    from sitl.params import param_table_for
    from sitl.vehicle_logic import VehicleControl
    for firmware in ("ardupilot", "px4"):
        fleet = Fleet(*plant, [InitialCondition(np.array([0.0, 0.0, -100.0]))])
        cmd = Commands.for_fleet(fleet)
        vc = VehicleControl(fleet, cmd, 0, param_table_for(firmware, fleet.autopilot[0]),
                            firmware)
        sub = (13, 0) if firmware == "ardupilot" else (4, 2)
        assert vc.set_mode(1, *sub, 0.0)[0] == ACCEPTED and vc.takeoff is None
        goal = vc.nav.goal
        assert goal.kind == "circle" and goal.alt == pytest.approx(100.0, abs=0.5)
        if firmware == "ardupilot":       # 100 m up, above TKOFF_ALT 50
            assert vc.texts == ["Above TKOFF alt - loitering"] and vc.custom_mode == 13
        else:                             # Hold; no altitude asked: home + 2.5 m, below it
            assert vc.px4_mode.sub_mode == 3
            assert vc.texts == ["Using minimum takeoff altitude: 2.50 m"]
            assert vc.critical == ["Already higher than takeoff altitude"]


def test_arduplane_takeoff_mode_ends_at_tkoff_dist_when_it_can_not_climb():
    t = _controller("ardupilot", TKOFF_DIST=100.0)
    k = 0
    while not t.done and k < 2000:        # 20 m/s along the course, stuck at 5 m up
        t.update(k * 0.05, (k * 1.0, 0, -5), (20, 0, 0), 20.0, 5.0, 0, 0, True, False)
        k += 1
    # ModeTakeoff: done at TKOFF_DIST from the start (1 m a tick), well below TKOFF_ALT.
    assert t.done and k == 101
    assert t.loiter_point() == pytest.approx((100.0, 0.0))
