"""The ground-station side of the MAVLink mission protocol, as pure state machines.

The mission microservice (mavlink.io, "Mission Protocol"), client half:

    upload:   -> MISSION_COUNT(n)
              <- MISSION_REQUEST_INT(seq) | MISSION_REQUEST(seq)   (the vehicle asks)
              -> MISSION_ITEM_INT(seq)                             ... for every seq
              <- MISSION_ACK(type)      ACCEPTED: done; any other MAV_MISSION_RESULT: failed
    download: -> MISSION_REQUEST_LIST
              <- MISSION_COUNT(n)
              -> MISSION_REQUEST_INT(seq)
              <- MISSION_ITEM_INT(seq)                             ... for every seq
              -> MISSION_ACK(ACCEPTED)

Timeouts (the spec's defaults): a message that gets no answer within TIMEOUT_S is sent
again, at most RETRIES times, then the transfer fails. A vehicle that asks again for
an item (ours was lost) gets it again; the vehicle drives an upload, so asking for
items out of order is its right. Only messages from the target system/component, to us
(or broadcast), of our mission type are looked at.

No sockets, no clock: ``start(now_s)``, ``handle(msg, now_s)`` and ``poll(now_s)``
return the pymavlink messages to send, so the same machine runs over UDP
(``MissionLink``) and in-process against the SITL's protocol handler (lockstep).

``same_mission`` checks a download against what was sent: ArduPilot's item 0 is its
home, which it fills in itself, so it is not compared; frames compare by what they
mean (GLOBAL_INT is GLOBAL); params and z compare as the float32s the wire carries.

Over 400 lines: the client's state machines and the two transports they run over (in
process and UDP), which must behave alike.
"""
from __future__ import annotations

import socket
import struct
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mav

from messages import mission as mm
from messages.mission import MissionItem

TIMEOUT_S = 1.5          # mavlink.io mission protocol: default timeout
RETRIES = 5              # and retries
GCS_SYSID = 255          # a ground station's system id (QGC, Mission Planner)
GCS_COMPID = mav.MAV_COMP_ID_MISSIONPLANNER     # 190

_SAME_FRAME = {mm.FRAME_GLOBAL_INT: mm.FRAME_GLOBAL,
               mm.FRAME_GLOBAL_RELATIVE_ALT_INT: mm.FRAME_GLOBAL_RELATIVE_ALT,
               mm.FRAME_GLOBAL_TERRAIN_ALT_INT: mm.FRAME_GLOBAL_TERRAIN_ALT}


