"""The paper's section 4 quantities from a run's logs, and the acceptance verdict.

Per follower F of leader L (the graph's configured leader), on a common time grid:
|s_LF| (fig. 4), |v_LF| (fig. 5), Az (fig. 6) and El (fig. 7) of s_LF in the leader's
velocity frame, (2), (4), (8)-(12) with companion.guidance's definitions; and the
minimum distance between any two vehicles.

With faults (swarm.scenario.faults): from the time a vehicle leaves the formation (lose_vehicle,
kill_companion) the graph is companion.graph's ``after_loss``: its followers are judged
against their NEW leader at the composed slot (``slot_to``), and the departed vehicle's
own series ends. A lost vehicle (lose_vehicle) is also out of the separation from its
loss time: nothing reports where it is any more (its airframe flies on in hold in the
simulator, and its log goes on, but no one in the formation can see it). A vehicle whose
companion was killed still flies, in hold, where everyone can see it on the SITL's logs:
it stays in the separation. Samples outside a follower's life are NaN.
Slot error: the distance from each follower to its slot as the scenario defines it
(guidance slot_frame): in the leader's current velocity frame (8), the paper's, or on
the leader's past track (companion.path_slot), computed from the leader's logged track.
Beside the paper's Az/El errors it says in metres whether a turning formation held.
A part of the swarm (one host's vehicles of a swarm flown over several, the tracks
given are not all the scenario's): a follower is judged only where its track and its
leaders' are all there; the others are listed as not judged (``not_judged``), and the
separation is over the vehicles given. The whole swarm is judged on the hosts' folders
merged (swarm.report.run_report.merge).
Separation is judged in every run: two vehicles closer than ``separation_floor`` (the
scenario's ``acceptance.min_separation_m``, or DEFAULT_SEPARATION_SPANS wingspans of
its airframe when it sets none) fail it, whatever else its [acceptance] table asks or
forgot to ask; every other criterion it leaves unset is listed as not judged
(``not_judged_criteria``), never counted as passed. So is a crash: a vehicle whose
HEARTBEAT says MAV_STATE_EMERGENCY (a touchdown the gear did not take, sitl.landing)
fails the run, named with the time it first said so (``crashes``), read from the tlogs
so that lockstep and distributed runs are judged alike.
Recovery: after each timed fault event (a departure, a link cut's start), each follower
still in the formation is "recovered" at the first time after which all its tolerances
hold to the end; ``recover_s`` is that time minus the event's (0 if it never left them).
"""
from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from companion.attitude import load_airframe_model
from companion.formation_geometry import relative_to_leader, slot_errors, slot_points
from companion.graph import FormationGraph
from companion.guidance import Slot, slot_vector
from companion.path_slot import Track as PathTrack
from companion.path_slot import slot_on_track
from swarm.report.logs import TlogTrack
from swarm.scenario.faults import LoseVehicle
from swarm.scenario.file import Acceptance, Scenario

GRID_HZ = 10.0
# Two vehicles closer than this many wingspans, centre to centre, fail any run whose
# [acceptance] sets no min_separation_m: one span of clearance between the wingtips of
# two aircraft side by side (1.22 m for the paper's 0.61 m MAV). Not d_n_m: that is
# where collision avoidance starts to push, not a collision.
DEFAULT_SEPARATION_SPANS = 2.0
# The per-run criteria an [acceptance] table may set; those it leaves unset are named
# in the verdict as not judged (separation always is).
CRITERIA = ("distance_tol_m", "azimuth_tol_deg", "elevation_tol_deg", "diff_speed_max_mps",
            "slot_tol_m", "distance_rms_max_m", "azimuth_rms_max_deg", "elevation_rms_max_deg",
            "settle_max_s", "recover_max_s")


@functools.lru_cache(maxsize=8)
def _span_m(airframe_file: Path) -> float:
    return load_airframe_model(airframe_file).span_m


