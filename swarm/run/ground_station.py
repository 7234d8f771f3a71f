"""A distributed run's ground station, on the SITL's GCS link (swarm.run.mission_client).

What the launcher does as a ground station would: a mission-led leader's mission
uploaded, read back and started, the leader_rtl fault's mode change, and a sortie's
schedule (swarm.scenario.sortie): every ground start's mission uploaded, each one armed
and started at its takeoff_at_s, MAV_CMD_DO_LAND_START at its land_at_s. What it did
goes to the run folder's ground_station.json.
"""
from __future__ import annotations

from pathlib import Path

from pymavlink.dialects.v20 import common as mav

from messages import run_folder
from swarm.run.mission_client import (
    MISSION,
    MissionLink,
    companion_commands_in_tlog,
    set_mode_command,
    start_mission_over_udp,
    upload_mission_over_udp,
)
from swarm.scenario.file import Scenario

START_TIMEOUT_S = 60.0     # a vehicle's first HEARTBEAT on the GCS link


class GroundStation:
    """The run's ground station on the SITL's GCS link (swarm.run.mission_client): for a
    main leader its autopilot flies, it uploads the scenario's mission, reads it back and
    starts AUTO / Mission as soon as the vehicle's HEARTBEAT comes, and sends the
    leader_rtl fault's DO_SET_MODE. For a sortie (swarm.scenario.sortie) it uploads every
    ground-started vehicle's mission instead, then arms each and starts its mission at
    its takeoff_at_s and sends MAV_CMD_DO_LAND_START at its land_at_s, on the run's
    simulated clock (``schedule``). Bound before the SITL starts, so the first HEARTBEAT
    finds it."""

    def __init__(self, scenario: Scenario, port: int):
        self.scenario = scenario
        self.sysid = scenario.companion.graph.main_leader
        self.link = MissionLink(port)
        self.journal: dict = {"sysid": self.sysid, "firmware": scenario.leader_firmware()}

    def start_mission(self, show=None) -> None:
        if self.scenario.sortie:
            self._upload_sortie(show)
            return
        mission = self.scenario.mission
        if mission is None:
            return
        wall_s = start_mission_over_udp(self.link, self.sysid, self.scenario.leader_firmware(),
                                        mission, START_TIMEOUT_S)
        n = len(mission.steps)
        self.journal.update({"mission": str(mission.path), "items": n,
                             "upload_to_auto_wall_s": round(wall_s, 3)})
        if show:
            show(f"vehicle {self.sysid}: mission of {n} items uploaded, read back equal, "
                 f"{'AUTO' if self.scenario.leader_firmware() == 'ardupilot' else 'Mission'} "
                 f"{1e3 * wall_s:.0f} ms (wall) after its first HEARTBEAT")

    def _upload_sortie(self, show=None) -> None:
        """A sortie: every vehicle started on the ground gets its mission (the main
        leader's [trajectory] one, a follower's own), read back; none is armed yet."""
        sc = self.scenario
        self._takeoffs = sorted((g.takeoff_at_s, s) for s, g in sc.sortie.vehicles.items())
        self._landings = sorted((g.land_at_s, s) for s, g in sc.sortie.vehicles.items()
                                if g.land_at_s is not None)
        firmware = {v.sysid: v.firmware or "px4" for v in sc.sitl.vehicles}
        sortie: dict = self.journal.setdefault("sortie", {})
        for s, g in sorted(sc.sortie.vehicles.items()):
            mission = g.mission if g.mission is not None else sc.mission
            if mission is None:
                continue
            upload_mission_over_udp(self.link, s, firmware[s], mission, START_TIMEOUT_S)
            sortie[str(s)] = {"mission": str(mission.path), "items": len(mission.steps)}
            if show:
                show(f"vehicle {s}: mission of {len(mission.steps)} items uploaded, read back equal")

    def schedule(self, t_s: float, show=None) -> None:
        """A sortie's commands due at simulated ``t_s``: arm and Mission at each one's
        takeoff_at_s, MAV_CMD_DO_LAND_START at its land_at_s (its companion stops
        guiding then by itself, companion.sortie)."""
        sortie = self.journal.get("sortie")
        if sortie is None:
            return
        while self._takeoffs and t_s >= self._takeoffs[0][0]:
            _, s = self._takeoffs.pop(0)
            arm = self.link.command(s, mav.MAVLink_command_long_message(
                s, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
            hb = self.link.heartbeats.get(s)
            mode = -1 if hb is None else self.link.command(
                s, set_mode_command(hb.autopilot, s, MISSION))
            sortie.setdefault(str(s), {}).update(takeoff_command_s=round(t_s, 3),
                                                 arm_result=arm, mission_result=mode)
            if show:
                show(f"t={t_s:5.1f}s  vehicle {s}: armed ({arm}), Mission ({mode})")
        while self._landings and t_s >= self._landings[0][0]:
            _, s = self._landings.pop(0)
            land = self.link.command(s, mav.MAVLink_command_long_message(
                s, 1, mav.MAV_CMD_DO_LAND_START, 0, 0, 0, 0, 0, 0, 0, 0))
            sortie.setdefault(str(s), {}).update(land_start_s=round(t_s, 3),
                                                 land_start_result=land)
            if show:
                show(f"t={t_s:5.1f}s  vehicle {s}: DO_LAND_START ({land})")

    def set_mode(self, mode: str) -> str:
        """DO_SET_MODE ``mode``; what the vehicle answered, in words."""
        hb = self.link.heartbeats.get(self.sysid)
        if hb is None:
            return "no HEARTBEAT from the leader on the GCS link"
        result = self.link.command(self.sysid, set_mode_command(hb.autopilot, self.sysid, mode))
        self.journal.setdefault("commands", []).append([mode, result])
        entry = mav.enums["MAV_RESULT"].get(result)
        return f"DO_SET_MODE {mode}: {entry.name if entry is not None else 'no answer'}"

    def drain(self) -> None:
        self.link.discard()

    def close(self, out_dir: Path, status=None) -> None:
        """``status``: the leader companion's last VehicleStatus seen on the bus. The
        journal gets its counters and what its vehicle's tlog says reached it."""
        self.link.close()
        if status is not None:
            c = status.counters
            self.journal["leader_companion"] = {k: c.get(k, 0) for k in (
                "setpoints_tx", "offboard_requests", "state_tx", "link_up")}
        tlog = out_dir / run_folder.tlog_name(self.sysid)
        if tlog.exists():
            self.journal["from_leader_companion_in_tlog"] = companion_commands_in_tlog(
                tlog, self.sysid)
