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
- released ``release_after_s`` (the scenario's land_at_s) after the first fix it was
  asked about (the run's start), never engaged again.

Pure and clock-free: times are the companion's own (UTC from companion.fix, or the
lockstep's simulated seconds), heights its fix's altitude AMSL against home's.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mav

IN_AIR = mav.MAV_LANDED_STATE_IN_AIR


@dataclass
class SortieGate:
    engage_height_m: float
    home_alt_m: float                       # AMSL
    release_after_s: float = math.inf
    start_s: float | None = None            # the first time asked: the run's start
    engaged_s: float | None = None          # when guidance first engaged

    def guiding(self, now_s: float, landed_state: int | None, alt_amsl_m: float) -> bool:
        """May the companion send a setpoint now? ``landed_state`` None: none heard yet."""
        if self.start_s is None:
            self.start_s = now_s
        if now_s - self.start_s >= self.release_after_s - 1e-9:
            return False
        if self.engaged_s is None:
            if landed_state != IN_AIR or not alt_amsl_m - self.home_alt_m >= self.engage_height_m:
                return False
            self.engaged_s = now_s
        return True