def result_name(result: int) -> str:
    entry = mav.enums["MAV_MISSION_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_MISSION_RESULT {result}"


@dataclass
class _Transfer:
    target_system: int
    target_component: int = 1
    mission_type: int = mm.MISSION_TYPE_MISSION
    timeout_s: float = TIMEOUT_S
    retries: int = RETRIES
    own_system: int = GCS_SYSID
    own_component: int = GCS_COMPID
    done: bool = False
    error: str | None = None          # set when done and failed
    counters: Counter = field(default_factory=Counter)
    _last: list = field(default_factory=list)        # what is resent on a timeout
    _deadline_s: float = 0.0
    _tries: int = 0

    @property
    def ok(self) -> bool:
        return self.done and self.error is None

    def _ours(self, msg) -> bool:
        """From our vehicle, to us (or to everyone), about our mission type."""
        if msg.get_srcSystem() != self.target_system or msg.get_srcComponent() != self.target_component:
            return False
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        if ts not in (0, self.own_system) or tc not in (0, self.own_component):
            return False
        return getattr(msg, "mission_type", mm.MISSION_TYPE_MISSION) == self.mission_type

    def _send(self, msgs: list, now_s: float, fresh: bool = True) -> list:
        self._last = msgs
        self._deadline_s = now_s + self.timeout_s
        if fresh:
            self._tries = 0
        return msgs

    def _fail(self, why: str) -> list:
        self.done, self.error = True, why
        return []

    def poll(self, now_s: float) -> list:
        """Resend what is unanswered after timeout_s; fail after ``retries`` resends."""
        if self.done or now_s < self._deadline_s:
            return []
        if self._tries >= self.retries:
            return self._fail(f"no answer from the vehicle after {self.retries} retries of "
                              f"{self._last[0].get_type() if self._last else 'nothing'} "
                              f"({self.timeout_s:g} s each)")
        self._tries += 1
        self.counters["retries"] += 1
        return self._send(self._last, now_s, fresh=False)


@dataclass
class MissionUpload(_Transfer):
    """Upload ``items`` (numbered 0..n-1, as mission_file.Mission.items gives them)."""
    items: list = field(default_factory=list)
    result: int | None = None         # the vehicle's MISSION_ACK type
    requested: set = field(default_factory=set)

    def start(self, now_s: float) -> list:
        if [i.seq for i in self.items] != list(range(len(self.items))):
            raise ValueError("mission items must be numbered 0..n-1")
        return self._send([mav.MAVLink_mission_count_message(
            self.target_system, self.target_component, len(self.items), self.mission_type)], now_s)

    def handle(self, msg, now_s: float) -> list:
        if self.done or not self._ours(msg):
            return []
        kind = msg.get_type()
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            seq = int(msg.seq)
            if not 0 <= seq < len(self.items):
                self.counters["bad_requests"] += 1     # not ours to answer; its timeout resends
                return []
            self.counters["items_sent"] += 1
            if seq in self.requested:
                self.counters["items_resent"] += 1
            self.requested.add(seq)
            item = self.items[seq]
            # MISSION_ITEM_INT either way: both firmwares take it in answer to the old
            # float request, and it keeps 1e-7 degrees exact.
            return self._send([item.to_msg(self.target_system, self.target_component)], now_s)
        if kind == "MISSION_ACK":
            self.result = int(msg.type)
            self.done = True
            if self.result != mm.ACCEPTED:
                self.error = f"the vehicle refused the mission: {result_name(self.result)}"
            elif len(self.requested) < len(self.items):
                self.error = (f"the vehicle accepted the mission after asking for "
                              f"{len(self.requested)} of its {len(self.items)} items")
            return []
        return []


@dataclass
class MissionDownload(_Transfer):
    """Read the vehicle's mission back: ``items`` when done."""
    items: list = field(default_factory=list)
    count: int | None = None

    def start(self, now_s: float) -> list:
        return self._send([mav.MAVLink_mission_request_list_message(
            self.target_system, self.target_component, self.mission_type)], now_s)

    def _request(self, seq: int, now_s: float) -> list:
        return self._send([mav.MAVLink_mission_request_int_message(
            self.target_system, self.target_component, seq, self.mission_type)], now_s)

    def _ack(self, now_s: float) -> list:
        self.done = True
        return [mav.MAVLink_mission_ack_message(self.target_system, self.target_component,
                                                mm.ACCEPTED, self.mission_type)]

    def handle(self, msg, now_s: float) -> list:
        if self.done or not self._ours(msg):
            return []
        kind = msg.get_type()
        if kind == "MISSION_COUNT":
            if self.count is not None:       # a repeat (our first request was lost)
                return [] if self.items else self._request(0, now_s)
            self.count = int(msg.count)
            return self._ack(now_s) if self.count == 0 else self._request(0, now_s)
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM") and self.count is not None:
            if int(msg.seq) != len(self.items):
                self.counters["items_out_of_order"] += 1
                return []
            self.items.append(MissionItem.from_msg(msg))
            if len(self.items) == self.count:
                return self._ack(now_s)
            return self._request(len(self.items), now_s)
        if kind == "MISSION_ACK" and int(msg.type) != mm.ACCEPTED:
            return self._fail(f"the vehicle ended the download: {result_name(int(msg.type))}")
        return []


def _f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]


def _comparable(item: MissionItem) -> tuple:
    frame = _SAME_FRAME.get(item.frame, item.frame)
    if item.command not in mm.NAV_COMMANDS:
        frame = None           # a DO command's frame means nothing; firmwares rewrite it
    return (item.seq, frame, item.command, item.autocontinue,
            *(_f32(p) for p in (item.param1, item.param2, item.param3, item.param4)),
            item.x, item.y, _f32(item.z))


def same_mission(sent: list[MissionItem], got: list[MissionItem], home_first: bool
                 ) -> str | None:
    """None if the vehicle holds what was sent, else the first difference, in words.
    ``home_first``: ArduPilot's seq 0 is the vehicle's home and is not compared."""
    if len(sent) != len(got):
        return f"the vehicle holds {len(got)} items, {len(sent)} were sent"
    for a, b in zip(sent, got):
        if home_first and a.seq == 0:
            continue
        if _comparable(a) != _comparable(b):
            return f"item {a.seq} differs: sent {a}, the vehicle holds {b}"
    return None


