"""MAVSDK scripts equivalent to MAVSDK-Python's examples that fly ground to ground,
written against the native MAVSDK the other tests use, each against one vehicle
started on the ground (as ``formation-sitl --sysid 1 --on-ground``):

- ``takeoff_and_land`` (PX4): arm, takeoff(), hold a while, land(), until in_air turns
  false and the vehicle disarms itself.
- ``mission`` with a return and a landing (PX4): the Mission plugin (a takeoff item,
  waypoints, return to launch after the mission). A fixed-wing PX4's Return circles
  home (rc.fw_defaults sets RTL_LAND_DELAY -1: no landing at home), so the script
  lands there with land(), as a PX4 fixed-wing pilot does without a mission landing.
- ``offboard_attitude`` then land() (PX4): offboard attitude setpoints in the air,
  Offboard.stop() (back to Hold), land().
- ``goto`` and ``do_orbit`` (PX4): takeoff(), goto_location() (Hold about the point),
  do_orbit() (Hold about its point on its radius); ArduPlane refuses do_orbit.
- ``manual_control`` (PX4): sticks, takeoff(), start_position_control(), the course
  held through a crosswind, the roll stick turning it.
- ``mission`` on ArduPlane (MissionRaw: home, NAV_TAKEOFF ... DO_LAND_START ...
  NAV_LAND): AUTO takes off, flies and lands it and disarms LAND_DISARMDELAY after the
  touchdown; land() in the air is UNSUPPORTED there (a plane without a quadplane has
  no MAV_CMD_NAV_LAND), as MAVSDK's takeoff() is FAILED (tests/test_mavsdk_takeoff.py).

The PX4 vehicle is configured as a PX4 user configures an airframe that stalls near
FW_AIRSPD_MIN: FW_LND_AIRSPD 12 m/s (docs/sitl.md, Landing); the scripts themselves
set only what the examples set through MAVSDK (the takeoff and return altitudes)."""
from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mav

mavsdk = pytest.importorskip("mavsdk")

from mavsdk_support import Run  # noqa: E402 - after the mavsdk skip, as pytest documents
from mission_support import latlon, ne_of  # noqa: E402
from test_sitl_mavsdk import _until  # noqa: E402

NAV_LOITER_RAD_M = 80.0                   # PX4's default: Land mode's and Return's circle
PX4_AIRFRAME = {"FW_LND_AIRSPD": 12.0}


def _takeoff(run: Run, altitude_m: float) -> None:
    """action.takeoff() to ``altitude_m`` (MIS_TAKEOFF_ALT), until PX4 holds there."""
    from mavsdk.plugins.telemetry import FlightMode, LandedState
    tel = run.tel
    run.action.set_takeoff_altitude(altitude_m)
    run.action.arm()
    run.action.takeoff()
    # Takeoff (landed_state TAKEOFF) first; PX4 was in Hold on the ground before it.
    _until(lambda: tel.landed_state() == LandedState.TAKING_OFF, 5.0, "TAKING_OFF")
    _until(lambda: tel.flight_mode() == FlightMode.HOLD, 30.0, "Hold after the takeoff")
    assert tel.in_air() and tel.position().relative_altitude_m > altitude_m - 1.0


def _land_here(run: Run, limit_s: float):
    """action.land(): PX4's Land mode corkscrews down on NAV_LOITER_RAD about where it
    was asked; LANDING, then on the ground, then disarmed COM_DISARM_LAND later."""
    from mavsdk.plugins.telemetry import FlightMode, LandedState
    tel = run.tel
    run.action.land()                     # raises ActionError unless ACCEPTED
    _until(lambda: tel.flight_mode() == FlightMode.LAND, 5.0, "Land mode")
    _until(lambda: tel.landed_state() == LandedState.LANDING, 5.0, "LANDING")
    ld = run.landed_and_disarmed(limit_s)
    (n, e), (cn, ce) = ld.touchdown_ne, ld.leg.b
    assert abs(math.hypot(n - cn, e - ce) - NAV_LOITER_RAD_M) < 10.0, (n, e, cn, ce)
    assert run.ep.counters[f"cmd_{mav.MAV_CMD_NAV_LAND}_result_{mav.MAV_RESULT_ACCEPTED}"] == 1
    return ld


