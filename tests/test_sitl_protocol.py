"""formation-sitl over real loopback UDP with pymavlink as the client: streams and their
rates, every command's ACK, modes, the setpoint watchdog, parameters, signing.

Expected numbers are PX4's (docs/references.md), typed here rather than read from the code."""
from __future__ import annotations

import collections
import dataclasses

import pytest
from pymavlink.dialects.v20 import common as mav
from sitl_support import Client, all_finite

SYSID = 3
T = (SYSID, 1)
HOLD_CUSTOM_MODE = (4 << 16) | (3 << 24)      # PX4 AUTO / LOITER
OFFBOARD_CUSTOM_MODE = 6 << 16
# PX4 onboard-link defaults, Hz of simulated time.
COMPANION_RATES = {"HEARTBEAT": 1, "SYS_STATUS": 5, "ATTITUDE": 100, "ATTITUDE_QUATERNION": 50,
                   "GLOBAL_POSITION_INT": 50, "LOCAL_POSITION_NED": 30, "GPS_RAW_INT": 5,
                   "VFR_HUD": 10, "EXTENDED_SYS_STATE": 5, "POSITION_TARGET_LOCAL_NED": 10,
                   "SYSTEM_TIME": 1, "HOME_POSITION": 0.5}


def rates_by_sim_time(msgs) -> tuple[dict[str, float], float]:
    """Message rates over the simulated span of the ATTITUDE stream received."""
    att = [i for i, m in enumerate(msgs) if m.get_type() == "ATTITUDE"]
    span_s = (msgs[att[-1]].time_boot_ms - msgs[att[0]].time_boot_ms) / 1000.0
    window = msgs[att[0]:att[-1]]
    counts = collections.Counter(m.get_type() for m in window)
    return {k: c / span_s for k, c in counts.items()}, span_s


def _simulated_span(client, span_s: float, wall_timeout_s: float = 60.0) -> list:
    """Every message from the next ATTITUDE until one span_s of simulated time later: a
    rate is judged over simulated time, whatever pace a loaded machine keeps."""
    msgs: list = []
    first = client.wait("ATTITUDE", 10.0, collect=msgs)
    client.wait("ATTITUDE", wall_timeout_s, collect=msgs,
                cond=lambda m: m.time_boot_ms >= first.time_boot_ms + span_s * 1000.0)
    return msgs


def test_every_stream_arrives_at_its_rate(vehicles):
    v, comp, gcs = vehicles(speedup=5.0, sysid=SYSID)
    msgs = _simulated_span(comp, 12.0)             # ~2.4 s of wall time at x5, when it keeps up
    rates, span_s = rates_by_sim_time(msgs)
    assert span_s >= 12.0
    for name, hz in COMPANION_RATES.items():
        assert rates.get(name, 0.0) == pytest.approx(hz, rel=0.2), name
    assert all(all_finite(m) for m in msgs)
    assert {(m.get_srcSystem(), m.get_srcComponent()) for m in msgs} == {(SYSID, 1)}

    by_type = {m.get_type(): m for m in msgs}
    hb = by_type["HEARTBEAT"]
    assert (hb.type, hb.autopilot) == (mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_PX4)
    assert hb.base_mode & 128 and hb.base_mode & 1 and hb.custom_mode == HOLD_CUSTOM_MODE
    lpn = by_type["LOCAL_POSITION_NED"]                # hold: level at 100 m, 15 m/s north
    assert lpn.z == pytest.approx(-100.0, abs=3.0) and lpn.vx == pytest.approx(15.0, abs=1.0)
    assert by_type["GLOBAL_POSITION_INT"].relative_alt == pytest.approx(100_000, abs=3000)
    assert by_type["EXTENDED_SYS_STATE"].landed_state == mav.MAV_LANDED_STATE_IN_AIR
    assert by_type["GPS_RAW_INT"].fix_type == mav.GPS_FIX_TYPE_3D_FIX
    # One simulated clock: SYSTEM_TIME's boot time matches the other streams'.
    st = by_type["SYSTEM_TIME"]
    assert abs(st.time_boot_ms - by_type["ATTITUDE"].time_boot_ms) < 1100

    # The GCS link gets its own, slower streams (PX4 normal mode): 15 Hz attitude.
    g_rates, _ = rates_by_sim_time(_simulated_span(gcs, 5.0))
    assert g_rates["ATTITUDE"] == pytest.approx(15.0, rel=0.2)
    assert g_rates["GLOBAL_POSITION_INT"] == pytest.approx(5.0, rel=0.25)