def separation_floor(scenario: Scenario) -> tuple[float, str]:
    """The closest two vehicles may come in this scenario's runs, and where it comes
    from: its acceptance.min_separation_m, or DEFAULT_SEPARATION_SPANS of its airframe's
    span."""
    if scenario.acceptance.min_separation_m is not None:
        return scenario.acceptance.min_separation_m, "acceptance.min_separation_m"
    airframe = Path(scenario.companion.airframe_file)
    floor = DEFAULT_SEPARATION_SPANS * _span_m(airframe)
    return floor, f"default: {DEFAULT_SEPARATION_SPANS:g} wingspans of {airframe.name}"


@dataclass
class FollowerSeries:
    sysid: int
    leader: int
    d_e_m: float
    az_cmd_deg: float
    el_cmd_deg: float
    dist_m: np.ndarray
    diff_speed_mps: np.ndarray
    az_deg: np.ndarray
    el_deg: np.ndarray
    # The slot in force at each grid time (the configured one, or after a departure the
    # composed one to the new leader), and that leader; NaN / -1 once the follower left.
    leader_t: np.ndarray
    d_e_t: np.ndarray
    az_cmd_t_deg: np.ndarray
    el_cmd_t_deg: np.ndarray
    slot_ned_m: np.ndarray           # (n, 3) the slot in the scenario's slot frame; NaN as above
    slot_err_m: np.ndarray           # |p_F - slot|

    @property
    def valid(self) -> np.ndarray:
        return self.leader_t >= 0


@dataclass
class RunSeries:
    t_s: np.ndarray
    pos_ned_m: dict[int, np.ndarray]
    followers: list[FollowerSeries]
    min_separation_m: np.ndarray     # at each grid time, the closest pair
    names: dict[int, str]
    events: list[tuple[float, str]] = field(default_factory=list)   # (time_s, what) of faults
    # Followers not judged: their own or a leader's track is not among those given
    # (flown on another host), with the missing sysids.
    not_judged: dict[int, list[int]] = field(default_factory=dict)
    # sysid -> the time its vehicle first reported a crash (TlogTrack.crash_t_s).
    crashes: dict[int, float] = field(default_factory=dict)


def formation_segments(scenario: Scenario) -> list[tuple[float, FormationGraph]]:
    """(from time, graph in force) for the run: the scenario's graph, then after each
    departure (swarm.scenario.faults) the graph without the departed vehicle."""
    graph = scenario.companion.graph
    segs = [(0.0, graph)]
    for f in scenario.fault_plan.departures:
        graph = graph.after_loss(f.sysid)
        segs.append((f.at_s, graph))
    return segs


