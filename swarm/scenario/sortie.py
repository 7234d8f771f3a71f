"""A sortie: vehicles that start on the ground, and the ground station's schedule for them.

A scenario's ``[[vehicles]]`` may start on the ground (``start = "ground"``, with
``runway_ne_m``: sitl.scenario_file reads both). Such a vehicle flies from the ground
to the ground, as a formation team flies one:

    [[vehicles]]
    start = "ground"
    runway_ne_m = [[0, -8], [400, -8]]
    mission_file = "missions/sortie_b2.waypoints"   # a follower's own: NAV_TAKEOFF first,
                                                     # its landing sequence after (DO_LAND_START)
    takeoff_at_s = 3.0     # the ground station arms it and starts its mission (default 0)
    land_at_s = 95.0       # the ground station sends MAV_CMD_DO_LAND_START (optional)

The main leader's mission is ``[trajectory] mission_file`` (kind = "autopilot"), taking
off from it, flying it and landing at its end; a follower's is its own ``mission_file``.
Each companion holds guidance until its aircraft is airborne and climbed out (its
EXTENDED_SYS_STATE IN_AIR, no longer TAKEOFF, and ``[companion] engage_height_m`` above
home: companion.sortie) and stops it at its ``land_at_s``, before the ground station
starts the landing.

Checked here, before anything flies: a ground start has a mission that begins with
NAV_TAKEOFF; ``land_at_s`` comes after ``takeoff_at_s`` and the mission has a
DO_LAND_START; ``mission_file`` and the schedule keys go with ``start = "ground"`` only.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from messages import mission as mm
from messages.config import ConfigError, Section
from swarm.scenario.mission_file import Mission, load_mission

VEHICLE_KEYS = frozenset({"start", "runway_ne_m", "mission_file", "takeoff_at_s", "land_at_s"})


@dataclass(frozen=True)
class GroundStart:
    """One vehicle's ground-station schedule."""
    sysid: int
    takeoff_at_s: float
    land_at_s: float | None
    mission: Mission | None       # a follower's own; None for the main leader (scenario.mission)
    mission_file: str | None = None   # a follower's, as the scenario names it


@dataclass(frozen=True)
class Sortie:
    vehicles: dict[int, GroundStart] = field(default_factory=dict)

    def __bool__(self) -> bool:
        return bool(self.vehicles)


def load_sortie(doc: dict, path: Path, firmware_of: dict[int, str], main_leader: int,
                leader_mission: Mission | None, sections: list[Section],
                read_mission: bool = True) -> Sortie:
    """The ground starts of ``doc``'s [[vehicles]]; ``leader_mission`` the main leader's
    [trajectory] mission (None: kind is not "autopilot", or the mission was not read).
    ``read_mission`` False: the followers' mission files are not read (a run folder's
    report)."""
    out: dict[int, GroundStart] = {}
    for sec in sections:
        sysid = int(sec.table["sysid"])
        ground = sec.table.get("start", "air") == "ground"
        if not ground:
            extra = sorted(k for k in ("mission_file", "takeoff_at_s", "land_at_s") if k in sec.table)
            if extra:
                raise ConfigError(f"{sec.where}.{extra[0]}: applies to start = \"ground\" only")
            continue
        takeoff_at = sec.number("takeoff_at_s", 0.0, lo=0.0)
        land_at = sec.number("land_at_s", lo=0.0) if "land_at_s" in sec.table else None
        if land_at is not None and not land_at > takeoff_at:
            raise ConfigError(f"{sec.where}.land_at_s = {land_at:g}: expected after "
                              f"takeoff_at_s ({takeoff_at:g} s)")
        mission = None
        if sysid == main_leader:
            if "mission_file" in sec.table:
                raise ConfigError(f"{sec.where}.mission_file: the main leader flies "
                                  "[trajectory] mission_file (kind = \"autopilot\")")
            flown = leader_mission
            if flown is None and "mission_file" not in doc.get("trajectory", {}):
                raise ConfigError(f"{sec.where}.start = \"ground\": the main leader needs "
                                  "[trajectory] kind = \"autopilot\" with a mission_file "
                                  "that takes off (NAV_TAKEOFF first)")
        else:
            if "mission_file" not in sec.table:
                raise ConfigError(f"{sec.where}.start = \"ground\": expected a mission_file "
                                  "(NAV_TAKEOFF first, its landing sequence after) for its "
                                  "autopilot to take off and land on")
            name = sec.string("mission_file")
            mission = flown = load_mission(path.parent / name, firmware_of[sysid]) \
                if read_mission else None
        if flown is not None:
            _check_mission(sec, flown, land_at)
        out[sysid] = GroundStart(sysid, takeoff_at, land_at, mission,
                                 sec.table.get("mission_file"))
    return Sortie(out)


def _check_mission(sec: Section, mission: Mission, land_at: float | None) -> None:
    commands = [s.command for s in mission.steps]
    if not commands or commands[0] != mm.NAV_TAKEOFF:
        raise ConfigError(f"{sec.where}: {mission.path}: expected NAV_TAKEOFF as the first "
                          "item of a mission flown from the ground")
    if land_at is not None and mm.DO_LAND_START not in commands:
        raise ConfigError(f"{sec.where}.land_at_s: {mission.path} has no DO_LAND_START for "
                          "MAV_CMD_DO_LAND_START to start")
