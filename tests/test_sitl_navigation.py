"""The navigation modes without sockets: the guidance laws against numbers worked out from
their published form, and the mission items flown in-process (Fleet + VehicleControl
stepped as the lockstep runner steps them: ``tick`` then ``Fleet.step``)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from mission_support import item, renumber
from pymavlink.dialects.v20 import common as mav

from sitl import navigation as nav
from sitl.fleet import Commands
from sitl.params import param_table_for
from sitl.streams import Geo
from sitl.vehicle_logic import VehicleControl

HOME = Geo(47.397742, 8.545594, 0.0)
WP, UNLIM, TURNS, TIME, JUMP, SPEED = (
    mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_NAV_LOITER_UNLIM, mav.MAV_CMD_NAV_LOITER_TURNS,
    mav.MAV_CMD_NAV_LOITER_TIME, mav.MAV_CMD_DO_JUMP, mav.MAV_CMD_DO_CHANGE_SPEED)
G = 9.80665


# --- the guidance laws ----------------------------------------------------------------
def test_l1_distance_turn_distance_and_the_lateral_demand():
    # L1 = damping x period x V / pi: 0.75 x 17 x 15 / pi = 60.88 m.
    assert nav.l1_distance(17.0, 0.75, 15.0) == pytest.approx(0.75 * 17 * 15 / math.pi, rel=1e-5)
    # Turn distance: min(WP_RADIUS 90, L1) at 90 deg and more, scaled below.
    assert nav.l1_turn_distance(90.0, 120.0, 17.0, 0.75, 15.0) == pytest.approx(60.88, abs=0.01)
    assert nav.l1_turn_distance(90.0, 45.0, 17.0, 0.75, 15.0) == pytest.approx(30.44, abs=0.01)
    assert nav.l1_turn_distance(40.0, 90.0, 17.0, 0.75, 15.0) == 40.0
    # On the line, along it: nothing. 10 m left of a northward line, flying north:
    # a = 4 z^2 V^2 / L1 x sin(asin(10 / L1)) = 4 x 0.5625 x 225 x 10 / L1^2, to the right.
    a, b = (0.0, 0.0), (1000.0, 0.0)
    assert nav.l1_waypoint((100.0, 0.0), (15.0, 0.0), a, b, 17.0, 0.75) == pytest.approx(0.0)
    L1 = 0.75 * 17 * 15 / math.pi
    want = 4 * 0.75 ** 2 * 225.0 * 10.0 / L1 ** 2
    assert nav.l1_waypoint((100.0, -10.0), (15.0, 0.0), a, b, 17.0, 0.75) == \
        pytest.approx(want, rel=1e-4)
    assert nav.l1_waypoint((100.0, 10.0), (15.0, 0.0), a, b, 17.0, 0.75) == \
        pytest.approx(-want, rel=1e-4)


def test_loiters_hold_the_centripetal_acceleration_on_the_circle():
    # On a 60 m circle, flying its tangent clockwise at 15 m/s: V^2 / R = 3.75 m/s^2 right.
    pos, vel, c = (60.0, 0.0), (0.0, 15.0), (0.0, 0.0)
    assert nav.l1_loiter(pos, vel, c, 60.0, 1, 17.0, 0.75) == pytest.approx(3.75, rel=1e-6)
    assert nav.l1_loiter((60.0, 0.0), (0.0, -15.0), c, 60.0, -1, 17.0, 0.75) == \
        pytest.approx(-3.75, rel=1e-6)
    # NPFG on its track: the bearing is the tangent, so only the curvature's V^2 k is left.
    assert nav.npfg_loiter(pos, vel, c, 60.0, 1, 10.0, 0.7) == pytest.approx(3.75, rel=1e-6)
    assert nav.npfg_line((5.0, 0.0), (15.0, 0.0), (0.0, 0.0), (100.0, 0.0), 10.0, 0.7) == \
        pytest.approx(0.0, abs=1e-9)
    # Far off the track (beyond e_b = V T z = 105 m) NPFG heads straight at it: a
    # northbound vehicle 200 m west of a northward track turns right at the full gain
    # 4 pi z / T x V (sin 90 deg).
    far = nav.npfg_line((0.0, -200.0), (15.0, 0.0), (0.0, 0.0), (100.0, 0.0), 10.0, 0.7)
    assert far == pytest.approx(4 * math.pi * 0.7 / 10.0 * 15.0, rel=1e-6)
    # PX4's switch distance: min(radius, e_b x 0.32) = min(500, 105 x 0.32) = 33.6 m.
    assert nav.npfg_switch_distance(500.0, 15.0, 10.0, 0.7) == pytest.approx(33.6)


def test_the_lateral_demand_is_cut_at_the_bank_limit():
    # g tan(45 deg) = g; turning right while flying north is +east.
    a = nav.accel_command((15.0, 0.0, 0.0), 50.0, 0.0, 0.0, math.radians(45.0))
    assert a == pytest.approx((0.0, G, -0.0), abs=1e-9)


# --- missions flown in-process --------------------------------------------------------
class Flight:
    """One vehicle 100 m above home heading north, stepped as lockstep steps it."""

    def __init__(self, make_fleet, autopilot_params, firmware: str):
        self.fleet = make_fleet(1)
        self.cmd = Commands.for_fleet(self.fleet)
        self.vc = VehicleControl(self.fleet, self.cmd, 0, param_table_for(firmware, autopilot_params),
                                 firmware, origin=HOME, home_ned_m=(0.0, 0.0, 0.0))
        self.reached: list[int] = []
        self.texts: list[str] = []
        self.track: list[tuple[float, float, float]] = []

    def run(self, seconds: float, until=None) -> None:
        dt = self.fleet.dt_s
        for _ in range(int(round(seconds / dt))):
            self.vc.tick(self.fleet.time_s)
            self.fleet.step(self.cmd, dt)
            self.reached += self.vc.reached
            self.texts += self.vc.texts
            self.vc.reached.clear()
            self.vc.texts.clear()
            if round(self.fleet.time_s / dt) % 10 == 0:
                n, e, _ = self.fleet.pos_ned_m[0]
                self.track.append((float(n), float(e), float(self.fleet.airspeed_mps[0])))
            if until is not None and until(self):
                return


@pytest.fixture
def flight(make_fleet, autopilot_params):
    return lambda firmware="ardupilot": Flight(make_fleet, autopilot_params, firmware)


def _turned_deg(track, center) -> float:
    """The angle swept about ``center`` along the track (deg, signed: + clockwise)."""
    total = 0.0
    angs = [math.atan2(e - center[1], n - center[0]) for n, e, _ in track]
    for a, b in zip(angs, angs[1:]):
        total += (b - a + math.pi) % (2 * math.pi) - math.pi
    return math.degrees(total)


def test_do_jump_loiter_turns_and_speed_change_arduplane(flight):
    f = flight("ardupilot")
    mission = renumber([item(0), item(0, n=300), item(0, n=300, e=300),
                        item(0, JUMP, frame=mav.MAV_FRAME_MISSION, p1=1, p2=1),
                        item(0, SPEED, frame=mav.MAV_FRAME_MISSION, p1=0, p2=18),
                        item(0, TURNS, n=600, e=300, p1=2, p3=-70),
                        item(0, WP, n=600, e=-300)])
    f.vc.mission.load(mission)
    assert f.vc.start_mission(0.0)[0] == mav.MAV_RESULT_ACCEPTED
    f.run(400.0, until=lambda fl: 6 in fl.reached)
    # The jump back to 1 once, then on; the speed change is no NAV item.
    assert f.reached == [1, 2, 1, 2, 5, 6]
    assert any("Jump to #1" in t for t in f.texts)
    # After DO_CHANGE_SPEED the airspeed settles at 18 m/s (within the TECS loop's 0.5).
    i5 = next(k for k, t in enumerate(f.texts) if "Set airspeed 18" in t)
    assert i5 >= 0
    speeds = [s for _, _, s in f.track[-200:]]
    assert np.mean(speeds) == pytest.approx(18.0, abs=0.5)
    # Two turns counter-clockwise (p3 < 0) on a 70 m circle about (600, 300).
    on_circle = [(n, e, s) for n, e, s in f.track
                 if abs(math.hypot(n - 600, e - 300) - 70.0) < 8.0]
    assert _turned_deg(on_circle, (600.0, 300.0)) < -700.0


def test_loiter_unlimited_circles_at_its_radius_and_never_ends(flight):
    f = flight("px4")
    f.vc.mission.load(renumber([item(0, UNLIM, n=300, p3=90)]))
    f.vc.start_mission(0.0)
    f.run(150.0)
    tail = f.track[-300:]
    d = [math.hypot(n - 300.0, e) for n, e, _ in tail]
    assert max(abs(x - 90.0) for x in d) < 3.0
    assert _turned_deg(tail, (300.0, 0.0)) > 0            # clockwise
    assert f.reached == []


def test_takeoff_and_land_in_the_air(flight):
    # ArduPlane skips a takeoff in the air and says so; a land item starts a landing
    # (tests/test_sitl_landing.py flies them down).
    f = flight("ardupilot")
    f.vc.mission.load(renumber([item(0), item(0, mav.MAV_CMD_NAV_TAKEOFF, alt=100.0),
                                item(0, n=300), item(0, 31000, frame=mav.MAV_FRAME_MISSION),
                                item(0, mav.MAV_CMD_NAV_LAND, n=600)]))
    f.vc.start_mission(0.0)
    f.run(120.0)
    assert f.reached[:2] == [1, 2]
    assert any("already flying" in t for t in f.texts)       # at 100 m, not above it
    assert "Skipping invalid cmd #3" in f.texts          # ArduPlane stores it, then skips
    assert "Landing approach start at 100.0m" in f.texts
    assert f.vc.nav.landing is not None
    # PX4 flies a takeoff item in the air as a waypoint.
    p = flight("px4")
    p.vc.mission.load(renumber([item(0, mav.MAV_CMD_NAV_TAKEOFF, n=300), item(0, n=600)]))
    p.vc.start_mission(0.0)
    p.run(80.0, until=lambda fl: 1 in fl.reached)
    assert p.reached == [0, 1]


def test_arduplane_takeoff_item_below_the_vehicle_is_complete_at_once(flight):
    # verify_takeoff: the height above home (100 m) over the item's (80 m): done, and
    # the leg after it starts where the vehicle is.
    f = flight("ardupilot")
    f.vc.mission.load(renumber([item(0), item(0, mav.MAV_CMD_NAV_TAKEOFF, e=500, alt=80.0),
                                item(0, n=600)]))
    f.vc.start_mission(0.0)
    f.run(60.0, until=lambda fl: 2 in fl.reached)
    assert f.reached == [1, 2]
    assert f.texts[0] == "Takeoff complete at 100.00m"
    assert not any("already flying" in t for t in f.texts)


def test_px4_ends_in_a_loiter_and_reposition_moves_it(flight):
    f = flight("px4")
    f.vc.mission.load(renumber([item(0, n=300), item(0, n=300, e=300)]))
    f.vc.start_mission(0.0)
    f.run(200.0)
    assert f.reached == [0, 1]
    assert f.vc.mission.mission_current().mission_state == mav.MISSION_STATE_COMPLETE
    d = [math.hypot(n - 300.0, e - 300.0) for n, e, _ in f.track[-200:]]
    assert max(abs(x - 80.0) for x in d) < 4.0            # NAV_LOITER_RAD
    # DO_REPOSITION with the mode-change flag: Hold about the new point.
    from mission_support import latlon
    lat, lon = latlon(0.0, 300.0)
    assert f.vc.reposition(lat, lon, 100.0, True)[0] == mav.MAV_RESULT_ACCEPTED
    f.run(150.0)
    d = [math.hypot(n, e - 300.0) for n, e, _ in f.track[-200:]]
    assert max(abs(x - 80.0) for x in d) < 4.0


def test_hostile_item_parameters_fly_without_a_nan(flight):
    # What the protocol lets through (ArduPlane stores any command and parameter): a
    # DO_JUMP to NaN, an infinite speed, a NaN loiter radius and time.
    nan, inf = float("nan"), float("inf")
    f = flight("ardupilot")
    f.vc.mission.load(renumber([item(0), item(0, JUMP, frame=mav.MAV_FRAME_MISSION, p1=nan, p2=inf),
                                item(0, SPEED, frame=mav.MAV_FRAME_MISSION, p1=nan, p2=inf),
                                item(0, TIME, n=300, p1=nan, p3=nan)]))
    f.vc.start_mission(0.0)
    f.run(60.0)
    assert np.isfinite(f.cmd.accel_ned_mps2).all() and np.isfinite(f.fleet.x).all()
    d = [math.hypot(n - 300.0, e) for n, e, _ in f.track[-100:]]
    assert max(abs(x - 60.0) for x in d) < 10.0      # the NaN radius is WP_LOITER_RAD


def test_arduplane_guided_circles_its_entry_point_and_moves_to_a_guided_target(flight):
    f = flight("ardupilot")
    assert f.vc.set_mode(1, 15, 0, 0.0)[0] == mav.MAV_RESULT_ACCEPTED       # GUIDED
    f.run(60.0)
    d = [math.hypot(n, e) for n, e, _ in f.track[-100:]]       # entered at (0, 0)
    assert max(abs(x - 60.0) for x in d) < 5.0
    # "Fly here": a MISSION_ITEM with current = 2 moves the circle.
    assert f.vc.guided_position(item(0, n=400, e=200, current=2))
    f.run(120.0)
    d = [math.hypot(n - 400.0, e - 200.0) for n, e, _ in f.track[-100:]]
    assert max(abs(x - 60.0) for x in d) < 5.0


def test_amsl_and_relative_frames_and_the_rtl_altitude_parameter(flight):
    # Home at 0 m AMSL. An AMSL waypoint (MAV_FRAME_GLOBAL_INT) at 130 m, then a float
    # relative one (MAV_FRAME_GLOBAL_RELATIVE_ALT) at 80 m above home.
    f = flight("ardupilot")
    f.vc.mission.load(renumber([item(0), item(0, n=600, alt=130.0, frame=mav.MAV_FRAME_GLOBAL_INT),
                                item(0, n=1200, alt=80.0,
                                     frame=mav.MAV_FRAME_GLOBAL_RELATIVE_ALT)]))
    f.vc.start_mission(0.0)
    f.run(200.0, until=lambda fl: 1 in fl.reached)
    assert float(f.fleet.altitude_m[0]) == pytest.approx(130.0, abs=3.0)
    f.run(200.0, until=lambda fl: 2 in fl.reached)
    assert float(f.fleet.altitude_m[0]) == pytest.approx(80.0, abs=3.0)
    # RTL_ALTITUDE (m above home; ALT_HOLD_RTL in cm before ArduPlane 4.5), set as
    # PARAM_SET sets it: RTL climbs to 120 m.
    assert f.vc.params.set("RTL_ALTITUDE", 120.0) is None
    assert f.vc.params.set("RTL_ALTITUDE", -5.0) is not None        # below -1: refused
    f.vc.start_rtl()
    f.run(120.0)
    assert float(f.fleet.altitude_m[0]) == pytest.approx(120.0, abs=2.0)
    d = [math.hypot(n, e) for n, e, _ in f.track[-100:]]
    assert max(abs(x - 60.0) for x in d) < 5.0
