"""The mission microservice of formation-sitl over real loopback UDP, per personality,
with a pymavlink client: uploads and downloads, every refusal's MISSION_ACK code, the
timers (re-requests, upload timeout) judged on the vehicle's simulated clock, and the
extension fields (MISSION_CURRENT.mission_id, opaque_id) read from the raw payload.

What each firmware does is in docs/references.md ("Missions"): ArduPlane's
MissionItemProtocol.cpp, PX4's mavlink_mission.cpp."""
from __future__ import annotations

import struct
import zlib

import pytest
from mission_support import download, item, renumber, same_item, upload
from pymavlink.dialects.v20 import common as mav
from sitl_support import Client, vehicles

FIXTURES = (vehicles,)      # pytest finds the fixture by this module's name for it
SYSID = 3
T = (SYSID, 1)
pytestmark = pytest.mark.timeout(60)

WP, UNLIM = mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_NAV_LOITER_UNLIM


def square(first_seq: int) -> list:
    return [item(first_seq + k, n=n, e=e) for k, (n, e) in
            enumerate([(500, 0), (500, 500), (0, 500)])]


def ardu_mission():
    return renumber([item(0)] + square(1))


def _payload(msg) -> bytes:
    """The payload of a received MAVLink 2 frame (header 10 bytes, length at byte 1)."""
    buf = msg.get_msgbuf()
    return bytes(buf[10:10 + buf[1]]).ljust(255, b"\0")


def px4_crc(items) -> int:
    """PX4's crc32_for_mission_item chained over the items, as its source reads: a packed
    struct of frame u8, command u16, autocontinue u8, params 1-4, x, y (int32 bits in
    int mode), z, through crc32part, which is zlib's CRC-32 without the inversions."""
    crc = 0
    for it in items:
        raw = struct.pack("<BHB4fiif", it.frame, it.command, it.autocontinue, it.param1,
                          it.param2, it.param3, it.param4, it.x, it.y, it.z)
        crc = zlib.crc32(raw, crc ^ 0xFFFFFFFF) ^ 0xFFFFFFFF
    return crc


def sim_time_s(msgs) -> float:
    """The vehicle's boot clock (s) of the latest ATTITUDE seen in ``msgs``."""
    t = [m.time_boot_ms for m in msgs if m.get_type() == "ATTITUDE"]
    return t[-1] / 1000.0


def test_arduplane_upload_download_home_and_texts(vehicles):
    v, comp, gcs = vehicles(speedup=4.0, sysid=SYSID, firmware="ardupilot")
    items = [_with(it, frame=mav.MAV_FRAME_GLOBAL_RELATIVE_ALT) for it in ardu_mission()]
    seen: list = []
    # Float MISSION_ITEM as old ground stations send: ArduPlane takes either kind.
    ack, requests = upload(comp, items, T, as_int=False, collect=seen)
    assert ack.type == mav.MAV_MISSION_ACCEPTED
    assert {r.get_type() for r in requests} == {"MISSION_REQUEST"}     # never _INT
    assert [r.seq for r in requests] == [0, 1, 2, 3]
    comp.wait("STATUSTEXT", cond=lambda m: m.text == "Flight plan received", collect=seen)
    got = download(comp, T)
    assert len(got) == 4
    # Item 0 is home, AMSL (the vehicle's home: 47.397742, 8.545594 at 0 m).
    assert (got[0].frame, got[0].x, got[0].y, got[0].z) == (mav.MAV_FRAME_GLOBAL, 473977420,
                                                             85455940, 0.0)
    # Sent as float32 degrees: 47.4 deg is carried to its float32 spacing, 2^-18 deg
    # (3.8e-6), so the stored 1e-7 deg integers are within 38 of the ones meant.
    for g, it in zip(got[1:], items[1:]):
        assert abs(g.x - it.x) <= 38 and abs(g.y - it.y) <= 38
        assert same_item(g, _with(it, x=g.x, y=g.y))
    cur = comp.wait("MISSION_CURRENT")
    assert (cur.seq, cur.total, cur.mission_state) == (1, 3, mav.MISSION_STATE_NOT_STARTED)
    # A fresh client (a companion reconnecting from another port) reads the same mission.
    again = Client(sysid=246)
    try:
        again.peer = comp.peer
        assert [m.x for m in download(again, T)] == [m.x for m in got]
    finally:
        again.close()


