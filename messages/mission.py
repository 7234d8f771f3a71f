"""The mission contract: one stored mission item and the MAVLink numbers the mission
microservice uses (docs/references.md, "Missions").

Producer/consumer: the sitl's mission protocol (sitl.mission_protocol) stores and serves
``MissionItem``; a mission uploader (companion side) builds them from a file and sends
them as MISSION_ITEM_INT. The field names are pymavlink's MISSION_ITEM_INT names, so
``MissionItem.from_msg(msg)`` and ``item.to_msg(...)`` are one-to-one with the wire.

What must hold:
- x, y are degrees x 1e7 (int) for the global frames, as MISSION_ITEM_INT carries them;
  a float MISSION_ITEM is converted on receipt (round(deg * 1e7)), which is what
  ArduPilot and PX4 do with it.
- z is metres in the item's frame: above home for the *_RELATIVE_ALT frames, AMSL for
  MAV_FRAME_GLOBAL(_INT).
- mission_type 0 is the mission; fence (1) and rally (2) are separate lists, kept,
  uploaded and cleared each on its own. A fence polygon is its vertices in a row, each
  carrying the polygon's vertex count in param1; a fence circle's param1 is its radius
  (m); a rally point is one MAV_CMD_NAV_RALLY_POINT at its position.
"""
from __future__ import annotations

from dataclasses import astuple, dataclass

from pymavlink.dialects.v20 import common as mav

# --- Mission types ----------------------------------------------------------------------
MISSION_TYPE_MISSION = mav.MAV_MISSION_TYPE_MISSION      # 0
MISSION_TYPE_FENCE = mav.MAV_MISSION_TYPE_FENCE          # 1
MISSION_TYPE_RALLY = mav.MAV_MISSION_TYPE_RALLY          # 2
MISSION_TYPE_ALL = mav.MAV_MISSION_TYPE_ALL              # 255 (MISSION_CLEAR_ALL only)

# --- Commands (MAV_CMD) the vehicles fly ------------------------------------------------
NAV_WAYPOINT = mav.MAV_CMD_NAV_WAYPOINT                  # 16
NAV_LOITER_UNLIM = mav.MAV_CMD_NAV_LOITER_UNLIM          # 17
NAV_LOITER_TURNS = mav.MAV_CMD_NAV_LOITER_TURNS          # 18
NAV_LOITER_TIME = mav.MAV_CMD_NAV_LOITER_TIME            # 19
NAV_RETURN_TO_LAUNCH = mav.MAV_CMD_NAV_RETURN_TO_LAUNCH  # 20
NAV_LAND = mav.MAV_CMD_NAV_LAND                          # 21
NAV_TAKEOFF = mav.MAV_CMD_NAV_TAKEOFF                    # 22
DO_JUMP = mav.MAV_CMD_DO_JUMP                            # 177
DO_CHANGE_SPEED = mav.MAV_CMD_DO_CHANGE_SPEED            # 178
DO_SET_MISSION_CURRENT = mav.MAV_CMD_DO_SET_MISSION_CURRENT  # 224
MISSION_START = mav.MAV_CMD_MISSION_START                # 300
DO_REPOSITION = mav.MAV_CMD_DO_REPOSITION                # 192
DO_FENCE_ENABLE = mav.MAV_CMD_DO_FENCE_ENABLE            # 207
DO_LAND_START = mav.MAV_CMD_DO_LAND_START                # 189: a landing sequence starts here

# --- Fence (mission type 1) and rally (mission type 2) items ----------------------------
FENCE_RETURN_POINT = mav.MAV_CMD_NAV_FENCE_RETURN_POINT                    # 5000
FENCE_POLYGON_INCLUSION = mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION   # 5001
FENCE_POLYGON_EXCLUSION = mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION   # 5002
FENCE_CIRCLE_INCLUSION = mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION            # 5003
FENCE_CIRCLE_EXCLUSION = mav.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION            # 5004
RALLY_POINT = mav.MAV_CMD_NAV_RALLY_POINT                                  # 5100
FENCE_POLYGONS = frozenset({FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION})
FENCE_CIRCLES = frozenset({FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION})
FENCE_COMMANDS = FENCE_POLYGONS | FENCE_CIRCLES | {FENCE_RETURN_POINT}

# Commands that move the vehicle (the "NAV" range below MAV_CMD_NAV_LAST, 95, plus the
# ones MAVLink numbers past it that both firmwares treat as navigation).
NAV_COMMANDS = frozenset({NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TURNS, NAV_LOITER_TIME,
                          NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF})
LOITER_COMMANDS = frozenset({NAV_LOITER_UNLIM, NAV_LOITER_TURNS, NAV_LOITER_TIME})

# DO_CHANGE_SPEED param1 speed type (MAV_SPEED_TYPE).
SPEED_TYPE_AIRSPEED = mav.SPEED_TYPE_AIRSPEED            # 0
SPEED_TYPE_GROUNDSPEED = mav.SPEED_TYPE_GROUNDSPEED      # 1

