"""Geofence geometry and rally-point choice, as ArduPilot's AC_Fence / AC_PolyFence_loader
/ AP_Rally and PX4's navigator geofence and RTL work them out (docs/references.md,
"Geofence and rally").

Pure: positions are metres north and east in the plant's NED frame (the caller turns an
item's latitude and longitude into them), altitudes metres. A ``Fence`` is what a fence
list (mission type 1) holds: inclusion and exclusion polygons and circles, and an
optional return point. The breach rule is both firmwares': a position is breached when
it is outside any inclusion zone or inside any exclusion zone (ArduPilot's default
intersection of inclusion areas; PX4 checks each zone the same way).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from messages import mission as mi
from messages.mission import MissionItem

# AC_Fence's fence-type bits (FENCE_TYPE, the breach mask) and their names in its texts.
TYPE_ALT_MAX, TYPE_CIRCLE, TYPE_POLYGON, TYPE_ALT_MIN = 1, 2, 4, 8
_TYPE_NAMES = ("Max Alt", "Circle", "Polygon", "Min Alt")


@dataclass(frozen=True)
class Polygon:
    vertices_ne: np.ndarray        # (k, 2) m, k >= 3, not closed (last != first needed)
    inclusion: bool


@dataclass(frozen=True)
class Circle:
    center_ne: tuple[float, float]
    radius_m: float
    inclusion: bool


@dataclass(frozen=True)
class Fence:
    polygons: tuple[Polygon, ...] = ()
    circles: tuple[Circle, ...] = ()
    return_point_ne: tuple[float, float] | None = None

    @property
    def zones(self) -> int:
        """How many areas it has (AC_PolyFence_loader's total_fence_count)."""
        return len(self.polygons) + len(self.circles)


def inside_polygon(n: float, e: float, vertices_ne: np.ndarray) -> bool:
    """Crossing-number test (PNPOLY, as PX4's insidePolygon and ArduPilot's
    Polygon_outside): a ray from the point crosses the edges an odd number of times."""
    v = np.asarray(vertices_ne, float)
    vn, ve = v[:, 0], v[:, 1]
    wn, we = np.roll(vn, 1), np.roll(ve, 1)            # each edge: vertex j -> vertex i
    straddles = (ve >= e) != (we >= e)
    with np.errstate(divide="ignore", invalid="ignore"):
        n_cross = (wn - vn) * (e - ve) / (we - ve) + vn
    return bool(np.count_nonzero(straddles & (n <= n_cross)) % 2)


def inside_circle(n: float, e: float, center_ne, radius_m: float) -> bool:
    return math.hypot(n - center_ne[0], e - center_ne[1]) < radius_m


def zones_breached(fence: Fence, n: float, e: float) -> bool:
    """Outside any inclusion zone or inside any exclusion zone."""
    for p in fence.polygons:
        if inside_polygon(n, e, p.vertices_ne) != p.inclusion:
            return True
    for c in fence.circles:
        # ArduPilot: an inclusion circle is left beyond its radius, an exclusion one
        # entered within it; the rim itself counts as inside both.
        d = math.hypot(n - c.center_ne[0], e - c.center_ne[1])
        if (d > c.radius_m) if c.inclusion else (d < c.radius_m):
            return True
    return False


def fence_names(mask: int) -> str:
    """AC_Fence::get_fence_names: "Polygon fence", "Max Alt and Polygon fences", ..."""
    names = [_TYPE_NAMES[k] for k in range(4) if mask & (1 << k)]
    if not names:
        return ""
    text = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]
    return text + (" fences" if len(names) > 1 else " fence")


# --- the fence list ------------------------------------------------------------------------
def ardupilot_fence_refusal(items: list[MissionItem]) -> str | None:
    """AC_PolyFence_loader::validate_fence over a complete upload: None if it can be
    stored, else the STATUSTEXT ArduPilot sends before "Fence validation failed"."""
    expecting, left, count = None, 0, 0
    seen_return = False
    for it in items:
        c = it.command
        if c in mi.FENCE_POLYGONS:
            k = int(it.param1)
            if k < 3:
                return f"Invalid vertex count ({k})"
            if left == 0:
                expecting, left, count = c, k, k
            elif c != expecting:
                return f"Received incorrect vertex type (want={expecting} got={c})"
            elif k != count:
                return f"Unexpected vertex count want={count} got={k}"
            left -= 1
        elif c in mi.FENCE_CIRCLES or c == mi.FENCE_RETURN_POINT:
            if left:
                return f"Received incorrect type (want={expecting} got={c})"
            if c in mi.FENCE_CIRCLES and not it.param1 > 0:
                return "Non-positive circle radius"
            if c == mi.FENCE_RETURN_POINT:
                if seen_return:
                    return "Multiple return points"
                seen_return = True
        if abs(it.x) > 90 * mi.DEG_E7 or abs(it.y) > 180 * mi.DEG_E7:
            return "Bad lat or lon"
    if left:
        return "Incorrect item count"
    return None


