"""Landing (issue 32 part 3): the glide slope, the flare, the touchdown, the rollout and
the disarm, as ArduPlane and PX4 fly them, and a touchdown too hard for the gear.

The laws' numbers are worked by hand from the firmware's formulas (docs/references.md,
"Landing"); the flights are judged by where the wheels first touched (within 10 m of the
land point along the approach, 3 m across), the sink rate then, the words the vehicle
said and when it disarmed."""
from __future__ import annotations

import math

import numpy as np
import pytest
from mission_support import HOME_LAT, HOME_LON, item
from pymavlink.dialects.v20 import common as mav
from sitl_support import AIRFRAME_TOML, AUTOPILOT_TOML, Client, ThreadedVehicles

from messages.mavlink_profile import MAV_RESULT_CANCELLED

LAND, LAND_START = mav.MAV_CMD_NAV_LAND, mav.MAV_CMD_DO_LAND_START
FT = 0.3048


# --- the laws ----------------------------------------------------------------------------
def test_arduplane_aim_point_and_altitude_target_by_hand():
    from sitl.landing import arduplane_glide_slope, arduplane_target_alt
    # 30 m to lose over a 400 m leg at 15 m/s: 26.7 s, 1.125 m/s; the aim height is 2 s
    # of that (2.25 m, under 2 x LAND_FLARE_ALT); the slope (30 - 2.25) / 400; the flare
    # 2.25 / 0.25 = 9 s, 135 m at 15 m/s (under half the leg). The aim line's far point
    # is 500 m past the aim point: 400 - 135 + 500 = 765 m along, 2.25 - 500 x slope high.
    s = arduplane_glide_slope(30.0, 0.0, 400.0, 15.0, 2.0, 3.0, 0.25)
    assert s.aim_height_m == pytest.approx(2.25)
    assert s.slope == pytest.approx(27.75 / 400.0)
    assert s.flare_distance_m == pytest.approx(135.0)
    assert s.aim_along_m == pytest.approx(765.0)
    assert s.aim_alt_m == pytest.approx(2.25 - 500.0 * 27.75 / 400.0)
    # The target runs from 30 m at the leg's start to that point, linearly.
    assert arduplane_target_alt(30.0, s, 0.0) == pytest.approx(30.0)
    assert arduplane_target_alt(30.0, s, 200.0) == pytest.approx(30.0 - (30.0 + 32.4375) * 200 / 765)
    assert arduplane_target_alt(30.0, s, -50.0) == pytest.approx(30.0)      # before the leg
    # A short leg: the flare may take no more than half of it; a big sink rate's aim
    # height stops at 2 x LAND_FLARE_ALT.
    short = arduplane_glide_slope(30.0, 0.0, 100.0, 15.0, 2.0, 3.0, 0.25)
    assert short.aim_height_m == pytest.approx(6.0) and short.flare_distance_m == 50.0


def test_arduplane_flare_conditions():
    from sitl.landing import arduplane_flare_due
    # LAND_FLARE_ALT 3 m on approach; LAND_FLARE_SEC 2 s at 1.5 m/s is 3 m too, but
    # only past half the leg; past the land point always.
    assert arduplane_flare_due(True, 2.9, 0.5, 0.2, 3.0, 2.0)
    assert not arduplane_flare_due(False, 2.9, 0.5, 0.2, 3.0, 2.0)     # not lined up yet
    assert arduplane_flare_due(True, 3.9, 2.0, 0.6, 3.0, 2.0)          # 3.9 <= 2 x 2
    assert not arduplane_flare_due(True, 3.9, 2.0, 0.4, 3.0, 2.0)
    assert not arduplane_flare_due(True, 3.9, 2.0, 0.6, 3.0, 0.0)      # LAND_FLARE_SEC off
    assert arduplane_flare_due(False, 20.0, 0.0, 1.0, 3.0, 2.0)        # past the land point