# --- Frames (MAV_FRAME) the vehicles accept for a position item --------------------------
FRAME_GLOBAL = mav.MAV_FRAME_GLOBAL                                  # 0, AMSL, float
FRAME_MISSION = mav.MAV_FRAME_MISSION                                # 2, no position
FRAME_GLOBAL_RELATIVE_ALT = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT        # 3
FRAME_GLOBAL_INT = mav.MAV_FRAME_GLOBAL_INT                          # 5, AMSL
FRAME_GLOBAL_RELATIVE_ALT_INT = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT  # 6
FRAME_GLOBAL_TERRAIN_ALT = mav.MAV_FRAME_GLOBAL_TERRAIN_ALT          # 10
FRAME_GLOBAL_TERRAIN_ALT_INT = mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT  # 11
AMSL_FRAMES = frozenset({FRAME_GLOBAL, FRAME_GLOBAL_INT})
RELATIVE_FRAMES = frozenset({FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_RELATIVE_ALT_INT})
POSITION_FRAMES = AMSL_FRAMES | RELATIVE_FRAMES

# --- MISSION_ACK results (MAV_MISSION_RESULT) --------------------------------------------
ACCEPTED = mav.MAV_MISSION_ACCEPTED                      # 0
ERROR = mav.MAV_MISSION_ERROR                            # 1
UNSUPPORTED_FRAME = mav.MAV_MISSION_UNSUPPORTED_FRAME    # 2
UNSUPPORTED = mav.MAV_MISSION_UNSUPPORTED                # 3
NO_SPACE = mav.MAV_MISSION_NO_SPACE                      # 4
INVALID = mav.MAV_MISSION_INVALID                        # 5
INVALID_PARAM1 = mav.MAV_MISSION_INVALID_PARAM1          # 6
INVALID_PARAM5_X = mav.MAV_MISSION_INVALID_PARAM5_X      # 10
INVALID_PARAM6_Y = mav.MAV_MISSION_INVALID_PARAM6_Y      # 11
INVALID_PARAM7 = mav.MAV_MISSION_INVALID_PARAM7          # 12
INVALID_SEQUENCE = mav.MAV_MISSION_INVALID_SEQUENCE      # 13
DENIED = mav.MAV_MISSION_DENIED                          # 14
OPERATION_CANCELLED = mav.MAV_MISSION_OPERATION_CANCELLED  # 15

# --- MISSION_CURRENT.mission_state (MISSION_STATE) ---------------------------------------
STATE_UNKNOWN = mav.MISSION_STATE_UNKNOWN                # 0
STATE_NO_MISSION = mav.MISSION_STATE_NO_MISSION          # 1
STATE_NOT_STARTED = mav.MISSION_STATE_NOT_STARTED        # 2
STATE_ACTIVE = mav.MISSION_STATE_ACTIVE                  # 3
STATE_PAUSED = mav.MISSION_STATE_PAUSED                  # 4
STATE_COMPLETE = mav.MISSION_STATE_COMPLETE              # 5

DEG_E7 = 1e7


@dataclass(frozen=True)
class MissionItem:
    """One mission item as MISSION_ITEM_INT carries it (pymavlink's field names)."""
    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int            # latitude, deg x 1e7 (global frames)
    y: int            # longitude, deg x 1e7
    z: float          # altitude, m (frame says above what)
    mission_type: int = MISSION_TYPE_MISSION

    @property
    def lat_deg(self) -> float:
        return self.x / DEG_E7

    @property
    def lon_deg(self) -> float:
        return self.y / DEG_E7

    @classmethod
    def from_msg(cls, msg) -> "MissionItem":
        """From a MISSION_ITEM_INT or a (float) MISSION_ITEM."""
        x, y = msg.x, msg.y
        if msg.get_type() == "MISSION_ITEM":
            x, y = int(round(x * DEG_E7)), int(round(y * DEG_E7))
        return cls(int(msg.seq), int(msg.frame), int(msg.command), int(msg.current),
                   int(msg.autocontinue), float(msg.param1), float(msg.param2),
                   float(msg.param3), float(msg.param4), int(x), int(y), float(msg.z),
                   int(getattr(msg, "mission_type", 0)))

    def to_msg(self, target_system: int, target_component: int, as_int: bool = True):
        """MISSION_ITEM_INT (or the float MISSION_ITEM) carrying this item."""
        if as_int:
            return mav.MAVLink_mission_item_int_message(
                target_system, target_component, self.seq, self.frame, self.command,
                self.current, self.autocontinue, self.param1, self.param2, self.param3,
                self.param4, self.x, self.y, self.z, self.mission_type)
        return mav.MAVLink_mission_item_message(
            target_system, target_component, self.seq, self.frame, self.command,
            self.current, self.autocontinue, self.param1, self.param2, self.param3,
            self.param4, self.x / DEG_E7, self.y / DEG_E7, self.z, self.mission_type)

    def astuple(self) -> tuple:
        return astuple(self)
