"""Progress lines while a run flies: simulated time and each follower's errors."""
from __future__ import annotations

import math

import numpy as np

from companion.guidance import azimuth_elevation, velocity_frame_dcm, wrap_pi
from swarm.scenario import Scenario

EVERY_S = 5.0


def follower_errors(scenario: Scenario, pos: dict, vel: dict) -> str:
    """'B2 d+0.12m az-0.3° el+0.1°  B3 ...' for the followers whose states are known."""
    parts = []
    for node in scenario.companion.graph.nodes:
        slot = node.slot
        if node.leader is None or slot is None or node.sysid not in pos or node.leader not in pos:
            continue
        s = np.asarray(pos[node.leader]) - np.asarray(pos[node.sysid])
        az, el = azimuth_elevation(velocity_frame_dcm(np.asarray(vel[node.leader])) @ s)
        parts.append(f"{node.name} d{np.linalg.norm(s) - slot.d_e_m:+.2f}m "
                     f"az{math.degrees(wrap_pi(az - slot.az_cmd_rad)):+.1f}° "
                     f"el{math.degrees(el - slot.el_cmd_rad):+.1f}°")
    return "  ".join(parts)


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
        self.show(f"t={t_s:5.1f}s  {follower_errors(self.scenario, pos, vel)}")
