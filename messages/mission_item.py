"""One mission item as MISSION_ITEM_INT carries it: the contract between a mission file,
the ground-station side of the mission protocol (swarm.mission_client) and a vehicle.

Interim: the SITL side (issue 21) defines ``messages.mission.MissionItem`` with these
same field names; when both land, this module is that one (the lead merges them).

Fields as pymavlink's MISSION_ITEM_INT: ``x``, ``y`` are latitude and longitude in
1e-7 degrees (int32), ``z`` the altitude in metres in ``frame``'s reference, params as
float32 on the wire.
"""
from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mav

MISSION_TYPE_MISSION = mav.MAV_MISSION_TYPE_MISSION      # 0
DEG_E7 = 1e7                                              # x, y: degrees * 1e7


@dataclass(frozen=True)
class MissionItem:
    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = MISSION_TYPE_MISSION

    def to_message(self, target_system: int, target_component: int):
        """The MISSION_ITEM_INT that carries it."""
        return mav.MAVLink_mission_item_int_message(
            target_system, target_component, self.seq, self.frame, self.command, self.current,
            self.autocontinue, self.param1, self.param2, self.param3, self.param4, self.x,
            self.y, self.z, self.mission_type)

    @classmethod
    def from_message(cls, msg) -> "MissionItem":
        """From a MISSION_ITEM_INT, or a (deprecated) float MISSION_ITEM, whose x, y are
        degrees."""
        x, y = msg.x, msg.y
        if msg.get_type() == "MISSION_ITEM":
            x, y = int(round(x * DEG_E7)), int(round(y * DEG_E7))
        return cls(int(msg.seq), int(msg.frame), int(msg.command), int(msg.current),
                   int(msg.autocontinue), float(msg.param1), float(msg.param2),
                   float(msg.param3), float(msg.param4), int(x), int(y), float(msg.z),
                   int(getattr(msg, "mission_type", MISSION_TYPE_MISSION)))
