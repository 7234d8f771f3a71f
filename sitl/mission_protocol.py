"""The MAVLink mission microservice of one vehicle, as ArduPlane or PX4 runs it.

A pure state machine: ``handle(msg, now_s)`` takes a decoded mission message already
addressed to this vehicle and returns the messages to send back (to the sender; a
STATUSTEXT goes to every link); ``poll(now_s)`` runs the timers (re-requests, upload
timeout) and returns what they send, to the upload partner. No sockets or clocks: the
endpoint and the lockstep runner feed it, on simulated time.

What each personality does (docs/references.md, "Missions"; ArduPilot
libraries/GCS_MAVLink/MissionItemProtocol.cpp, PX4 src/modules/mavlink/mavlink_mission.cpp):

ArduPlane
- Item 0 is home: a download always has it (the vehicle's home, MAV_FRAME_GLOBAL), an
  upload's item 0 is taken but home stays the vehicle's. Execution starts at 1;
  MISSION_CURRENT.total is the count less home.
- Upload: MISSION_COUNT truncates the stored mission at once (not atomic), each item is
  asked for with MISSION_REQUEST (float) and either item kind is taken; a request is
  repeated after 1 s without an item, and 8 s without one cancels the upload
  (MISSION_ACK OPERATION_CANCELLED). A wrong seq is answered INVALID_SEQUENCE and the
  upload goes on; an item from another sysid/compid DENIED; a MISSION_COUNT from another
  peer mid-upload DENIED, from the same peer restarts. "Flight plan received" on success.
- Unknown commands are stored (and skipped in flight); a position item needs a global
  frame (UNSUPPORTED_FRAME otherwise) and a valid latitude/longitude (INVALID_PARAM5_X,
  INVALID_PARAM6_Y).
- MISSION_REQUEST_LIST / MISSION_REQUEST(_INT) during an upload: DENIED.

PX4
- No home item: seq 0 is the first real item. Items are asked for with
  MISSION_REQUEST_INT (float MISSION_REQUEST once the peer sent a float item), repeated
  every 250 ms; 5 s of silence ends the transfer with "Operation timeout" and no ACK.
- Atomic: the upload fills a second buffer, swapped in only once complete, so a failed
  upload keeps the old mission. opaque_id = CRC32 of the items (PX4's
  crc32_for_mission_item) in the final ACK, MISSION_COUNT and MISSION_CURRENT.mission_id.
- An item with an unexpected seq is ignored (the request is repeated); an unsupported
  command or frame ends the upload with UNSUPPORTED / UNSUPPORTED_FRAME; COUNT while
  busy (or from another peer) ERROR.
- MISSION_CURRENT.total is UINT16_MAX with no mission.

Fence (mission type 1) and rally (type 2) lists go through the same transfers, each
list kept, served and cleared on its own (docs/references.md, "Geofence and rally"):
- ArduPlane (MissionItemProtocol_Fence / _Rally): no home item. A fence upload fills a
  buffer checked whole once complete (AC_PolyFence_loader::validate_fence): a bad one is
  answered ERROR after its reason and "Fence validation failed", the old fence kept. A
  rally upload is not atomic (COUNT truncates), "Rally points received" at the end.
  Timeouts also say "Fence upload timeout" / "Rally upload timeout".
- PX4: atomic as the mission; opaque_id = CRC32 of the points (crc32_for_fence_point's
  layout), echoed in MISSION_CURRENT.fence_id / rally_points_id. A polygon vertex with
  fewer than 3 vertices ends the upload ERROR ("Unable to write fence point to storage").
- Items are checked as each firmware converts them (sitl.geofence.fence_item_result,
  rally_item_result).
MISSION_CLEAR_ALL clears the list of its type (255: all three) (ACK ACCEPTED, ERROR
mid-upload as ArduPilot; PX4 ignores it while busy).

Over 500 lines: the three lists share one transfer state machine (one upload at a time,
its timers and partner), which is what the firmwares' own code shares too.
"""
from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass, replace
from typing import Any