def test_arduplane_flare_blends_the_sink_rate_and_the_pitch_floor_with_height():
    from sitl.landing import arduplane_flare_pitch_min_deg, arduplane_flare_progress
    # AP_TECS: a flare begun at 3 m is halfway to TECS_LAND_SINK at 2 m (TECS_FLARE_HGT
    # 1 m), there at 1 m and held below; begun below the holdoff height, there at once.
    assert arduplane_flare_progress(3.0, 3.0, 1.0) == 0.0
    assert arduplane_flare_progress(3.0, 2.0, 1.0) == pytest.approx(0.5)
    assert arduplane_flare_progress(3.0, 1.0, 1.0) == 1.0
    assert arduplane_flare_progress(3.0, 0.4, 1.0) == 1.0
    assert arduplane_flare_progress(0.8, 0.8, 1.0) == 1.0
    # The pitch floor goes from the approach's (-25 deg) to LAND_PITCH_DEG (0) by the
    # height lost of the start height: half of 3 m lost, halfway.
    assert arduplane_flare_pitch_min_deg(3.0, 1.5, 1.0, -25.0, 0.0) == pytest.approx(-12.5)
    assert arduplane_flare_pitch_min_deg(3.0, 0.0, 1.0, -25.0, 0.0) == 0.0
    assert arduplane_flare_pitch_min_deg(0.8, 0.8, 1.0, -25.0, 2.0) == 2.0


def test_px4_glide_slope_altitude_at_a_distance_and_flare_height_from_the_sink_rate():
    from sitl.landing import px4_flare_blend, px4_flare_height_m, px4_glide_slope, px4_target_alt
    # 30 m over 400 m is 4.29 deg, under FW_LND_ANG 5 deg: kept. 200 m out the slope is
    # 15 m up; a vehicle at 20 m is sent down to it, one at 10 m holds its 10 m.
    slope, length = px4_glide_slope(30.0, 400.0, 5.0)
    assert (slope, length) == (pytest.approx(0.075), 400.0)
    assert px4_target_alt(0.0, 30.0, slope, 200.0, 20.0) == pytest.approx(15.0)
    assert px4_target_alt(0.0, 30.0, slope, 200.0, 10.0) == 10.0
    assert px4_target_alt(0.0, 30.0, slope, 600.0, 40.0) == pytest.approx(30.0)   # no higher
    # 50 m over 400 m (7.1 deg) is too steep: the slope is tan(5 deg), 571.5 m long.
    slope, length = px4_glide_slope(50.0, 400.0, 5.0)
    assert slope == pytest.approx(math.tan(math.radians(5.0)))
    assert length == pytest.approx(50.0 / math.tan(math.radians(5.0)))
    # Flare height max(FW_LND_FL_TIME x sink, FW_LND_FLALT): 12 m/s down 5 deg sinks at
    # 12 sin(5 deg) = 1.046 m/s, so 1.046 m; a slow sink flares at the 0.5 m floor.
    assert px4_flare_height_m(1.0, 12.0 * math.sin(math.radians(5.0)), 0.5) == \
        pytest.approx(1.0459, abs=1e-4)
    assert px4_flare_height_m(1.0, 0.3, 0.5) == 0.5
    # The blend is the square root of the elapsed part of FW_LND_FL_TIME.
    assert px4_flare_blend(0.25, 1.0) == pytest.approx(0.5)
    assert px4_flare_blend(3.0, 1.0) == 1.0


def test_the_gear_limit_is_7_ft_s_for_the_paper_mav():
    from sitl.airframe import load_airframe
    from sitl.landing import GEAR_SINK_LIMIT_MPS, is_crash
    af = load_airframe(AIRFRAME_TOML)
    # 14 CFR 23.473(d): V = 4.4 (W/S)^0.25 ft/s, W/S in lb/ft^2, at least 7 ft/s.
    ws_lb_ft2 = af.mass_kg / 0.45359237 / (af.area_m2 / FT ** 2)
    v_fps = max(7.0, min(10.0, 4.4 * ws_lb_ft2 ** 0.25))
    assert v_fps == 7.0 and GEAR_SINK_LIMIT_MPS == pytest.approx(2.1336)
    assert is_crash(2.2) and not is_crash(2.0)


def test_the_pitch_floor_and_the_closed_throttle():
    from sitl.landing import Demand, longitudinal_accel
    from sitl.navigation import SpeedHeight
    sh = SpeedHeight(5.0, 5.0, 5.0, 3.0)
    # Holding height (no error, no climb) at 15 m/s, 1 deg nose down under a 0 deg floor:
    # the flight path is turned up at V (theta_c - theta) / tau = 15 x 0.01745 / 0.5.
    up, along = longitudinal_accel(Demand(100.0, 0.0, 15.0, 5.0, 1.0, 0.0), 100.0, 0.0, 15.0,
                                   math.radians(-1.0), sh)
    assert up == pytest.approx(15.0 * math.radians(1.0) / 0.5)
    assert along == -3.0                         # throttle closed: the largest deceleration
    up, along = longitudinal_accel(Demand(100.0, 0.0, 15.0, 5.0, hold_down=True), 100.0, 0.0,
                                   15.0, 0.0, sh)
    assert up == -3.0 and along == 0.0