def test_arduplane_refusals(vehicles):
    v, comp, gcs = vehicles(speedup=4.0, sysid=SYSID, firmware="ardupilot")
    items = ardu_mission()
    comp.send(mav.MAVLink_mission_count_message(*T, 4, 0))
    assert comp.wait("MISSION_REQUEST").seq == 0
    # Wrong seq: INVALID_SEQUENCE, and the upload goes on.
    comp.send(items[2].to_msg(*T))
    assert comp.wait("MISSION_ACK").type == mav.MAV_MISSION_INVALID_SEQUENCE
    # Another peer's COUNT mid-upload, and any download meanwhile: DENIED.
    gcs.send(mav.MAVLink_mission_count_message(*T, 2, 0), comp.peer)
    assert gcs.wait("MISSION_ACK").type == mav.MAV_MISSION_DENIED
    gcs.send(mav.MAVLink_mission_request_list_message(*T, 0), comp.peer)
    assert gcs.wait("MISSION_ACK").type == mav.MAV_MISSION_DENIED
    # The right item from another component: DENIED.
    other = Client(sysid=245, compid=190)
    try:
        other.send(items[0].to_msg(*T), comp.peer)
        assert other.wait("MISSION_ACK").type == mav.MAV_MISSION_DENIED
    finally:
        other.close()
    comp.send(items[0].to_msg(*T))
    assert comp.wait("MISSION_REQUEST", cond=lambda m: m.seq == 1).seq == 1
    # A waypoint in a local frame: UNSUPPORTED_FRAME; a latitude past 90: INVALID_PARAM5_X.
    bad = item(1, frame=mav.MAV_FRAME_LOCAL_NED)
    comp.send(bad.to_msg(*T))
    assert comp.wait("MISSION_ACK").type == mav.MAV_MISSION_UNSUPPORTED_FRAME
    ack, _ = upload(comp, renumber([items[0], _with(item(1), x=910000000)]), T)
    assert ack.type == mav.MAV_MISSION_INVALID_PARAM5_X
    # An unknown command is stored (and skipped in flight).
    ack, _ = upload(comp, renumber([items[0], item(1), _with(item(2), command=31000)]), T)
    assert ack.type == mav.MAV_MISSION_ACCEPTED
    assert [m.command for m in download(comp, T)] == [WP, WP, 31000]
    # Fence and rally: empty lists of their own; a rally point must be in a relative
    # frame (MissionItemProtocol_Rally): UNSUPPORTED_FRAME (tests/test_geofence_protocol.py
    # has the rest).
    comp.send(mav.MAVLink_mission_request_list_message(*T, mav.MAV_MISSION_TYPE_FENCE))
    fence = comp.wait("MISSION_COUNT", cond=lambda m: m.mission_type == 1)
    assert fence.count == 0
    comp.send(mav.MAVLink_mission_count_message(*T, 3, mav.MAV_MISSION_TYPE_RALLY))
    assert comp.wait("MISSION_REQUEST", cond=lambda m: m.mission_type == 2).seq == 0
    comp.send(_with(item(0, command=mav.MAV_CMD_NAV_RALLY_POINT, frame=mav.MAV_FRAME_GLOBAL_INT),
                    mission_type=2).to_msg(*T))
    assert comp.wait("MISSION_ACK").type == mav.MAV_MISSION_UNSUPPORTED_FRAME
    # Clear: only home is left.
    comp.send(mav.MAVLink_mission_clear_all_message(*T, 0))
    assert comp.wait("MISSION_ACK").type == mav.MAV_MISSION_ACCEPTED
    assert len(download(comp, T)) == 1


def _with(it, **kw):
    from dataclasses import replace
    return replace(it, **kw)


