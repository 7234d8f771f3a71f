"""What the watch page draws, worked out from what the watcher last saw of each vehicle.

Pure: no sockets, no clocks of its own (the caller passes its times), so a test can
hand it made-up states and check every number. The page (swarm/watch/page/index.html)
only scales and pans what this module gives it.

Two views of the top plane, both centred on the main leader (a frame carries north and
east; the page turns them into the leader's frame by its heading, ``leader_view``):

- "leader": the main leader's horizontal velocity frame, forward up, right to the
  right: companion.guidance.velocity_frame_dcm of the main leader's velocity with its
  vertical part removed (the top view of the paper's (8), so a V reads as a V
  whatever way it flies);
- "north": north up, east to the right, metres from the main leader.

Slots are where each follower should be, relative to the leader it follows NOW: the
status says which one (companion.controller re-links up the chain when a leader is
lost); a leader up the chain gets the composed slot (companion.graph.slot_to), the
same the metrics judge after a departure. The slot lies in that leader's velocity
frame (guidance (8), the paper's) or on its past track (slot_frame "leader_path",
companion.path_slot), as swarm.report.metrics places it. Errors are those of swarm.run.progress
and swarm.report.metrics: |s_LF| - d_e, Az and El of s_LF in the leader's velocity frame
minus their commands, and |p_F - slot|.

A vehicle's colour on the page is its ``state``: ``formation`` (flying its slot, or
the main leader flying its path), ``hold`` (a follower with no live leader: the
controller holds course, speed and altitude), ``bad_fix`` (its companion refuses its
own fix, or its state says its estimate is unusable), ``no_bus`` (nothing heard from
it for NO_BUS_S, or its liveliness token is gone). Whether its states were checked
against the swarm key (``verified``) is drawn apart from the state.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from companion.formation_geometry import relative_to_leader, slot_errors, slot_points
from companion.graph import FormationGraph
from companion.guidance import Slot, slot_vector, velocity_frame_dcm
from companion.path_slot import Track as PathTrack
from companion.path_slot import slot_on_track
from messages.bus import FIX_OK, VehicleStatus

FORMATION, HOLD, BAD_FIX, NO_BUS = "formation", "hold", "bad_fix", "no_bus"
STATES = (FORMATION, HOLD, BAD_FIX, NO_BUS)
# Nothing heard for this long (wall): the vehicle is drawn as off the bus. Summaries
# come at 10 Hz (messages.bus SUMMARY_RATE_HZ): 15 of them missed.
NO_BUS_S = 1.5
# A state older than this against the newest one is not dead-reckoned further: it is
# drawn where it was last seen (and is off the bus by then anyway).
DEAD_RECKON_MAX_S = 1.0
TRAIL_S = 6.0                # the short trail behind each aircraft (90 m at 15 m/s)
TRAIL_EVERY_S = 1.0
COUNTER_WINDOW_S = 10.0      # "counters that moved": over the last this many seconds
# Counters that move all the time in a healthy run, and gauges: not news when they move.
STEADY_COUNTERS = frozenset((
    "link_up", "in_offboard", "guidance_runs", "setpoints_tx", "state_tx", "state_rx",
    "states_accepted", "mav_datagrams", "bus_signed", "clock_skew_ms", "bus_subscriptions",
    "streams_muted", "cmd_ok", "offboard_requests", "offboard_entries", "bus_cell_changes",
    "bus_redeclarations", "bus_duplicates"))
# in_offboard's gauge values (companion.node STATUS_COUNTERS).
OFFBOARD_NAMES = {0: "other", 1: "companion", 2: "released"}


@dataclass
class Seen:
    """One vehicle as the watcher last saw it. ``verified``: True for a state whose
    signature the swarm key checked, False for one it could not check (no key, or the
    key refused it), None on an unsigned bus (nothing to check)."""
    sysid: int
    time_utc_s: float
    pos_ned_m: np.ndarray | tuple[float, float, float]
    vel_ned_mps: np.ndarray | tuple[float, float, float]
    wall_s: float                      # when it arrived (the caller's monotonic clock)
    valid: bool = True
    verified: bool | None = None
    status: VehicleStatus | None = None
    mode: str | None = None            # the vehicle's mode where the caller knows it
    leader: int | None = None          # the leader in force where no status says it
    alive: bool = True                 # its liveliness token (True where none is kept)


# ------------------------------------------------------------------ pure geometry

def view_frame(vel_ned_mps) -> np.ndarray:
    """The 2 x 2 rotation from (north, east) to (forward, right) of the main leader's
    horizontal velocity frame: the top rows of velocity_frame_dcm of its velocity
    without its vertical part."""
    v = np.array([float(vel_ned_mps[0]), float(vel_ned_mps[1]), 0.0])
    return velocity_frame_dcm(v)[:2, :2]


def to_views(points_ned_m: np.ndarray, origin_ned_m, rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(north, east) and (forward, right) of each row, metres from ``origin``."""
    ne = np.asarray(points_ned_m, float).reshape(-1, 3)[:, :2] - np.asarray(origin_ned_m, float)[:2]
    return ne, ne @ rot.T