@pytest.mark.timeout(90)
def test_takeoff_and_land_on_px4():
    run = Run("px4", 8.0, PX4_AIRFRAME)
    try:
        _takeoff(run, 20.0)
        run.sim_wait(10.0)                # the example's sleep(10), circling in Hold
        assert run.tel.in_air()
        _land_here(run, 60.0)
    finally:
        run.close()


@pytest.mark.timeout(120)
def test_mission_with_return_then_land_on_px4():
    from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan
    from mavsdk.plugins.telemetry import FlightMode
    run = Run("px4", 10.0, PX4_AIRFRAME)
    nan = float("nan")

    def waypoint(n, e, action=MissionItem.VehicleAction.NONE):
        lat, lon = latlon(n, e)
        return MissionItem(lat, lon, 30.0, 15.0, True, nan, nan, MissionItem.CameraAction.NONE,
                           nan, nan, nan, nan, nan, action)

    try:
        mission = Mission(run.system)
        # Off the runway (east) to a takeoff item 250 m out, a corner, then home.
        plan = [waypoint(0, 250, MissionItem.VehicleAction.TAKEOFF), waypoint(250, 250)]
        mission.set_return_to_launch_after_mission(True)
        run.action.set_return_to_launch_altitude(30.0)             # RTL_RETURN_ALT
        mission.upload_mission(MissionPlan(plan))
        stored = [it.command for it in run.ep.control.mission.items]
        assert stored[0] == mav.MAV_CMD_NAV_TAKEOFF
        assert stored[-1] == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH
        run.action.arm()
        mission.start_mission()
        _until(lambda: run.tel.flight_mode() == FlightMode.MISSION, 5.0, "Mission mode")
        _until(lambda: run.tel.in_air(), 10.0, "in the air")
        # The mission's end switches PX4 to Return; it circles home at 30 m.
        _until(lambda: run.tel.flight_mode() == FlightMode.RETURN_TO_LAUNCH, 60.0, "Return")
        home_circle = NAV_LOITER_RAD_M + 10.0

        def near_home():
            p = run.tel.position()
            return math.hypot(*ne_of(p.latitude_deg, p.longitude_deg)) < home_circle
        _until(near_home, 60.0, "home")
        assert run.tel.in_air()
        ld = _land_here(run, 60.0)
        assert math.hypot(*ld.leg.b) < home_circle               # Land mode's centre
    finally:
        run.close()


@pytest.mark.timeout(90)
def test_offboard_attitude_then_land_on_px4():
    from mavsdk.plugins.offboard import Attitude, Offboard
    from mavsdk.plugins.telemetry import FlightMode
    # x4: MAVSDK repeats the last setpoint at 20 Hz of wall time, 0.2 s simulated,
    # well inside COM_OF_LOSS_T.
    run = Run("px4", 4.0, PX4_AIRFRAME)
    try:
        offboard = Offboard(run.system)
        _takeoff(run, 20.0)
        # The example's way: an initial setpoint, start, then a bank each way and level
        # (degrees, thrust 0..1); a fixed wing keeps some pitch and thrust to hold height.
        offboard.set_attitude(Attitude(0.0, 3.0, 0.0, 0.5))
        offboard.start()
        _until(lambda: run.tel.flight_mode() == FlightMode.OFFBOARD, 5.0, "Offboard")
        fleet = run.vehicle.host.fleet
        for roll_deg in (20.0, -20.0, 0.0):
            offboard.set_attitude(Attitude(roll_deg, 3.0, 0.0, 0.5))
            run.sim_wait(3.0)
            assert math.degrees(fleet.euler_rad[0][0]) == pytest.approx(roll_deg, abs=3.0)
        assert run.tel.in_air()
        offboard.stop()                   # PX4: back to Hold
        _until(lambda: run.tel.flight_mode() == FlightMode.HOLD, 5.0, "Hold")
        _land_here(run, 60.0)
        assert run.ep.counters["attitude_accepted"] > 0
    finally:
        run.close()


