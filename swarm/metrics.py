"""The paper's section 4 quantities from a run's logs, and the acceptance verdict.

Per follower F of leader L (the graph's configured leader), on a common time grid:
|s_LF| (fig. 4), |v_LF| (fig. 5), Az (fig. 6) and El (fig. 7) of s_LF in the leader's
velocity frame, (2), (4), (8)-(12) with companion.guidance's definitions; and the
minimum distance between any two vehicles.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from companion.guidance import azimuth_elevation, velocity_frame_dcm, wrap_pi
from swarm.logs import Track
from swarm.scenario import Acceptance, Scenario

GRID_HZ = 10.0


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


@dataclass
class RunSeries:
    t_s: np.ndarray
    pos_ned_m: dict[int, np.ndarray]
    followers: list[FollowerSeries]
    min_separation_m: np.ndarray     # at each grid time, the closest pair
    names: dict[int, str]


def series(scenario: Scenario, tracks: dict[int, Track]) -> RunSeries:
    t_end = min(tr.t_s[-1] for tr in tracks.values())
    t = np.arange(0.0, t_end + 1e-9, 1.0 / GRID_HZ)
    pos, vel = {}, {}
    for s, tr in tracks.items():
        pos[s], vel[s] = tr.at(t)
    graph = scenario.companion.graph
    followers = []
    for node in graph.nodes:
        if node.leader is None:
            continue
        s_lf = pos[node.leader] - pos[node.sysid]
        v_lf = vel[node.leader] - vel[node.sysid]
        az = np.empty(len(t))
        el = np.empty(len(t))
        for k in range(len(t)):
            az[k], el[k] = azimuth_elevation(velocity_frame_dcm(vel[node.leader][k]) @ s_lf[k])
        followers.append(FollowerSeries(
            node.sysid, node.leader, node.slot.d_e_m, math.degrees(node.slot.az_cmd_rad),
            math.degrees(node.slot.el_cmd_rad), np.linalg.norm(s_lf, axis=1),
            np.linalg.norm(v_lf, axis=1), np.degrees(az), np.degrees(el)))
    ids = list(tracks)
    stack = np.stack([pos[s] for s in ids])          # (vehicles, time, 3)
    sep = np.full(len(t), np.inf)
    for i in range(len(ids)):
        for j in range(i + 1, len(ids)):
            sep = np.minimum(sep, np.linalg.norm(stack[i] - stack[j], axis=1))
    return RunSeries(t, pos, followers, sep, {n.sysid: n.name for n in graph.nodes})


def _errors(f: FollowerSeries):
    return (np.abs(f.dist_m - f.d_e_m),
            np.abs(np.degrees([wrap_pi(math.radians(a - f.az_cmd_deg)) for a in f.az_deg])),
            np.abs(f.el_deg - f.el_cmd_deg))


def settling_time(t: np.ndarray, f: FollowerSeries, acc: Acceptance) -> float | None:
    """First time after which every tolerance given holds to the end; None if never."""
    e_d, e_az, e_el = _errors(f)
    ok = np.ones(len(t), dtype=bool)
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


def metrics(scenario: Scenario, rs: RunSeries) -> dict:
    acc = scenario.acceptance
    t_end = float(rs.t_s[-1])
    t0 = acc.from_s if acc.from_s is not None else 0.75 * t_end
    short = t0 >= t_end
    if short:  # a run cut short: report on its last quarter, and fail the criteria
        t0 = 0.75 * t_end
    window = rs.t_s >= t0
    out = {"scenario": scenario.name, "duration_s": float(rs.t_s[-1]), "steady_from_s": t0,
           "min_separation_m": float(np.min(rs.min_separation_m)),
           "min_separation_t_s": float(rs.t_s[int(np.argmin(rs.min_separation_m))]),
           "followers": {}}
    for f in rs.followers:
        e_d, e_az, e_el = _errors(f)
        out["followers"][rs.names[f.sysid]] = {
            "sysid": f.sysid, "leader": rs.names[f.leader],
            "settling_time_s": settling_time(rs.t_s, f, acc),
            "distance_err_max_m": float(np.max(e_d[window])),
            "distance_err_rms_m": float(np.sqrt(np.mean(e_d[window] ** 2))),
            "azimuth_err_max_deg": float(np.max(e_az[window])),
            "azimuth_err_rms_deg": float(np.sqrt(np.mean(e_az[window] ** 2))),
            "elevation_err_max_deg": float(np.max(e_el[window])),
            "elevation_err_rms_deg": float(np.sqrt(np.mean(e_el[window] ** 2))),
            "diff_speed_max_mps": float(np.max(f.diff_speed_mps[window])),
            "distance_mean_m": float(np.mean(f.dist_m[window])),
            "azimuth_mean_deg": float(np.mean(f.az_deg[window])),
            "elevation_mean_deg": float(np.mean(f.el_deg[window])),
        }
    out["acceptance"] = asdict(acc)
    out["failures"] = check(acc, out)
    if short:
        out["failures"].insert(0, f"the run ({t_end:.1f} s) ends before the acceptance window "
                                  f"starts (acceptance.from_s = {acc.from_s} s)")
    out["passed"] = not out["failures"]
    return out


def check(acc: Acceptance, m: dict) -> list[str]:
    """Every criterion that fails, as a sentence a user can read."""
    fails = []
    limits = (("distance_err_max_m", acc.distance_tol_m, "distance error", "m"),
              ("azimuth_err_max_deg", acc.azimuth_tol_deg, "azimuth error", "deg"),
              ("elevation_err_max_deg", acc.elevation_tol_deg, "elevation error", "deg"),
              ("diff_speed_max_mps", acc.diff_speed_max_mps, "differential speed", "m/s"))
    for name, f in m["followers"].items():
        for key, limit, what, unit in limits:
            if limit is not None and f[key] > limit:
                fails.append(f"{name}: {what} {f[key]:.3f} {unit} > {limit} {unit} "
                             f"after {m['steady_from_s']:.0f} s")
        if acc.settle_max_s is not None and (f["settling_time_s"] is None
                                             or f["settling_time_s"] > acc.settle_max_s):
            fails.append(f"{name}: settling time {f['settling_time_s']} s > {acc.settle_max_s} s")
    if acc.min_separation_m is not None and m["min_separation_m"] < acc.min_separation_m:
        fails.append(f"minimum separation {m['min_separation_m']:.2f} m at "
                     f"{m['min_separation_t_s']:.1f} s < {acc.min_separation_m} m")
    return fails
