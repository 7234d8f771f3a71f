"""On the ground (issue 32 part 1): the ground contact under the plant, arming by
MAV_CMD_COMPONENT_ARM_DISARM with each firmware's pre-arm checks, PX4's pre-flight
auto-disarm, EXTENDED_SYS_STATE's landed state, and airborne starts left alone.

The numbers are worked by hand from the physics and the firmware's documents
(docs/references.md, "Arming and the ground"), never read off the code."""
from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav
from sitl_support import AIRFRAME_TOML, AUTOPILOT_TOML, Client, ThreadedVehicles

G = 9.80665


@pytest.fixture(scope="module")
def plant():
    from sitl.airframe import load_airframe
    from sitl.autopilot import load_autopilot
    return load_airframe(AIRFRAME_TOML), load_autopilot(AUTOPILOT_TOML)


def _ground_fleet(plant, heading_rad=0.0, airborne_too=False):
    from sitl.fleet import Commands, Fleet, InitialCondition
    ics = [InitialCondition(np.array([20.0, -5.0, 0.0]), speed_mps=0.0, heading_rad=heading_rad,
                            on_ground=True)]
    if airborne_too:
        ics.append(InitialCondition(np.array([0.0, 50.0, -100.0])))
    fleet = Fleet(*plant, ics)
    cmd = Commands.for_fleet(fleet)
    cmd.armed[0] = False
    return fleet, cmd


def _control(fleet, cmd, firmware="px4"):
    from sitl.params import param_table_for
    from sitl.vehicle_logic import VehicleControl
    table = param_table_for(firmware, fleet.autopilot[0])
    return VehicleControl(fleet, cmd, 0, table, firmware), table


def test_a_disarmed_vehicle_stays_where_it_was_put_level_and_on_the_ground(plant):
    fleet, cmd = _ground_fleet(plant, heading_rad=math.radians(30))
    fleet.step(cmd, 20.0)                 # 20 s, motor off
    assert np.abs(fleet.pos_ned_m[0] - [20.0, -5.0, 0.0]).max() < 0.01
    assert np.abs(fleet.vel_ned_mps[0]).max() < 1e-6
    roll, pitch, yaw = fleet.euler_rad[0]
    assert (roll, pitch) == (0.0, 0.0) and yaw == pytest.approx(math.radians(30), abs=1e-12)
    assert fleet.on_ground[0] and fleet.throttle[0] == 0.0


def test_the_contact_stops_the_fall_and_friction_takes_mu_g_dt_a_step():
    from sitl.dynamics import N_STATE, PD, Q0, U, V, W
    from sitl.ground import ROLLING_MU, contact
    x = np.zeros(N_STATE)
    x[Q0] = 1.0                           # level, heading north
    # One step's end, rolling north at 3 m/s with 0.5 m/s sideways, having fallen
    # g dt through the ground (dt = 5 ms): the ground's impulse is g dt a unit mass.
    x[U], x[V], x[W], x[PD] = 3.0, 0.5, G * 0.005, 0.0001
    contact(x, 0.0, ROLLING_MU)
    assert x[PD] == 0.0 and x[W] == 0.0 and x[V] == 0.0      # on it, no sideways slip
    assert x[U] == pytest.approx(3.0 - 0.04 * G * 0.005, abs=1e-12)


def test_a_rolling_vehicle_stops_no_farther_than_friction_alone_would_let_it(plant):
    # v^2 / (2 mu g) = 9 / (2 * 0.04 * 9.80665) = 11.47 m from 3 m/s; the drag only
    # shortens it (by little: a few percent at 3 m/s).
    fleet, cmd = _ground_fleet(plant)
    fleet.x[0, 3] = 3.0
    fleet.step(cmd, 10.0)
    rolled = fleet.pos_ned_m[0, 0] - 20.0
    assert 0.85 * 11.47 < rolled <= 11.47
    assert np.abs(fleet.vel_ned_mps[0]).max() < 1e-9 and fleet.pos_ned_m[0, 1] == -5.0


def test_an_airborne_vehicle_has_no_ground_and_flies_as_before(plant):
    from sitl.fleet import Commands, Fleet, InitialCondition
    fleet, cmd = _ground_fleet(plant, airborne_too=True)
    alone = Fleet(*plant, [InitialCondition(np.array([0.0, 50.0, -100.0]))])
    alone_cmd = Commands.for_fleet(alone)
    fleet.step(cmd, 5.0)
    alone.step(alone_cmd, 5.0)
    assert np.array_equal(fleet.x[1], alone.x[0])       # bit for bit
    assert fleet.ground_d_m[1] == math.inf and not fleet.on_ground[1]
    vc_air, _ = _control(alone, alone_cmd)
    assert vc_air.in_air and vc_air.landed_state == mav.MAV_LANDED_STATE_IN_AIR


