"""formation-sitl's firmware personalities over real loopback UDP, pymavlink as the client:
``ardupilot`` is an ArduPlane as a client sees it (HEARTBEAT autopilot 3, its mode
numbers, GUIDED flying SET_ATTITUDE_TARGET with GUIDED_TIMEOUT), ``px4`` flies
SET_ATTITUDE_TARGET in OFFBOARD as well as acceleration setpoints.

Mode numbers are ArduPlane's (ArduPlane/mode.h) and PX4's, typed here."""
from __future__ import annotations

import math
import time

import pytest
from pymavlink.dialects.v20 import common as mav
from sitl_support import all_finite, vehicles

from sitl.modes import Mode

FIXTURES = (vehicles,)      # pytest finds the fixture by this module's name for it

SYSID = 4
T = (SYSID, 1)
LOITER, RTL, GUIDED = 12, 11, 15                 # ArduPlane custom_mode
PX4_HOLD = (4 << 16) | (3 << 24)
PX4_OFFBOARD = 6 << 16
MASK_ANGLES_THRUST = 0x07                         # body rates ignored


def q_of(roll_deg: float, pitch_deg: float = 0.0) -> list[float]:
    r, p = math.radians(roll_deg) / 2, math.radians(pitch_deg) / 2
    return [math.cos(r) * math.cos(p), math.sin(r) * math.cos(p),
            math.cos(r) * math.sin(p), -math.sin(r) * math.sin(p)]


def attitude(client, roll_deg, pitch_deg=2.0, thrust=0.25, q=None, mask=MASK_ANGLES_THRUST):
    client.send(mav.MAVLink_set_attitude_target_message(
        0, SYSID, 1, mask, q if q is not None else q_of(roll_deg, pitch_deg), 0, 0, 0, thrust))


def heartbeat_mode(client, mode, timeout_s=5.0):
    return client.wait("HEARTBEAT", timeout_s, cond=lambda m: m.custom_mode == mode)


def roll_reaches(client, roll_deg, tol_deg=1.0, timeout_s=5.0, keep=None):
    """ATTITUDE roll within tol of roll_deg; ``keep()`` is called between reads (a
    setpoint stream)."""
    def ok(m):
        if keep is not None:
            keep()
        return abs(math.degrees(m.roll) - roll_deg) < tol_deg
    return client.wait("ATTITUDE", timeout_s, cond=ok)


def test_ardupilot_looks_like_arduplane(vehicles):
    v, comp, gcs = vehicles(speedup=5.0, sysid=SYSID, firmware="ardupilot")
    hb = comp.wait("HEARTBEAT")
    assert (hb.type, hb.autopilot) == (mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert hb.custom_mode == LOITER and hb.base_mode & 1 and hb.base_mode & 128
    ack = comp.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                       target=T)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    ver = comp.wait("AUTOPILOT_VERSION")
    assert bytes(ver.flight_custom_version) != b"FFACCEL1"      # no acceleration marker
    assert ver.capabilities & mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    # Its parameters: ArduPlane's GUIDED_TIMEOUT (3 s), not PX4's COM_OF_LOSS_T.
    gcs.send(mav.MAVLink_param_request_read_message(SYSID, 1, b"GUIDED_TIMEOUT", -1), comp.peer)
    p = gcs.wait("PARAM_VALUE", cond=lambda m: m.param_id == "GUIDED_TIMEOUT")
    assert p.param_value == pytest.approx(3.0)
    # Every one of ArduPlane's listed modes is taken; TRAINING (3) is not one we have.
    # AUTO with no mission ends it at once and changes to RTL, as ArduPlane's
    # exit_mission_callback does.
    for number in (0, 1, 2, 5, 6, 7, 10, 11, 12):
        assert comp.command(mav.MAV_CMD_DO_SET_MODE, 1, number, target=T).result == \
            mav.MAV_RESULT_ACCEPTED
        heartbeat_mode(comp, RTL if number == 10 else number)
    assert comp.command(mav.MAV_CMD_DO_SET_MODE, 1, 3, target=T).result == mav.MAV_RESULT_DENIED
    # The deprecated SET_MODE message (custom_mode is the number) and MAVLink 2's
    # DO_SET_STANDARD_MODE (safe recovery: RTL; position hold: LOITER).
    gcs.send(mav.MAVLink_set_mode_message(SYSID, 1, LOITER), comp.peer)
    heartbeat_mode(comp, LOITER)
    ack = comp.command(mav.MAV_CMD_DO_SET_STANDARD_MODE, mav.MAV_STANDARD_MODE_SAFE_RECOVERY,
                       target=T)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    heartbeat_mode(comp, RTL)
    # Outside GUIDED an attitude is not flown; an acceleration setpoint never is. (In
    # FBWA with no stick: RTL would bank into its loiter.)
    assert comp.command(mav.MAV_CMD_DO_SET_MODE, 1, 5, target=T).result == \
        mav.MAV_RESULT_ACCEPTED
    before = dict(v.endpoints[0].counters)
    comp.setpoint([0.0, 3.0, 0.0], target=T)
    # Refusal notices come at most once a simulated second: send until one says so.
    sent, deadline = 0, time.monotonic() + 5.0
    while True:
        attitude(comp, 30.0)
        sent += 1
        if any(m.get_type() == "STATUSTEXT" and "outside GUIDED: not flown" in m.text
               for m in comp.recv(0.05)):
            break
        assert time.monotonic() < deadline, "no refusal notice"
    c = v.endpoints[0].counters
    assert 1 <= c["attitude_refused"] - before.get("attitude_refused", 0) <= sent
    assert c["setpoints_refused"] == before.get("setpoints_refused", 0) + 1
    # FBWA with the stick centred levels the wings (from RTL's bank, which takes a few
    # simulated seconds, however loaded the machine) and stays level under the 30 deg
    # targets still coming.
    keep = lambda: attitude(comp, 30.0)                               # noqa: E731
    roll_reaches(comp, 0.0, tol_deg=2.0, timeout_s=20.0, keep=keep)
    for _ in range(10):
        assert abs(math.degrees(comp.wait("ATTITUDE", cond=lambda m: keep() or True).roll)) < 2.0


