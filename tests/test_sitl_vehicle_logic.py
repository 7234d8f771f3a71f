"""The socket-free parts of formation-sitl: modes and arming, parameters, builders."""
from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from messages.mavlink_profile import (
    AUTOPILOT_ARDUPILOT,
    AUTOPILOT_PX4,
    SETPOINT_TIMEOUT_PARAM,
    encode_setpoint,
)
from sitl import streams, telemetry, telemetry_rows
from sitl.modes import Mode
from sitl.params import ParamTable, default_validator, param_id_for
from sitl.vehicle_logic import ACCEPTED, DENIED, FORCE_DISARM_MAGIC, TEMPORARILY_REJECTED, VehicleControl


@pytest.fixture
def control(autopilot_params):
    fleet = SimpleNamespace(altitude_m=np.array([123.0]), airspeed_mps=np.array([16.5]),
                            pos_ned_m=np.array([[0.0, 0.0, -123.0]]),
                            vel_ned_mps=np.array([[16.5, 0.0, 0.0]]))
    cmd = SimpleNamespace(mode=np.zeros(1, np.int8), armed=np.ones(1, bool),
                          accel_ned_mps2=np.zeros((1, 3)), hold_alt_m=np.array([100.0]),
                          hold_speed_mps=np.array([15.0]))
    return VehicleControl(fleet, cmd, 0, ParamTable(autopilot_params, 0.5, default_validator))


def test_offboard_needs_a_live_stream_and_falls_back_after_the_timeout(control):
    assert control.set_mode(1, 6, 0, now_s=1.0)[0] == TEMPORARILY_REJECTED
    assert control.on_setpoint(encode_setpoint([0, 3, 0], 0, 1), now_s=1.0) is None
    assert control.set_mode(1, 6, 0, now_s=1.2) == (ACCEPTED, None)
    assert control.mode == Mode.OFFBOARD
    np.testing.assert_array_equal(control.cmd.accel_ned_mps2[0], [0, 3, 0])
    assert control.tick(1.5) is None                     # 0.5 s: still live
    text = control.tick(1.51)
    assert control.mode == Mode.HOLD and "lost" in text
    # Hold captured the altitude and airspeed of the moment it was entered.
    assert control.cmd.hold_alt_m[0] == 123.0 and control.cmd.hold_speed_mps[0] == 16.5


def test_a_sped_up_sitl_catching_up_does_not_fail_safe_on_setpoints_in_flight(control):
    # At x4 a SITL that fell behind steps back to back: 0.6 s of simulated time pass in
    # 10 ms of wall time, less than any companion needs to answer. The stream is lost
    # only once it is also silent for the timeout on the wall clock at that speed
    # (0.5 s / 4 = 0.125 s of wall).
    wall = [100.0]
    control.watch_wall_clock(lambda: wall[0], 4.0)
    assert control.on_setpoint(encode_setpoint([0, 3, 0], 0, 1), now_s=1.0) is None
    assert control.set_mode(1, 6, 0, now_s=1.0) == (ACCEPTED, None)
    wall[0] = 100.01
    assert control.tick(1.6) is None and control.mode == Mode.OFFBOARD
    wall[0] = 100.13                                    # 0.13 s x 4 = 0.52 s > 0.5 s
    assert "lost" in control.tick(1.61) and control.mode == Mode.HOLD


def test_mode_numbers(control):
    assert control.set_mode(0, 4, 3, 0.0)[0] == DENIED          # custom-mode flag missing
    # AUTO/MISSION with no mission: commander refuses the switch for now.
    assert control.set_mode(1, 4, 4, 0.0)[0] == TEMPORARILY_REJECTED
    assert control.set_mode(1 | 128, 4, 3, 0.0)[0] == ACCEPTED  # MAVSDK's stop(): hold
    assert control.set_mode(math.nan, 4, 3, 0.0)[0] == DENIED


def test_disarm_in_air_needs_force(control):
    assert control.arm_disarm(0, 0)[0] == DENIED and control.armed
    assert control.arm_disarm(0, FORCE_DISARM_MAGIC)[0] == ACCEPTED and not control.armed
    assert control.arm_disarm(1, 0)[0] == ACCEPTED and control.armed
    assert control.arm_disarm(0.5, 0)[0] == DENIED


def test_refused_setpoint_leaves_the_command_alone(control):
    bad = encode_setpoint([1, 1, 1], 0, 1)
    bad.type_mask = 0x0DF8
    assert "type_mask" in control.on_setpoint(bad, 0.0)
    assert control.last_setpoint_s is None and not control.cmd.accel_ned_mps2.any()


def test_param_ids_fit_and_are_unique(autopilot_params):
    table = ParamTable(autopilot_params)
    assert all(len(p) <= 16 for p in table.ids) and len(set(table.ids)) == len(table.ids)
    assert len(table) == len(dataclasses.fields(autopilot_params)) + 1
    assert param_id_for("roll_kp") == "ROLL_KP"
    assert param_id_for("design_airspeed_mps") == "DSGN_ASPD_MPS"


def test_param_set_validates(autopilot_params):
    table = ParamTable(autopilot_params, 0.5, default_validator)
    assert table.set("BANK_MAX_DEG", 35.0) is None and table.autopilot.bank_max_deg == 35.0
    assert table.set("BANK_MAX_DEG", 95.0) is not None and table.value("BANK_MAX_DEG") == 35.0
    assert table.set("BANK_MAX_DEG", math.nan) is not None
    assert table.set("NORMAL_KP", -1.0) is not None
    assert table.set(SETPOINT_TIMEOUT_PARAM, 2.0) is None and table.setpoint_timeout_s == 2.0
    assert table.set(SETPOINT_TIMEOUT_PARAM, 0.0) is not None
    assert table.set("NO_SUCH_PARAM", 1.0) is not None