def test_arduplane_re_requests_every_second_and_cancels_after_8_s(vehicles):
    v, comp, gcs = vehicles(speedup=8.0, sysid=SYSID, firmware="ardupilot")
    seen: list = []
    comp.wait("ATTITUDE", 2.0, collect=seen)          # the clock before the first request
    comp.send(mav.MAVLink_mission_count_message(*T, 3, 0))
    ack = comp.wait("MISSION_ACK", 5.0, collect=seen)
    assert ack.type == mav.MAV_MISSION_OPERATION_CANCELLED
    # The requests for seq 0, on the vehicle's clock (its ATTITUDE stream, 15 Hz here).
    times, since = [], []
    for m in seen:
        since.append(m)
        if m.get_type() == "MISSION_REQUEST":
            times.append(sim_time_s(since))
    gaps = [b - a for a, b in zip(times, times[1:])]
    assert len(times) == 8                      # at 0, then after 1 s each: 8 before 8 s
    assert all(0.95 < g < 1.2 for g in gaps), gaps
    assert 7.9 < sim_time_s(seen) - times[0] < 8.3


def test_px4_upload_is_atomic_with_crc_and_int_requests(vehicles):
    v, comp, gcs = vehicles(speedup=8.0, sysid=SYSID)
    cur = comp.wait("MISSION_CURRENT")
    assert cur.total == 0xFFFF and cur.mission_state == mav.MISSION_STATE_NO_MISSION
    items = renumber(square(0))
    seen: list = []
    ack, requests = upload(comp, items, T, collect=seen)
    assert ack.type == mav.MAV_MISSION_ACCEPTED
    assert {r.get_type() for r in requests} == {"MISSION_REQUEST_INT"}
    assert [r.seq for r in requests] == [0, 1, 2]           # no home item
    crc = px4_crc(items)
    assert struct.unpack_from("<I", _payload(ack), 4)[0] == crc           # ACK opaque_id
    comp.send(mav.MAVLink_mission_request_list_message(*T, 0))
    count = comp.wait("MISSION_COUNT")
    assert count.count == 3 and struct.unpack_from("<I", _payload(count), 5)[0] == crc
    cur = comp.wait("MISSION_CURRENT", cond=lambda m: m.total == 3)
    assert struct.unpack_from("<I", _payload(cur), 6)[0] == crc          # mission_id
    got = download(comp, T)
    assert all(same_item(g, it) for g, it in zip(got, items))
    # An unsupported command ends the upload: UNSUPPORTED, the old mission kept.
    ack, _ = upload(comp, renumber([item(0), _with(item(1), command=31000)]), T)
    assert ack.type == mav.MAV_MISSION_UNSUPPORTED
    assert len(download(comp, T)) == 3
    # A wrong seq is ignored (the request is repeated, 250 ms later), no ACK.
    seen = []
    comp.send(mav.MAVLink_mission_count_message(*T, 2, 0))
    comp.wait("MISSION_REQUEST_INT", cond=lambda m: m.seq == 0)
    comp.send(item(1).to_msg(*T))
    r = comp.wait("MISSION_REQUEST_INT", 3.0, collect=seen)
    assert r.seq == 0 and not any(m.get_type() == "MISSION_ACK" for m in seen)
    # Silence: after 5 s "Operation timeout", no ACK, and the old mission is still there.
    seen = []
    comp.wait("STATUSTEXT", 5.0, cond=lambda m: "Operation timeout" in m.text, collect=seen)
    assert not any(m.get_type() == "MISSION_ACK" for m in seen)
    requests = [m for m in seen if m.get_type() == "MISSION_REQUEST_INT"]
    assert len(requests) >= 10                       # every 250 ms for 5 s
    assert [m.x for m in download(comp, T)] == [it.x for it in items]
    # Clear: no mission (PX4 has no home item).
    comp.send(mav.MAVLink_mission_clear_all_message(*T, 0))
    assert comp.wait("MISSION_ACK").type == mav.MAV_MISSION_ACCEPTED
    comp.send(mav.MAVLink_mission_request_list_message(*T, 0))
    assert comp.wait("MISSION_COUNT").count == 0