# --- flights, one vehicle, its own control loop -------------------------------------------
class Flight:
    """One vehicle at ``start_alt_m`` over home heading north, flown step by step through
    VehicleControl as the host and the lockstep runner fly it."""

    def __init__(self, firmware: str, params: dict | None = None, start_alt_m: float = 30.0):
        from sitl.airframe import load_airframe
        from sitl.autopilot import load_autopilot
        from sitl.fleet import Commands, Fleet, InitialCondition
        from sitl.params import param_table_for
        from sitl.streams import Geo
        from sitl.vehicle_logic import VehicleControl
        ap = load_autopilot(AUTOPILOT_TOML)
        self.fleet = Fleet(load_airframe(AIRFRAME_TOML), ap,
                           [InitialCondition(np.array([0.0, 0.0, -start_alt_m]))])
        self.cmd = Commands.for_fleet(self.fleet)
        table = param_table_for(firmware, ap)
        for k, v in (params or {}).items():
            assert table.set(k, v) is None, k
        self.vc = VehicleControl(self.fleet, self.cmd, 0, table, firmware,
                                 origin=Geo(HOME_LAT, HOME_LON, 0.0))
        self.said: list[tuple[float, int, str]] = []      # (time, severity, text)
        self.touchdown_s: float | None = None
        self.states: set[int] = set()

    def run(self, limit_s: float, until=None) -> None:
        f, vc = self.fleet, self.vc
        while f.time_s < limit_s and not (until and until(self)):
            vc.tick(f.time_s)
            f.step(self.cmd, f.dt_s)
            for severity, box in ((mav.MAV_SEVERITY_INFO, vc.texts),
                                  (mav.MAV_SEVERITY_CRITICAL, vc.critical),
                                  (mav.MAV_SEVERITY_EMERGENCY, vc.emergency)):
                self.said.extend((f.time_s, severity, t) for t in box)
                box.clear()
            self.states.add(vc.landed_state)
            if self.touchdown_s is None and f.on_ground[0]:
                self.touchdown_s = f.time_s

    def texts(self) -> list[str]:
        return [t for _, _, t in self.said]

    def said_at(self, prefix: str) -> float:
        return next(t for t, _, s in self.said if s.startswith(prefix))


def _on_the_point(ne, land_n: float) -> None:
    """Within 10 m of the land point along the (northward) approach, 3 m across."""
    assert abs(ne[0] - land_n) <= 10.0 and abs(ne[1]) <= 3.0, ne


def test_arduplane_flies_its_landing_sequence_down_to_the_land_point_and_disarms_20_s_later():
    f = Flight("ardupilot")
    f.vc.mission.load([item(0, alt=0.0), item(1, n=200, alt=30),
                       item(2, LAND_START, n=300, alt=0), item(3, n=400, alt=30),
                       item(4, LAND, n=800, alt=0)])
    # MAV_CMD_DO_LAND_START: the nearest DO_LAND_START, AUTO from there.
    assert f.vc.land_start(0.0) == (mav.MAV_RESULT_ACCEPTED, None)
    assert f.vc.ap_mode == 10 and f.vc.mission.current_seq == 3
    f.run(120.0, until=lambda fl: not fl.vc.armed)
    ld = f.vc.nav.landing
    assert ld is not None and not ld.crashed and not f.vc.crashed
    _on_the_point(ld.touchdown_ne, 800.0)
    assert 0.0 < ld.touchdown_sink_mps < 2.1336
    texts = f.texts()
    assert texts[0] == "Landing sequence start"
    assert "Landing approach start at 30.0m" in texts
    assert any(t.startswith("Landing glide slope ") and t.endswith(" degrees") for t in texts)
    flare = next(t for t in texts if t.startswith("Flare "))
    assert float(flare.split("m ")[0][6:]) <= 3.0 + 0.1         # LAND_FLARE_ALT, a step late
    # Disarmed LAND_DISARMDELAY (20 s) after the wheels touched, at the next step.
    assert texts[-1] == "Auto disarmed"
    assert f.said_at("Auto disarmed") - f.touchdown_s == pytest.approx(20.0, abs=0.011)
    assert {mav.MAV_LANDED_STATE_LANDING, mav.MAV_LANDED_STATE_ON_GROUND} <= f.states
    assert f.vc.landed_state == mav.MAV_LANDED_STATE_ON_GROUND and not f.vc.in_air
    # Once disarmed, the statistics line, and the rollout ends at rest on the runway line.
    f.run(f.fleet.time_s + 15.0)
    assert f.texts()[-1].startswith("Distance from LAND point=")
    assert np.abs(f.fleet.vel_ned_mps[0]).max() < 1e-6 and abs(f.fleet.pos_ned_m[0, 1]) <= 3.0