def series(scenario: Scenario, tracks: dict[int, TlogTrack]) -> RunSeries:
    t_end = min(tr.t_s[-1] for tr in tracks.values())
    t = np.arange(0.0, t_end + 1e-9, 1.0 / GRID_HZ)
    pos, vel = {}, {}
    for s, tr in tracks.items():
        pos[s], vel[s] = tr.at(t)
    graph = scenario.companion.graph
    on_path = scenario.companion.params.slot_frame == "leader_path"
    paths = {s: _path_track(tr) for s, tr in tracks.items()} if on_path else {}
    segs = formation_segments(scenario)
    seg_of = np.searchsorted([t0 for t0, _ in segs], t + 1e-9, side="right") - 1
    followers = []
    not_judged: dict[int, list[int]] = {}
    for node in graph.nodes:
        if node.leader is None or node.slot is None:
            continue
        needed = {node.sysid} | {lead for _, g in segs if node.sysid in g.sysids
                                 if (lead := g.node(node.sysid).leader) is not None}
        if not needed <= set(tracks):
            not_judged[node.sysid] = sorted(needed - set(tracks))
            continue
        leader_t = np.full(len(t), -1, dtype=int)
        slot_t = np.full((len(t), 3), np.nan)
        slot_of: dict[int, Slot] = {}
        for k_seg, (_, g) in enumerate(segs):
            if node.sysid not in g.sysids:
                continue
            nd = g.node(node.sysid)
            if nd.leader is None or nd.slot is None:
                continue
            sel = seg_of == k_seg
            slot_of[k_seg] = nd.slot
            leader_t[sel] = nd.leader
            slot_t[sel] = (nd.slot.d_e_m, math.degrees(nd.slot.az_cmd_rad),
                           math.degrees(nd.slot.el_cmd_rad))
        dist = np.full(len(t), np.nan)
        dv = np.full(len(t), np.nan)
        az = np.full(len(t), np.nan)
        el = np.full(len(t), np.nan)
        slot_err = np.full(len(t), np.nan)
        slot_ned = np.full((len(t), 3), np.nan)
        # Every sample at once, one leader (and slot) at a time: per-sample 3-vector calls
        # took a 101-vehicle report over a second.
        for lead in np.unique(leader_t[leader_t >= 0]):
            for k_seg in np.unique(seg_of[leader_t == lead]):
                ks = np.flatnonzero((leader_t == lead) & (seg_of == k_seg))
                p_l, p_f = pos[lead][ks], pos[node.sysid][ks]
                dist[ks], az[ks], el[ks], frames = relative_to_leader(p_l, p_f, vel[lead][ks])
                dv[ks] = np.linalg.norm(vel[lead][ks] - vel[node.sysid][ks], axis=1)
                slot = slot_of[int(k_seg)]
                if on_path:
                    where = np.array([slot_on_track(paths[lead], float(t[k]), slot)[0] for k in ks])
                else:
                    where = slot_points(p_l, frames, slot_vector(slot))
                slot_ned[ks] = where
                slot_err[ks] = np.linalg.norm(p_f - where, axis=1)
        followers.append(FollowerSeries(
            node.sysid, node.leader, node.slot.d_e_m, math.degrees(node.slot.az_cmd_rad),
            math.degrees(node.slot.el_cmd_rad), dist, dv, np.degrees(az), np.degrees(el),
            leader_t, slot_t[:, 0], slot_t[:, 1], slot_t[:, 2], slot_ned, slot_err))
    ids = list(tracks)
    seen = {s: np.ones(len(t), dtype=bool) for s in ids}
    for f in scenario.fault_plan.of(LoseVehicle):
        seen[f.sysid] &= t < f.at_s
    sep = np.full(len(t), np.inf)
    for i in range(len(ids)):
        for j in range(i + 1, len(ids)):
            d = np.linalg.norm(pos[ids[i]] - pos[ids[j]], axis=1)
            sep = np.minimum(sep, np.where(seen[ids[i]] & seen[ids[j]], d, np.inf))
    crashes = {s: tr.crash_t_s for s, tr in tracks.items() if tr.crash_t_s is not None}
    return RunSeries(t, pos, followers, sep, {n.sysid: n.name for n in graph.nodes},
                     scenario.fault_plan.events(), not_judged, crashes)


def _path_track(tr: TlogTrack) -> PathTrack:
    """A logged track as the path a follower's slot lies on, every sample kept."""
    path = PathTrack(horizon_s=math.inf)
    for t, p, v in zip(tr.t_s, tr.pos_ned_m, tr.vel_ned_mps):
        path.add(float(t), p, v)
    return path


def _errors(f: FollowerSeries):
    """|distance|, |azimuth| and |elevation| errors against the slot in force (NaN where
    the follower is out of the formation)."""
    e_d, e_az, e_el = slot_errors(f.dist_m, np.radians(f.az_deg), np.radians(f.el_deg),
                                  f.d_e_t, np.radians(f.az_cmd_t_deg), np.radians(f.el_cmd_t_deg))
    return np.abs(e_d), np.abs(np.degrees(e_az)), np.abs(np.degrees(e_el))