def test_set_current_and_capabilities(vehicles):
    v, comp, gcs = vehicles(speedup=4.0, sysid=SYSID)
    upload(comp, renumber(square(0)), T)
    comp.send(mav.MAVLink_mission_set_current_message(*T, 2))
    assert comp.wait("MISSION_CURRENT", cond=lambda m: m.seq == 2).total == 3
    ack = comp.command(mav.MAV_CMD_DO_SET_MISSION_CURRENT, 1, target=T)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    comp.wait("MISSION_CURRENT", cond=lambda m: m.seq == 1)
    assert comp.command(mav.MAV_CMD_DO_SET_MISSION_CURRENT, 7, target=T).result == \
        mav.MAV_RESULT_DENIED
    comp.send(mav.MAVLink_mission_set_current_message(*T, 9))
    comp.wait("STATUSTEXT", cond=lambda m: "Not in list" in m.text)
    # MISSION_START from item 2: Mission mode (PX4 main 4, sub 4), MISSION_CURRENT 2.
    assert comp.command(mav.MAV_CMD_MISSION_START, 2, target=T).result == mav.MAV_RESULT_ACCEPTED
    comp.wait("HEARTBEAT", 5.0, cond=lambda m: m.custom_mode == (4 << 16) | (4 << 24))
    cur = comp.wait("MISSION_CURRENT", 5.0, cond=lambda m: m.seq == 2)
    assert (cur.mission_state, cur.mission_mode) == (mav.MISSION_STATE_ACTIVE, 1)
    comp.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION, target=T)
    caps = comp.wait("AUTOPILOT_VERSION").capabilities
    # The navigation parameters by the firmware's names, settable.
    comp.send(mav.MAVLink_param_set_message(*T, b"NPFG_PERIOD", 12.0, mav.MAV_PARAM_TYPE_REAL32))
    comp.wait("PARAM_VALUE", cond=lambda m: m.param_id == "NPFG_PERIOD" and m.param_value == 12.0)
    comp.send(mav.MAVLink_param_request_read_message(*T, b"NAV_LOITER_RAD", -1))
    assert comp.wait("PARAM_VALUE", cond=lambda m: m.param_id == "NAV_LOITER_RAD").param_value == 80.0
    assert caps & mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert caps & mav.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT


def test_missions_are_per_vehicle(tmp_path):
    """Two vehicles in one process: a mission uploaded to one is not the other's."""
    from sitl_support import AIRFRAME_TOML, AUTOPILOT_TOML, one_vehicle

    from sitl.airframe import load_airframe
    from sitl.autopilot import load_autopilot
    from sitl.launch import build_host
    spec = one_vehicle(SYSID)
    second = one_vehicle(SYSID + 1).vehicles[0]
    spec.vehicles.append(second)
    host = build_host(spec, load_airframe(AIRFRAME_TOML), load_autopilot(AUTOPILOT_TOML))
    try:
        a, b = (ep.control.mission for ep in host.endpoints)
        a.handle(_from(mav.MAVLink_mission_count_message(SYSID, 1, 1, 0)), 0.0)
        out = a.handle(_from(item(0).to_msg(SYSID, 1)), 0.1)
        assert out[0].type == mav.MAV_MISSION_ACCEPTED
        assert (a.count, b.count) == (1, 0)
    finally:
        host.close()


def _from(msg, src=(245, 191)):
    """A message as the parser hands it over: packed and decoded (it knows its sender)."""
    m = mav.MAVLink(None, *src)
    return m.decode(bytearray(msg.pack(m)))


def test_protocol_timers_run_on_the_callers_clock():
    # The protocol state machine alone: ArduPlane's 8 s and PX4's 5 s counted in the
    # caller's time, and nothing sent before they run out.
    from sitl.mission_protocol import MissionProtocol
    home = lambda: (47.0, 8.0, 0.0)  # noqa: E731
    ap = MissionProtocol("ardupilot", 1, 1, home)
    out = ap.handle(_from(mav.MAVLink_mission_count_message(1, 1, 2, 0)), 0.0)
    assert out[0].get_type() == "MISSION_REQUEST"
    assert ap.poll(0.99) == [] and ap.poll(1.01)[0].get_type() == "MISSION_REQUEST"
    assert ap.poll(7.5)[0].get_type() == "MISSION_REQUEST"     # still re-requesting
    ack = ap.poll(8.01)
    assert ack[0].type == mav.MAV_MISSION_OPERATION_CANCELLED and ap.upload is None
    px = MissionProtocol("px4", 1, 1, home)
    px.handle(_from(mav.MAVLink_mission_count_message(1, 1, 2, 0)), 0.0)
    assert px.poll(0.2) == [] and px.poll(0.26)[0].get_type() == "MISSION_REQUEST_INT"
    out = px.poll(5.01)
    assert out[0].get_type() == "STATUSTEXT" and px.upload is None