def _most_flare_pitch_deg(params) -> float:
    f = Flight("ardupilot", params, start_alt_m=20.0)
    f.vc.mission.load([item(0, alt=0.0), item(1, n=200, alt=20), item(2, n=400, alt=20),
                       item(3, LAND, n=700, alt=0)])
    f.vc.start_mission(0.0)
    most = -90.0

    def flaring(fl):
        nonlocal most
        ld = fl.vc.nav.landing
        if ld is not None and ld.stage == "flare":
            most = max(most, math.degrees(fl.fleet.euler_rad[0][1]))
        return ld is not None and ld.touchdown_ne is not None
    f.run(120.0, until=flaring)
    assert not f.vc.nav.landing.crashed
    return most


def test_arduplane_flare_pitch_is_capped_by_tecs_land_pmax():
    # Throttle closed in the flare, the nose rises to hold the sink as the speed bleeds;
    # TECS_LAND_PMAX caps it. Here the cap acts on the flight path through the pitch
    # loop (0.5 s) while the angle of attack still grows as the speed falls (about
    # 1 deg of the stall's 9 deg over that lag), so the pitch may pass the cap by that.
    free = _most_flare_pitch_deg({"TECS_LAND_PMAX": 0.0})     # 0: the normal limits
    capped = _most_flare_pitch_deg({"TECS_LAND_PMAX": 4.0})
    assert free > 6.0                      # the flare goes well above 4 deg uncapped
    assert capped <= 4.0 + 1.5 and capped < free - 1.0, (capped, free)


def test_px4_lands_a_mission_ending_in_nav_land_and_disarms_com_disarm_land_later():
    # The paper MAV stalls near PX4's FW_AIRSPD_MIN (10 m/s, the default landing
    # airspeed): a PX4 user sets FW_LND_AIRSPD for such an airframe, here 12 m/s.
    f = Flight("px4", {"FW_LND_AIRSPD": 12.0})
    f.vc.mission.load([item(0, n=200, alt=30), item(1, n=400, alt=30), item(2, LAND, n=800, alt=0)])
    assert f.vc.start_mission(0.0)[0] == mav.MAV_RESULT_ACCEPTED
    f.run(120.0, until=lambda fl: not fl.vc.armed)
    ld = f.vc.nav.landing
    assert ld is not None and not ld.crashed
    _on_the_point(ld.touchdown_ne, 800.0)
    assert 0.0 < ld.touchdown_sink_mps < 2.1336
    assert f.texts()[-3:] == ["Landing, flaring", "Landing detected", "Disarmed by landing"]
    assert f.said_at("Disarmed by landing") - f.touchdown_s == pytest.approx(2.0, abs=0.011)
    assert f.vc.reached[-1] == 2 and f.vc.nav.complete         # the land item is reached
    assert {mav.MAV_LANDED_STATE_LANDING, mav.MAV_LANDED_STATE_ON_GROUND} <= f.states


@pytest.mark.parametrize("height_m, final_m", [(20.0, 300.0), (50.0, 600.0)])
def test_px4_touches_down_on_the_point_from_shallow_and_steep_finals(height_m, final_m):
    # 3.8 deg and 4.8 deg, both under FW_LND_ANG: the slope ends at the land point and
    # the flare (below about 1 m) floats little at 0.25 m/s.
    f = Flight("px4", {"FW_LND_AIRSPD": 12.0}, start_alt_m=height_m)
    f.vc.mission.load([item(0, n=200, alt=height_m), item(1, n=400, alt=height_m),
                       item(2, LAND, n=400 + final_m, alt=0)])
    f.vc.start_mission(0.0)
    f.run(200.0, until=lambda fl: fl.vc.nav.landing is not None
          and fl.vc.nav.landing.touchdown_ne is not None)
    _on_the_point(f.vc.nav.landing.touchdown_ne, 400.0 + final_m)
    assert f.vc.nav.landing.touchdown_sink_mps < 1.0