def settling_time(t: np.ndarray, f: FollowerSeries, acc: Acceptance,
                  from_s: float = 0.0) -> float | None:
    """First time (at or after from_s) after which every tolerance given holds to the
    end of the follower's life (or of the window, acceptance.until_s); None if never."""
    e_d, e_az, e_el = _errors(f)
    keep = f.valid & (t >= from_s - 1e-9)
    if acc.until_s is not None:         # a sortie's window ends before its landings
        keep &= t <= acc.until_s + 1e-9
    if not np.any(keep):
        return None
    t, e_d, e_az, e_el = t[keep], e_d[keep], e_az[keep], e_el[keep]
    e_slot = f.slot_err_m[keep]
    ok = np.ones(len(t), dtype=bool)
    if acc.slot_tol_m is not None:
        ok &= e_slot <= acc.slot_tol_m
    if acc.distance_tol_m is not None:
        ok &= e_d <= acc.distance_tol_m
    if acc.azimuth_tol_deg is not None:
        ok &= e_az <= acc.azimuth_tol_deg
    if acc.elevation_tol_deg is not None:
        ok &= e_el <= acc.elevation_tol_deg
    if not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return float(t[bad[-1] + 1]) if len(bad) else float(t[0])


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x ** 2)))


def metrics(scenario: Scenario, rs: RunSeries) -> dict:
    acc = scenario.acceptance
    t_end = float(rs.t_s[-1])
    t0 = acc.from_s if acc.from_s is not None else 0.75 * t_end
    short = t0 >= t_end
    if short:  # a run cut short: report on its last quarter, and fail the criteria
        t0 = 0.75 * t_end
    window = rs.t_s >= t0
    if acc.until_s is not None:
        window &= rs.t_s <= acc.until_s + 1e-9
    finite = np.isfinite(rs.min_separation_m)
    k_min = int(np.argmin(np.where(finite, rs.min_separation_m, np.inf)))
    # One vehicle alone (a host's share of a swarm) has no pair: no separation, not inf.
    paired = bool(np.any(finite))
    out: dict[str, Any] = {"scenario": scenario.name, "duration_s": float(rs.t_s[-1]), "steady_from_s": t0,
           "vehicles": sorted(rs.pos_ned_m),
           "min_separation_m": float(rs.min_separation_m[k_min]) if paired else None,
           "min_separation_t_s": float(rs.t_s[k_min]) if paired else None,
           "followers": {}, "events": [list(e) for e in (rs.events or [])],
           "not_judged": {rs.names[s]: [rs.names[m] for m in missing]
                          for s, missing in rs.not_judged.items()},
           # A crash fails the run whenever it happens, as separation does.
           "crashes": {rs.names.get(s, f"sysid {s}"): round(t_c, 3)
                       for s, t_c in sorted(rs.crashes.items())}}
    event_times = [e[0] for e in (rs.events or [])]
    for f in rs.followers:
        e_d, e_az, e_el = _errors(f)
        w = window & f.valid
        name = rs.names[f.sysid]
        life = rs.t_s[f.valid]
        row = {"sysid": f.sysid, "leader": rs.names[f.leader],
               "leader_at_end": rs.names.get(int(f.leader_t[-1]), None),
               "left_formation_s": (None if f.valid[-1] else float(life[-1]) if len(life) else 0.0),
               "settling_time_s": settling_time(rs.t_s, f, acc)}
        if not np.any(w):       # left the formation before the window: nothing to judge
            out["followers"][name] = row
            continue
        row.update({
            "distance_err_max_m": float(np.max(e_d[w])),
            "distance_err_rms_m": _rms(e_d[w]),
            "azimuth_err_max_deg": float(np.max(e_az[w])),
            "azimuth_err_rms_deg": _rms(e_az[w]),
            "elevation_err_max_deg": float(np.max(e_el[w])),
            "elevation_err_rms_deg": _rms(e_el[w]),
            "diff_speed_max_mps": float(np.max(f.diff_speed_mps[w])),
            "slot_err_max_m": float(np.max(f.slot_err_m[w])),
            "slot_err_rms_m": _rms(f.slot_err_m[w]),
            "distance_mean_m": float(np.mean(f.dist_m[w])),
            "azimuth_mean_deg": float(np.mean(f.az_deg[w])),
            "elevation_mean_deg": float(np.mean(f.el_deg[w])),
        })
        rec = []
        for te in event_times:
            settle = settling_time(rs.t_s, f, acc, te)
            rec.append(None if settle is None else max(0.0, settle - te))
        if rec:
            row["recover_s"] = rec
        out["followers"][name] = row
    out["acceptance"] = asdict(acc)
    out["separation_floor_m"], out["separation_floor_from"] = separation_floor(scenario)
    out["not_judged_criteria"] = [c for c in CRITERIA if getattr(acc, c) is None
                                  and not (c == "recover_max_s" and not event_times)]
    out["failures"] = check(acc, out)
    if short:
        out["failures"].insert(0, f"the run ({t_end:.1f} s) ends before the acceptance window "
                                  f"starts (acceptance.from_s = {acc.from_s} s)")
    out["passed"] = not out["failures"]
    return out


