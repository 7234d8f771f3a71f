"""MAVSDK (the native C++ stack, pip mavsdk 4.x) flies missions on both personalities over
real loopback UDP: MissionRaw upload, download back equal, start and progress, on PX4 and
on ArduPlane (item 0 = home, as MAVSDK's MissionRaw expects for ArduPilot); the Mission
plugin on PX4, then Return from mid-mission (Action.return_to_launch).

The flight is judged by a separate pymavlink listener on the GCS link, not by MAVSDK:
MISSION_ITEM_REACHED in order, and the cross-track error on each straight leg from its
first 200 m, worked out from GLOBAL_POSITION_INT (tests/mission_support.py)."""
from __future__ import annotations

import pytest

mavsdk = pytest.importorskip("mavsdk")

from mission_support import FlightLog, circles_home, latlon, leg_errors  # noqa: E402 - after the skip
from pymavlink.dialects.v20 import common as mav  # noqa: E402
from sitl_support import Client, ThreadedVehicles, one_vehicle  # noqa: E402
from test_sitl_mavsdk import _free_udp_port, _until  # noqa: E402

pytestmark = pytest.mark.timeout(120)
SPEEDUP = 8.0
WP, SPEED, LOITER_TIME = (mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_DO_CHANGE_SPEED,
                          mav.MAV_CMD_NAV_LOITER_TIME)
REL = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
# A 400 m square from home with two airspeed changes and a timed loiter: 8 items.
PLAN = [(WP, 400, 0, 0, 0), (SPEED, 0, 0, 0, 17), (WP, 400, 400, 0, 0), (WP, 0, 400, 0, 0),
        (SPEED, 0, 0, 0, 15), (WP, 0, 0, 0, 0), (WP, 400, 0, 0, 0), (LOITER_TIME, 400, 0, 3, 0)]


def _raw_items(first_seq: int, with_home: bool):
    from mavsdk.plugins.mission_raw import MissionItem
    items = []
    if with_home:
        items.append(MissionItem(0, mav.MAV_FRAME_GLOBAL, WP, 0, 1, 0, 0, 0, 0, 473977420,
                                 85455940, 0.0, 0))
    for k, (cmd, n, e, p1, p2) in enumerate(PLAN):
        seq = first_seq + k
        if cmd == SPEED:
            items.append(MissionItem(seq, mav.MAV_FRAME_MISSION, cmd, 0, 1, p1, p2, -1, 0, 0, 0,
                                     0.0, 0))
            continue
        lat, lon = latlon(n, e)
        items.append(MissionItem(seq, REL, cmd, int(seq == first_seq), 1, p1, p2, 0, 0,
                                 int(round(lat * 1e7)), int(round(lon * 1e7)), 100.0, 0))
    return items


def _legs(first_seq: int):
    corners = {first_seq + k: (p[1], p[2]) for k, p in enumerate(PLAN) if p[0] == WP}
    seqs = sorted(corners)
    return [(corners[a], corners[b], b) for a, b in zip(seqs, seqs[1:])]


def _connect(port: int):
    from mavsdk import ComponentType, Configuration, Mavsdk
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    assert int(sdk.add_any_connection(f"udpin://127.0.0.1:{port}")) == 0
    system = sdk.first_autopilot(10.0)
    assert system is not None, "MAVSDK did not discover the vehicle"
    return sdk, system


