"""Mission files as a ground station writes them, read and checked before anything flies.

Two formats, told apart by their first bytes:

- QGroundControl's ``.plan`` (JSON): ``mission.items`` of ``SimpleItem`` tables
  ``{command, frame, params[7], autoContinue, doJumpId}`` (params 5-7 latitude,
  longitude, altitude) and ``mission.plannedHomePosition`` [lat, lon, alt AMSL].
  A DO_JUMP's param1 names the *doJumpId* of its target, as QGC writes it (QGC turns
  it into a sequence number when it uploads). ``ComplexItem`` (survey, corridor scan,
  structure scan) is refused: QGC expands those into waypoints itself, and so must
  whoever plans the mission (export the expanded legs as waypoints).
- ``QGC WPL 110`` (``.waypoints``, Mission Planner / MAVProxy), read by pymavlink's
  ``mavwp``: line 0 is home, a DO_JUMP's param1 is a line number.

A ``null`` in params 1-4 (QGC writes one for "default yaw") is sent as 0: fixed-wing
firmware ignores those yaw params, and the project never puts a NaN on a link.

What a vehicle is sent (``Mission.items``): ArduPilot's mission has home at seq 0 and the
file's items from seq 1 (ArduPlane overwrites item 0 with its own home, so a check-back
skips it); PX4's starts at seq 0 with the first real item. Jump targets are renumbered
to match.

Errors: ``ConfigError`` (the CLIs print it on one line and exit 2), naming the file, the
item (``item K (doJumpId J)`` in a plan, ``line N`` in a WPL file) and what was wrong.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import common as mav

from messages import mission as mm
from messages.config import ConfigError
from messages.mission import DEG_E7, MissionItem
from sitl.vehicle_logic import ARDUPILOT, FIRMWARES, PX4

C = mav
# Commands that need a position in params 5-7 (x, y, z).
POSITIONAL = frozenset({mm.NAV_WAYPOINT, mm.NAV_LOITER_UNLIM, mm.NAV_LOITER_TURNS,
                        mm.NAV_LOITER_TIME, mm.NAV_LAND})
# What each personality of this SITL flies in AUTO / Mission (sitl.mission_exec: the
# navigation commands of messages.mission, DO_JUMP, DO_CHANGE_SPEED, and DO_LAND_START,
# the landing sequence's marker). ArduPlane would store any other command and skip it
# in flight, PX4 refuse the upload: refusing it here says so before anything flies.
SUPPORTED_COMMANDS = {
    PX4: frozenset(mm.NAV_COMMANDS | {mm.DO_JUMP, mm.DO_CHANGE_SPEED, mm.DO_LAND_START}),
    ARDUPILOT: frozenset(mm.NAV_COMMANDS | {mm.DO_JUMP, mm.DO_CHANGE_SPEED, mm.DO_LAND_START}),
}
GLOBAL_FRAMES = mm.POSITION_FRAMES
# A command without a position (DO_*, RTL) ignores its frame; ground stations write
# MISSION (QGC) or a global one (Mission Planner).
NON_POSITIONAL_FRAMES = GLOBAL_FRAMES | {mm.FRAME_MISSION}
SPEED_UNCHANGED = (-1.0, -2.0)     # DO_CHANGE_SPEED param2: no change / back to default


def command_name(command: int) -> str:
    entry = mav.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else str(command)


def frame_name(frame: int) -> str:
    entry = mav.enums["MAV_FRAME"].get(frame)
    return entry.name if entry is not None else str(frame)


@dataclass(frozen=True)
class MissionStep:
    """One item of the file, before it is numbered for a firmware."""
    where: str                   # "item 3 (doJumpId 3)" / "line 4", for errors
    command: int
    frame: int
    params: tuple[float, float, float, float]
    lat_deg: float
    lon_deg: float
    alt_m: float
    autocontinue: bool = True
    jump_to: int | None = None   # DO_JUMP: index of its target among the steps


@dataclass(frozen=True)
class Mission:
    path: Path
    steps: tuple[MissionStep, ...]
    home: tuple[float, float, float] | None = None    # lat, lon (deg), alt AMSL (m)

    def items(self, firmware: str, home: tuple[float, float, float] | None = None
              ) -> list[MissionItem]:
        """The items a vehicle of ``firmware`` is sent, numbered from seq 0. ``home``
        (lat, lon, alt AMSL) is ArduPilot's item 0; by default the file's own."""
        first = 1 if firmware == ARDUPILOT else 0
        out: list[MissionItem] = []
        if firmware == ARDUPILOT:
            lat, lon, alt = home or self.home or (0.0, 0.0, 0.0)
            out.append(MissionItem(0, C.MAV_FRAME_GLOBAL, C.MAV_CMD_NAV_WAYPOINT, 0, 1,
                                   0.0, 0.0, 0.0, 0.0, _e7(lat), _e7(lon), float(alt)))
        for k, s in enumerate(self.steps):
            p1, p2, p3, p4 = s.params
            if s.jump_to is not None:
                p1 = float(s.jump_to + first)
            out.append(MissionItem(k + first, s.frame, s.command, 1 if k == 0 else 0,
                                   int(s.autocontinue), p1, p2, p3, p4, _e7(s.lat_deg),
                                   _e7(s.lon_deg), s.alt_m))
        return out


def _e7(deg: float) -> int:
    return int(round(deg * DEG_E7))


def load_mission(path: str | Path, firmware: str) -> Mission:
    """Read and check ``path`` for a vehicle of ``firmware`` ("px4" | "ardupilot")."""
    path = Path(path)
    if firmware not in FIRMWARES:
        raise ValueError(f"firmware {firmware!r}")
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such mission file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: cannot read the mission file ({e})") from None
    head = text.lstrip()[:16]
    if head.startswith("QGC WPL"):
        mission = _read_wpl(path, head)
    elif head.startswith("{"):
        mission = _read_plan(path, text)
    else:
        raise ConfigError(f"{path}: not a mission file: expected a QGroundControl .plan "
                          "(JSON) or a 'QGC WPL 110' waypoint file")
    _check(mission, firmware)
    return mission


# ------------------------------------------------------------------------------ .plan

def _read_plan(path: Path, text: str) -> Mission:
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise ConfigError(f"{path}: not valid JSON: {e}") from None
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise ConfigError(f"{path}: fileType = {doc.get('fileType') if isinstance(doc, dict) else doc!r}:"
                          " expected 'Plan' (a QGroundControl .plan)")
    mission = doc.get("mission")
    if not isinstance(mission, dict):
        mission = {}
    items = mission.get("items")
    if not isinstance(items, list) or not items:
        raise ConfigError(f"{path}: mission.items: missing or empty (expected a list of "
                          "mission items)")
    home = None
    if "plannedHomePosition" in mission:
        hp = mission["plannedHomePosition"]
        if not (isinstance(hp, list) and len(hp) == 3 and all(_finite(v) for v in hp)):
            raise ConfigError(f"{path}: mission.plannedHomePosition = {hp!r}: expected "
                              "[lat, lon, alt] finite numbers")
        home = (float(hp[0]), float(hp[1]), float(hp[2]))
        _check_lat_lon(f"{path}: mission.plannedHomePosition", home[0], home[1])
    raw_steps = []
    jump_ids: dict[int, int] = {}
    for k, item in enumerate(items):
        where = f"item {k + 1}"
        if not isinstance(item, dict):
            raise ConfigError(f"{path}: mission {where} = {item!r}: expected a table")
        jid = item.get("doJumpId")
        if jid is not None:
            if not _integer(jid):
                raise ConfigError(f"{path}: mission {where}.doJumpId = {jid!r}: expected an integer")
            where = f"item {k + 1} (doJumpId {jid})"
            if jid in jump_ids:
                raise ConfigError(f"{path}: mission {where}: doJumpId {jid} is used by item "
                                  f"{jump_ids[jid] + 1} too")
            jump_ids[jid] = k
        kind = item.get("type")
        if kind == "ComplexItem":
            raise ConfigError(f"{path}: mission {where}: ComplexItem "
                              f"{item.get('complexItemType', '?')!r} is not supported: plan its "
                              "legs as waypoints (SimpleItem)")
        if kind != "SimpleItem":
            raise ConfigError(f"{path}: mission {where}.type = {kind!r}: expected 'SimpleItem'")
        for key in ("command", "frame", "params", "autoContinue"):
            if key not in item:
                raise ConfigError(f"{path}: mission {where}.{key}: missing")
        command, frame, params = item["command"], item["frame"], item["params"]
        for key, v in (("command", command), ("frame", frame)):
            if not _integer(v):
                raise ConfigError(f"{path}: mission {where}.{key} = {v!r}: expected an integer")
        if not isinstance(item["autoContinue"], bool):
            raise ConfigError(f"{path}: mission {where}.autoContinue = {item['autoContinue']!r}: "
                              "expected true or false")
        if not isinstance(params, list) or len(params) != 7:
            raise ConfigError(f"{path}: mission {where}.params = {params!r}: expected 7 numbers")
        for n, v in enumerate(params):
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))):
                raise ConfigError(f"{path}: mission {where}.param{n + 1} = {v!r}: expected a number")
            if v is not None and not _finite(v):
                raise ConfigError(f"{path}: mission {where}.param{n + 1} = {v!r}: "
                                  "expected a finite number (NaN/Infinity)")
        if command in POSITIONAL:
            for n, name in ((4, "latitude"), (5, "longitude"), (6, "altitude")):
                if params[n] is None:
                    raise ConfigError(f"{path}: mission {where} ({command_name(command)}): "
                                      f"param{n + 1} ({name}) missing (null)")
        p = tuple(0.0 if v is None else float(v) for v in params)
        raw_steps.append((where, int(command), int(frame), p, item["autoContinue"]))
    steps = []
    for where, command, frame, p, auto in raw_steps:
        jump_to = None
        if command == C.MAV_CMD_DO_JUMP:
            target = p[0]
            if not float(target).is_integer() or int(target) not in jump_ids:
                raise ConfigError(f"{path}: mission {where} (MAV_CMD_DO_JUMP): param1 = "
                                  f"{target:g}: expected the doJumpId of an item of this "
                                  f"mission ({', '.join(map(str, sorted(jump_ids))) or 'none'})")
            jump_to = jump_ids[int(target)]
        steps.append(MissionStep(where, command, frame, (p[0], p[1], p[2], p[3]),
                                 p[4], p[5], p[6], auto, jump_to))
    return Mission(path, tuple(steps), home)


# ------------------------------------------------------------------------------- WPL

def _read_wpl(path: Path, head: str) -> Mission:
    if not head.startswith("QGC WPL 110"):
        raise ConfigError(f"{path}: {head.splitlines()[0]!r}: expected the 'QGC WPL 110' format")
    # Here, not at the top: mavwp brings mavutil and every MAVLink 1 dialect (40 ms), which
    # a .plan or a scenario without a mission never needs.
    from pymavlink import mavwp

    loader = mavwp.MAVWPLoader()
    try:
        loader.load(str(path))
    except (mavwp.MAVWPError, ValueError) as e:
        line = _bad_wpl_line(path)
        raise ConfigError(f"{path}: {line or 'a line'}: {e} (expected 12 numbers: seq current "
                          "frame command p1 p2 p3 p4 lat lon alt autocontinue)") from None
    wps = [loader.wp(k) for k in range(loader.count())]
    if len(wps) < 2:
        raise ConfigError(f"{path}: no mission items after the home line (line 0)")
    home_wp, rest = wps[0], wps[1:]
    home = (float(home_wp.x), float(home_wp.y), float(home_wp.z))
    if not all(map(math.isfinite, home)):
        raise ConfigError(f"{path}: line 0 (home) = {home!r}: expected finite lat, lon, alt")
    _check_lat_lon(f"{path}: line 0 (home)", home[0], home[1])
    steps = []
    for k, w in enumerate(rest, start=1):
        where = f"line {k}"
        values = (w.param1, w.param2, w.param3, w.param4, w.x, w.y, w.z)
        for n, v in enumerate(values):
            if not math.isfinite(v):
                raise ConfigError(f"{path}: {where}: value {n + 5} = {v!r}: expected a finite "
                                  "number (NaN/Infinity)")
        jump_to = None
        if w.command == C.MAV_CMD_DO_JUMP:
            target = w.param1
            if not float(target).is_integer() or not 1 <= int(target) <= len(rest):
                raise ConfigError(f"{path}: {where} (MAV_CMD_DO_JUMP): p1 = {target:g}: expected "
                                  f"the line of a mission item (1..{len(rest)})")
            jump_to = int(target) - 1
        steps.append(MissionStep(where, int(w.command), int(w.frame),
                                 (float(w.param1), float(w.param2), float(w.param3),
                                  float(w.param4)),
                                 float(w.x), float(w.y), float(w.z), bool(w.autocontinue), jump_to))
    return Mission(path, tuple(steps), home)


def _bad_wpl_line(path: Path) -> str | None:
    """The first line mavwp could not read, named as the errors name items."""
    lines = [ln.strip() for ln in path.read_text(encoding="utf-8").splitlines()[1:]]
    k = 0
    for ln in lines:
        if not ln or ln.startswith("#"):
            continue
        a = ln.split()
        try:
            [int(v) for v in (a[0], a[1], a[2], a[3], a[11])]
            [float(v) for v in a[4:11]]
            ok = len(a) == 12
        except (ValueError, IndexError):
            ok = False
        if not ok:
            return f"line {k}" if k else "line 0 (home)"
        k += 1
    return None


# --------------------------------------------------------------------------- checks

def _check(mission: Mission, firmware: str) -> None:
    path = mission.path
    supported = SUPPORTED_COMMANDS[firmware]
    names = ", ".join(sorted(command_name(c) for c in supported))
    for s in mission.steps:
        what = f"{path}: mission {s.where}" if not s.where.startswith("line") else f"{path}: {s.where}"
        if s.command not in supported:
            raise ConfigError(f"{what}: command {command_name(s.command)} is not flown by a "
                              f"{firmware} vehicle here (expected one of {names})")
        cname = command_name(s.command)
        if s.command in POSITIONAL:
            if s.frame not in GLOBAL_FRAMES:
                raise ConfigError(f"{what} ({cname}): frame {frame_name(s.frame)}: expected one "
                                  "of MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_RELATIVE_ALT (or their "
                                  "_INT forms)")
            _check_lat_lon(f"{what} ({cname})", s.lat_deg, s.lon_deg)
        elif s.frame not in NON_POSITIONAL_FRAMES:
            raise ConfigError(f"{what} ({cname}): frame {frame_name(s.frame)}: expected "
                              "MAV_FRAME_MISSION or a global frame")
        else:      # a position the command may use (TAKEOFF's), or zeros: in range either way
            _check_lat_lon(f"{what} ({cname})", s.lat_deg, s.lon_deg)
        if s.command == C.MAV_CMD_DO_CHANGE_SPEED:
            speed = s.params[1]
            if speed not in SPEED_UNCHANGED and not 0.0 < speed <= 100.0:
                raise ConfigError(f"{what} ({cname}): param2 (speed) = {speed:g}: expected "
                                  "0 < speed <= 100 m/s, or -1 (unchanged)")
        if s.command == C.MAV_CMD_DO_JUMP:
            repeat = s.params[1]
            if not float(repeat).is_integer() or repeat < -1:
                raise ConfigError(f"{what} ({cname}): param2 (repeat) = {repeat:g}: expected an "
                                  "integer >= 0 (-1: for ever)")
        if s.command == C.MAV_CMD_NAV_LOITER_TURNS and not s.params[0] > 0:
            raise ConfigError(f"{what} ({cname}): param1 (turns) = {s.params[0]:g}: expected > 0")
        if s.command == C.MAV_CMD_NAV_LOITER_TIME and not s.params[0] >= 0:
            raise ConfigError(f"{what} ({cname}): param1 (time) = {s.params[0]:g} s: expected >= 0")
    if not any(s.command in POSITIONAL for s in mission.steps):
        raise ConfigError(f"{path}: no waypoint or loiter item: expected a mission to fly")


def _check_lat_lon(what: str, lat: float, lon: float) -> None:
    if not -90.0 <= lat <= 90.0:
        raise ConfigError(f"{what}: latitude {lat!r}: expected -90..90 degrees")
    if not -180.0 <= lon <= 180.0:
        raise ConfigError(f"{what}: longitude {lon!r}: expected -180..180 degrees")


def _finite(v) -> bool:
    return (not isinstance(v, bool) and isinstance(v, (int, float))
            and math.isfinite(v))


def _integer(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)