def check(acc: Acceptance, m: dict) -> list[str]:
    """Every criterion that fails, as a sentence a user can read."""
    fails: list[str] = []
    limits = (("distance_err_max_m", acc.distance_tol_m, "distance error", "m"),
              ("azimuth_err_max_deg", acc.azimuth_tol_deg, "azimuth error", "deg"),
              ("elevation_err_max_deg", acc.elevation_tol_deg, "elevation error", "deg"),
              ("diff_speed_max_mps", acc.diff_speed_max_mps, "differential speed", "m/s"),
              ("slot_err_max_m", acc.slot_tol_m, "slot error", "m"),
              ("distance_err_rms_m", acc.distance_rms_max_m, "RMS distance error", "m"),
              ("azimuth_err_rms_deg", acc.azimuth_rms_max_deg, "RMS azimuth error", "deg"),
              ("elevation_err_rms_deg", acc.elevation_rms_max_deg, "RMS elevation error", "deg"))
    for name, f in m["followers"].items():
        if "distance_err_max_m" not in f:   # left the formation (a fault) before the window
            continue
        if acc.recover_max_s is not None:
            for (te, what), r in zip(m["events"], f.get("recover_s", [])):
                if r is None or r > acc.recover_max_s:
                    fails.append(f"{name}: not recovered within {acc.recover_max_s} s of "
                                 f"{what} at {te:g} s (took {r} s)")
        for key, limit, what, unit in limits:
            if limit is not None and f[key] > limit:
                fails.append(f"{name}: {what} {f[key]:.3f} {unit} > {limit} {unit} "
                             f"after {m['steady_from_s']:.0f} s")
        if acc.settle_max_s is not None and (f["settling_time_s"] is None
                                             or f["settling_time_s"] > acc.settle_max_s):
            fails.append(f"{name}: settling time {f['settling_time_s']} s > {acc.settle_max_s} s")
    for name, t_c in m.get("crashes", {}).items():
        fails.append(f"{name}: crashed at {t_c:.1f} s (its HEARTBEAT said MAV_STATE_EMERGENCY)")
    floor = m.get("separation_floor_m", acc.min_separation_m)
    if floor is not None and m["min_separation_m"] is not None and m["min_separation_m"] < floor:
        source = m.get("separation_floor_from", "acceptance.min_separation_m")
        bound = f"{floor} m" if source == "acceptance.min_separation_m" else \
            f"{floor:.2f} m ({source}: the scenario sets no min_separation_m)"
        fails.append(f"minimum separation {m['min_separation_m']:.2f} m at "
                     f"{m['min_separation_t_s']:.1f} s < {bound}")
    return fails
