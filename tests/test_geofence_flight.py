"""Geofence actions and rally returns flown in-process (the lockstep runner's path: one
vehicle 100 m above home heading north at 15 m/s, tests/test_sitl_navigation.Flight),
judged from the track: ArduPlane's FENCE_ACTION 6 (GUIDED to the return point at the
middle of its altitude band), its max-altitude fence, and PX4's Return to the closest
safe point."""
from __future__ import annotations

import math
from dataclasses import replace

import pytest
from mission_support import item
from pymavlink.dialects.v20 import common as mav
from test_sitl_navigation import flight

FIXTURES = (flight,)
pytestmark = pytest.mark.timeout(60)
INC = mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
REL = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def _texts(vc) -> list[str]:
    return [m.text for m in vc.fence.outbox if m.get_type() == "STATUSTEXT"]


def _square(half_m: float):
    corners = [(-half_m, -half_m), (-half_m, half_m), (half_m, half_m), (half_m, -half_m)]
    return [replace(item(k, INC, n=n, e=e, frame=mav.MAV_FRAME_GLOBAL_INT, p1=4.0), mission_type=1)
            for k, (n, e) in enumerate(corners)]


def test_arduplane_guided_to_the_fence_return_point(flight):
    f = flight("ardupilot")
    ret = replace(item(4, mav.MAV_CMD_NAV_FENCE_RETURN_POINT, n=-50, e=30,
                       frame=mav.MAV_FRAME_GLOBAL_INT), mission_type=1)
    f.vc.mission.load_list(1, _square(100.0) + [ret])
    assert f.vc.params.set("FENCE_ENABLE", 1.0) is None
    assert f.vc.params.set("FENCE_ACTION", 6.0) is None
    f.run(30.0, until=lambda fl: fl.vc.ap_mode == 15)
    assert f.vc.ap_mode == 15                                              # GUIDED
    n, e, _ = f.fleet.pos_ned_m[0]
    # Checked at 10 Hz at 15 m/s: caught within 1.5 m past the north edge (n = 100).
    assert 100.0 <= n < 102.0
    assert _texts(f.vc) == ["Polygon fence breached"]
    # The return point at the middle of the band FENCE_ALT_MIN + 2 .. FENCE_ALT_MAX - 2:
    # (-8 + 98) / 2 = 45 m above home (home at 0 m AMSL here).
    g = f.vc.nav.goal
    # (The test's flat-earth projection and the SITL's differ by ~0.1 %.)
    assert g.kind == "circle" and g.a == pytest.approx((-50.0, 30.0), abs=0.5)
    assert g.alt == pytest.approx(45.0)
    f.run(50.0)
    n, e, _ = f.fleet.pos_ned_m[0]
    assert math.hypot(n + 50.0, e - 30.0) == pytest.approx(60.0, abs=10.0)   # WP_LOITER_RAD
    assert float(f.fleet.altitude_m[0]) == pytest.approx(45.0, abs=3.0)
    # Back inside, but still recovering in GUIDED: no "cleared", no second action.
    assert "Fence breach cleared" not in _texts(f.vc) and f.vc.ap_mode == 15


def test_arduplane_max_altitude_fence_is_rtl(flight):
    f = flight("ardupilot")
    for name, value in (("FENCE_TYPE", 1.0), ("FENCE_ALT_MAX", 90.0), ("FENCE_ENABLE", 1.0)):
        assert f.vc.params.set(name, value) is None
    geofence = mav.MAV_SYS_STATUS_GEOFENCE
    assert f.vc.fence.sys_status_bits() == (geofence, geofence, geofence)
    f.run(1.0)
    # 100 m above home, over FENCE_ALT_MAX 90: at the first check.
    assert _texts(f.vc) == ["Max Alt fence breached"] and f.vc.ap_mode == 11
    assert f.vc.fence.sys_status_bits() == (geofence, geofence, 0)
    status = [m for m in f.vc.fence.outbox if m.get_type() == "FENCE_STATUS"][0]
    assert (status.breach_status, status.breach_type) == (1, mav.FENCE_BREACH_MAXALT)


def test_px4_return_flies_to_the_closest_safe_point(flight):
    f = flight("px4")
    rally = [replace(item(k, mav.MAV_CMD_NAV_RALLY_POINT, n=n, e=e, frame=REL, alt=50.0),
                     mission_type=2) for k, (n, e) in enumerate([(300, 150), (-2000, 0)])]
    f.vc.mission.load_list(2, rally)
    f.run(20.0)                                   # about 300 m north of home
    n0, e0, _ = f.fleet.pos_ned_m[0]
    # Home is ~300 m away, the first rally point ~150 m, the second ~2300 m.
    assert math.hypot(n0 - 300.0, e0 - 150.0) < math.hypot(n0, e0)
    f.vc.start_rtl()
    g = f.vc.nav.goal
    # (The test's flat-earth projection and the SITL's differ by ~0.1 %.)
    assert g.b == pytest.approx((300.0, 150.0), abs=1.0)
    assert g.alt == pytest.approx(100.0, abs=1.0)     # max(its altitude, home + 60 m)
    f.run(40.0)
    n, e, _ = f.fleet.pos_ned_m[0]
    assert math.hypot(n - 300.0, e - 150.0) == pytest.approx(80.0, abs=10.0)  # NAV_LOITER_RAD


def test_px4_warning_action_changes_nothing_and_says_nothing(flight):
    f = flight("px4")
    mode = f.vc.custom_mode
    for name, value in (("GF_ACTION", 1.0), ("GF_MAX_HOR_DIST", 30.0)):
        assert f.vc.params.set(name, value) is None
    f.run(4.0)                  # 60 m north: past GF_MAX_HOR_DIST 30 m since t = 2 s
    assert f.vc.fence.violated and f.vc.custom_mode == mode
    assert _texts(f.vc) == []   # PX4's warning is an event message only
    assert f.vc.params.set("GF_ACTION", 4.0) is not None     # terminate: not modelled


def test_arduplane_circle_about_home_reported_only(flight):
    f = flight("ardupilot")
    mode = f.vc.custom_mode
    for name, value in (("FENCE_TYPE", 2.0), ("FENCE_RADIUS", 50.0), ("FENCE_ACTION", 0.0),
                        ("FENCE_ENABLE", 1.0)):
        assert f.vc.params.set(name, value) is None
    f.run(3.0)                  # 45 m north of home: inside FENCE_RADIUS 50 m
    assert _texts(f.vc) == []
    f.run(1.0)                  # 60 m: breached; FENCE_ACTION 0 reports only
    assert _texts(f.vc) == ["Circle fence breached"] and f.vc.custom_mode == mode
    # Reporting only: the fence is not "enabled" for SYS_STATUS (AC_Fence), and unhealthy.
    assert f.vc.fence.sys_status_bits() == (mav.MAV_SYS_STATUS_GEOFENCE, 0, 0)