MISSION, RTL = "mission", "rtl"      # the modes a ground station puts a leader in here


def set_mode_command(autopilot: int, target_system: int, mode: str = MISSION,
                     target_component: int = 1):
    """COMMAND_LONG MAV_CMD_DO_SET_MODE as a ground station sends it: the mission mode
    (ArduPlane AUTO, custom mode 10; PX4 AUTO/MISSION, main 4 sub 4) or RTL (ArduPlane
    RTL 11; PX4 AUTO/RTL, main 4 sub 5). ``autopilot``: HEARTBEAT.autopilot."""
    from messages.mavlink_profile import (
        ARDUPLANE_MODE_AUTO,
        ARDUPLANE_MODE_RTL,
        AUTOPILOT_ARDUPILOT,
        PX4_MAIN_MODE_AUTO,
        PX4_SUB_MODE_AUTO_MISSION,
        PX4_SUB_MODE_AUTO_RTL,
    )
    base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_SAFETY_ARMED
    if autopilot == AUTOPILOT_ARDUPILOT:
        main, sub = (ARDUPLANE_MODE_AUTO if mode == MISSION else ARDUPLANE_MODE_RTL), 0
    else:
        main = PX4_MAIN_MODE_AUTO
        sub = PX4_SUB_MODE_AUTO_MISSION if mode == MISSION else PX4_SUB_MODE_AUTO_RTL
    return mav.MAVLink_command_long_message(target_system, target_component,
                                            mav.MAV_CMD_DO_SET_MODE, 0, base, main, sub,
                                            0, 0, 0, 0)


def set_mode_in_process(vehicle, mode: str, now_s: float) -> None:
    """Lockstep: the DO_SET_MODE a ground station would send, to a SITL VehicleControl."""
    cmd = set_mode_command(vehicle.autopilot, vehicle.mission.sysid, mode)
    result, why = vehicle.set_mode(cmd.param1, cmd.param2, cmd.param3, now_s)
    if result != mav.MAV_RESULT_ACCEPTED:
        raise MissionRefused(f"vehicle {vehicle.mission.sysid}: {mode} mode refused "
                             f"({result}: {why})")


def wire(msg, src_system: int, src_component: int):
    """``msg`` as it arrives from (src_system, src_component): packed and parsed again,
    so an in-process exchange carries what a link would, header ids included."""
    sender = mav.MAVLink(None, src_system, src_component)
    parsed = mav.MAVLink(None).parse_buffer(msg.pack(sender))
    if not parsed or len(parsed) != 1:
        raise ValueError(f"{msg.get_type()} did not survive packing")
    return parsed[0]


def run_in_process(transfer, vehicle, now_s: float = 0.0, max_rounds: int = 10000) -> None:
    """Run a transfer to its end against a vehicle-side protocol handler in this process
    (the lockstep runner's way): ``vehicle.handle(msg, now_s) -> list of messages``,
    every message packed and parsed on the way (``wire``). The handler answers at once,
    so a retry only follows a message it did not answer."""
    pending = list(transfer.start(now_s))
    for _ in range(max_rounds):
        if transfer.done:
            return
        if not pending:
            now_s += transfer.timeout_s
            pending = transfer.poll(now_s)
            continue
        replies = []
        for m in pending:
            replies += vehicle.handle(wire(m, transfer.own_system, transfer.own_component), now_s)
        pending = []
        for r in replies:
            pending += transfer.handle(wire(r, transfer.target_system, transfer.target_component),
                                       now_s)
    raise RuntimeError("mission transfer did not end in process")


class MissionRefused(RuntimeError):
    """The vehicle did not take the mission, or holds another one, or refused AUTO."""


def _outcome(sysid: int, up: MissionUpload, dl: MissionDownload, sent: list,
             home_first: bool) -> None:
    if not up.ok:
        raise MissionRefused(f"vehicle {sysid}: mission upload failed: {up.error}")
    if not dl.ok:
        raise MissionRefused(f"vehicle {sysid}: mission check-back failed: {dl.error}")
    diff = same_mission(sent, dl.items, home_first)
    if diff is not None:
        raise MissionRefused(f"vehicle {sysid}: the mission read back is not the one sent: {diff}")