def test_px4_arms_with_a_fix_refuses_without_one_and_forced_arms_anyway(plant):
    fleet, cmd = _ground_fleet(plant)
    vc, _ = _control(fleet, cmd, "px4")
    assert not vc.in_air and vc.landed_state == mav.MAV_LANDED_STATE_ON_GROUND
    vc.fix_type = lambda: mav.GPS_FIX_TYPE_NO_FIX
    assert vc.arm_disarm(1, 0, 0.0) == (mav.MAV_RESULT_TEMPORARILY_REJECTED, None)
    assert not vc.armed
    assert vc.critical == ["Preflight Fail: No valid global position estimate",
                           "Arming denied: Resolve system health failures first"]
    assert vc.arm_disarm(1, 21196, 0.0)[0] == mav.MAV_RESULT_ACCEPTED and vc.armed
    assert vc.arm_disarm(0, 0, 0.0)[0] == mav.MAV_RESULT_ACCEPTED and not vc.armed  # landed
    vc.fix_type = lambda: mav.GPS_FIX_TYPE_3D_FIX
    assert vc.arm_disarm(1, 0, 0.0)[0] == mav.MAV_RESULT_ACCEPTED and vc.armed
    assert vc.arm_disarm(1, 0, 0.0)[0] == mav.MAV_RESULT_ACCEPTED       # already armed


def test_px4_stabilized_needs_no_position_to_arm(plant):
    from messages.mavlink_profile import PX4_MAIN_MODE_STABILIZED
    fleet, cmd = _ground_fleet(plant)
    vc, _ = _control(fleet, cmd, "px4")
    vc.take_sticks(0, 0, 0, 0, 0.0)
    assert vc.set_mode(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN_MODE_STABILIZED, 0,
                       0.0)[0] == mav.MAV_RESULT_ACCEPTED
    vc.fix_type = lambda: mav.GPS_FIX_TYPE_NO_FIX
    assert vc.arm_disarm(1, 0, 0.0)[0] == mav.MAV_RESULT_ACCEPTED


def test_arduplane_refuses_with_failed_and_its_prearm_line_unless_checks_off_or_forced(plant):
    fleet, cmd = _ground_fleet(plant)
    vc, table = _control(fleet, cmd, "ardupilot")
    vc.fix_type = lambda: mav.GPS_FIX_TYPE_NO_FIX
    assert vc.arm_disarm(1, 0, 0.0)[0] == mav.MAV_RESULT_FAILED and not vc.armed
    assert vc.critical == ["PreArm: GPS 1: Bad fix"]
    assert vc.arm_disarm(1, 2989, 0.0)[0] == mav.MAV_RESULT_ACCEPTED and vc.armed
    assert vc.arm_disarm(0, 0, 0.0)[0] == mav.MAV_RESULT_ACCEPTED and not vc.armed
    assert table.set("ARMING_CHECK", 0) is None
    assert vc.arm_disarm(1, 0, 0.0)[0] == mav.MAV_RESULT_ACCEPTED and vc.armed


def _run_until_disarmed(fleet, cmd, vc, limit_s):
    while vc.armed and fleet.time_s < limit_s:
        vc.tick(fleet.time_s)
        fleet.step(cmd, fleet.dt_s)
    return fleet.time_s


def test_px4_disarms_com_disarm_prflt_after_arming_without_a_takeoff(plant):
    fleet, cmd = _ground_fleet(plant)
    vc, table = _control(fleet, cmd, "px4")
    fleet.step(cmd, 1.0)
    assert vc.arm_disarm(1, 0, fleet.time_s)[0] == mav.MAV_RESULT_ACCEPTED
    t = _run_until_disarmed(fleet, cmd, vc, 30.0)
    # Armed at 1 s; the 10 s default is up at the tick at 11 s, after which one step runs.
    assert 11.0 <= t <= 11.0 + 2 * fleet.dt_s and not vc.armed
    assert vc.texts[-1] == "Disarmed by auto preflight disarming"
    assert np.abs(fleet.pos_ned_m[0] - [20.0, -5.0, 0.0]).max() < 0.01   # armed, idle: still
    assert table.set("COM_DISARM_PRFLT", -1) is None                    # off
    vc.arm_disarm(1, 0, fleet.time_s)
    assert _run_until_disarmed(fleet, cmd, vc, 40.0) >= 40.0 and vc.armed


