"""Fence (mission type 1) and rally (type 2) lists over real loopback UDP with a pymavlink
client, per personality: uploaded, downloaded back, cleared each on its own, a bad
fence refused with the firmware's codes and texts; then breaches in short runs: the
vehicle, flying north from home at 15 m/s, leaves a 600 m square about home and the
firmware's action follows (ArduPlane FENCE_ACTION 1 RTL to the rally point, with
"Polygon fence breached", SYS_STATUS's geofence health bit and FENCE_STATUS; PX4
GF_ACTION 3 Return with "Failsafe activated"), MAV_CMD_DO_FENCE_ENABLE answered.

What each firmware does is in docs/references.md ("Geofence and rally")."""
from __future__ import annotations

import math
import struct
import zlib
from dataclasses import replace

import pytest
from mission_support import download, latlon, ne_of, upload
from pymavlink.dialects.v20 import common as mav
from sitl_support import vehicles

from messages.mission import MissionItem

FIXTURES = (vehicles,)
SYSID = 3
T = (SYSID, 1)
pytestmark = pytest.mark.timeout(60)

INC, CEXC = mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, mav.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
RALLY = mav.MAV_CMD_NAV_RALLY_POINT
GLOBAL_INT, REL_INT = mav.MAV_FRAME_GLOBAL_INT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
FENCE, RALLY_TYPE = mav.MAV_MISSION_TYPE_FENCE, mav.MAV_MISSION_TYPE_RALLY


def point(seq, command, n, e, p1=0.0, frame=GLOBAL_INT, z=0.0, mtype=FENCE) -> MissionItem:
    lat, lon = latlon(n, e)
    return MissionItem(seq, frame, command, 0, 1, p1, 0.0, 0.0, 0.0, int(round(lat * 1e7)),
                       int(round(lon * 1e7)), z, mtype)


def square_fence(half_m: float = 300.0, north_m: float = 0.0) -> list[MissionItem]:
    corners = [(-half_m, -half_m), (-half_m, half_m), (half_m, half_m), (half_m, -half_m)]
    return [point(k, INC, north_m + n, e, 4.0) for k, (n, e) in enumerate(corners)]


def fence_with_hole() -> list[MissionItem]:
    return square_fence() + [point(4, CEXC, 100.0, 100.0, 25.0)]


def rally_points() -> list[MissionItem]:
    return [point(0, RALLY, 0.0, 600.0, frame=REL_INT, z=80.0, mtype=RALLY_TYPE),
            point(1, RALLY, -2000.0, 0.0, frame=REL_INT, z=90.0, mtype=RALLY_TYPE)]


def px4_point_crc(items) -> int:
    """PX4's crc32_for_fence_point over a list, as its source reads: frame u8, command
    u16, autocontinue 0, params 1-4 zero, latitude, longitude (float degrees) and altitude,
    packed, through crc32part (zlib's CRC-32 without the inversions)."""
    crc = 0
    for it in items:
        raw = struct.pack("<BHB7f", it.frame, it.command, 0, 0, 0, 0, 0, it.x / 1e7, it.y / 1e7,
                          it.z)
        crc = zlib.crc32(raw, crc ^ 0xFFFFFFFF) ^ 0xFFFFFFFF
    return crc


def _opaque_id(ack) -> int:
    buf = ack.get_msgbuf()
    payload = bytes(buf[10:10 + buf[1]]).ljust(8, b"\0")
    return struct.unpack_from("<I", payload, 4)[0]


def _text(client, text: str, timeout_s: float = 10.0):
    return client.wait("STATUSTEXT", timeout_s, cond=lambda m: m.text == text)


def _texts(msgs) -> list[str]:
    return [m.text for m in msgs if m.get_type() == "STATUSTEXT"]


def _clear(client, mtype: int):
    client.send(mav.MAVLink_mission_clear_all_message(*T, mtype))
    return client.wait("MISSION_ACK", cond=lambda m: m.mission_type == mtype).type


def _same(got, sent: list[MissionItem], ardupilot_fence: bool = False) -> None:
    assert [(g.command, g.x, g.y, g.mission_type) for g in got] == [
        (s.command, s.x, s.y, s.mission_type) for s in sent]
    assert [g.param1 for g in got] == pytest.approx([s.param1 for s in sent])
    if not ardupilot_fence:       # ArduPlane keeps a fence point's position only
        assert [(g.frame, g.z) for g in got] == [(s.frame, pytest.approx(s.z)) for s in sent]