def leader_view(ne_m, heading_deg: float) -> np.ndarray:
    """(forward, right) of (north, east) points in the frame of a leader whose course is
    ``heading_deg``: the turn the page makes (to_views' second part, with view_frame of
    a velocity of that course), forward = n cos h + e sin h, right = -n sin h + e cos h."""
    h = math.radians(heading_deg)
    c, s = math.cos(h), math.sin(h)
    p = np.asarray(ne_m, float).reshape(-1, 2)
    return np.column_stack([p[:, 0] * c + p[:, 1] * s, -p[:, 0] * s + p[:, 1] * c])


def slot_for(graph: FormationGraph, sysid: int, leader: int | None) -> Slot | None:
    """sysid's slot behind ``leader``: its own if that is its configured leader, the
    composed one if the leader is further up its chain (after a loss), else None."""
    if leader is None or sysid not in graph.sysids:
        return None
    node = graph.node(sysid)
    if leader == node.leader:
        return node.slot
    if leader in graph.chain(sysid)[1:]:
        return graph.slot_to(sysid, leader)
    return None


def closest_pair(pos: dict[int, np.ndarray]) -> tuple[int, int, float] | None:
    """(a, b, distance) of the two vehicles nearest each other, a < b; None under two."""
    ids = sorted(pos)
    if len(ids) < 2:
        return None
    return closest_rows(ids, np.array([pos[s] for s in ids], float))


def closest_rows(ids: list[int], p: np.ndarray) -> tuple[int, int, float]:
    """closest_pair of the vehicles ``ids`` (two or more) at the rows of ``p``."""
    diff = p[:, None, :] - p[None, :, :]
    d2 = (diff * diff).sum(axis=2)        # as np.linalg.norm sums them, without its sqrt of all
    np.fill_diagonal(d2, np.inf)
    i, j = divmod(int(np.argmin(d2)), len(ids))
    a, b = sorted((ids[i], ids[j]))
    return a, b, float(np.sqrt(d2[i, j]))


def vehicle_state(seen: Seen, now_wall_s: float, is_main_leader: bool) -> str:
    """One of STATES (module doc)."""
    if not seen.alive or now_wall_s - seen.wall_s > NO_BUS_S:
        return NO_BUS
    st = seen.status
    if not seen.valid or (st is not None and st.fix != FIX_OK):
        return BAD_FIX
    if st is not None and st.role == "follower" and st.leader_sysid is None and not is_main_leader:
        return HOLD
    return FORMATION


def moved_counters(history: deque, now_s: float) -> dict[str, int]:
    """Counters (not STEADY_COUNTERS) that went up over the window held in ``history``
    ((time, counters) pairs, oldest first): name -> how much."""
    if len(history) < 2:
        return {}
    (_, old), (_, new) = history[0], history[-1]
    return {k: int(v - old.get(k, 0)) for k, v in new.items()
            if k not in STEADY_COUNTERS and v > old.get(k, 0)}


def mode_of(seen: Seen) -> str | None:
    if seen.mode is not None:
        return seen.mode
    if seen.status is not None and "in_offboard" in seen.status.counters:
        return OFFBOARD_NAMES.get(int(seen.status.counters["in_offboard"]), "?")
    return None


