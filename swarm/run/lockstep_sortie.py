"""The lockstep runner's sortie: the ground station's schedule and the companions' gates.

For the vehicles a scenario starts on the ground (swarm.scenario.sortie), in process, as
a ground station and the companions would do it over MAVLink:

- at t = 0 the ground station uploads each one's mission (the main leader's [trajectory]
  mission, a follower's own) and reads it back (swarm.run.mission_client);
- at its ``takeoff_at_s`` it arms it (MAV_CMD_COMPONENT_ARM_DISARM, the firmware's
  pre-arm checks) and puts it in AUTO / Mission, whose NAV_TAKEOFF on the ground is the
  firmware's takeoff (sitl.takeoff);
- at its ``land_at_s`` it sends MAV_CMD_DO_LAND_START (sitl.vehicle_logic.land_start),
  the companion having stopped guiding on that tick (companion.sortie.SortieGate);
- a follower's companion sends setpoints only while its gate says so: airborne (the
  vehicle's EXTENDED_SYS_STATE IN_AIR, its takeoff done) and ``engage_height_m`` above
  home, until ``land_at_s``.

What happened is written to ``sortie.json`` in the run folder: each vehicle's takeoff
command, first companion setpoint, guidance engaged and released, and its landing
command's result.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from pymavlink.dialects.v20 import common as mav

from companion.sortie import SortieGate
from messages.run_folder import SORTIE
from swarm.run.mission_client import MISSION, set_mode_in_process, upload_mission_in_process


class LockstepSortie:
    def __init__(self, scenario, vehicles, flown: list[bool]):
        self.sysids = scenario.sysids
        self.vehicles = vehicles
        plan = scenario.sortie.vehicles
        self.ground = {i: plan[s] for i, s in enumerate(self.sysids) if s in plan}
        engage = scenario.companion.settings.engage_height_m
        homes_amsl = [scenario.sitl.origin.alt_amsl_m - v.home_ned_m[2]
                      for v in scenario.sitl.vehicles]
        self.gates = {i: SortieGate(engage, homes_amsl[i],
                                    g.land_at_s if g.land_at_s is not None else math.inf)
                      for i, g in self.ground.items() if not flown[i]}
        self.log: dict[int, dict] = {i: {} for i in self.ground}
        for i, g in self.ground.items():
            mission = g.mission if g.mission is not None else scenario.mission
            if mission is not None:
                upload_mission_in_process(vehicles[i], mission, 0.0)
        self._takeoffs = sorted((g.takeoff_at_s, i) for i, g in self.ground.items())
        self._landings = sorted((g.land_at_s, i) for i, g in self.ground.items()
                                if g.land_at_s is not None)

    def tick(self, t: float) -> None:
        """The ground station's commands due at ``t``."""
        while self._takeoffs and t >= self._takeoffs[0][0] - 1e-9:
            _, i = self._takeoffs.pop(0)
            vc = self.vehicles[i]
            result, _ = vc.arm_disarm(1.0, 0.0, t)
            self.log[i]["takeoff_command_s"] = round(t, 3)
            self.log[i]["arm_result"] = int(result)
            if result == mav.MAV_RESULT_ACCEPTED:
                set_mode_in_process(vc, MISSION, t)
        while self._landings and t >= self._landings[0][0] - 1e-9:
            _, i = self._landings.pop(0)
            result, _ = self.vehicles[i].land_start(t)
            self.log[i]["land_start_s"] = round(t, 3)
            self.log[i]["land_start_result"] = int(result)

    def guiding(self, i: int, t: float, fix) -> bool:
        """May follower i's companion send a setpoint now (its gate; no gate: always)."""
        gate = self.gates.get(i)
        if gate is None:
            return True
        was = gate.engaged_s
        ok = gate.guiding(t, self.vehicles[i].landed_state, fix.alt_m)
        if was is None and gate.engaged_s is not None:
            self.log[i]["engaged_s"] = round(t, 3)
        if not ok and gate.engaged_s is not None and "released_s" not in self.log[i]:
            self.log[i]["released_s"] = round(t, 3)
        return ok

    def sent(self, i: int, t: float) -> None:
        """A setpoint of companion i reached its vehicle."""
        if i in self.log:
            self.log[i].setdefault("first_setpoint_s", round(t, 3))

    def write(self, out_dir: Path) -> None:
        doc = {str(self.sysids[i]): dict(entry, crashed=bool(self.vehicles[i].crashed))
               for i, entry in self.log.items()}
        (Path(out_dir) / SORTIE).write_text(json.dumps(doc, indent=2) + "\n")