def _fleet_with(value):
    n = 1
    return SimpleNamespace(time_s=1.5, pos_ned_m=np.full((n, 3), value),
                           vel_ned_mps=np.full((n, 3), value), euler_rad=np.full((n, 3), value),
                           quat_wxyz=np.full((n, 4), value), rates_body_rps=np.full((n, 3), value),
                           airspeed_mps=np.full(n, value), throttle=np.full(n, value))


def _cmd_with(value):
    return SimpleNamespace(mode=np.ones(1, np.int8), armed=np.ones(1, bool),
                           accel_ned_mps2=np.full((1, 3), value), hold_alt_m=np.full(1, value),
                           hold_speed_mps=np.full(1, value))


def _rows(fleet, cmd, epoch_us, home=(0.0, 0.0, 0.0), local=(0.0, 0.0, 0.0), boot_us=0,
          autopilot=AUTOPILOT_PX4):
    return telemetry.FleetRows(fleet, cmd, epoch_us, [home], [local], [boot_us], [1], [autopilot])


def _msg(name: str, rows, origin):
    return telemetry.message(telemetry_rows.msgid_of(name), rows, origin)


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, 1e300, -1e300])
def test_streams_pack_finite_messages_whatever_the_plant_says(value):
    packer, parser = mav.MAVLink(None, 1, 1), mav.MAVLink(None, 2, 1)
    for autopilot in (AUTOPILOT_PX4, AUTOPILOT_ARDUPILOT):
        rows = _rows(_fleet_with(value), _cmd_with(value), 0, autopilot=autopilot)
        msgs = [telemetry.message(m, rows, streams.Geo(47.0, 8.0, 0.0))
                for m in telemetry_rows.FIELDS] + [streams.autopilot_version(autopilot, 1)]
        for out in msgs:
            (msg,) = parser.parse_buffer(out.pack(packer))   # packs: ints in range
            for name in msg.get_fieldnames():
                vals = np.atleast_1d(np.asarray(getattr(msg, name), dtype=object))
                assert all(not isinstance(x, float) or math.isfinite(x) for x in vals), (msg, name)


def test_builders_hand_computed_values():
    fleet = _fleet_with(0.0)
    # 1e-3 deg of latitude at 47 N on WGS-84: M pi / 180 / 1000 with the meridian radius
    # M = a (1 - e2) / (1 - e2 sin^2 47)^1.5 = 6 369 629 m: 111.1708 m.
    fleet.pos_ned_m[:] = [111.1708, 0.0, -80.0]
    fleet.vel_ned_mps[:] = [0.0, 15.0, -1.0]          # east, climbing 1 m/s
    fleet.euler_rad[:] = [0.1, 0.05, math.pi / 2]
    fleet.quat_wxyz[:] = [2.0, 0.0, 0.0, 0.0]         # not unit: normalised
    geo = streams.Geo(47.0, 8.0, 20.0)
    view = _rows(fleet, _cmd_with(0.0), 10**15, home=(111.1708, 0.0, 0.0))
    gpi = _msg("GLOBAL_POSITION_INT", view, geo)
    # AMSL 20 + 80 m, plus the tangent plane's rise over the ellipsoid 111 m out,
    # s^2 / (2 M) = 0.97 mm.
    assert gpi.time_boot_ms == 1500 and gpi.relative_alt == 80000 and gpi.alt == 100001
    assert abs(gpi.lat - 470010000) <= 2 and gpi.lon == 80000000
    assert (gpi.vx, gpi.vy, gpi.vz, gpi.hdg) == (0, 1500, -100, 9000)
    hud = _msg("VFR_HUD", view, geo)
    assert hud.heading == 90 and hud.climb == 1.0 and hud.groundspeed == 15.0
    assert _msg("ATTITUDE_QUATERNION", view, geo).q1 == 1.0
    hb = _msg("HEARTBEAT", view, geo)
    assert hb.base_mode & 128 and hb.base_mode & 1 and hb.system_status == mav.MAV_STATE_ACTIVE
    assert _msg("SYSTEM_TIME", view, geo).time_unix_usec == 10**15 + 1_500_000
    # Its own frame about its home, its own boot 30 s before the run: LOCAL_POSITION_NED
    # starts from there, GPS_GLOBAL_ORIGIN says where that is, the clocks say when.
    own = _rows(fleet, _cmd_with(0.0), 10**15, home=(111.1708, 0.0, 0.0),
                local=(111.1708, 0.0, 0.0), boot_us=30_000_000)
    lp = _msg("LOCAL_POSITION_NED", own, geo)
    assert (lp.x, lp.y, lp.z, lp.time_boot_ms) == (0.0, 0.0, -80.0, 31_500)
    go = _msg("GPS_GLOBAL_ORIGIN", own, geo)
    assert abs(go.latitude - 470010000) <= 2 and go.longitude == 80000000 and go.altitude == 20001
    home = _msg("HOME_POSITION", own, geo)
    assert (home.x, home.y, home.z) == (0.0, 0.0, 0.0) and abs(home.latitude - 470010000) <= 2
    st = _msg("SYSTEM_TIME", own, geo)
    assert (st.time_unix_usec, st.time_boot_ms) == (10**15 + 1_500_000, 31_500)