def test_arduplane_has_no_preflight_auto_disarm(plant):
    fleet, cmd = _ground_fleet(plant)
    vc, _ = _control(fleet, cmd, "ardupilot")
    vc.arm_disarm(1, 0, 0.0)
    assert _run_until_disarmed(fleet, cmd, vc, 30.0) >= 30.0 and vc.armed


def test_landing_disarm_delays_after_a_flight():
    """The timers alone (sitl.arming): PX4 COM_DISARM_LAND 2 s after a touchdown;
    ArduPlane LAND_DISARMDELAY 20 s, only after a landing flown in AUTO."""
    from sitl.arming import Arming
    px4 = Arming("px4", {})
    assert px4.arm(0.0, False, 0, 3, True, True)[0] == mav.MAV_RESULT_ACCEPTED   # in the air
    assert px4.auto_disarm(5.0, True, True, False) is None
    assert px4.auto_disarm(6.0, True, False, False) is None           # touchdown
    assert px4.auto_disarm(7.99, True, False, False) is None
    assert px4.auto_disarm(8.0, True, False, False) == "Disarmed by landing"
    ap = Arming("ardupilot", {})
    ap.arm(0.0, False, 0, 3, True, True)
    ap.auto_disarm(5.0, True, True, True)
    ap.auto_disarm(6.0, True, False, True)
    assert ap.auto_disarm(25.99, True, False, True) is None
    assert ap.auto_disarm(26.0, True, False, True) == "Auto disarmed"
    assert ap.auto_disarm(26.0, True, False, False) is None           # not in AUTO


def _ground_spec(sysid, cport, gport, firmware):
    from sitl.scenario_file import single_vehicle
    spec = single_vehicle(sysid, 47.397742, 8.545594, 0.0, 100.0, 90.0, 15.0)
    v = spec.vehicles[0]
    v.companion_port, v.gcs_port, v.firmware = cport, gport, firmware
    v.put_on_ground()
    spec.field.gps = "ideal"
    return spec


def _command(client, command, *params, target=1, timeout_s=5.0):
    p = list(params) + [0.0] * (7 - len(params))
    client.send(mav.MAVLink_command_long_message(target, 1, command, 0, *p))
    return client.wait("COMMAND_ACK", timeout_s, cond=lambda m: m.command == command)


