"""Progress lines while a run flies: simulated time and each follower's errors.

A small swarm gets every follower's errors on the line; when that would pass
LINE_MAX columns with more than FULL_LINE_FOLLOWERS followers (a big swarm), the line
says instead who is worst, the median errors
and how many followers are within the scenario's tolerances. The full table is printed
at the end of the run (swarm.report.run_report.summary)."""
from __future__ import annotations

import math

import numpy as np

from companion.formation_geometry import relative_to_leader, slot_errors
from swarm.scenario.file import Scenario

EVERY_S = 5.0
LINE_MAX = 120
FULL_LINE_FOLLOWERS = 4    # the paper's V keeps its every-follower line, a little longer
# Tolerances a progress line counts against when the scenario's [acceptance] sets none.
DEFAULT_TOL = (0.5, 2.0, 2.0)      # distance m, azimuth deg, elevation deg


def errors(scenario: Scenario, pos: dict, vel: dict) -> list[tuple[str, float, float, float]]:
    """(name, distance error m, azimuth error deg, elevation error deg) of each follower
    whose own and leader's states are known."""
    nodes = [n for n in scenario.companion.graph.nodes
             if n.leader is not None and n.slot is not None and n.sysid in pos and n.leader in pos]
    if not nodes:
        return []
    dist, az, el, _ = relative_to_leader(np.array([pos[n.leader] for n in nodes], float),
                                         np.array([pos[n.sysid] for n in nodes], float),
                                         np.array([vel[n.leader] for n in nodes], float))
    slots = [n.slot for n in nodes if n.slot is not None]
    e_d, e_az, e_el = slot_errors(dist, az, el, np.array([s.d_e_m for s in slots]),
                                  np.array([s.az_cmd_rad for s in slots]),
                                  np.array([s.el_cmd_rad for s in slots]))
    return [(n.name, float(d), math.degrees(a), math.degrees(e))
            for n, d, a, e in zip(nodes, e_d, e_az, e_el)]


def follower_errors(rows: list[tuple[str, float, float, float]]) -> str:
    """'B2 d+0.12m az-0.3° el+0.1°  B3 ...' of ``errors``' rows."""
    return "  ".join(f"{n} d{d:+.2f}m az{a:+.1f}° el{e:+.1f}°" for n, d, a, e in rows)


def progress_line(t_s: float, scenario: Scenario, pos: dict, vel: dict) -> str:
    """Every follower's errors, or the summary of them when that is too long."""
    rows = errors(scenario, pos, vel)
    full = f"t={t_s:5.1f}s  {follower_errors(rows)}"
    if len(full) <= LINE_MAX or len(rows) <= FULL_LINE_FOLLOWERS:
        return full
    acc = scenario.acceptance
    tol = (acc.distance_tol_m or DEFAULT_TOL[0], acc.azimuth_tol_deg or DEFAULT_TOL[1],
           acc.elevation_tol_deg or DEFAULT_TOL[2])

    def badness(r):   # the largest error as a multiple of its tolerance
        return max(abs(r[1]) / tol[0], abs(r[2]) / tol[1], abs(r[3]) / tol[2])
    n, d, a, e = max(rows, key=badness)
    within = sum(1 for r in rows if badness(r) <= 1.0)
    med = [float(np.median(np.abs([r[1] for r in rows]))), float(np.median(np.abs([r[2] for r in rows]))),
           float(np.median(np.abs([r[3] for r in rows])))]
    return (f"t={t_s:5.1f}s  worst {n} d{d:+.2f}m az{a:+.1f}° el{e:+.1f}°  "
            f"median |d| {med[0]:.2f}m |az| {med[1]:.1f}° |el| {med[2]:.1f}°  "
            f"{within}/{len(rows)} within tolerance")


class Progress:
    def __init__(self, scenario: Scenario, show):
        self.scenario = scenario
        self.show = show
        self.next_s = 0.0

    def lockstep(self, t_s: float, fleet) -> None:
        if t_s + 1e-9 < self.next_s:
            return
        self.next_s = t_s + EVERY_S
        ids = self.scenario.sysids
        pos = {s: fleet.pos_ned_m[i] for i, s in enumerate(ids)}
        vel = {s: fleet.vel_ned_mps[i] for i, s in enumerate(ids)}
        self.show(progress_line(t_s, self.scenario, pos, vel))