from pymavlink.dialects.v20 import common as mav

from messages import mission as mi
from messages.mission import MissionItem
from sitl import geofence

ARDUPILOT_RETRY_S = 1.0
ARDUPILOT_UPLOAD_TIMEOUT_S = 8.0
PX4_RETRY_S = 0.25
PX4_TIMEOUT_S = 5.0
MAX_ITEMS = 724            # ArduPilot's mission storage on a typical board; PX4 allows more
UINT16_MAX = 0xFFFF
# Commands this SITL flies (or skips in flight, for ArduPlane); PX4 refuses others.
PX4_SUPPORTED = frozenset(mi.NAV_COMMANDS | {mi.DO_JUMP, mi.DO_CHANGE_SPEED, mi.DO_LAND_START})
TYPES = (mi.MISSION_TYPE_MISSION, mi.MISSION_TYPE_FENCE, mi.MISSION_TYPE_RALLY)
_TYPE_WORD = {mi.MISSION_TYPE_FENCE: "Fence", mi.MISSION_TYPE_RALLY: "Rally"}


@dataclass
class Transfer:
    partner: tuple[int, int]       # sysid, compid
    count: int
    next_seq: int
    last_recv_s: float
    last_request_s: float
    items: list[MissionItem]       # PX4 (and ArduPlane's fence): the inactive buffer
    mission_type: int = mi.MISSION_TYPE_MISSION


def px4_crc32(items: list[MissionItem], int_mode: bool = True) -> int:
    """PX4's crc32_for_mission_item over the items, chained: a packed struct of frame
    (u8), command (u16), autocontinue (u8) and params 1-4, x, y, z as float (x, y are
    the int32s' bits in int mode), through PX4's crc32part (no pre/post inversion)."""
    crc = 0
    for it in items:
        if int_mode:
            raw = struct.pack("<BHB4fiif", it.frame, it.command, it.autocontinue, it.param1,
                              it.param2, it.param3, it.param4, it.x, it.y, it.z)
        else:
            raw = struct.pack("<BHB7f", it.frame, it.command, it.autocontinue, it.param1,
                              it.param2, it.param3, it.param4, it.lat_deg, it.lon_deg, it.z)
        crc = ~zlib.crc32(raw, ~crc & 0xFFFFFFFF) & 0xFFFFFFFF
    return crc


def px4_point_crc32(items: list[MissionItem]) -> int:
    """PX4's crc32_for_fence_point chained over a fence (or rally) list: frame, command,
    autocontinue 0, params 1-4 zero, latitude and longitude as float degrees, altitude."""
    crc = 0
    for it in items:
        raw = struct.pack("<BHB7f", it.frame, it.command, 0, 0.0, 0.0, 0.0, 0.0,
                          it.lat_deg, it.lon_deg, it.z)
        crc = ~zlib.crc32(raw, ~crc & 0xFFFFFFFF) & 0xFFFFFFFF
    return crc


class _Ext:
    """Extension fields the bundled pymavlink lacks (MISSION_CURRENT.mission_id, the
    opaque_id of MISSION_COUNT and MISSION_ACK): packed after its fields, which a reader
    without them truncates (MAVLink 2 extensions)."""
    fmt = ""
    extra: tuple = ()

    def _wire(self) -> tuple:
        raise NotImplementedError

    def pack(self, mav_, force_mavlink1=False):
        msg: Any = self                  # a pymavlink message (the subclasses' other base)
        return msg._pack(mav_, msg.crc_extra, struct.pack(self.fmt, *self._wire()),
                         force_mavlink1=force_mavlink1)


class MissionCurrent(_Ext, mav.MAVLink_mission_current_message):
    fmt = "<HHBBIII"

    def __init__(self, seq, total, mission_state, mission_mode, mission_id=0, fence_id=0,
                 rally_points_id=0):
        super().__init__(seq, total, mission_state, mission_mode)
        self.mission_id, self.fence_id, self.rally_points_id = mission_id, fence_id, rally_points_id

    def _wire(self):
        return (self.seq, self.total, self.mission_state, self.mission_mode, self.mission_id,
                self.fence_id, self.rally_points_id)


