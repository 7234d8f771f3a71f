"""Helpers for the mission tests: missions built from north/east offsets, a pymavlink
upload and download over a sitl_support.Client, and the flight judged from what the
vehicle streamed (GLOBAL_POSITION_INT, MISSION_ITEM_REACHED).

The cross-track error is worked out here on its own terms, not with the SITL's frames:
a flat-earth (equirectangular) projection about home, good to centimetres over the
kilometre these missions span."""
from __future__ import annotations

import math
import time

from pymavlink.dialects.v20 import common as mav

from messages.mission import MissionItem

HOME_LAT, HOME_LON = 47.397742, 8.545594    # sitl_support.one_vehicle's home
EARTH_R_M = 6378137.0
REL_INT = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def latlon(n_m: float, e_m: float) -> tuple[float, float]:
    lat = HOME_LAT + math.degrees(n_m / EARTH_R_M)
    lon = HOME_LON + math.degrees(e_m / (EARTH_R_M * math.cos(math.radians(HOME_LAT))))
    return lat, lon


def ne_of(lat_deg: float, lon_deg: float) -> tuple[float, float]:
    n = math.radians(lat_deg - HOME_LAT) * EARTH_R_M
    e = math.radians(lon_deg - HOME_LON) * EARTH_R_M * math.cos(math.radians(HOME_LAT))
    return n, e


def item(seq: int, command: int = mav.MAV_CMD_NAV_WAYPOINT, n: float = 0.0, e: float = 0.0,
         alt: float = 100.0, frame: int = REL_INT, p1: float = 0.0, p2: float = 0.0,
         p3: float = 0.0, p4: float = 0.0, current: int = 0) -> MissionItem:
    if frame in (mav.MAV_FRAME_MISSION,):
        x = y = 0
    else:
        lat, lon = latlon(n, e)
        x, y = int(round(lat * 1e7)), int(round(lon * 1e7))
    return MissionItem(seq, frame, command, current, 1, p1, p2, p3, p4, x, y, alt)


def renumber(items: list[MissionItem]) -> list[MissionItem]:
    from dataclasses import replace
    return [replace(it, seq=k) for k, it in enumerate(items)]


def upload(client, items: list[MissionItem], target=(3, 1), as_int: bool = True,
           timeout_s: float = 10.0, collect=None, mission_type: int = 0):
    """MISSION_COUNT, then each requested item, until the MISSION_ACK; returns the ACK
    and the request messages seen (their kind: MISSION_REQUEST or _INT)."""
    client.send(mav.MAVLink_mission_count_message(target[0], target[1], len(items),
                                                  mission_type))
    requests = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for m in client.recv(0.2):
            if collect is not None:
                collect.append(m)
            t = m.get_type()
            if t in ("MISSION_REQUEST", "MISSION_REQUEST_INT"):
                requests.append(m)
                client.send(items[m.seq].to_msg(target[0], target[1], as_int=as_int))
            elif t == "MISSION_ACK":
                return m, requests
    raise AssertionError(f"no MISSION_ACK within {timeout_s} s ({len(requests)} requests)")


def download(client, target=(3, 1), timeout_s: float = 10.0, mission_type: int = 0) -> list:
    """MISSION_REQUEST_LIST, then MISSION_REQUEST_INT for each seq; the MISSION_ITEM_INTs."""
    client.send(mav.MAVLink_mission_request_list_message(target[0], target[1], mission_type))
    count = client.wait("MISSION_COUNT", timeout_s,
                        cond=lambda m: m.mission_type == mission_type).count
    out = []
    for seq in range(count):
        client.send(mav.MAVLink_mission_request_int_message(target[0], target[1], seq,
                                                            mission_type))
        out.append(client.wait("MISSION_ITEM_INT", timeout_s, cond=lambda m, s=seq: m.seq == s))
    client.send(mav.MAVLink_mission_ack_message(target[0], target[1], 0, mission_type))
    return out