def _r(x: float, nd: int = 3) -> float | None:
    return round(float(x), nd) if math.isfinite(x) else None


# ------------------------------------------------------------------ the model

@dataclass
class _History:
    trail: deque = field(default_factory=deque)        # (utc, pos) every TRAIL_EVERY_S
    counters: deque = field(default_factory=deque)     # (utc, counters)
    moved: dict = field(default_factory=dict)          # moved_counters of the newest status
    moved_of: Any = None                               # ... which that was
    row: dict = field(default_factory=dict)            # Picture._of_status's fields
    row_of: Any = None                                 # ... of this (status, mode)
    path: PathTrack | None = None                      # leader_path slots: its track


def _rows(a: np.ndarray, nd: int) -> list:
    """Rows rounded to nd decimals, as lists (None where not finite), for JSON."""
    a = np.round(np.asarray(a, float), nd)
    out = a.tolist()
    if not np.all(np.isfinite(a)):
        out = [[x if math.isfinite(x) else None for x in row] if isinstance(row, list)
               else (row if math.isfinite(row) else None) for row in out]
    return out


class Picture:
    """The page's frames from successive sightings: keeps what a frame needs of the
    past (trails, counters' history, leaders' tracks for path slots). Every vehicle's
    numbers are worked out at once (arrays), as the scalar functions above define
    them: a frame of a 31-vehicle swarm is a few hundred microseconds, not tens of ms."""

    def __init__(self, graph: FormationGraph | None, d_n_m: float | None = None,
                 slot_frame: str = "leader_velocity", path_horizon_s: float = 60.0):
        self.graph = graph
        self.d_n_m = d_n_m
        self.on_path = slot_frame == "leader_path"
        self.path_horizon_s = path_horizon_s
        self.names = {n.sysid: n.name for n in graph.nodes} if graph is not None else {}
        self.main = graph.main_leader if graph is not None else None
        self._hist: dict[int, _History] = {}
        self._t_last: float | None = None
        # _trail_points' (ids, points, cuts), None when a trail has changed since.
        self._trails: tuple[list[int], np.ndarray, list[int]] | None = None
        self._slots: dict[tuple[int, int | None], tuple[Slot, np.ndarray] | None] = {}

    def reset(self) -> None:
        """Forget the past (a replay seeked backwards)."""
        self._hist.clear()
        self._t_last = None
        self._trails = None

    def _slot(self, s: int, leader: int | None) -> tuple[Slot, np.ndarray] | None:
        """slot_for and its slot_vector, once per (vehicle, leader)."""
        key = (s, leader)
        if key not in self._slots:
            slot = slot_for(self.graph, s, leader) if self.graph is not None else None
            self._slots[key] = None if slot is None else (slot, slot_vector(slot))
        return self._slots[key]

    def _leader(self, s: int, v: Seen) -> int | None:
        if v.status is not None:
            return v.status.leader_sysid
        if v.leader is None and self.graph is not None and s in self.graph.sysids:
            return self.graph.node(s).leader
        return v.leader

    def frame(self, seen: dict[int, Seen], now_wall_s: float, t_s: float | None = None) -> dict[str, Any]:
        """One frame of the page (JSON-ready). ``t_s``: the run's time to show (else
        the newest state's UTC). Points are north, east metres from the main leader
        (``ne``, ``slot.ne``, ``trail_ne_dm`` in decimetres); the page turns them into
        the main leader's frame by ``heading_deg`` (leader_view is that turn)."""
        ids = sorted(seen)
        vs = [seen[s] for s in ids]
        live = {s for s, v in zip(ids, vs) if now_wall_s - v.wall_s <= NO_BUS_S and v.alive}
        t_ref = max((seen[s].time_utc_s for s in live), default=None)
        if t_ref is None:
            t_ref = max((v.time_utc_s for v in vs), default=0.0)
        if self._t_last is not None and t_ref < self._t_last - 1e-9:
            self.reset()
        self._t_last = t_ref
        n = len(ids)
        at = {s: i for i, s in enumerate(ids)}
        if n:
            V = np.array([v.vel_ned_mps for v in vs], float).reshape(n, 3)
            age = t_ref - np.array([v.time_utc_s for v in vs], float)
            ahead = np.where((age >= 0.0) & (age <= DEAD_RECKON_MAX_S), age, 0.0)
            P = np.array([v.pos_ned_m for v in vs], float).reshape(n, 3) + V * ahead[:, None]
        else:
            P, V = np.zeros((0, 3)), np.zeros((0, 3))
        for i, s in enumerate(ids):
            self._remember(s, vs[i], t_ref, P[i])
        main: int | None = self.main if self.main in at else (ids[0] if ids else None)
        origin = P[at[main]] if main is not None else np.zeros(3)
        heading = math.degrees(math.atan2(V[at[main]][1], V[at[main]][0])) if main is not None else 0.0
        ne = P[:, :2] - origin[:2]
        course = np.degrees(np.arctan2(V[:, 1], V[:, 0])) if n else np.zeros(0)
        speed = np.linalg.norm(V, axis=1)
        leaders = [self._leader(s, v) for s, v in zip(ids, vs)]
        # Followers with a slot behind a leader in sight: all their slots and errors at once.
        fol = [(i, at[lead], slot) for i, (s, lead) in enumerate(zip(ids, leaders))
               if lead is not None and lead in at and (slot := self._slot(s, lead)) is not None]
        slot_ne = err = None
        if fol:
            fi = np.array([f[0] for f in fol])
            li = np.array([f[1] for f in fol])
            slots = [f[2][0] for f in fol]
            S = np.array([f[2][1] for f in fol])
            dist, az, el, T = relative_to_leader(P[li], P[fi], V[li])
            where = slot_points(P[li], T, S)
            if self.on_path:
                for k, (i, j, (sl, _)) in enumerate(fol):
                    lh = self._hist.get(ids[j])
                    if lh is not None and lh.path is not None and len(lh.path) >= 2:
                        where[k] = np.asarray(slot_on_track(lh.path, t_ref, sl)[0], float)
            slot_ne = where[:, :2] - origin[:2]
            e_d, e_az, e_el = slot_errors(dist, az, el, np.array([sl.d_e_m for sl in slots]),
                                          np.array([sl.az_cmd_rad for sl in slots]),
                                          np.array([sl.el_cmd_rad for sl in slots]))
            err = np.column_stack([dist, np.degrees(az), np.degrees(el), e_d,
                                   np.degrees(e_az), np.degrees(e_el),
                                   np.linalg.norm(P[fi] - where, axis=1)])
        row_of = {f[0]: k for k, f in enumerate(fol)}
        # The trails, every vehicle's at once, in whole decimetres (ints are a third of a
        # float's cost to encode, and the trail is half the frame's numbers). Each ends
        # where its aircraft is now, not at its last sample.
        # The trails' points change once a TRAIL_EVERY_S; only "now" and the origin move
        # every frame, so their array is made when a trail changed (_trail_points).
        past, cuts = self._trail_points(ids)
        tne_past = np.round((past[:, :2] - origin[:2]) * 10.0).astype(int).tolist()
        tne_now = np.round((P[:, :2] - origin[:2]) * 10.0).astype(int).tolist() if n else []
        ne_l, pos_l = _rows(ne, 2), _rows(P, 2)
        course_l, speed_l = _rows(course, 1), _rows(speed, 2)
        err_l = _rows(err, 4) if err is not None else []
        sne_l = _rows(slot_ne, 2) if slot_ne is not None else []
        vehicles, slot_errs = [], []
        names, hist = self.names, self._hist
        for i, s in enumerate(ids):
            v, lead = vs[i], leaders[i]
            state = vehicle_state(v, now_wall_s, s == self.main)
            r = row_of.get(i)
            e = None if r is None else dict(zip(_ERR_KEYS, err_l[r]))
            if e is not None and state != NO_BUS and e["slot_err_m"] is not None:
                slot_errs.append(float(e["slot_err_m"]))
            row = {"sysid": s, "name": names.get(s, f"#{s}"), "state": state,
                   "verified": v.verified}
            row.update(self._of_status(s, v))
            z = pos_l[i][2]
            row.update({
                "leader": lead, "leader_name": None if lead is None else names.get(lead, f"#{lead}"),
                "ne": ne_l[i], "pos_ned_m": pos_l[i], "alt_m": None if z is None else -z,
                "course_deg": course_l[i], "speed_mps": speed_l[i],
                "slot": None if r is None else {"ne": sne_l[r]}, "err": e,
                "moved": hist[s].moved,
                "trail_ne_dm": tne_past[cuts[i]:cuts[i + 1]] + [tne_now[i]]})
            vehicles.append(row)
        near = [s for s in ids if s in live]          # ids are sorted, as closest_pair's
        pair = closest_rows(near, P[[at[s] for s in near]]) if len(near) >= 2 else None
        return {
            "t_s": _r(t_s if t_s is not None else t_ref), "utc_s": _r(t_ref),
            "main_leader": main, "heading_deg": _r(heading, 4), "d_n_m": self.d_n_m,
            "vehicles": vehicles,
            "closest": None if pair is None else {"a": pair[0], "b": pair[1], "d_m": _r(pair[2])},
            "slot_err_max_m": _r(max(slot_errs)) if slot_errs else None,
            "slot_err_rms_m": _r(math.sqrt(sum(x * x for x in slot_errs) / len(slot_errs)))
            if slot_errs else None,
        }

    def _of_status(self, s: int, v: Seen) -> dict[str, Any]:
        """A row's fields from the vehicle's status and mode, made once per status (they
        change twice a second, the frame ten times)."""
        h = self._hist[s]
        if h.row_of is None or h.row_of[0] is not v.status or h.row_of[1] != v.mode:
            st = v.status
            h.row_of = (v.status, v.mode)
            h.row = {"bus_signed": None if st is None else st.counters.get("bus_signed"),
                     "mode": mode_of(v), "fix": None if st is None else st.fix,
                     "a_mps2": None if st is None else [round(float(a), 2) for a in st.a_behaviours_mps2],
                     "a_total_mps2": None if st is None else round(float(st.a_total_mps2), 2)}
        return h.row

    def _trail_points(self, ids: list[int]) -> tuple[np.ndarray, list[int]]:
        """Every trail's points (not "now"), the vehicles' in ``ids`` order, as one (k, 3)
        array, and where each vehicle's start and end in it."""
        if self._trails is None or self._trails[0] != ids:
            trails = [[p for _, p in self._hist[s].trail] for s in ids]
            cuts = np.cumsum([0] + [len(t) for t in trails]).tolist()
            pts = np.array([p for t in trails for p in t], float).reshape(-1, 3)
            self._trails = (list(ids), pts, cuts)
        return self._trails[1], self._trails[2]

    def _remember(self, s: int, v: Seen, t_ref: float, p: np.ndarray) -> None:
        h = self._hist.get(s)
        if h is None:                     # (setdefault would build a _History every call)
            h = self._hist[s] = _History()
        if not h.trail or t_ref - h.trail[-1][0] >= TRAIL_EVERY_S - 1e-9:
            h.trail.append((t_ref, p.copy()))
            self._trails = None
        while h.trail and h.trail[0][0] < t_ref - TRAIL_S:
            h.trail.popleft()
            self._trails = None
        if v.status is not None and v.status is not h.moved_of:
            h.moved_of = v.status
            h.counters.append((v.time_utc_s, v.status.counters))
            while len(h.counters) > 2 and h.counters[1][0] <= v.time_utc_s - COUNTER_WINDOW_S:
                h.counters.popleft()
            h.moved = moved_counters(h.counters, v.time_utc_s)
        if self.on_path:
            if h.path is None:
                h.path = PathTrack(horizon_s=self.path_horizon_s)
            h.path.add(v.time_utc_s, v.pos_ned_m, v.vel_ned_mps)


_ERR_KEYS = ("dist_m", "az_deg", "el_deg", "d_err_m", "az_err_deg", "el_err_deg", "slot_err_m")