@pytest.mark.timeout(120)
def test_mission_with_a_landing_sequence_on_arduplane():
    from mavsdk.plugins.action import ActionError, ActionResult
    from mavsdk.plugins.mission_raw import MissionItem, MissionRaw
    run = Run("ardupilot", 10.0)
    rel = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT

    def raw(seq, command, n, e, alt):
        lat, lon = latlon(n, e)
        return MissionItem(seq, rel, command, int(seq == 1), 1, 0, 0, 0, 0,
                           int(round(lat * 1e7)), int(round(lon * 1e7)), alt, 0)

    try:
        missions = MissionRaw(run.system)
        # Item 0 is home (MissionRaw on ArduPilot); the final is 30 m over 400 m east.
        home = MissionItem(0, mav.MAV_FRAME_GLOBAL, mav.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
                           473977420, 85455940, 0.0, 0)
        land_ne = (0.0, 1100.0)
        items = [home, raw(1, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 30.0),
                 raw(2, mav.MAV_CMD_NAV_WAYPOINT, 0, 450, 30.0),
                 raw(3, mav.MAV_CMD_DO_LAND_START, 0, 600, 0.0),
                 raw(4, mav.MAV_CMD_NAV_WAYPOINT, 0, 700, 30.0),
                 raw(5, mav.MAV_CMD_NAV_LAND, *land_ne, 0.0)]
        missions.upload_mission(items)
        run.action.arm()
        missions.start_mission()          # AUTO; on the ground at NAV_TAKEOFF: takes off
        _until(lambda: run.tel.in_air(), 15.0, "in the air")
        with pytest.raises(ActionError) as err:
            run.action.land()
        assert err.value.args[0] == ActionResult.UNSUPPORTED
        ld = run.landed_and_disarmed(60.0)
        n, e = ld.touchdown_ne
        assert abs(e - land_ne[1]) <= 10.0 and abs(n - land_ne[0]) <= 3.0, (n, e)
        assert run.ep.control.ap_mode == 10                         # still AUTO
    finally:
        run.close()


def _circle_flown(fleet, center_ne, seconds_s: float, sim_wait) -> tuple[float, float, float]:
    """Over ``seconds_s`` simulated: the mean distance from ``center_ne``, the mean
    altitude, and the mean of r x v (> 0: clockwise seen from above, north to east)."""
    dist, alt, turn = [], [], []
    for _ in range(int(seconds_s)):
        sim_wait(1.0)
        (n, e, d), (vn, ve, _) = fleet.pos_ned_m[0], fleet.vel_ned_mps[0]
        rn, re = n - center_ne[0], e - center_ne[1]
        dist.append(math.hypot(rn, re))
        alt.append(-d)
        turn.append(rn * ve - re * vn)
    return sum(dist) / len(dist), sum(alt) / len(alt), sum(turn) / len(turn)


@pytest.mark.timeout(120)
def test_goto_then_orbit_on_px4():
    # MAVSDK-Python's goto.py and do_orbit.py: arm, takeoff, then goto_location (PX4:
    # DO_REPOSITION into Hold, circling the point on NAV_LOITER_RAD) and do_orbit (PX4
    # fixed wing: Hold about its point on |radius|, clockwise for radius > 0).
    from mavsdk.plugins.action import ActionError, OrbitYawBehavior
    from mavsdk.plugins.telemetry import FlightMode
    run = Run("px4", 10.0, PX4_AIRFRAME)
    fleet = run.vehicle.host.fleet
    try:
        _takeoff(run, 20.0)
        goal_ne, goal_alt = (300.0, 200.0), 40.0            # AMSL: home is at 0 m
        run.action.goto_location(*latlon(*goal_ne), goal_alt, 0.0)
        _until(lambda: run.tel.flight_mode() == FlightMode.HOLD, 5.0, "Hold")
        run.sim_wait(60.0)                                   # 360 m away at 15 m/s, then on
        r, alt, turn = _circle_flown(fleet, goal_ne, 20.0, run.sim_wait)
        assert abs(r - NAV_LOITER_RAD_M) < 10.0 and abs(alt - goal_alt) < 3.0, (r, alt)
        # The orbit: 120 m counter-clockwise about a point 200 m west of the goal, 10 m up.
        orbit_ne, orbit_alt = (300.0, 0.0), 50.0
        run.action.do_orbit(-120.0, 2.0, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER,
                            *latlon(*orbit_ne), orbit_alt)
        assert run.tel.flight_mode() == FlightMode.HOLD
        run.sim_wait(60.0)
        r, alt, turn = _circle_flown(fleet, orbit_ne, 20.0, run.sim_wait)
        assert abs(r - 120.0) < 10.0 and abs(alt - orbit_alt) < 3.0 and turn < 0.0, (r, alt, turn)
        assert run.ep.counters[f"cmd_{mav.MAV_CMD_DO_ORBIT}_result_{mav.MAV_RESULT_ACCEPTED}"] == 1
    finally:
        run.close()
    # ArduPlane has no MAV_CMD_DO_ORBIT: MAVSDK's do_orbit() there is refused.
    run = Run("ardupilot", 10.0)
    try:
        with pytest.raises(ActionError):
            run.action.do_orbit(120.0, 2.0, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER,
                                *latlon(0.0, 0.0), 50.0)
        assert run.ep.counters[f"cmd_{mav.MAV_CMD_DO_ORBIT}_result_{mav.MAV_RESULT_UNSUPPORTED}"] == 1
    finally:
        run.close()


