"""The geofence geometry and rally choice of sitl.geofence, on hand-made shapes whose
answers are worked out by hand: a 100 m square, an L whose notch is outside, circles
judged on their rim, ArduPilot's fence-list checks (AC_PolyFence_loader::validate_fence)
and its texts, and the rally point RTL picks on each firmware (AP_Rally's nearest with
RALLY_LIMIT_KM and RALLY_INCL_HOME; PX4's closest safe point)."""
from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from messages.mission import MissionItem
from sitl import geofence as gf

SQUARE = np.array([(0.0, 0.0), (0.0, 100.0), (100.0, 100.0), (100.0, 0.0)])
# An L: the square less its north-east quarter (n 50..100, e 50..100).
ELL = np.array([(0, 0), (0, 100), (50, 100), (50, 50), (100, 50), (100, 0)], float)
INC, EXC = mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
CINC, CEXC = mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, mav.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
RET, RALLY = mav.MAV_CMD_NAV_FENCE_RETURN_POINT, mav.MAV_CMD_NAV_RALLY_POINT
GLOBAL, REL = mav.MAV_FRAME_GLOBAL_INT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def fence_item(command, p1, n=0.0, e=0.0, frame=GLOBAL) -> MissionItem:
    # x, y carry the north/east metres themselves here: to_ne below reads them back.
    return MissionItem(0, frame, command, 0, 1, p1, 0.0, 0.0, 0.0, int(n), int(e), 0.0, 1)


def to_ne(it: MissionItem) -> tuple[float, float]:
    return float(it.x), float(it.y)


@pytest.mark.parametrize("point, inside", [
    ((50, 50), True), ((150, 50), False), ((50, -1), False), ((99.9, 0.1), True),
    ((-0.1, 50), False)])
def test_point_in_the_square(point, inside):
    assert gf.inside_polygon(*point, SQUARE) is inside


@pytest.mark.parametrize("point, inside", [
    ((75, 75), False),       # the missing quarter
    ((25, 75), True), ((75, 25), True), ((25, 25), True), ((50.5, 50.5), False)])
def test_point_in_the_l_shape(point, inside):
    assert gf.inside_polygon(*point, ELL) is inside


def test_outside_any_inclusion_or_inside_any_exclusion_is_a_breach():
    fence = gf.Fence(polygons=(gf.Polygon(SQUARE, True),),
                     circles=(gf.Circle((50.0, 50.0), 10.0, False),))
    assert not gf.zones_breached(fence, 50, 70)          # in the square, 20 m off the hole
    assert gf.zones_breached(fence, 50, 55)              # in the hole
    assert gf.zones_breached(fence, 150, 50)             # out of the square
    # Two inclusion areas: their intersection is the allowed area.
    two = gf.Fence(polygons=(gf.Polygon(SQUARE, True), gf.Polygon(SQUARE + (50.0, 0.0), True)))
    assert not gf.zones_breached(two, 75, 50)            # in both
    assert gf.zones_breached(two, 25, 50)                # in the first only
    assert not gf.zones_breached(gf.Fence(), 1e6, 1e6)   # no zones, no breach


def test_a_circle_rim_counts_as_inside_both_kinds():
    # (60, 80) is 100 m from the origin exactly: 60^2 + 80^2 = 100^2.
    inc = gf.Fence(circles=(gf.Circle((0.0, 0.0), 100.0, True),))
    exc = gf.Fence(circles=(gf.Circle((0.0, 0.0), 100.0, False),))
    assert not gf.zones_breached(inc, 60, 80) and not gf.zones_breached(exc, 60, 80)
    assert gf.zones_breached(inc, 60, 80.5) and not gf.zones_breached(exc, 60, 80.5)
    assert gf.zones_breached(exc, 60, 79.5) and not gf.zones_breached(inc, 60, 79.5)


@pytest.mark.parametrize("mask, text", [
    (4, "Polygon fence"), (1, "Max Alt fence"), (5, "Max Alt and Polygon fences"),
    (7, "Max Alt, Circle and Polygon fences"), (0, "")])
def test_fence_names_as_ac_fence_words_them(mask, text):
    assert gf.fence_names(mask) == text


def _poly(command, count, corners):
    return [fence_item(command, count, n, e) for n, e in corners]


@pytest.mark.parametrize("items, why", [
    (_poly(INC, 3, [(0, 0), (0, 10), (10, 0)]), None),
    (_poly(INC, 4, [(0, 0), (0, 10), (10, 10)]) + [fence_item(INC, 3, 10, 0)],
     "Unexpected vertex count want=4 got=3"),
    (_poly(INC, 2, [(0, 0), (0, 10)]), "Invalid vertex count (2)"),
    (_poly(INC, 4, [(0, 0), (0, 10), (10, 10)]), "Incorrect item count"),
    (_poly(INC, 3, [(0, 0), (0, 10)]) + [fence_item(EXC, 3, 10, 0)],
     f"Received incorrect vertex type (want={INC} got={EXC})"),
    (_poly(INC, 3, [(0, 0), (0, 10)]) + [fence_item(CEXC, 5.0)],
     f"Received incorrect type (want={INC} got={CEXC})"),
    ([fence_item(CINC, 0.0)], "Non-positive circle radius"),
    ([fence_item(RET, 0.0), fence_item(RET, 0.0)], "Multiple return points"),
    ([fence_item(CINC, 50.0, 91 * 10**7, 0)], "Bad lat or lon"),
])
def test_arduplane_fence_list_checks(items, why):
    assert gf.ardupilot_fence_refusal(items) == why