def test_a_landing_too_steep_for_the_gear_is_a_crash_the_vehicle_reports():
    # No flare (LAND_FLARE_ALT and _SEC 0) down 40 m over 200 m (11.3 deg) at 15 m/s:
    # 15 sin(11.3 deg) = 2.9 m/s on the slope, over the gear's 2.13 m/s.
    f = Flight("ardupilot", {"LAND_FLARE_ALT": 0.0, "LAND_FLARE_SEC": 0.0}, start_alt_m=40.0)
    f.vc.mission.load([item(0, alt=0.0), item(1, n=400, alt=40), item(2, LAND, n=600, alt=0)])
    f.vc.start_mission(0.0)
    f.run(80.0, until=lambda fl: fl.touchdown_s is not None)
    f.run(f.fleet.time_s + 0.05)
    ld = f.vc.nav.landing
    assert f.vc.crashed and ld.crashed and ld.touchdown_sink_mps > 2.1336
    crash = {sev: t for _, sev, t in f.said if sev != mav.MAV_SEVERITY_INFO}
    assert crash[mav.MAV_SEVERITY_EMERGENCY].startswith("Crash: touchdown ")
    # Within 75 m of the land point ArduPlane calls it a hard landing (CRASH_DETECT 0).
    assert crash[mav.MAV_SEVERITY_CRITICAL] == "Hard Landing Detected - no action taken"
    assert not f.vc.in_air                        # no bounce: down, and it stays down


# --- over MAVLink --------------------------------------------------------------------------
def _air_spec(cport, gport, firmware, alt_m, params):
    from sitl.scenario_file import single_vehicle
    spec = single_vehicle(1, HOME_LAT, HOME_LON, 0.0, alt_m, 0.0, 15.0)
    v = spec.vehicles[0]
    v.companion_port, v.gcs_port, v.firmware, v.params = cport, gport, firmware, params
    spec.field.gps = "ideal"
    return spec


@pytest.mark.timeout(60)
def test_over_mavlink_a_crash_says_emergency_in_statustext_and_heartbeat():
    from mission_support import upload
    comp, gcs = Client(), Client(sysid=255, compid=mav.MAV_COMP_ID_MISSIONPLANNER)
    v = ThreadedVehicles(_air_spec(comp.port, gcs.port, "ardupilot", 40.0,
                                   {"LAND_FLARE_ALT": 0.0, "LAND_FLARE_SEC": 0.0}), speedup=20.0)
    try:
        comp.wait("HEARTBEAT", 5.0)
        gcs.wait("HEARTBEAT", 5.0)            # the GCS link knows its peer
        ack, _ = upload(gcs, [item(0, alt=0.0), item(1, n=400, alt=40),
                              item(2, LAND, n=600, alt=0)], target=(1, 1))
        assert ack.type == mav.MAV_MISSION_ACCEPTED
        gcs.send(mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_MISSION_START, 0,
                                                  0, 0, 0, 0, 0, 0, 0))
        texts: list = []
        gcs.wait("STATUSTEXT", 20.0, collect=texts,
                 cond=lambda m: m.severity == mav.MAV_SEVERITY_EMERGENCY)
        assert texts[-1].text.startswith("Crash: touchdown ")
        hb = gcs.wait("HEARTBEAT", 3.0, cond=lambda m: m.system_status == mav.MAV_STATE_EMERGENCY)
        assert hb is not None
        ext = gcs.wait("EXTENDED_SYS_STATE", 3.0)
        assert ext.landed_state == mav.MAV_LANDED_STATE_ON_GROUND
    finally:
        v.stop()
        comp.close()
        gcs.close()


# --- how a landing is started ----------------------------------------------------------------
def _sequence(home: bool) -> list:
    """A survey leg, then a landing sequence: DO_LAND_START, a final 400 m long, NAV_LAND."""
    head = [item(0, alt=0.0)] if home else []
    return head + [item(0, n=-400, alt=30), item(0, LAND_START, n=300, alt=0),
                   item(0, n=400, alt=30), item(0, LAND, n=800, alt=0)]


def _renumbered(items):
    from dataclasses import replace
    return [replace(it, seq=k) for k, it in enumerate(items)]