@pytest.mark.slow         # 15-45 s each: a 2 km mission at x8 (the machine's load decides)
@pytest.mark.parametrize("firmware", ["px4", "ardupilot"])
def test_mavsdk_mission_raw_uploads_downloads_and_flies(firmware):
    from mavsdk.plugins.mission_raw import MissionRaw
    ardu = firmware == "ardupilot"
    port = _free_udp_port()
    listener = Client()
    vehicle = ThreadedVehicles(one_vehicle(1, listener.port, port), SPEEDUP, firmware=firmware)
    sdk = None
    try:
        sdk, system = _connect(port)
        raw = MissionRaw(system)
        first = 1 if ardu else 0
        items = _raw_items(first, with_home=ardu)
        raw.upload_mission(items)
        got = raw.download_mission()
        assert len(got) == len(items)
        for g, it in zip(got[first:], items[first:]):
            assert (g.seq, g.frame, g.command, g.x, g.y, g.autocontinue) == (
                it.seq, it.frame, it.command, it.x, it.y, it.autocontinue)
            assert g.z == pytest.approx(it.z) and g.param1 == pytest.approx(it.param1)
            assert g.param2 == pytest.approx(it.param2)
        if ardu:      # item 0: the vehicle's home
            assert (got[0].x, got[0].y) == (473977420, 85455940)
        raw.start_mission()
        log = FlightLog()
        nav = [first + k for k, p in enumerate(PLAN) if p[0] != SPEED]
        log.listen(listener, lambda lg: lg.reached[-1:] == nav[-1:], 90.0)
        assert log.reached == nav
        progress = _until(lambda: (p := raw.mission_progress()) and p.current >= nav[-1] and p,
                          5.0, "MAVSDK's mission progress")
        assert progress.total == len(items)          # as MAVSDK counts them (home too)
        worst = leg_errors(log.track, _legs(first))
        assert max(worst) < 5.0, worst
        # The end: ArduPlane changes to RTL by itself; PX4 loiters, still in Mission.
        hb = listener.wait("HEARTBEAT", 5.0)
        assert hb.custom_mode == (11 if ardu else (4 << 16) | (4 << 24))
    finally:
        del sdk
        vehicle.stop()
        listener.close()


def test_mavsdk_mission_plugin_on_px4_then_return_from_mid_mission():
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan
    port = _free_udp_port()
    listener = Client()
    vehicle = ThreadedVehicles(one_vehicle(1, listener.port, port), SPEEDUP)
    sdk = None
    try:
        sdk, system = _connect(port)
        mission, action = Mission(system), Action(system)
        # Four waypoints with a speed each: MAVSDK writes each as a NAV_WAYPOINT and a
        # DO_CHANGE_SPEED (ground speed type, which a fixed wing does not fly): 8 items.
        corners = [(400, 0), (400, 400), (0, 400), (0, 0)]
        plan = []
        for k, (n, e) in enumerate(corners):
            lat, lon = latlon(n, e)
            plan.append(MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=100.0,
                                    is_fly_through=True, acceptance_radius_m=20.0,
                                    speed_m_s=15.0 + k))
        mission.upload_mission(MissionPlan(plan))
        stored = vehicle.endpoints[0].control.mission.items
        assert [it.command for it in stored] == [WP, SPEED] * 4
        back = mission.download_mission().mission_items
        assert len(back) == len(plan)
        for b, p in zip(back, plan):
            assert b.latitude_deg == pytest.approx(p.latitude_deg, abs=1e-7)
            assert b.longitude_deg == pytest.approx(p.longitude_deg, abs=1e-7)
            assert b.relative_altitude_m == pytest.approx(100.0, abs=1e-3)
            assert (b.speed_m_s, b.acceptance_radius_m) == (p.speed_m_s, 20.0)
        mission.start_mission()
        log = FlightLog()
        log.listen(listener, lambda lg: 2 in lg.reached, 60.0)
        assert log.reached == [0, 2]                    # the waypoints' raw seqs
        prog = mission.mission_progress()
        assert prog.total == 4 and prog.current >= 1
        # Return from mid-mission: home at max(100 m, RTL_RETURN_ALT 60 m), then the
        # loiter about home at NAV_LOITER_RAD (80 m).
        action.return_to_launch()
        listener.wait("HEARTBEAT", 5.0, cond=lambda m: m.custom_mode == (4 << 16) | (5 << 24))
        circles_home(listener, 80.0, 100.0, SPEEDUP)
    finally:
        del sdk
        vehicle.stop()
        listener.close()