def test_every_command_is_acked_to_its_sender(vehicles):
    v, comp, _ = vehicles(sysid=SYSID)
    mine = (comp.mav.srcSystem, comp.mav.srcComponent)

    def ack(command, *p, result):
        a = comp.command(command, *p, target=T)
        assert (a.result, a.target_system, a.target_component) == (result, *mine), command

    ack(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, result=mav.MAV_RESULT_ACCEPTED)
    ack(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, result=mav.MAV_RESULT_DENIED)      # in the air
    ack(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196, result=mav.MAV_RESULT_ACCEPTED)
    comp.wait("HEARTBEAT", cond=lambda m: not m.base_mode & 128)
    ack(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, result=mav.MAV_RESULT_ACCEPTED)
    comp.wait("HEARTBEAT", cond=lambda m: m.base_mode & 128)
    ack(mav.MAV_CMD_DO_SET_MODE, 1, 4, 3, result=mav.MAV_RESULT_ACCEPTED)
    ack(mav.MAV_CMD_DO_SET_MODE, 1, 6, result=mav.MAV_RESULT_TEMPORARILY_REJECTED)  # no stream
    # ALTCTL needs a live manual control input (MANUAL_CONTROL), as PX4's commander.
    ack(mav.MAV_CMD_DO_SET_MODE, 1, 2, result=mav.MAV_RESULT_TEMPORARILY_REJECTED)
    ack(mav.MAV_CMD_DO_SET_MODE, 1, 5, result=mav.MAV_RESULT_DENIED)          # ACRO: absent
    ack(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 31, 100000, result=mav.MAV_RESULT_ACCEPTED)
    ack(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 100000, result=mav.MAV_RESULT_DENIED)
    # PX4's commander takes NAV_TAKEOFF (Takeoff mode; in the air it holds: sitl.takeoff).
    ack(mav.MAV_CMD_NAV_TAKEOFF, result=mav.MAV_RESULT_ACCEPTED)
    ack(31999, result=mav.MAV_RESULT_UNSUPPORTED)
    for msgid, name in ((242, "HOME_POSITION"), (49, "GPS_GLOBAL_ORIGIN"),
                        (148, "AUTOPILOT_VERSION")):
        ack(mav.MAV_CMD_REQUEST_MESSAGE, msgid, result=mav.MAV_RESULT_ACCEPTED)
        comp.wait(name, 2.0)
    ack(mav.MAV_CMD_REQUEST_MESSAGE, 9999, result=mav.MAV_RESULT_DENIED)
    comp.command(mav.MAV_CMD_REQUEST_MESSAGE, 49, target=T)
    origin = comp.wait("GPS_GLOBAL_ORIGIN")
    assert (origin.latitude, origin.longitude) == (473977420, 85455940)
    # COMMAND_INT is answered like COMMAND_LONG.
    comp.send(mav.MAVLink_command_int_message(SYSID, 1, 0, mav.MAV_CMD_DO_SET_MODE, 0, 0,
                                              1, 4, 3, 0, 0, 0, 0))
    assert comp.wait("COMMAND_ACK", cond=lambda m: m.command == 176).result == 0
    # A command for another vehicle is ignored: the next ACK is for the one after it.
    comp.send(mav.MAVLink_command_long_message(SYSID + 1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    comp.send(mav.MAVLink_command_long_message(SYSID, 1, 31998, 0, 0, 0, 0, 0, 0, 0, 0))
    assert comp.wait("COMMAND_ACK").command == 31998
    assert v.endpoints[0].counters["rx_wrong_target"] == 1
    assert v.endpoints[0].counters["handler_errors"] == 0


def test_set_message_interval_changes_the_link_it_came_on(vehicles):
    v, comp, gcs = vehicles(speedup=5.0, sysid=SYSID)
    assert comp.command(511, 32, 200_000, target=T).result == 0    # LOCAL_POSITION_NED 5 Hz
    assert comp.command(511, 74, -1, target=T).result == 0         # VFR_HUD off
    comp.command(510, 32, target=T)
    assert comp.wait("MESSAGE_INTERVAL").interval_us == 200_000
    rates, _ = rates_by_sim_time(_simulated_span(comp, 10.0))
    assert rates["LOCAL_POSITION_NED"] == pytest.approx(5.0, rel=0.2)
    assert "VFR_HUD" not in rates and rates["ATTITUDE"] == pytest.approx(100, rel=0.2)
    g_rates, _ = rates_by_sim_time(_simulated_span(gcs, 5.0))            # GCS link untouched
    assert g_rates["VFR_HUD"] == pytest.approx(4.0, rel=0.3)
    assert comp.command(511, 32, 0, target=T).result == 0           # 0: back to default
    rates, _ = rates_by_sim_time(_simulated_span(comp, 5.0))
    assert rates["LOCAL_POSITION_NED"] == pytest.approx(30.0, rel=0.2)


def test_offboard_flies_setpoints_then_falls_back_to_hold_when_they_stop(vehicles):
    v, comp, _ = vehicles(speedup=2.0, sysid=SYSID)
    # OFFBOARD needs the stream first, as in PX4.
    for _ in range(3):
        comp.setpoint([0.0, 2.0, 0.0], target=T)
        comp.wait("LOCAL_POSITION_NED")
    assert comp.command(176, 1, 6, target=T).result == mav.MAV_RESULT_ACCEPTED
    last_boot_ms, offboard_seen, echo = 0, False, None
    while not (offboard_seen and echo is not None):
        for m in comp.recv(3.0):
            t = m.get_type()
            if t == "LOCAL_POSITION_NED":          # a setpoint per state update
                comp.setpoint([0.0, 2.0, 0.0], target=T)
                last_boot_ms = m.time_boot_ms
            elif t == "HEARTBEAT" and m.custom_mode == OFFBOARD_CUSTOM_MODE:
                offboard_seen = True
            elif t == "POSITION_TARGET_LOCAL_NED" and m.type_mask == 3135:
                echo = m
    assert (echo.coordinate_frame, echo.afx, echo.afy, echo.afz) == (1, 0.0, 2.0, 0.0)
    # Stop sending: after COM_OF_LOSS_T = 0.5 s of simulated time, hold and a STATUSTEXT.
    text = comp.wait("STATUSTEXT", 5.0, cond=lambda m: "lost" in m.text)
    hb = comp.wait("HEARTBEAT", 3.0, cond=lambda m: m.custom_mode == HOLD_CUSTOM_MODE)
    assert text.severity == mav.MAV_SEVERITY_WARNING
    lpn = comp.wait("LOCAL_POSITION_NED")
    # The fallback happened 0.5 s after the last setpoint, give or take the 30 Hz grain
    # of our view of it and the HEARTBEAT that follows the change at once.
    assert 400 <= lpn.time_boot_ms - last_boot_ms <= 1200
    assert hb.base_mode & 128
    echo = comp.wait("POSITION_TARGET_LOCAL_NED")
    assert echo.type_mask != 3135      # hold targets now, not the acceleration


def test_refused_setpoints_are_counted_and_explained(vehicles):
    v, comp, _ = vehicles(sysid=SYSID)
    comp.setpoint([0, 1, 0], target=T, mask=0x0DF8)
    text = comp.wait("STATUSTEXT", cond=lambda m: "refused" in m.text)
    assert "type_mask" in text.text
    comp.setpoint([0, 1, 0], target=T, frame=mav.MAV_FRAME_BODY_NED)
    comp.setpoint([float("nan"), 1, 0], target=T)
    comp.setpoint([0, 1e5, 0], target=T)
    comp.setpoint([0, 1, 0], target=(SYSID + 1, 1))
    # None of those is a live stream: OFFBOARD is still refused.
    assert comp.command(176, 1, 6, target=T).result == mav.MAV_RESULT_TEMPORARILY_REJECTED
    c = v.endpoints[0].counters
    assert (c["setpoints_refused"], c["setpoints_accepted"], c["rx_wrong_target"]) == (4, 0, 1)


def test_param_set_and_read_round_trip(vehicles):
    v, comp, _ = vehicles(sysid=SYSID)
    from sitl.arming import PX4_ARMING_PARAMS
    from sitl.field import FieldParams
    from sitl.landing import PX4_LANDING_PARAMS
    from sitl.params import PX4_FAILURE_PARAMS, PX4_FENCE_PARAMS, PX4_NAV_PARAMS
    from sitl.takeoff import PX4_TAKEOFF_PARAMS
    # + COM_OF_LOSS_T, + PX4's navigation parameters (NAV_ACC_RAD, NPFG_PERIOD, ...), +
    # SYS_FAILURE_EN, + GF_ACTION and the geofence's, + COM_DISARM_PRFLT and
    # COM_DISARM_LAND, + the FW_LND_* landing's, + MIS_TAKEOFF_ALT and the takeoff's,
    # + the simulator's own SIM_* (sitl.field)
    n = (len(dataclasses.fields(v.host.fleet.autopilot[0])) + 1 + len(PX4_NAV_PARAMS)
         + len(PX4_FAILURE_PARAMS) + len(PX4_FENCE_PARAMS) + len(PX4_ARMING_PARAMS)
         + len(PX4_LANDING_PARAMS) + len(PX4_TAKEOFF_PARAMS) + len(FieldParams.ids))
    comp.send(mav.MAVLink_param_request_list_message(*T))
    values = {}
    while len(values) < n:
        p = comp.wait("PARAM_VALUE", 3.0)
        values[p.param_index] = p
    assert sorted(values) == list(range(n)) and {p.param_count for p in values.values()} == {n}
    names = {p.param_id: p.param_value for p in values.values()}
    assert names["COM_OF_LOSS_T"] == pytest.approx(0.5)
    old_bank = names["BANK_MAX_DEG"]

    comp.send(mav.MAVLink_param_set_message(*T, b"BANK_MAX_DEG", 30.0, mav.MAV_PARAM_TYPE_REAL32))
    assert comp.wait("PARAM_VALUE").param_value == 30.0
    comp.send(mav.MAVLink_param_request_read_message(*T, b"BANK_MAX_DEG", -1))
    p = comp.wait("PARAM_VALUE")
    assert (p.param_id, p.param_value, p.param_type) == ("BANK_MAX_DEG", 30.0, 9)
    assert v.host.fleet.autopilot[0].bank_max_deg == 30.0          # reached the plant
    # Out of range: refused, the reply carries the value in force, and we're told why.
    comp.send(mav.MAVLink_param_set_message(*T, b"BANK_MAX_DEG", 95.0, 9))
    seen = []
    assert comp.wait("PARAM_VALUE", collect=seen).param_value == 30.0
    assert any(m.get_type() == "STATUSTEXT" and "BANK_MAX_DEG" in m.text for m in seen)
    comp.send(mav.MAVLink_param_set_message(*T, b"COM_OF_LOSS_T", 1.5, 9))
    assert comp.wait("PARAM_VALUE").param_value == 1.5
    comp.send(mav.MAVLink_param_request_read_message(*T, b"", 0))  # by index
    assert comp.wait("PARAM_VALUE").param_index == 0
    assert old_bank != 30.0


def test_signing_signed_client_flies_unsigned_is_refused(vehicles, tmp_path):
    key = bytes(range(32))
    v, comp, gcs = vehicles(sysid=SYSID, signing_key=key, client_key=key)
    hb = comp.wait("HEARTBEAT")
    assert hb._signed                              # verified by the client's key
    # An unsigned client (the GCS port here) is heard only for HEARTBEAT.
    gcs.wait("HEARTBEAT")
    for _ in range(3):
        gcs.setpoint([0, 2, 0], target=T)
    gcs.send(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
    gcs.send(mav.MAVLink_command_long_message(*T, 176, 0, 1, 6, 0, 0, 0, 0, 0))
    # The signed client's command is answered; the unsigned ones never were.
    for _ in range(3):
        comp.setpoint([0, 2, 0], target=T)
        comp.wait("LOCAL_POSITION_NED")
    assert comp.command(176, 1, 6, target=T).result == mav.MAV_RESULT_ACCEPTED
    c = v.endpoints[0].counters
    assert c["rx_unsigned_refused"] >= 4 and c["setpoints_accepted"] >= 3
    assert c["cmd_176_result_0"] == 1                 # only the signed one executed
    assert comp.wait("HEARTBEAT", cond=lambda m: m.custom_mode == OFFBOARD_CUSTOM_MODE)
    # A client with the wrong key is refused like an unsigned one.
    wrong = Client(signing_key=bytes(32))
    try:
        wrong.send(mav.MAVLink_command_long_message(*T, 400, 0, 1, 0, 0, 0, 0, 0, 0),
                   addr=comp.peer)
        comp.command(31997, target=T)                 # a fence: processed after it
        assert c["cmd_400_result_0"] == 0 and c["rx_unsigned_refused"] >= 5
    finally:
        wrong.close()