def test_zones_and_return_point_from_a_list():
    items = (_poly(INC, 4, [(0, 0), (0, 100), (40, 100), (40, 0)])
             + [fence_item(CEXC, 5.0, 20, 50)]
             + _poly(EXC, 3, [(1, 1), (1, 2), (2, 1)]))
    fence = gf.fence_from_items(items, to_ne)
    assert [p.inclusion for p in fence.polygons] == [True, False] and fence.zones == 3
    assert fence.circles[0] == gf.Circle((20.0, 50.0), 5.0, False)
    # No return point: the middle of the first inclusion polygon's box, (20, 50).
    assert gf.return_point(fence, (-7.0, -7.0)) == (20.0, 50.0)
    with_ret = gf.fence_from_items(items + [fence_item(RET, 0.0, 5, 6)], to_ne)
    assert gf.return_point(with_ret, (-7.0, -7.0)) == (5.0, 6.0)
    assert gf.return_point(gf.Fence(), (-7.0, -7.0)) == (-7.0, -7.0)      # home
    # A polygon whose vertices disagree about their count is left out.
    bad = _poly(INC, 4, [(0, 0), (0, 10), (10, 10)]) + [fence_item(CINC, 9.0)]
    assert gf.fence_from_items(bad, to_ne).zones == 1


def test_arduplane_rally_choice():
    home = (0.0, 0.0)
    pts = [(1000.0, 0.0), (0.0, 3000.0)]
    # 200 m from the first rally point, 800 m from home: the rally point.
    assert gf.arduplane_rally(pts, home, 800, 0, 5.0, False) == 0
    # 100 m from home, 900 m from the rally point: still the rally point (RALLY_INCL_HOME
    # 0, within RALLY_LIMIT_KM) unless home counts as one.
    assert gf.arduplane_rally(pts, home, 100, 0, 5.0, False) == 0
    assert gf.arduplane_rally(pts, home, 100, 0, 5.0, True) == -1
    far = [(7000.0, 0.0)]
    # 7000.7 m to the only rally point, past 5 km, and home 100 m away: home...
    assert gf.arduplane_rally(far, home, 0, 100, 5.0, False) == -1
    # ... unless there is no limit, or home is further still (6 km vs 9.2 km).
    assert gf.arduplane_rally(far, home, 0, 100, 0.0, False) == 0
    assert gf.arduplane_rally(far, home, 7000, 6000, 5.0, False) == 0
    assert gf.arduplane_rally([], home, 0, 100, 5.0, False) == -1


def test_px4_closest_safe_point():
    pts = [(1000.0, 0.0), (0.0, 3000.0)]
    assert gf.px4_safe_point(pts, (0.0, 0.0), 800, 0) == 0
    assert gf.px4_safe_point(pts, (0.0, 0.0), 100, 0) == -1     # home is closer
    assert gf.px4_safe_point(pts, (0.0, 0.0), 0, 2000) == 1     # 1000 m vs 2000 m
    assert gf.px4_safe_point([], (0.0, 0.0), 0, 2000) == -1


@pytest.mark.parametrize("it, ardupilot, result", [
    (fence_item(INC, 4.0), True, mav.MAV_MISSION_ACCEPTED),
    (fence_item(INC, 4.0, frame=mav.MAV_FRAME_LOCAL_NED), True, mav.MAV_MISSION_UNSUPPORTED_FRAME),
    (fence_item(INC, 300.0), True, mav.MAV_MISSION_INVALID_PARAM1),
    (fence_item(INC, float("nan")), False, mav.MAV_MISSION_INVALID_PARAM1),
    (fence_item(INC, 2.0), False, mav.MAV_MISSION_ERROR),    # PX4: too few vertices
    (fence_item(INC, 2.0), True, mav.MAV_MISSION_ACCEPTED),  # ArduPlane: judged whole
    (fence_item(mav.MAV_CMD_NAV_WAYPOINT, 0.0), True, mav.MAV_MISSION_UNSUPPORTED),
])
def test_fence_item_results(it, ardupilot, result):
    assert gf.fence_item_result(it, ardupilot) == result


@pytest.mark.parametrize("frame, command, x, z, ardupilot, result", [
    (REL, RALLY, 0, 50.0, True, mav.MAV_MISSION_ACCEPTED),
    (GLOBAL, RALLY, 0, 50.0, True, mav.MAV_MISSION_UNSUPPORTED_FRAME),   # relative only
    (GLOBAL, RALLY, 0, 50.0, False, mav.MAV_MISSION_ACCEPTED),
    (REL, RALLY, 91 * 10**7, 50.0, True, mav.MAV_MISSION_INVALID_PARAM5_X),
    (REL, RALLY, 0, 40000.0, True, mav.MAV_MISSION_INVALID_PARAM7),     # past int16
    (REL, mav.MAV_CMD_NAV_WAYPOINT, 0, 50.0, False, mav.MAV_MISSION_UNSUPPORTED),
])
def test_rally_item_results(frame, command, x, z, ardupilot, result):
    it = MissionItem(0, frame, command, 0, 1, 0.0, 0.0, 0.0, 0.0, x, 0, z, 2)
    assert gf.rally_item_result(it, ardupilot) == result