def start_mission_in_process(vehicle, mission, now_s: float) -> None:
    """Lockstep: upload ``mission`` (swarm.scenario.mission_file.Mission) to a SITL vehicle
    (sitl.vehicle_logic.VehicleControl) through its own mission protocol handler, read it
    back, and put it in AUTO (ArduPlane) / Mission (PX4) as the ground station's
    DO_SET_MODE would. MissionRefused if any step fails."""
    upload_mission_in_process(vehicle, mission, now_s)
    set_mode_in_process(vehicle, MISSION, now_s)


def upload_mission_in_process(vehicle, mission, now_s: float) -> None:
    """``start_mission_in_process`` without the mode change: uploaded and read back."""
    from sitl.vehicle_logic import ARDUPILOT
    proto = vehicle.mission
    sent = mission.items(vehicle.firmware, vehicle.home_geo())
    up = MissionUpload(proto.sysid, proto.compid, items=sent)
    run_in_process(up, proto, now_s)
    dl = MissionDownload(proto.sysid, proto.compid)
    run_in_process(dl, proto, now_s)
    _outcome(proto.sysid, up, dl, sent, vehicle.firmware == ARDUPILOT)


# ---------------------------------------------------------------------------- the edge

class MissionLink:
    """A ground station's UDP link to vehicles that stream to ``port`` (formation-sitl's
    GCS link): their HEARTBEATs tell where each one answers from, and transfers run on
    it with the wall clock."""

    def __init__(self, port: int, host: str = "127.0.0.1", clock=time.monotonic):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.clock = clock
        self.mav = mav.MAVLink(None, GCS_SYSID, GCS_COMPID)
        self.mav.robust_parsing = True
        self.peers: dict[int, tuple[str, int]] = {}
        self.heartbeats: dict[int, Any] = {}
        self.acks: list = []

    def close(self) -> None:
        self.sock.close()

    def _read(self) -> list:
        out: list = []
        while True:
            try:
                data, addr = self.sock.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:
                continue
            try:
                msgs = self.mav.parse_buffer(data) or []
            except Exception:  # noqa: BLE001 - a bad datagram is dropped
                continue
            for m in msgs:
                if m.get_type() == "BAD_DATA":
                    continue
                if m.get_srcComponent() == 1:
                    self.peers[m.get_srcSystem()] = addr
                    if m.get_type() == "HEARTBEAT":
                        self.heartbeats[m.get_srcSystem()] = m
                    elif m.get_type() == "COMMAND_ACK":
                        self.acks.append(m)
                out.append(m)

    def discard(self) -> None:
        """Drop what came in unread (the GCS streams), parsing none of it."""
        while True:
            try:
                self.sock.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                continue

    def wait_heartbeat(self, sysid: int, timeout_s: float) -> Any:
        deadline = self.clock() + timeout_s
        while sysid not in self.heartbeats:
            if self.clock() > deadline:
                raise RuntimeError(f"no HEARTBEAT from vehicle {sysid} on the GCS link "
                                   f"within {timeout_s:g} s")
            self._wait(0.05)
            self._read()
        return self.heartbeats[sysid]

    def _wait(self, s: float) -> None:
        import select
        select.select([self.sock], [], [], s)

    def send(self, sysid: int, msgs: list) -> None:
        for m in msgs:
            self.sock.sendto(m.pack(self.mav), self.peers[sysid])

    def run(self, transfer, limit_s: float = 60.0) -> None:
        """Run ``transfer`` to its end (ok or failed) within ``limit_s``."""
        sysid = transfer.target_system
        self.send(sysid, transfer.start(self.clock()))
        deadline = self.clock() + limit_s
        while not transfer.done:
            if self.clock() > deadline:
                transfer.done, transfer.error = True, f"not done within {limit_s:g} s"
                break
            self._wait(0.02)
            for m in self._read():
                self.send(sysid, transfer.handle(m, self.clock()))
            self.send(sysid, transfer.poll(self.clock()))

    def command(self, sysid: int, cmd, timeout_s: float = TIMEOUT_S, retries: int = RETRIES) -> int:
        """Send a COMMAND_LONG until its COMMAND_ACK; the MAV_RESULT (-1: no answer)."""
        for attempt in range(retries + 1):
            cmd.confirmation = attempt
            self.acks.clear()
            self.send(sysid, [cmd])
            deadline = self.clock() + timeout_s
            while self.clock() < deadline:
                self._wait(0.02)
                self._read()
                for a in self.acks:
                    if a.get_srcSystem() == sysid and a.command == cmd.command:
                        return int(a.result)
        return -1