class MissionCount(_Ext, mav.MAVLink_mission_count_message):
    fmt = "<HBBBI"

    def __init__(self, target_system, target_component, count, mission_type, opaque_id=0):
        super().__init__(target_system, target_component, count, mission_type)
        self.opaque_id = opaque_id

    def _wire(self):
        return (self.count, self.target_system, self.target_component, self.mission_type,
                self.opaque_id)


class MissionAck(_Ext, mav.MAVLink_mission_ack_message):
    fmt = "<BBBBI"

    def __init__(self, target_system, target_component, type, mission_type, opaque_id=0):  # noqa: A002
        super().__init__(target_system, target_component, type, mission_type)
        self.opaque_id = opaque_id

    def _wire(self):
        return (self.target_system, self.target_component, self.type, self.mission_type,
                self.opaque_id)


def statustext(text: str, severity=mav.MAV_SEVERITY_INFO):
    return mav.MAVLink_statustext_message(severity, text.encode()[:50])


_POSITION_COMMANDS = mi.NAV_COMMANDS - {mi.NAV_RETURN_TO_LAUNCH}


class MissionProtocol:
    """One vehicle's mission (type 0) and its transfers, for ``firmware`` "px4" or
    "ardupilot". ``home()`` gives the vehicle's home as (lat_deg, lon_deg, alt_amsl_m),
    read when item 0 is downloaded from an ArduPlane."""

    def __init__(self, firmware: str, sysid: int, compid: int, home):
        self.firmware, self.sysid, self.compid, self.home = firmware, sysid, compid, home
        self.ardupilot = firmware == "ardupilot"
        # ArduPlane keeps a home slot at 0 (its content is served from ``home``).
        self.items: list[MissionItem] = [self._home_item()] if self.ardupilot else []
        self.current_seq = 1 if self.ardupilot else 0
        self.mission_id = 0
        self.version = 0               # bumped whenever the stored mission changes
        # The fence and rally lists, their versions (bumped on any change) and PX4's ids.
        self.lists: dict[int, list[MissionItem]] = {mi.MISSION_TYPE_FENCE: [],
                                                    mi.MISSION_TYPE_RALLY: []}
        self.list_version = {mi.MISSION_TYPE_FENCE: 0, mi.MISSION_TYPE_RALLY: 0}
        self.list_id = {mi.MISSION_TYPE_FENCE: 0, mi.MISSION_TYPE_RALLY: 0}
        self.upload: Transfer | None = None
        self.download: tuple[int, int] | None = None     # PX4: the partner of SENDLIST
        self.download_type = mi.MISSION_TYPE_MISSION
        self.int_mode = True
        self.counters: dict[str, int] = {}
        # (mission_state, mission_mode) for MISSION_CURRENT: the executor's to say.
        self.status = lambda: (mi.STATE_NOT_STARTED if self.mission else mi.STATE_NO_MISSION, 0)

    # -- what the rest of the vehicle reads -------------------------------------------
    @property
    def first_seq(self) -> int:
        return 1 if self.ardupilot else 0

    @property
    def mission(self) -> list[MissionItem]:
        """The items flown (ArduPlane's home slot left out), seq as stored."""
        return self.items[self.first_seq:]

    @property
    def count(self) -> int:
        return len(self.items)

    def total(self) -> int:
        """MISSION_CURRENT.total: the count less home (ArduPlane), UINT16_MAX with no
        mission (PX4)."""
        if self.ardupilot:
            return max(self.count - 1, 0)
        return self.count if self.count else UINT16_MAX

    def set_current(self, seq: int) -> bool:
        """Make ``seq`` the current item; False (nothing changed) if it isn't one.
        ArduPlane's 0 (home) means the first item."""
        if self.ardupilot and seq == 0:
            seq = 1
        if not self.first_seq <= seq < self.count:
            return False
        self.current_seq = seq
        self.version += 1
        return True

    def load(self, items: list[MissionItem]) -> None:
        """Replace the mission in one go (lockstep, tests): ``items`` as an upload would
        carry them (ArduPlane's with item 0 = home)."""
        self._store([replace(it, seq=k) for k, it in enumerate(items)])

    def load_list(self, mission_type: int, items: list[MissionItem]) -> None:
        """Replace the fence (1) or rally (2) list in one go (lockstep, tests), as a
        completed upload would leave it."""
        self._store_list(mission_type, items)

    @property
    def fence(self) -> list[MissionItem]:
        return self.lists[mi.MISSION_TYPE_FENCE]

    @property
    def rally(self) -> list[MissionItem]:
        return self.lists[mi.MISSION_TYPE_RALLY]

    def mission_current(self) -> MissionCurrent:
        state, mode = self.status()
        return MissionCurrent(self.current_seq if self.count else 0, self.total(), state, mode,
                              self.mission_id, self.list_id[mi.MISSION_TYPE_FENCE],
                              self.list_id[mi.MISSION_TYPE_RALLY])

    # -- helpers ------------------------------------------------------------------------
    def _home_item(self) -> MissionItem:
        lat, lon, alt = self.home()
        return MissionItem(0, mi.FRAME_GLOBAL, mi.NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0,
                           int(round(lat * 1e7)), int(round(lon * 1e7)), float(alt))

    def _ack(self, to: tuple[int, int], result: int, mission_type: int = 0,
             opaque_id: int = 0) -> MissionAck:
        self.counters[f"ack_{result}"] = self.counters.get(f"ack_{result}", 0) + 1
        return MissionAck(to[0], to[1], result, mission_type, opaque_id)

    def _store_list(self, mtype: int, items: list[MissionItem]) -> None:
        """A fence or rally list in place, numbered from 0 and typed."""
        self.lists[mtype] = [replace(it, seq=k, current=0, mission_type=mtype)
                             for k, it in enumerate(items)]
        self.list_id[mtype] = 0 if self.ardupilot else px4_point_crc32(self.lists[mtype])
        self.list_version[mtype] += 1

    def _stored(self, mtype: int) -> list[MissionItem]:
        return self.items if mtype == mi.MISSION_TYPE_MISSION else self.lists[mtype]

    def _store(self, items: list[MissionItem]) -> None:
        if self.ardupilot:
            items = [self._home_item()] + list(items[1:]) if items else [self._home_item()]
        self.items = list(items)
        self.mission_id = px4_crc32(self.items) if not self.ardupilot else 0
        cur = [it.seq for it in self.items if it.current == 1 and it.seq >= self.first_seq]
        if not self.ardupilot:
            self.current_seq = cur[0] if cur else 0
        elif not self.first_seq <= self.current_seq < len(self.items):
            self.current_seq = 1
        self.version += 1

    def _request(self, t: Transfer):
        to = t.partner
        if self.ardupilot or not self.int_mode:
            return mav.MAVLink_mission_request_message(to[0], to[1], t.next_seq, t.mission_type)
        return mav.MAVLink_mission_request_int_message(to[0], to[1], t.next_seq, t.mission_type)

    def _check_typed(self, it: MissionItem, mtype: int) -> int:
        if mtype == mi.MISSION_TYPE_FENCE:
            return geofence.fence_item_result(it, self.ardupilot)
        if mtype == mi.MISSION_TYPE_RALLY:
            return geofence.rally_item_result(it, self.ardupilot)
        return self._check_item(it)

    def _check_item(self, it: MissionItem) -> int:
        """The MAV_MISSION_RESULT a firmware gives an item it parses."""
        positional = it.command in _POSITION_COMMANDS
        if positional and not math.isfinite(it.z):
            return mav.MAV_MISSION_INVALID_PARAM7
        if self.ardupilot:
            if positional or it.frame in mi.POSITION_FRAMES:
                if it.frame not in mi.POSITION_FRAMES | {mi.FRAME_MISSION} and positional:
                    return mi.UNSUPPORTED_FRAME
                if positional and abs(it.x) > 90 * 1e7:
                    return mav.MAV_MISSION_INVALID_PARAM5_X
                if positional and abs(it.y) > 180 * 1e7:
                    return mav.MAV_MISSION_INVALID_PARAM6_Y
            return mi.ACCEPTED
        if it.command not in PX4_SUPPORTED:
            return mi.UNSUPPORTED
        if positional and it.frame not in mi.POSITION_FRAMES:
            return mi.UNSUPPORTED_FRAME
        # NaN params mean "unchanged" (MAVSDK sends a NaN yaw): taken.
        return mi.ACCEPTED

    # -- the state machine ----------------------------------------------------------------
    def handle(self, msg, now_s: float) -> list:
        """A mission message addressed to us (target already checked by the caller)."""
        t = msg.get_type()
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        mtype = int(getattr(msg, "mission_type", 0))
        if t == "MISSION_COUNT":
            return self._count(msg, peer, mtype, now_s)
        if t in ("MISSION_ITEM", "MISSION_ITEM_INT"):
            return self._item(msg, peer, mtype, now_s)
        if t == "MISSION_REQUEST_LIST":
            return self._request_list(peer, mtype)
        if t in ("MISSION_REQUEST", "MISSION_REQUEST_INT"):
            return self._serve(msg, peer, mtype, t == "MISSION_REQUEST_INT")
        if t == "MISSION_CLEAR_ALL":
            return self._clear(peer, mtype)
        if t == "MISSION_SET_CURRENT":
            return self._set_current_msg(msg.seq)
        if t == "MISSION_ACK":
            if self.download == peer:
                self.download = None
            return []
        return []

    def poll(self, now_s: float) -> list:
        """Timers: re-request the awaited item, give up on a silent upload."""
        u = self.upload
        if u is None:
            return []
        timeout = ARDUPILOT_UPLOAD_TIMEOUT_S if self.ardupilot else PX4_TIMEOUT_S
        if now_s - u.last_recv_s > timeout:
            self.upload = None
            self.counters["upload_timeouts"] = self.counters.get("upload_timeouts", 0) + 1
            if self.ardupilot:
                out = [self._ack(u.partner, mi.OPERATION_CANCELLED, u.mission_type)]
                if u.mission_type in _TYPE_WORD:
                    out.append(statustext(f"{_TYPE_WORD[u.mission_type]} upload timeout",
                                          mav.MAV_SEVERITY_WARNING))
                return out
            return [statustext("Operation timeout", mav.MAV_SEVERITY_CRITICAL)]
        retry = ARDUPILOT_RETRY_S if self.ardupilot else PX4_RETRY_S
        if now_s - u.last_request_s > retry:
            u.last_request_s = now_s
            self.counters["re_requests"] = self.counters.get("re_requests", 0) + 1
            return [self._request(u)]
        return []

    def _count(self, msg, peer, mtype, now_s) -> list:
        if mtype not in TYPES:
            return [self._ack(peer, mi.UNSUPPORTED, mtype)]
        n = int(msg.count)
        u = self.upload
        if u is not None and u.partner != peer:
            return [self._ack(peer, mi.DENIED if self.ardupilot else mi.ERROR, mtype)]
        if u is not None and not self.ardupilot and u.next_seq > 0:
            return [statustext("WPM: REJ. CMD: Busy", mav.MAV_SEVERITY_CRITICAL),
                    self._ack(peer, mi.ERROR, mtype)]
        if n > MAX_ITEMS:
            out = [self._ack(peer, mi.NO_SPACE, mtype)]
            if self.ardupilot:
                out.append(statustext(f"Only {MAX_ITEMS} items are supported",
                                      mav.MAV_SEVERITY_WARNING))
            return out
        if n == 0:
            self.upload = None
            if mtype == mi.MISSION_TYPE_MISSION:
                self._store([])
            else:
                self._store_list(mtype, [])
            return [self._ack(peer, mi.ACCEPTED, mtype)]
        if self.ardupilot and mtype == mi.MISSION_TYPE_MISSION:
            self.items = self.items[:n]          # truncated at once: not atomic
            self.version += 1
        elif self.ardupilot and mtype == mi.MISSION_TYPE_RALLY:
            self._store_list(mtype, self.rally[:n])   # AP_Rally::truncate, as the mission
        self.upload = Transfer(peer, n, 0, now_s, now_s, [], mtype)
        return [self._request(self.upload)]

    def _item(self, msg, peer, mtype, now_s) -> list:
        u = self.upload
        if self.ardupilot:
            if u is None or mtype != u.mission_type:
                return [self._ack(peer, mi.ERROR, mtype)]
            if msg.seq != u.next_seq:
                return [self._ack(peer, mi.INVALID_SEQUENCE, mtype)]
            if peer != u.partner:
                return [self._ack(peer, mi.DENIED, mtype)]
        else:
            if u is None:
                return [statustext("IGN MISSION_ITEM: No transfer", mav.MAV_SEVERITY_CRITICAL),
                        self._ack(peer, mi.ERROR, mtype)]
            if peer != u.partner:
                return [statustext("REJ. MIS ITEM: partner id mismatch",
                                   mav.MAV_SEVERITY_CRITICAL)]
            if mtype != u.mission_type:
                return [self._ack(peer, mi.ERROR, mtype)]
            if msg.seq != u.next_seq:
                return []                    # ignored; the request is repeated
            self.int_mode = msg.get_type() == "MISSION_ITEM_INT"
        item = MissionItem.from_msg(msg)
        result = self._check_typed(item, mtype)
        if result != mi.ACCEPTED:
            self.upload = None
            out = [self._ack(peer, result, mtype)]
            if not self.ardupilot:
                text = ("Unable to write fence point to storage" if mtype == mi.MISSION_TYPE_FENCE
                        and result == mi.ERROR else "IGN MISSION_ITEM: Invalid item")
                out.insert(0, statustext(text, mav.MAV_SEVERITY_CRITICAL))
            return out
        u.last_recv_s = now_s
        u.last_request_s = now_s
        if self.ardupilot and mtype == mi.MISSION_TYPE_MISSION:
            if item.seq < len(self.items):
                self.items[item.seq] = item if item.seq > 0 else self._home_item()
            else:
                self.items.append(item)
            self.version += 1
        elif self.ardupilot and mtype == mi.MISSION_TYPE_RALLY:
            rally = list(self.rally)
            rally[item.seq:item.seq + 1] = [item]
            self._store_list(mtype, rally)
        else:
            u.items.append(item)
        u.next_seq += 1
        if u.next_seq < u.count:
            return [self._request(u)]
        self.upload = None
        self.counters["uploads"] = self.counters.get("uploads", 0) + 1
        if mtype != mi.MISSION_TYPE_MISSION:
            return self._list_complete(peer, mtype, u.items)
        if self.ardupilot:
            self._store(self.items)
            return [self._ack(peer, mi.ACCEPTED),
                    statustext("Flight plan received")]
        self._store(u.items)
        return [self._ack(peer, mi.ACCEPTED, 0, self.mission_id)]

    def _list_complete(self, peer, mtype: int, items: list[MissionItem]) -> list:
        """The last fence or rally item arrived: store the list (ArduPlane checks a fence
        whole first)."""
        if not self.ardupilot:
            self._store_list(mtype, items)
            return [self._ack(peer, mi.ACCEPTED, mtype, self.list_id[mtype])]
        if mtype == mi.MISSION_TYPE_RALLY:
            return [self._ack(peer, mi.ACCEPTED, mtype), statustext("Rally points received")]
        refusal = geofence.ardupilot_fence_refusal(items)
        if refusal is not None:
            return [statustext(refusal, mav.MAV_SEVERITY_WARNING),
                    statustext("Fence validation failed", mav.MAV_SEVERITY_WARNING),
                    self._ack(peer, mi.ERROR, mtype)]
        # ArduPlane's storage keeps a fence item's type, count or radius and position.
        self._store_list(mtype, [replace(it, frame=mi.FRAME_GLOBAL, autocontinue=0, param2=0.0,
                                         param3=0.0, param4=0.0, z=0.0) for it in items])
        return [self._ack(peer, mi.ACCEPTED, mtype)]

    def _request_list(self, peer, mtype) -> list:
        if mtype not in TYPES:
            return [self._ack(peer, mi.UNSUPPORTED, mtype)]
        if self.upload is not None:
            if self.ardupilot:
                return [self._ack(peer, mi.DENIED, mtype)]
            return [statustext("Mission download request ignored, already active")]
        if mtype != mi.MISSION_TYPE_MISSION:
            n = len(self.lists[mtype])
            if not self.ardupilot:
                self.download, self.download_type = peer, mtype
            return [MissionCount(peer[0], peer[1], n, mtype, self.list_id[mtype])]
        if self.ardupilot:
            self.items[0] = self._home_item()
            return [MissionCount(peer[0], peer[1], self.count, 0)]
        self.download, self.download_type = peer, mtype
        return [MissionCount(peer[0], peer[1], self.count, 0, self.mission_id)]

    def _serve(self, msg, peer, mtype, as_int: bool) -> list:
        if mtype not in TYPES:
            return [self._ack(peer, mi.INVALID_SEQUENCE if self.ardupilot else mi.ERROR, mtype)]
        if self.upload is not None:
            if self.ardupilot:
                return [self._ack(peer, mi.DENIED, mtype)]
            return [statustext("WPM: REJ. CMD: Busy", mav.MAV_SEVERITY_CRITICAL)]
        seq = int(msg.seq)
        if not self.ardupilot and (self.download is None or mtype != self.download_type):
            return []                    # PX4 ignores a request outside a transfer
        stored = self._stored(mtype)
        if not 0 <= seq < len(stored):
            if self.ardupilot:
                return [self._ack(peer, mi.INVALID_SEQUENCE, mtype)]
            self.download = None
            return [statustext("WPM: REJ. CMD: Req. WP was unexpected",
                               mav.MAV_SEVERITY_CRITICAL), self._ack(peer, mi.ERROR, mtype)]
        if mtype != mi.MISSION_TYPE_MISSION:
            return [stored[seq].to_msg(peer[0], peer[1], as_int=as_int)]
        item = self._home_item() if self.ardupilot and seq == 0 else self.items[seq]
        item = replace(item, seq=seq, current=int(seq == self.current_seq))
        return [item.to_msg(peer[0], peer[1], as_int=as_int)]

    def _clear(self, peer, mtype) -> list:
        if self.upload is not None:
            if self.ardupilot:
                return [self._ack(peer, mi.ERROR, mtype)]
            return [statustext("WPM: IGN CLEAR CMD: Busy", mav.MAV_SEVERITY_CRITICAL)]
        if mtype not in TYPES + (mi.MISSION_TYPE_ALL,):
            return [self._ack(peer, mi.UNSUPPORTED, mtype)]
        if mtype in (mi.MISSION_TYPE_MISSION, mi.MISSION_TYPE_ALL):
            self._store([])
            self.current_seq = self.first_seq
        for t in (mi.MISSION_TYPE_FENCE, mi.MISSION_TYPE_RALLY):
            if mtype in (t, mi.MISSION_TYPE_ALL):
                self._store_list(t, [])
        return [self._ack(peer, mi.ACCEPTED, mtype)]

    def _set_current_msg(self, seq: int) -> list:
        """MISSION_SET_CURRENT: MISSION_CURRENT echoes the new item (the caller adds the
        mission state); out of range, ArduPlane ignores it and PX4 says so."""
        if self.set_current(int(seq)):
            return [self.mission_current()]
        if self.ardupilot:
            return []
        return [statustext("WPM: WP CURR CMD: Not in list", mav.MAV_SEVERITY_CRITICAL)]