@pytest.mark.timeout(30)
def test_over_mavlink_px4_on_the_ground_arms_and_disarms_itself_after_10_s():
    comp, gcs = Client(), Client(sysid=255, compid=mav.MAV_COMP_ID_MISSIONPLANNER)
    v = ThreadedVehicles(_ground_spec(1, comp.port, gcs.port, "px4"), speedup=10.0)
    try:
        hb = comp.wait("HEARTBEAT", 5.0)
        assert not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.system_status == mav.MAV_STATE_STANDBY
        ext = comp.wait("EXTENDED_SYS_STATE", 5.0)
        assert ext.landed_state == mav.MAV_LANDED_STATE_ON_GROUND
        assert ext.vtol_state == mav.MAV_VTOL_STATE_UNDEFINED
        gpi = comp.wait("GLOBAL_POSITION_INT", 5.0)
        assert abs(gpi.relative_alt) <= 10 and gpi.hdg == 9000          # mm; cdeg
        ack = _command(comp, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        t_armed = v.host.fleet.time_s
        comp.wait("HEARTBEAT", 5.0, cond=lambda m: m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        seen = []
        comp.wait("HEARTBEAT", 5.0, collect=seen,
                  cond=lambda m: not m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        texts = [m.text for m in seen if m.get_type() == "STATUSTEXT"]
        assert "Disarmed by auto preflight disarming" in texts
        assert v.host.fleet.time_s - t_armed == pytest.approx(10.0, abs=0.3)
        assert comp.wait("EXTENDED_SYS_STATE", 2.0).landed_state == mav.MAV_LANDED_STATE_ON_GROUND
    finally:
        v.stop()
        comp.close()
        gcs.close()


@pytest.mark.timeout(30)
def test_over_mavlink_arduplane_without_gps_is_refused_failed_with_its_prearm_text():
    comp, gcs = Client(), Client(sysid=255, compid=mav.MAV_COMP_ID_MISSIONPLANNER)
    v = ThreadedVehicles(_ground_spec(2, comp.port, gcs.port, "ardupilot"), speedup=5.0)
    try:
        comp.wait("HEARTBEAT", 5.0)
        comp.send(mav.MAVLink_param_set_message(2, 1, b"SIM_GPS1_ENABLE", 0.0,
                                                mav.MAV_PARAM_TYPE_REAL32))
        comp.wait("PARAM_VALUE", 5.0, cond=lambda m: m.param_id == "SIM_GPS1_ENABLE")
        comp.wait("GPS_RAW_INT", 5.0, cond=lambda m: m.fix_type == mav.GPS_FIX_TYPE_NO_GPS
                  or m.fix_type == mav.GPS_FIX_TYPE_NO_FIX)
        seen = []
        p = [1.0] + [0.0] * 6
        comp.send(mav.MAVLink_command_long_message(2, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, *p))
        ack = comp.wait("COMMAND_ACK", 5.0, collect=seen)
        assert ack.result == mav.MAV_RESULT_FAILED
        text = comp.wait("STATUSTEXT", 2.0, collect=seen, cond=lambda m: "PreArm" in m.text)
        assert text.text == "PreArm: GPS 1: Bad fix" and text.severity == mav.MAV_SEVERITY_CRITICAL
        assert not v.host.cmd.armed[0]
        # Forced (2989): armed, and STANDBY still, as ArduPlane is until it flies.
        assert _command(comp, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, 2989, target=2).result == \
            mav.MAV_RESULT_ACCEPTED
        hb = comp.wait("HEARTBEAT", 5.0, cond=lambda m: m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        assert hb.system_status == mav.MAV_STATE_STANDBY
    finally:
        v.stop()
        comp.close()
        gcs.close()


# A scenario file's head: the origin and a vehicle whose start the tests vary.
GROUND_VEHICLE_TOML = """[origin]
lat_deg = 47.397742
lon_deg = 8.545594
alt_m = 0.0
[[vehicles]]
sysid = 1
pos_ned_m = [10.0, 20.0, -100.0]
vel_body_mps = [15.0, 0.0, 0.0]
"""


def test_a_scenario_vehicle_starts_on_the_ground_and_a_bad_start_is_one_clear_line(tmp_path):
    from messages.config import ConfigError
    from sitl.scenario_file import load_scenario
    text = GROUND_VEHICLE_TOML + """heading_deg = 270.0
start = "%s"
[[vehicles]]
sysid = 2
pos_ned_m = [0.0, 0.0, -100.0]
vel_body_mps = [15.0, 0.0, 0.0]
"""
    path = tmp_path / "ground.toml"
    path.write_text(text % "ground")
    ground, air = load_scenario(path).vehicles
    assert ground.on_ground and not ground.armed and list(ground.pos_ned_m) == [10.0, 20.0, 0.0]
    assert ground.home_ned_m == (10.0, 20.0, 0.0)
    assert not air.on_ground and air.armed and air.pos_ned_m[2] == -100.0
    path.write_text(text % "runway")
    with pytest.raises(ConfigError, match=r"vehicles\[0\]\.start = 'runway': expected one of air, ground"):
        load_scenario(path)


@pytest.mark.timeout(30)
def test_formation_sitl_on_ground_runs_and_ends_cleanly():
    from sitl.cli import main
    comp, gcs = Client(), Client(sysid=255, compid=mav.MAV_COMP_ID_MISSIONPLANNER)
    try:
        assert main(["--sysid", "4", "--on-ground", "--duration", "1", "--speedup", "5",
                     "--quiet", "--companion-port", str(comp.port),
                     "--gcs-port", str(gcs.port)]) == 0
        hb = comp.wait("HEARTBEAT", 1.0)
        assert hb is not None and not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    finally:
        comp.close()
        gcs.close()


def test_a_runway_puts_the_vehicle_at_its_first_end_facing_the_second(tmp_path):
    from messages.config import ConfigError
    from sitl.scenario_file import load_scenario
    text = GROUND_VEHICLE_TOML + """%s
runway_ne_m = %s
"""
    path = tmp_path / "runway.toml"
    path.write_text(text % ('start = "ground"', "[[100.0, -50.0], [-200.0, 250.0]]"))
    v = load_scenario(path).vehicles[0]
    # From (100, -50) towards (-200, 250): 300 m south and 300 m east, heading 135 deg.
    assert list(v.pos_ned_m) == [100.0, -50.0, 0.0] and v.home_ned_m == (100.0, -50.0, 0.0)
    assert v.heading_rad == pytest.approx(math.radians(135.0), abs=1e-12)
    path.write_text(text % ('start = "ground"', "[[0.0, 0.0], [0.0, 5.0]]"))
    with pytest.raises(ConfigError, match=r"runway_ne_m = .*at least 10 m apart"):
        load_scenario(path)
    path.write_text(text % ("", "[[0.0, 0.0], [0.0, 400.0]]"))
    with pytest.raises(ConfigError, match=r'runway_ne_m: applies to start = "ground" only'):
        load_scenario(path)