@pytest.mark.timeout(120)
def test_manual_control_in_position_mode_on_px4():
    # MAVSDK-Python's manual_control.py: sticks before and after arming, takeoff,
    # start_position_control(), then the sticks fly it. PX4's fixed-wing Position mode:
    # roll and yaw centred, the course the vehicle flew is held as a line (and the
    # altitude as in Altitude); the roll stick banks it, and centred again it holds the
    # new course.
    import threading

    from mavsdk.plugins.manual_control import ManualControl
    from mavsdk.plugins.telemetry import FlightMode
    run = Run("px4", 4.0, PX4_AIRFRAME)      # x4: the sticks' 25 Hz wall is 6 Hz simulated
    fleet = run.vehicle.host.fleet
    sticks = [0.0, 0.0, 0.5, 0.0]            # pitch, roll, throttle (0..1), yaw
    stop = threading.Event()
    manual = ManualControl(run.system)

    def send():
        while not stop.wait(0.04):
            manual.set_manual_control_input(*sticks)

    sender = threading.Thread(target=send, daemon=True)
    try:
        _takeoff(run, 20.0)
        manual.set_manual_control_input(*sticks)     # MAVSDK wants an input before the mode
        sender.start()
        manual.start_position_control()
        _until(lambda: run.tel.flight_mode() == FlightMode.POSCTL, 5.0, "Position mode")

        def course_deg():
            vn, ve, _ = fleet.vel_ned_mps[0]
            return math.degrees(math.atan2(ve, vn))

        def held(seconds_s):
            """Course spread (deg) and altitude spread (m) over ``seconds_s`` simulated."""
            courses, alts = [], []
            for _ in range(int(seconds_s)):
                run.sim_wait(1.0)
                courses.append(course_deg())
                alts.append(-float(fleet.pos_ned_m[0][2]))
            spread = max(abs((c - courses[0] + 180.0) % 360.0 - 180.0) for c in courses)
            return spread, max(alts) - min(alts), courses[-1]

        run.sim_wait(8.0)                      # Hold's circle left: the lock engages level
        spread, alt_spread, before = held(10.0)
        assert spread < 2.0 and alt_spread < 2.0, (spread, alt_spread)
        # A crosswind from the right (SIM_WIND_DIR: where it blows from): held wings level
        # (Altitude) the track would turn atan(4 / 15) = 15 deg downwind; Position holds
        # the line, crabbed into the wind.
        from mavsdk.plugins.param import Param
        param = Param(run.system)
        param.set_param_float("SIM_WIND_DIR", (before + 90.0) % 360.0)
        param.set_param_float("SIM_WIND_SPD", 4.0)
        run.sim_wait(15.0)
        spread, alt_spread, crabbed = held(10.0)
        assert abs((crabbed - before + 180.0) % 360.0 - 180.0) < 3.0 and spread < 2.0, \
            (before, crabbed, spread)
        param.set_param_float("SIM_WIND_SPD", 0.0)
        run.sim_wait(10.0)
        _, _, before = held(5.0)
        sticks[1] = 0.5                        # half right roll: FW_R_LIM / 2 = 25 deg
        run.sim_wait(4.0)
        sticks[1] = 0.0
        run.sim_wait(4.0)
        spread, alt_spread, after = held(10.0)
        turned = (after - before) % 360.0      # to the right: the course grew
        assert 20.0 < turned < 180.0 and spread < 2.0 and alt_spread < 2.0, \
            (turned, spread, alt_spread)
        assert run.tel.in_air()
    finally:
        stop.set()
        if sender.is_alive():
            sender.join(1.0)
        run.close()