def test_arduplane_fence_and_rally_lists(vehicles):
    v, comp, _ = vehicles(speedup=4.0, sysid=SYSID, firmware="ardupilot")
    fence, rally = fence_with_hole(), rally_points()
    ack, reqs = upload(comp, fence, T, mission_type=FENCE)
    assert ack.type == mav.MAV_MISSION_ACCEPTED and ack.mission_type == FENCE
    assert {r.mission_type for r in reqs} == {FENCE}
    _same(download(comp, T, mission_type=FENCE), fence, ardupilot_fence=True)
    ack, _ = upload(comp, rally, T, mission_type=RALLY_TYPE)
    assert ack.type == mav.MAV_MISSION_ACCEPTED
    _text(comp, "Rally points received")
    _same(download(comp, T, mission_type=RALLY_TYPE), rally)
    assert len(download(comp, T)) == 1                    # the mission: home alone
    # A polygon whose vertices disagree about their count: refused whole, the old kept.
    bad = square_fence()
    bad[3] = replace(bad[3], param1=3.0)
    seen: list = []
    ack, _ = upload(comp, bad, T, mission_type=FENCE, collect=seen)
    assert ack.type == mav.MAV_MISSION_ERROR
    assert _texts(seen)[-2:] == ["Unexpected vertex count want=4 got=3", "Fence validation failed"]
    assert len(download(comp, T, mission_type=FENCE)) == 5
    # A rally point in an AMSL frame: UNSUPPORTED_FRAME (MissionItemProtocol_Rally).
    ack, _ = upload(comp, [replace(rally[0], frame=GLOBAL_INT)], T, mission_type=RALLY_TYPE)
    assert ack.type == mav.MAV_MISSION_UNSUPPORTED_FRAME
    # Cleared one list at a time: the fence only, then all.
    ack, _ = upload(comp, rally, T, mission_type=RALLY_TYPE)
    assert _clear(comp, FENCE) == mav.MAV_MISSION_ACCEPTED
    assert download(comp, T, mission_type=FENCE) == []
    assert len(download(comp, T, mission_type=RALLY_TYPE)) == 2
    assert _clear(comp, mav.MAV_MISSION_TYPE_ALL) == mav.MAV_MISSION_ACCEPTED
    assert download(comp, T, mission_type=RALLY_TYPE) == []


def test_px4_fence_and_rally_lists(vehicles):
    v, comp, _ = vehicles(speedup=4.0, sysid=SYSID)
    fence, rally = fence_with_hole(), rally_points()
    ack, _ = upload(comp, fence, T, mission_type=FENCE)
    assert ack.type == mav.MAV_MISSION_ACCEPTED
    assert _opaque_id(ack) == px4_point_crc(fence) != 0
    _same(download(comp, T, mission_type=FENCE), fence)
    # MISSION_CURRENT carries it as fence_id (extension bytes 14..17 of its payload).
    cur = comp.wait("MISSION_CURRENT", 5.0)
    buf = cur.get_msgbuf()
    fence_id = struct.unpack_from("<I", bytes(buf[10:10 + buf[1]]).ljust(18, b"\0"), 10)[0]
    assert fence_id == px4_point_crc(fence)
    ack, _ = upload(comp, rally, T, mission_type=RALLY_TYPE)
    assert ack.type == mav.MAV_MISSION_ACCEPTED and _opaque_id(ack) == px4_point_crc(rally)
    _same(download(comp, T, mission_type=RALLY_TYPE), rally)
    # A polygon of two vertices: ERROR at that item, the old fence kept.
    two = [replace(it, param1=2.0) for it in square_fence()[:2]]
    seen: list = []
    ack, _ = upload(comp, two, T, mission_type=FENCE, collect=seen)
    assert ack.type == mav.MAV_MISSION_ERROR
    assert _texts(seen)[-1:] == ["Unable to write fence point to storage"]
    assert len(download(comp, T, mission_type=FENCE)) == 5
    assert _clear(comp, RALLY_TYPE) == mav.MAV_MISSION_ACCEPTED
    assert download(comp, T, mission_type=RALLY_TYPE) == []
    assert len(download(comp, T, mission_type=FENCE)) == 5


def _param_set(client, name: str, value: float) -> None:
    client.send(mav.MAVLink_param_set_message(*T, name.encode(), value, mav.MAV_PARAM_TYPE_REAL32))
    # (PX4 sends an INT32 bytewise: its value field is not the number.)
    client.wait("PARAM_VALUE", 5.0, cond=lambda m: m.param_id == name)


GEOFENCE = mav.MAV_SYS_STATUS_GEOFENCE


def _fence_bits(m) -> tuple[bool, bool, bool]:
    return (bool(m.onboard_control_sensors_present & GEOFENCE),
            bool(m.onboard_control_sensors_enabled & GEOFENCE),
            bool(m.onboard_control_sensors_health & GEOFENCE))