def fence_from_items(items: list[MissionItem], to_ne) -> Fence:
    """The zones of a fence list; ``to_ne(item)`` gives an item's (north, east) m. A
    polygon whose vertices disagree about their count is left out (ArduPilot refused it
    at upload; PX4 keeps what it was sent and would read past it)."""
    polygons, circles, ret = [], [], None
    k = 0
    while k < len(items):
        it = items[k]
        if it.command in mi.FENCE_POLYGONS:
            n = int(it.param1)
            run = items[k:k + n]
            if n >= 3 and len(run) == n and all(
                    r.command == it.command and int(r.param1) == n for r in run):
                polygons.append(Polygon(np.array([to_ne(r) for r in run], float),
                                        it.command == mi.FENCE_POLYGON_INCLUSION))
                k += n
                continue
        elif it.command in mi.FENCE_CIRCLES and it.param1 > 0:
            circles.append(Circle(tuple(to_ne(it)), float(it.param1),
                                  it.command == mi.FENCE_CIRCLE_INCLUSION))
        elif it.command == mi.FENCE_RETURN_POINT and ret is None:
            ret = tuple(to_ne(it))
        k += 1
    return Fence(tuple(polygons), tuple(circles), ret)


def return_point(fence: Fence, home_ne) -> tuple[float, float]:
    """AC_PolyFence_loader::get_return_point: the uploaded return point, else the middle
    of the first inclusion polygon's bounding box, else home."""
    if fence.return_point_ne is not None:
        return fence.return_point_ne
    for p in fence.polygons:
        if p.inclusion:
            lo, hi = p.vertices_ne.min(axis=0), p.vertices_ne.max(axis=0)
            return (float(lo[0] + hi[0]) / 2.0, float(lo[1] + hi[1]) / 2.0)
    return (float(home_ne[0]), float(home_ne[1]))


# --- rally points ---------------------------------------------------------------------------
def nearest(points_ne, n: float, e: float) -> tuple[int, float]:
    """Index of the point nearest (n, e) and its distance; (-1, inf) with none."""
    p = np.asarray(points_ne, float).reshape(-1, 2)
    if len(p) == 0:
        return -1, math.inf
    d = np.hypot(p[:, 0] - n, p[:, 1] - e)
    k = int(np.argmin(d))
    return k, float(d[k])


def arduplane_rally(points_ne, home_ne, n: float, e: float, limit_km: float,
                    include_home: bool) -> int:
    """AP_Rally's choice for RTL: the index of the rally point to fly to, or -1 for home.
    The nearest rally point, unless home is nearer and either RALLY_INCL_HOME is set or
    every rally point is beyond RALLY_LIMIT_KM (0: no limit)."""
    k, d = nearest(points_ne, n, e)
    if k < 0:
        return -1
    d_home = math.hypot(home_ne[0] - n, home_ne[1] - e)
    if include_home and d_home < d:
        return -1
    if limit_km > 0 and d > limit_km * 1000.0 and d_home < d:
        return -1
    return k


def px4_safe_point(points_ne, home_ne, n: float, e: float) -> int:
    """PX4's RTL_TYPE 0 destination: the closest of home and the safe (rally) points;
    the index of the rally point, or -1 for home."""
    k, d = nearest(points_ne, n, e)
    if k >= 0 and d < math.hypot(home_ne[0] - n, home_ne[1] - e):
        return k
    return -1


# --- what an upload's item is answered --------------------------------------------------------
_FENCE_FRAMES = mi.POSITION_FRAMES | {mi.FRAME_GLOBAL_TERRAIN_ALT, mi.FRAME_GLOBAL_TERRAIN_ALT_INT}


def fence_item_result(it: MissionItem, ardupilot: bool) -> int:
    """The MAV_MISSION_RESULT a fence item (mission type 1) gets as it arrives: ArduPilot's
    MissionItemProtocol_Fence conversion, PX4's MavlinkMissionManager (which refuses a
    polygon of fewer than 3 vertices there, as an ERROR)."""
    if it.frame not in _FENCE_FRAMES:
        return mi.UNSUPPORTED_FRAME
    if not math.isfinite(it.param1):
        return mi.INVALID_PARAM1
    if it.command not in mi.FENCE_COMMANDS:
        return mi.UNSUPPORTED
    if it.command in mi.FENCE_POLYGONS:
        if ardupilot and not 0 <= it.param1 <= 255:
            return mi.INVALID_PARAM1
        if not ardupilot and int(it.param1 + 0.5) < 3:
            return mi.ERROR
    return mi.ACCEPTED


def rally_item_result(it: MissionItem, ardupilot: bool) -> int:
    """The MAV_MISSION_RESULT a rally item (mission type 2) gets: ArduPilot's
    MissionItemProtocol_Rally (a relative-altitude frame, an int16 altitude), PX4's
    safe point (a global frame)."""
    if it.command != mi.RALLY_POINT:
        return mi.UNSUPPORTED
    if ardupilot:
        if it.frame not in mi.RELATIVE_FRAMES:
            return mi.UNSUPPORTED_FRAME
        if abs(it.x) > 90 * mi.DEG_E7:
            return mi.INVALID_PARAM5_X
        if abs(it.y) > 180 * mi.DEG_E7:
            return mi.INVALID_PARAM6_Y
        if not (math.isfinite(it.z) and -32768 <= it.z <= 32767):
            return mi.INVALID_PARAM7
        return mi.ACCEPTED
    if it.frame not in mi.POSITION_FRAMES:
        return mi.UNSUPPORTED_FRAME
    return mi.ACCEPTED if math.isfinite(it.z) else mi.INVALID_PARAM7