def upload_mission_over_udp(link: MissionLink, sysid: int, firmware: str, mission,
                            heartbeat_timeout_s: float = 30.0):
    """``start_mission_over_udp`` without the mode change: the vehicle's HEARTBEAT
    waited for, ``mission`` uploaded and read back; that HEARTBEAT returned."""
    from sitl.vehicle_logic import ARDUPILOT
    hb = link.wait_heartbeat(sysid, heartbeat_timeout_s)
    home = None    # ArduPilot fills its own home into item 0
    sent = mission.items(firmware, home)
    up = MissionUpload(sysid, items=sent)
    link.run(up)
    dl = MissionDownload(sysid)
    link.run(dl)
    _outcome(sysid, up, dl, sent, firmware == ARDUPILOT)
    return hb


def start_mission_over_udp(link: MissionLink, sysid: int, firmware: str, mission,
                           heartbeat_timeout_s: float = 30.0) -> float:
    """Distributed: as a ground station on the SITL's GCS link, wait for the vehicle's
    HEARTBEAT, upload ``mission``, read it back, then DO_SET_MODE to AUTO / Mission and
    wait for the HEARTBEAT that says so. Returns the wall-clock seconds from the first
    HEARTBEAT to that one.
    MissionRefused if any step fails."""
    from messages.mavlink_profile import (
        ARDUPLANE_MODE_AUTO,
        AUTOPILOT_ARDUPILOT,
        MISSION_MODE,
        encode_px4_custom_mode,
    )
    t0 = link.clock()
    hb = upload_mission_over_udp(link, sysid, firmware, mission, heartbeat_timeout_s)
    result = link.command(sysid, set_mode_command(hb.autopilot, sysid, MISSION))
    if result != mav.MAV_RESULT_ACCEPTED:
        raise MissionRefused(f"vehicle {sysid}: DO_SET_MODE to the mission mode answered "
                             f"{result}")
    want = (ARDUPLANE_MODE_AUTO if hb.autopilot == AUTOPILOT_ARDUPILOT
            else encode_px4_custom_mode(MISSION_MODE))
    deadline = link.clock() + 3 * TIMEOUT_S
    while link.heartbeats[sysid].custom_mode != want:
        if link.clock() > deadline:
            raise MissionRefused(f"vehicle {sysid}: accepted the mission mode but its HEARTBEAT "
                                 f"says custom_mode {link.heartbeats[sysid].custom_mode}")
        link._wait(0.02)
        link._read()
    return link.clock() - t0


def companion_commands_in_tlog(tlog_path, sysid: int) -> dict[str, int]:
    """What reached vehicle ``sysid`` from its companion (component 191), counted from
    the SITL's tlog (which records what it receives): setpoints, attitude targets and
    mode changes (DO_SET_MODE and the like in COMMAND_LONG/COMMAND_INT, SET_MODE)."""
    from pymavlink import mavutil

    from companion.node import MODE_COMMANDS
    from messages.mavlink_profile import COMPANION_COMPID
    out = {"setpoints": 0, "attitude_targets": 0, "mode_changes": 0, "messages": 0}
    log = mavutil.mavlink_connection(str(tlog_path), robust_parsing=True)
    try:
        while (m := log.recv_match()) is not None:
            if m.get_srcComponent() != COMPANION_COMPID or m.get_srcSystem() != sysid:
                continue
            out["messages"] += 1
            t = m.get_type()
            if t == "SET_POSITION_TARGET_LOCAL_NED":
                out["setpoints"] += 1
            elif t == "SET_ATTITUDE_TARGET":
                out["attitude_targets"] += 1
            elif t == "SET_MODE" or (t in ("COMMAND_LONG", "COMMAND_INT")
                                     and m.command in MODE_COMMANDS):
                out["mode_changes"] += 1
    finally:
        log.close()
    return out