def test_arduplane_breach_is_rtl_to_the_rally_point(vehicles):
    v, comp, gcs = vehicles(speedup=10.0, sysid=SYSID, firmware="ardupilot")
    assert comp.command(mav.MAV_CMD_DO_FENCE_ENABLE, 3, target=T).result == mav.MAV_RESULT_FAILED
    assert _fence_bits(comp.wait("SYS_STATUS")) == (False, False, True)    # no fence
    ack, _ = upload(comp, rally_points(), T, mission_type=RALLY_TYPE)
    ack, _ = upload(comp, square_fence(), T, mission_type=FENCE)
    assert ack.type == mav.MAV_MISSION_ACCEPTED
    assert _fence_bits(comp.wait("SYS_STATUS")) == (True, False, True)     # FENCE_ENABLE 0
    _param_set(comp, "FENCE_ENABLE", 1.0)
    comp.wait("SYS_STATUS", 5.0, cond=lambda m: _fence_bits(m) == (True, True, True))
    _text(comp, "Polygon fence breached", 20.0)
    hb = comp.wait("HEARTBEAT", 5.0)
    assert hb.custom_mode == 11                                            # RTL
    comp.wait("SYS_STATUS", 5.0, cond=lambda m: _fence_bits(m) == (True, True, False))
    status = comp.wait("FENCE_STATUS", 5.0)
    assert (status.breach_status, status.breach_type, status.breach_count) == (
        1, mav.FENCE_BREACH_BOUNDARY, 1)
    # It left the square at n = 300 m heading north: the rally point (0, 600) is 671 m
    # away, the other 2300 m; RALLY_INCL_HOME 0 and within RALLY_LIMIT_KM: (0, 600) it is.
    goal = v.endpoints[0].control.nav.goal
    want = ne_of(*[c / 1e7 for c in (rally_points()[0].x, rally_points()[0].y)])
    # (The test's flat-earth projection is good to 0.2 % here: 1.2 m in 600 m.)
    assert math.hypot(goal.b[0] - want[0], goal.b[1] - want[1]) < 2.5
    assert goal.alt == pytest.approx(v.endpoints[0].control.nav.home_alt + 80.0)
    # DO_FENCE_ENABLE 0: the fence is off (not enabled; no breach, so healthy).
    assert comp.command(mav.MAV_CMD_DO_FENCE_ENABLE, 0, target=T).result == mav.MAV_RESULT_ACCEPTED
    comp.wait("SYS_STATUS", 5.0, cond=lambda m: _fence_bits(m) == (True, False, True))


def test_px4_breach_is_return_with_failsafe_text(vehicles):
    v, comp, gcs = vehicles(speedup=10.0, sysid=SYSID)
    assert comp.command(mav.MAV_CMD_DO_FENCE_ENABLE, 1, target=T).result == \
        mav.MAV_RESULT_UNSUPPORTED
    _param_set(comp, "GF_ACTION", 3.0)
    ack, _ = upload(comp, square_fence(), T, mission_type=FENCE)
    assert ack.type == mav.MAV_MISSION_ACCEPTED
    _text(comp, "Failsafe activated", 20.0)
    comp.wait("HEARTBEAT", 5.0, cond=lambda m: m.custom_mode == (4 << 16) | (5 << 24))
    # The breach came at the square's north edge, n = 300 m, flying north at 15 m/s.
    n, _ = ne_of(*[c / 1e7 for c in _position(comp)])
    assert 290.0 < n < 420.0
    # PX4's SYS_STATUS does not carry a geofence (its health bit as before).
    assert _fence_bits(comp.wait("SYS_STATUS")) == (False, False, True)


def _position(client) -> tuple[int, int]:
    m = client.wait("GLOBAL_POSITION_INT", 5.0)
    return m.lat, m.lon


def test_px4_drops_a_zone_without_home_and_holds_on_a_breach(vehicles):
    v, comp, _ = vehicles(speedup=10.0, sysid=SYSID)
    # A 200 m square 1 km north of home does not contain home: PX4 drops it.
    ack, _ = upload(comp, square_fence(100.0, north_m=1000.0), T, mission_type=FENCE)
    assert ack.type == mav.MAV_MISSION_ACCEPTED
    _text(comp, "Geofence invalid, doesn't contain Home position")
    assert v.endpoints[0].control.fence.fence.zones == 0
    # The vehicle starts in Hold: Return first, so that Hold (GF_ACTION 2) shows. With
    # GF_MAX_HOR_DIST 50 m, and Return's circle about home 80 m wide, it is breached.
    assert comp.command(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, target=T).result == \
        mav.MAV_RESULT_ACCEPTED
    comp.wait("HEARTBEAT", 5.0, cond=lambda m: m.custom_mode == (4 << 16) | (5 << 24))
    _param_set(comp, "GF_MAX_HOR_DIST", 50.0)
    _text(comp, "Failsafe activated", 20.0)
    comp.wait("HEARTBEAT", 5.0, cond=lambda m: m.custom_mode == (4 << 16) | (3 << 24))