def test_ardupilot_guided_flies_attitudes_then_levels_after_guided_timeout(vehicles):
    v, comp, gcs = vehicles(speedup=5.0, sysid=SYSID, firmware="ardupilot")
    comp.send(mav.MAVLink_param_set_message(SYSID, 1, b"GUIDED_TIMEOUT", 1.0,
                                            mav.MAV_PARAM_TYPE_REAL32))
    comp.wait("PARAM_VALUE", cond=lambda m: m.param_id == "GUIDED_TIMEOUT" and m.param_value == 1.0)
    # GUIDED needs no stream (ArduPlane); then it flies the attitude as it comes.
    assert comp.command(mav.MAV_CMD_DO_SET_MODE, 1, GUIDED, target=T).result == \
        mav.MAV_RESULT_ACCEPTED
    heartbeat_mode(comp, GUIDED)
    attitude(comp, 30.0)
    target = comp.wait("ATTITUDE_TARGET", cond=lambda m: abs(m.q[1] - q_of(30.0, 2.0)[1]) < 1e-4)
    assert target.thrust == pytest.approx(0.25, abs=1e-6)
    roll_reaches(comp, 30.0, keep=lambda: attitude(comp, 30.0))
    # The stream stops: after GUIDED_TIMEOUT (1 s, simulated) the vehicle navigates
    # again (the circle about where GUIDED was entered), still in GUIDED, as ArduPlane
    # does: the attitude is no longer the one it was sent.
    comp.wait("STATUSTEXT", cond=lambda m: "GUIDED attitude older than 1 s" in m.text)
    assert v.endpoints[0].control.mode == Mode.NAV
    assert heartbeat_mode(comp, GUIDED).custom_mode == GUIDED


def test_px4_offboard_flies_attitudes_and_refuses_a_nan_quaternion(vehicles):
    v, comp, gcs = vehicles(speedup=5.0, sysid=SYSID)
    ack = comp.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                       target=T)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    ver = comp.wait("AUTOPILOT_VERSION")
    assert bytes(ver.flight_custom_version) == b"FFACCEL1"      # acceleration setpoints flown
    assert comp.wait("HEARTBEAT").autopilot == mav.MAV_AUTOPILOT_PX4
    # PX4's rule: the stream runs first, then OFFBOARD.
    attitude(comp, -25.0)
    assert comp.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, target=T).result == \
        mav.MAV_RESULT_ACCEPTED
    heartbeat_mode(comp, PX4_OFFBOARD)
    roll_reaches(comp, -25.0, keep=lambda: attitude(comp, -25.0))
    before = v.endpoints[0].counters["attitude_refused"]
    attitude(comp, 0.0, q=[math.nan, 0.0, 0.0, 0.0])
    attitude(comp, 0.0, q=[0.0, 0.0, 0.0, 0.0])               # not a rotation
    comp.wait("STATUSTEXT", cond=lambda m: "quaternion" in m.text)
    msgs = comp.collect_for(0.3)
    assert all(all_finite(m) for m in msgs)
    assert v.endpoints[0].counters["attitude_refused"] == before + 2
    # The stream stops: COM_OF_LOSS_T later, hold.
    heartbeat_mode(comp, PX4_HOLD)


def test_a_bad_firmware_is_a_config_error_naming_it(tmp_path):
    from messages.config import ConfigError
    from sitl.scenario_file import load_scenario
    path = tmp_path / "s.toml"
    path.write_text('[origin]\nlat_deg = 47.4\nlon_deg = 8.5\nalt_m = 0.0\n[[vehicles]]\n'
                    'sysid = 1\npos_ned_m = [0.0, 0.0, -100.0]\nvel_body_mps = [15.0, 0.0, 0.0]\n'
                    'firmware = "apm"\n')
    with pytest.raises(ConfigError, match=r"vehicles\[0\]\.firmware = 'apm': expected one of "
                                          r"px4, ardupilot"):
        load_scenario(path)
    path.write_text(path.read_text().replace('"apm"', '"ardupilot"'))
    assert load_scenario(path).vehicles[0].firmware == "ardupilot"