def test_arduplane_rtl_autoland_2_goes_to_the_landing_sequence_at_once_and_0_does_not():
    f = Flight("ardupilot", {"RTL_AUTOLAND": 2})
    f.vc.mission.load(_renumbered(_sequence(home=True)))
    f.vc.start_rtl()
    assert f.vc.ap_mode == 10 and f.vc.mission.current_seq == 3      # AUTO, past the marker
    assert f.vc.texts == ["Landing sequence start"]
    off = Flight("ardupilot")                                       # RTL_AUTOLAND 0
    off.vc.mission.load(_renumbered(_sequence(home=True)))
    off.vc.start_rtl()
    assert off.vc.ap_mode == 11 and off.vc.nav.landing is None       # RTL, home


def test_arduplane_rtl_autoland_1_lands_by_the_sequence_once_home_is_reached():
    # RTL at 30 m (RTL_ALTITUDE) to home, 60 m circle; there: AUTO from DO_LAND_START.
    f = Flight("ardupilot", {"RTL_AUTOLAND": 1, "RTL_ALTITUDE": 30})
    f.vc.mission.load(_renumbered(_sequence(home=True)))
    f.vc.start_rtl()
    assert f.vc.ap_mode == 11
    f.run(60.0, until=lambda fl: fl.vc.ap_mode == 10)
    assert f.vc.ap_mode == 10 and "Landing sequence start" in f.texts()
    f.run(200.0, until=lambda fl: not fl.vc.armed)
    assert not f.vc.armed and f.vc.nav.landing.touchdown_ne is not None
    _on_the_point(f.vc.nav.landing.touchdown_ne, 800.0)


def test_do_land_start_without_a_landing_sequence_is_refused_and_px4_starts_its_mission_there():
    # Without a DO_LAND_START: ArduPlane FAILED ("Unable to start landing sequence"), PX4's
    # navigator CANCELLED ("planned mission landing not available").
    for firmware, refused in (("ardupilot", mav.MAV_RESULT_FAILED),
                              ("px4", MAV_RESULT_CANCELLED)):
        f = Flight(firmware)
        f.vc.mission.load([item(0, n=200, alt=30)])
        result, why = f.vc.land_start(0.0)
        assert result == refused and why
    p = Flight("px4")
    p.vc.mission.load(_renumbered(_sequence(home=False)))
    assert p.vc.land_start(0.0) == (mav.MAV_RESULT_ACCEPTED, None)
    # Mission mode from the marker (seq 1), flown past at once: on to the final's start.
    assert p.vc.px4_mode.sub_mode == 4 and p.vc.mission.current_seq == 2
    p.run(60.0, until=lambda fl: fl.vc.nav.landing is not None)
    assert p.vc.mission.current_seq == 3 and p.vc.landed_state == mav.MAV_LANDED_STATE_LANDING


@pytest.mark.timeout(30)
def test_over_mavlink_arduplane_answers_do_land_start_and_nav_land_as_it_does():
    from mission_support import upload
    comp, gcs = Client(), Client(sysid=255, compid=mav.MAV_COMP_ID_MISSIONPLANNER)
    v = ThreadedVehicles(_air_spec(comp.port, gcs.port, "ardupilot", 30.0, {}), speedup=1.0)
    try:
        gcs.wait("HEARTBEAT", 5.0)
        assert gcs.command(LAND_START, target=(1, 1)).result == mav.MAV_RESULT_FAILED
        assert gcs.command(LAND, target=(1, 1)).result == mav.MAV_RESULT_UNSUPPORTED
        ack, _ = upload(gcs, _renumbered(_sequence(home=True)), target=(1, 1))
        assert ack.type == mav.MAV_MISSION_ACCEPTED
        said: list = []
        assert gcs.command(LAND_START, target=(1, 1)).result == mav.MAV_RESULT_ACCEPTED
        gcs.wait("STATUSTEXT", 3.0, collect=said, cond=lambda m: m.text == "Landing sequence start")
        hb = gcs.wait("HEARTBEAT", 3.0, cond=lambda m: m.custom_mode == 10)       # AUTO
        assert hb is not None
        cur = gcs.wait("MISSION_CURRENT", 3.0, cond=lambda m: m.seq == 3)   # the final's start
        assert cur is not None
    finally:
        v.stop()
        comp.close()
        gcs.close()
