"""When a companion may guide a vehicle that flies from the ground (a sortie).

A vehicle started on the ground takes off in its autopilot's own takeoff (ArduPlane
TAKEOFF / NAV_TAKEOFF, PX4 Takeoff / MAV_CMD_NAV_TAKEOFF) and lands on its own landing
sequence. A companion that sent setpoints meanwhile would fight the takeoff (PX4 takes
OFFBOARD from any mode once a stream is live) or fly the aircraft into the runway, so
guidance holds until the aircraft is airborne and climbed out, and stops for good at the
time its landing is to begin:

- engaged once EXTENDED_SYS_STATE says IN_AIR (not ON_GROUND, not PX4's TAKEOFF while
  its takeoff runs, not LANDING) and the aircraft is ``engage_height_m`` above its home
  (ArduPlane says IN_AIR from the wheels' lift-off, long before its climb-out ends);
- released from ``release_utc_s`` on (the scenario's land_at_s), never engaged again.

Pure and clock-free: times are the companion's UTC (companion.fix).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mav

IN_AIR = mav.MAV_LANDED_STATE_IN_AIR


@dataclass
class SortieGate:
    engage_height_m: float
    release_utc_s: float = math.inf
    engaged_utc_s: float | None = None      # when guidance first engaged

    def guiding(self, now_utc_s: float, landed_state: int, height_m: float) -> bool:
        """May the companion send a setpoint now? ``height_m`` above home."""
        if now_utc_s >= self.release_utc_s - 1e-9:
            return False
        if self.engaged_utc_s is None:
            if landed_state != IN_AIR or not height_m >= self.engage_height_m:
                return False
            self.engaged_utc_s = now_utc_s
        return True