def same_item(msg, it: MissionItem) -> bool:
    return (msg.frame, msg.command, msg.x, msg.y, msg.autocontinue) == (
        it.frame, it.command, it.x, it.y, it.autocontinue) and abs(msg.z - it.z) < 1e-3 and all(
        abs(getattr(msg, f"param{k}") - getattr(it, f"param{k}")) < 1e-6 for k in range(1, 5))


def cross_track_m(p, a, b) -> float:
    """Distance of p from the line a-b (flat earth, metres; all (n, e))."""
    abn, abe = b[0] - a[0], b[1] - a[1]
    L = math.hypot(abn, abe)
    return abs(abn * (p[1] - a[1]) - abe * (p[0] - a[0])) / L


def along_m(p, a, b) -> float:
    abn, abe = b[0] - a[0], b[1] - a[1]
    return ((p[0] - a[0]) * abn + (p[1] - a[1]) * abe) / math.hypot(abn, abe)


def leg_errors(track: list[tuple[float, float, int]], legs, skip_m: float = 200.0,
               stop_before_m: float = 100.0) -> list[float]:
    """The largest cross-track error on each leg (a, b, seq of b), over the positions
    flown while b was the current item, from ``skip_m`` along the leg until
    ``stop_before_m`` before b (where the turn to the next leg begins)."""
    worst = []
    for a, b, seq in legs:
        L = math.hypot(b[0] - a[0], b[1] - a[1])
        errs = [cross_track_m((n, e), a, b) for n, e, cur in track
                if cur == seq and skip_m <= along_m((n, e), a, b) <= L - stop_before_m]
        assert errs, f"no positions on the leg to #{seq}"
        worst.append(max(errs))
    return worst


class FlightLog:
    """What a pymavlink listener heard from a flying vehicle: positions with the current
    item at that time, MISSION_ITEM_REACHED in order, STATUSTEXTs, modes."""

    def __init__(self):
        self.track: list[tuple[float, float, int]] = []
        self.reached: list[int] = []
        self.texts: list[str] = []
        self.modes: list[int] = []
        self.current = -1
        self.alts: list[float] = []

    def feed(self, msgs) -> None:
        for m in msgs:
            t = m.get_type()
            if t == "MISSION_CURRENT":
                self.current = m.seq
            elif t == "GLOBAL_POSITION_INT":
                n, e = ne_of(m.lat / 1e7, m.lon / 1e7)
                self.track.append((n, e, self.current))
                self.alts.append(m.relative_alt / 1000.0)
            elif t == "MISSION_ITEM_REACHED":
                if not self.reached or self.reached[-1] != m.seq:
                    self.reached.append(m.seq)
            elif t == "STATUSTEXT":
                self.texts.append(m.text)
            elif t == "HEARTBEAT" and m.get_srcComponent() == 1:
                if not self.modes or self.modes[-1] != m.custom_mode:
                    self.modes.append(m.custom_mode)

    def listen(self, client, until, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.feed(client.recv(0.2))
            if until(self):
                return
        raise AssertionError(f"flight not done in {timeout_s} s: reached {self.reached}, "
                             f"texts {self.texts[-8:]}")


def circles_home(client, radius_m: float, rel_alt_m: float, speedup: float,
                 within_sim_s: float = 120.0) -> None:
    """On a circle of ``radius_m`` (within 5 m) about home at ``rel_alt_m`` (within 5 m)
    for 10 s of the vehicle's clock, within ``within_sim_s`` simulated seconds."""
    ok_since = t0 = None
    deadline = time.monotonic() + within_sim_s / speedup * 3 + 10.0
    while time.monotonic() < deadline:
        for m in client.recv(0.2):
            if m.get_type() != "GLOBAL_POSITION_INT":
                continue
            t = m.time_boot_ms / 1000.0
            t0 = t if t0 is None else t0
            n, e = ne_of(m.lat / 1e7, m.lon / 1e7)
            good = (abs(math.hypot(n, e) - radius_m) < 5.0
                    and abs(m.relative_alt / 1000.0 - rel_alt_m) < 5.0)
            ok_since = (ok_since or t) if good else None
            if ok_since is not None and t - ok_since >= 10.0:
                return
            assert t - t0 < within_sim_s, f"not circling home within {within_sim_s} s"
    raise AssertionError("no circle about home")
