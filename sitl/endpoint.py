"""One vehicle's MAVLink endpoint: its UDP links, parser, handlers, streams and counters.

A vehicle has two links, like PX4 SITL's onboard and GCS instances: each is its own UDP
socket, sends its streams to a fixed remote (companion 14540 + k - 1, GCS 14550) and
answers a request to whoever sent it, from the same socket. Stream rates are per link
and in simulated time; MAV_CMD_SET_MESSAGE_INTERVAL changes the link it arrives on.

Everything a datagram can carry is distrusted: each datagram is parsed on its own (a
truncated frame never swallows the next datagram), any failure is counted in
``counters`` and dropped, and no exception from a datagram reaches the host loop.

Over 500 lines: one class, the vehicle's MAVLink side, whose command, parameter and stream
handlers all answer on the links it owns and read the same vehicle; every protocol with a
state of its own is its own module (mission_protocol, ftp, param_pck, failure_injection,
fence_monitor)."""
from __future__ import annotations

import logging
import math
import socket
from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mav

from messages.mavlink_datagram import datagram_messages
from messages.mavlink_profile import AUTOPILOT_COMPID, COMPANION_STREAM_RATES_HZ, GCS_STREAM_RATES_HZ
from messages.signing import SignatureFirstMAVLink, keep_near_wall_clock, setup_signing
from sitl import failure_injection, ftp, streams, telemetry_rows
from sitl import params as params_wire
from sitl.telemetry import COLUMN, new_schedule_row
from sitl.vehicle_logic import ACCEPTED, ARDUPILOT, DENIED, PX4, VehicleControl

log = logging.getLogger(__name__)

MAX_DATAGRAM = 2048            # a MAVLink 2 frame is at most 280 bytes; a few per datagram
MAX_DATAGRAMS_PER_POLL = 256   # per socket and poll, so a flood can't starve the physics
STATUSTEXT_INTERVAL_S = 1.0    # refusal notices, per vehicle (counts stay exact)
PARAMS_PER_TICK = 8            # PARAM_REQUEST_LIST replies paced like PX4's

_EXTRA_REQUESTABLE = {mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION}


@dataclass
class LinkConfig:
    name: str                       # "companion" or "gcs", for logs and counters
    remote: tuple[str, int]         # where streams go
    rates_hz: dict[str, float]      # default stream rates by message name


def default_links(companion: tuple[str, int], gcs: tuple[str, int]) -> list[LinkConfig]:
    return [LinkConfig("companion", companion, dict(COMPANION_STREAM_RATES_HZ)),
            LinkConfig("gcs", gcs, dict(GCS_STREAM_RATES_HZ) | telemetry_rows.GCS_FIELD_RATES_HZ)]


@dataclass
class Link:
    """One link; its streams' schedule rows (sitl.telemetry.COLUMN order, simulated s;
    interval 0 = off) are views of the host's, once a host serves it."""
    cfg: LinkConfig
    sock: socket.socket
    mav: mav.MAVLink
    default_interval: np.ndarray
    interval: np.ndarray
    next_due: np.ndarray
    param_queue: list
    muted: bool = False             # off by failure injection: sends and takes nothing
    # Where the host keeps this link's seq (sitl.telemetry: its array and this link's
    # row), so that a tick's streams read and advance it with no Python per link.
    seq_at: tuple | None = None


class Endpoint:
    """Vehicle ``index`` of the fleet, seen from the network as sysid ``sysid``."""

    def __init__(self, sysid: int, index: int, fleet, cmd, params, origin: streams.Geo,
                 home_ned_m, links: list[LinkConfig], epoch_us: int,
                 signing_key: bytes | None = None, tlog=None, firmware: str = PX4,
                 local_origin_ned_m=(0.0, 0.0, 0.0), boot_age_s: float = 0.0, nav=None):
        self.sysid, self.index, self.fleet, self.params = sysid, index, fleet, params
        self.origin, self.home_ned_m, self.epoch_us = origin, tuple(home_ned_m), epoch_us
        # Its own frame and clock (sitl.scenario_file, "Frames and clocks").
        self.local_origin_ned_m = tuple(local_origin_ned_m)
        self.boot_offset_us = int(round(boot_age_s * 1e6))
        self.control = VehicleControl(fleet, cmd, index, params, firmware, origin, home_ned_m,
                                      sysid)
        self.control.fence.boot_offset_s = boot_age_s     # FENCE_STATUS.breach_time
        self._mission_peer: tuple[Link, tuple] | None = None   # the upload partner's link
        self._mission_current_due_s = 0.0
        self._announced_seq = -1
        self._reached_repeats = 0          # PX4 repeats the last ITEM_REACHED 10 times
        self.tlog = tlog
        self.counters: Counter = Counter()
        self.telemetry: Any = None         # the host's sitl.telemetry.Telemetry
        # Endpoints that may have news after the next step (a mode change to announce,
        # PARAM_VALUEs queued): the host's set once it serves this one.
        self.attention: set = set()
        self.params_pending: set = set()
        self._last_notice_s = -1e9
        self._ftp: ftp.Server | None = None    # made by the first FTP request (ArduPilot)
        self.nav = nav                  # the host's sitl.nav_errors.NavErrors (failure injection)
        self.control.fix_type = self._fix_type          # the pre-arm GNSS check's
        self._announced = (self.control.custom_mode, bool(cmd.armed[index]))
        self.links = [self._open(c, signing_key, k) for k, c in enumerate(links)]

    def _fix_type(self) -> int:
        """The fix GPS_RAW_INT reports: the receiver's, or a 3D fix where the vehicle
        reports the plant's own state."""
        if self.nav is None or self.nav.passthrough[self.index]:
            return mav.GPS_FIX_TYPE_3D_FIX
        return self.nav.fix_type(self.index)

    # -- setup ------------------------------------------------------------------------
    def _open(self, cfg: LinkConfig, key: bytes | None, link_id: int) -> Link:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        loopback = cfg.remote[0].startswith("127.") or cfg.remote[0] == "localhost"
        sock.bind(("127.0.0.1" if loopback else "", 0))
        sock.setblocking(False)
        # Room for a burst (a flood, a PARAM dump from a GCS) between two ticks; the
        # kernel caps it at net.core.rmem_max.
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        # Signature checked before pymavlink records the replay timestamp (messages.signing).
        m = SignatureFirstMAVLink(None, self.sysid, AUTOPILOT_COMPID)
        if key is not None:
            setup_signing(m, key, link_id)   # unsigned: HEARTBEAT, RADIO_STATUS only
        # Every stream first due at t = 0, then on multiples of its interval, on every
        # vehicle alike: a host packs each stream for all its vehicles in one call
        # (sitl.telemetry), so streams falling due together cost once, and a link's
        # streams of one tick share its datagrams. SYSTEM_TIME goes first (a client
        # gets UTC at once; a log's first record marks the run's start, swarm.report.logs).
        interval, next_due = new_schedule_row()
        for name, hz in cfg.rates_hz.items():
            interval[COLUMN[telemetry_rows.msgid_of(name)]] = 1.0 / hz if hz > 0 else 0.0
        return Link(cfg, sock, m, interval.copy(), interval, next_due, [])

    def local_port(self, name: str) -> int:
        return next(link.sock.getsockname()[1] for link in self.links if link.cfg.name == name)

    def close(self) -> None:
        for link in self.links:
            link.sock.close()
        if self.tlog is not None:
            self.tlog.close()

    # -- sending ----------------------------------------------------------------------
    def _pack(self, link: Link, msg) -> bytes | None:
        if link.mav.signing.sign_outgoing:
            keep_near_wall_clock(link.mav)
        if link.seq_at is not None:
            link.mav.seq = int(link.seq_at[0][link.seq_at[1]])
        try:
            buf = msg.pack(link.mav)
        except Exception:          # a builder bug must not stop the host; count it
            self.counters["tx_pack_errors"] += 1
            log.exception("sysid %d: could not pack %s", self.sysid, msg.get_type())
            return None
        link.mav.seq = (link.mav.seq + 1) & 0xFF
        if link.seq_at is not None:
            link.seq_at[0][link.seq_at[1]] = link.mav.seq
        if self.tlog is not None:
            self.tlog.record(buf, self.fleet.time_s)
        return buf

    def _sendto(self, link: Link, data: bytes, n_msgs: int, addr=None) -> None:
        if link.muted:
            self.counters["tx_muted"] += n_msgs
            return
        try:
            link.sock.sendto(data, addr or link.cfg.remote)
            self.counters["tx_msgs"] += n_msgs
            self.counters["tx_datagrams"] += 1
        except OSError:            # nobody listening (ICMP refused), buffer full
            self.counters["tx_errors"] += 1

    def _send(self, link: Link, msg, addr=None) -> None:
        buf = self._pack(link, msg)
        if buf is not None:
            self._sendto(link, buf, 1, addr)

    def send_datagram(self, link: Link, data: bytes, n_msgs: int) -> None:
        """A datagram of ``n_msgs`` stream frames (sitl.telemetry packed them)."""
        self._sendto(link, data, n_msgs)

    def statustext(self, text: str, severity=mav.MAV_SEVERITY_INFO) -> None:
        msg = mav.MAVLink_statustext_message(severity, text.encode()[:50])
        for link in self.links:
            self._send(link, msg)

    def _notice(self, text: str, now_s: float) -> None:
        """A refusal STATUSTEXT, at most one per STATUSTEXT_INTERVAL_S."""
        if now_s - self._last_notice_s >= STATUSTEXT_INTERVAL_S:
            self._last_notice_s = now_s
            self.statustext(text, mav.MAV_SEVERITY_WARNING)

    def announce(self) -> None:
        """After a physics step, before the streams, if the mode or arming may have
        changed (``changed``): a change brings the HEARTBEAT forward to now, not up to
        1 s later, so a GCS (and MAVSDK's flight_mode) shows it at once; the 1 Hz phase
        restarts."""
        state = (self.control.custom_mode, self.control.armed)
        if state != self._announced:
            self._announced = state
            for link in self.links:
                if link.interval[_HEARTBEAT] > 0.0:
                    link.next_due[_HEARTBEAT] = self.fleet.time_s

    def after_streams(self) -> bool:
        """After a tick's streams: queued PARAM_VALUEs; False once none are left."""
        left = False
        for link in self.links:
            if link.param_queue:
                batch, link.param_queue = (link.param_queue[:PARAMS_PER_TICK],
                                           link.param_queue[PARAMS_PER_TICK:])
                for idx, addr in batch:
                    self._send(link, self._param_value(idx), addr)
                left = left or bool(link.param_queue)
        return left

    def changed(self) -> None:
        """The mode or arming may have changed (a command, a setpoint, the vehicle's own
        logic): checked after the next physics step (the host's ``attention``)."""
        self.attention.add(self)

    def before_step(self) -> None:
        now = self.fleet.time_s
        text = self.control.tick(now)
        if text:
            self.statustext(text, mav.MAV_SEVERITY_WARNING)
        self._mission_outputs(now)
        if (self.control.custom_mode, self.control.armed) != self._announced:
            self.changed()

    def _broadcast(self, msg) -> None:
        for link in self.links:
            self._send(link, msg)

    def _mission_outputs(self, now: float) -> None:
        """What the mission and the navigator said this tick, the transfer timers, and
        MISSION_CURRENT: at 1 Hz and at once when the current item changes."""
        c = self.control
        while c.texts:
            self.statustext(c.texts.pop(0))
        while c.critical:
            self.statustext(c.critical.pop(0), mav.MAV_SEVERITY_CRITICAL)
        while c.emergency:
            self.statustext(c.emergency.pop(0), mav.MAV_SEVERITY_EMERGENCY)
        fence_news = c.fence.outbox
        while fence_news:
            self._broadcast(fence_news.pop(0))
        reached = c.reached
        while reached:
            self._broadcast(mav.MAVLink_mission_item_reached_message(reached.pop(0)))
            self._reached_repeats = 0
        if self._mission_peer is not None:
            for out in c.mission.poll(now):
                self._mission_send(self._mission_peer, out)
        seq = c.mission.current_seq
        if seq != self._announced_seq or now + 1e-9 >= self._mission_current_due_s:
            self._announced_seq = seq
            self._mission_current_due_s = now + 1.0
            self._broadcast(c.mission.mission_current())
            last = c.nav.last_reached
            if c.firmware == PX4 and last is not None and self._reached_repeats < 10 \
                    and c.mission.mission:
                self._reached_repeats += 1
                self._broadcast(mav.MAVLink_mission_item_reached_message(last))

    def _mission_send(self, peer, msg) -> None:
        if msg.get_type() == "STATUSTEXT":
            self._broadcast(msg)
        else:
            self._send(peer[0], msg, peer[1])

    # -- receiving --------------------------------------------------------------------
    def poll(self, link: Link, buf: bytearray) -> None:
        """Drain up to MAX_DATAGRAMS_PER_POLL datagrams from one link's socket."""
        view = memoryview(buf)
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                n, addr = link.sock.recvfrom_into(buf)
            except BlockingIOError:
                return
            except OSError:            # ICMP port unreachable from an earlier send
                self.counters["rx_socket_errors"] += 1
                continue
            self.counters["rx_datagrams"] += 1
            if link.muted:
                self.counters["rx_muted"] += 1
                continue
            if n > MAX_DATAGRAM:
                self.counters["rx_oversized"] += 1
                continue
            self._datagram(link, bytes(view[:n]), addr)

    def _datagram(self, link: Link, data: bytes, addr) -> None:
        msgs, cut_short = datagram_messages(link.mav, data)
        if cut_short:                  # a frame cut short: dropped, never joined to the next
            self.counters["rx_truncated"] += 1
        for msg in msgs:
            if isinstance(msg, mav.MAVLink_bad_data):
                why = "rx_unsigned_refused" if "signature" in str(msg.reason) else "rx_bad"
                self.counters[why] += 1
                continue
            if isinstance(msg, mav.MAVLink_unknown):
                self.counters["rx_unknown"] += 1
                continue
            self.counters["rx_msgs"] += 1
            self.changed()             # whatever it asked, looked at after the next step
            if self.tlog is not None:
                self.tlog.record(msg.get_msgbuf(), self.fleet.time_s)
            try:
                self._handle(link, msg, addr)
            except Exception:
                self.counters["handler_errors"] += 1
                log.exception("sysid %d: handling %s", self.sysid, msg.get_type())

    def _for_us(self, msg) -> bool:
        ok = (msg.target_system in (0, self.sysid)
              and msg.target_component in (0, AUTOPILOT_COMPID))
        if not ok:
            self.counters["rx_wrong_target"] += 1
        return ok

    def _handle(self, link: Link, msg, addr) -> None:
        mid = msg.get_msgId()
        now = self.fleet.time_s
        if mid == mav.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
            if self._for_us(msg):
                reason = self.control.on_setpoint(msg, now)
                if reason is None:
                    self.counters["setpoints_accepted"] += 1
                else:
                    self.counters["setpoints_refused"] += 1
                    self._notice(f"Setpoint refused: {reason}", now)
        elif mid == mav.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET:
            if self._for_us(msg):
                reason = self.control.on_attitude_target(msg, now)
                if reason is None:
                    self.counters["attitude_accepted"] += 1
                else:
                    self.counters["attitude_refused"] += 1
                    self._notice(f"Attitude refused: {reason}", now)
        elif mid in (mav.MAVLINK_MSG_ID_COMMAND_LONG, mav.MAVLINK_MSG_ID_COMMAND_INT):
            if self._for_us(msg):
                self._command(link, msg, addr, now)
        elif mid == mav.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
            if self._for_us(msg):
                link.param_queue = [(k, addr) for k in range(len(self.params))]
                self.params_pending.add(self)
        elif mid == mav.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
            if self._for_us(msg):
                idx = msg.param_index if msg.param_index >= 0 else self.params.index(
                    _text(msg.param_id))
                if idx is not None and 0 <= idx < len(self.params):
                    self._send(link, self._param_value(idx), addr)
        elif mid == mav.MAVLINK_MSG_ID_PARAM_SET:
            if self._for_us(msg):
                self._param_set(link, msg, addr, now)
        elif mid == mav.MAVLINK_MSG_ID_SET_MODE:   # deprecated, still sent by old GCSes
            if msg.target_system == self.sysid:
                if self.control.firmware == ARDUPILOT:   # ArduPlane: custom_mode is the number
                    main, sub = msg.custom_mode, 0
                else:
                    main, sub = (msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF
                self._report(self.control.set_mode(msg.base_mode, main, sub, now)[1], now)
        elif mid in _MISSION_MSGIDS:
            if self._for_us(msg):
                self._mission_message(link, msg, addr, now)
        elif mid == mav.MAVLINK_MSG_ID_MANUAL_CONTROL:
            if msg.target == self.sysid:
                self.control.manual_control(msg, now)
        elif mid == mav.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL:
            if self._for_us(msg):
                self._file_transfer(link, msg, addr, now)
        elif mid == mav.MAVLINK_MSG_ID_TIMESYNC:
            if msg.tc1 == 0:    # a request: answer with our boot clock (simulated ns)
                boot_ns = int(now * 1e9) + self.boot_offset_us * 1000
                self._send(link, mav.MAVLink_timesync_message(boot_ns, msg.ts1), addr)
        else:
            self.counters["rx_ignored"] += 1

    def _file_transfer(self, link: Link, msg, addr, now: float) -> None:
        """MAVLink FTP (sitl.ftp), served as ArduPilot serves it; PX4's files are not
        modelled, so that personality ignores it and does not claim the capability."""
        if self.control.firmware != ARDUPILOT:
            self.counters["rx_ignored"] += 1
            return
        if self._ftp is None:
            self._ftp = ftp.Server(ftp.ParamTree(self.params.rows))
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        self.counters["ftp_requests"] += 1
        for reply in self._ftp.handle((link.cfg.name, sysid, compid), ftp.parse(msg.payload), now):
            self._send(link, mav.MAVLink_file_transfer_protocol_message(
                0, sysid, compid, ftp.pack(reply)), addr)

    def _mission_message(self, link: Link, msg, addr, now: float) -> None:
        c = self.control
        t = msg.get_type()
        if t == "MISSION_SET_CURRENT":
            result, text = c.set_mission_current(msg.seq)
            if result == ACCEPTED:
                self._announced_seq = -1          # MISSION_CURRENT goes out this tick
            elif c.firmware == PX4:
                self.statustext("WPM: WP CURR CMD: Not in list", mav.MAV_SEVERITY_CRITICAL)
            return
        if (t in ("MISSION_ITEM", "MISSION_ITEM_INT") and c.firmware == ARDUPILOT
                and c.mission.upload is None and msg.current == 2):
            # ArduPlane's GUIDED position target ("fly here"), acknowledged as accepted.
            from messages.mission import MissionItem
            ok = c.guided_position(MissionItem.from_msg(msg))
            self._send(link, mav.MAVLink_mission_ack_message(
                msg.get_srcSystem(), msg.get_srcComponent(),
                mav.MAV_MISSION_ACCEPTED if ok else mav.MAV_MISSION_ERROR, 0), addr)
            return
        if t in ("MISSION_COUNT", "MISSION_ITEM", "MISSION_ITEM_INT"):
            self._mission_peer = (link, addr)
        for out in c.mission.handle(msg, now):
            self._mission_send((link, addr), out)

    def _report(self, text: str | None, now: float) -> None:
        if text:
            self._notice(text, now)

    # -- commands ---------------------------------------------------------------------
    def _command(self, link: Link, msg, addr, now: float) -> None:
        c = msg.command
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        after = None                      # a message to send after the ACK
        text = None
        injection = None                  # a failure to inject once the ACK is out
        if c == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            result, text = self.control.arm_disarm(p[0], p[1], now)
        elif c == mav.MAV_CMD_DO_SET_MODE:
            result, text = self.control.set_mode(p[0], p[1], p[2], now)
        elif c == mav.MAV_CMD_DO_SET_STANDARD_MODE:
            result, text = self.control.set_standard_mode(p[0], now)
        elif c == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(link, p[0], p[1], now)
        elif c == mav.MAV_CMD_GET_MESSAGE_INTERVAL:
            result, after = self._get_interval(link, p[0])
        elif c == mav.MAV_CMD_REQUEST_MESSAGE:
            after = self._requested(link, p[0])
            result = ACCEPTED if after is not None else DENIED
        elif c == mav.MAV_CMD_MISSION_START:
            result, text = self.control.start_mission_from(p[0], now)
        elif c == mav.MAV_CMD_DO_SET_MISSION_CURRENT:
            result, text = self.control.set_mission_current(p[0])
            if result == ACCEPTED:
                self._announced_seq = -1
        elif c == mav.MAV_CMD_NAV_TAKEOFF:
            result, text = self.control.nav_takeoff_command(msg.param5, msg.param6, msg.param7,
                                                            now)
        elif c == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.control.start_rtl()
            result = ACCEPTED
        elif c == mav.MAV_CMD_DO_REPOSITION:
            result, text = self._reposition(msg, p)
        elif c == mav.MAV_CMD_DO_ORBIT and self.control.firmware == PX4:
            result, text = self.control.orbit(*self._global_target(msg), p[0])
        elif c == mav.MAV_CMD_NAV_LAND:
            result, text = self.control.land_here(now)
        elif c == mav.MAV_CMD_DO_LAND_START:
            result, text = self.control.land_start(now)
        elif c == mav.MAV_CMD_DO_FENCE_ENABLE and self.control.firmware == ARDUPILOT:
            result = self.control.fence.enable(p[0])   # PX4's commander: UNSUPPORTED
        elif c == mav.MAV_CMD_INJECT_FAILURE:
            result, injection = failure_injection.decide(
                self.control.firmware == PX4, self._failure_injection_enabled(), *p[:3])
        elif c == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:   # pre-2019 clients
            result, after = ACCEPTED, streams.autopilot_version(self.control.autopilot, self.sysid)
        else:
            result = mav.MAV_RESULT_UNSUPPORTED
        self.counters[f"cmd_{c}_result_{result}"] += 1
        ack = mav.MAVLink_command_ack_message(c, result, 0, 0, msg.get_srcSystem(),
                                              msg.get_srcComponent())
        self._send(link, ack, addr)
        if after is not None:
            self._send(link, after, addr)
        if injection is not None:
            self._inject(injection, link)
        self._report(text, now)

    def _failure_injection_enabled(self) -> bool:
        return self.params.index("SYS_FAILURE_EN") is not None and \
            self.params.value("SYS_FAILURE_EN") == 1.0

    def _inject(self, injection: failure_injection.Injection, asker: Link) -> None:
        """Apply an accepted MAV_CMD_INJECT_FAILURE to the receiver or the links."""
        self.counters[f"injected_{injection.unit}_{injection.kind}"] += 1
        if injection.unit == failure_injection.GPS:
            if self.nav is None:
                return
            on = injection.kind == failure_injection.OK
            self.nav.set_enabled(self.index, on or injection.kind == failure_injection.STUCK)
            self.nav.set_stuck(self.index, injection.kind == failure_injection.STUCK,
                               self.fleet.pos_ned_m[self.index], self.fleet.vel_ned_mps[self.index])
            return
        names = failure_injection.links_hit(injection, asker.cfg.name)
        for link in self.links:
            if link.cfg.name in names:
                link.muted = injection.kind == failure_injection.OFF

    def _global_target(self, msg) -> tuple[float, float, float]:
        """A command's position: COMMAND_INT carries lat/lon as deg x 1e7 in x, y (0, 0:
        none) and the altitude in z in its frame; COMMAND_LONG degrees in params 5, 6
        and AMSL in 7. NaN where the command leaves it to the vehicle."""
        if msg.get_type() == "COMMAND_INT":
            lat, lon, z = msg.x / 1e7, msg.y / 1e7, msg.z
            if msg.x == 0 and msg.y == 0:
                lat = lon = math.nan
            home_alt = self.control.nav.home_alt
            alt = z + home_alt if msg.frame in (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                                mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) else z
            return lat, lon, alt
        return msg.param5, msg.param6, msg.param7

    def _reposition(self, msg, p):
        """DO_REPOSITION: param2's flag asks for the mode change."""
        change = bool(int(p[1]) & mav.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE) if math.isfinite(p[1]) \
            else False
        return self.control.reposition(*self._global_target(msg), change)

    def _requested(self, link: Link, msgid: float):
        if not _is_int(msgid):
            return None
        msgid = int(msgid)
        if msgid == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return streams.autopilot_version(self.control.autopilot, self.sysid)
        if msgid not in COLUMN or (msgid in telemetry_rows.GCS_ONLY and link.cfg.name != "gcs"):
            return None
        return self.telemetry.message(self, msgid)

    def _set_interval(self, link: Link, msgid: float, interval_us: float, now: float) -> int:
        if not (_is_int(msgid) and int(msgid) in COLUMN and _is_int(interval_us)):
            return DENIED
        if int(msgid) in telemetry_rows.GCS_ONLY and link.cfg.name != "gcs":
            return DENIED              # the truth never reaches a companion
        c, interval_us = COLUMN[int(msgid)], int(interval_us)
        if interval_us == -1:
            link.interval[c] = 0.0
        elif interval_us == 0:
            link.interval[c] = link.default_interval[c]
        elif interval_us > 0:
            # Faster than the physics rate would only repeat the same state.
            link.interval[c] = max(interval_us * 1e-6, self.fleet.dt_s)
        else:
            return DENIED
        link.next_due[c] = now
        return ACCEPTED

    def _get_interval(self, link: Link, msgid: float):
        if not (_is_int(msgid) and int(msgid) in COLUMN):
            return DENIED, None
        s = float(link.interval[COLUMN[int(msgid)]])
        return ACCEPTED, mav.MAVLink_message_interval_message(int(msgid),
                                                              round(s * 1e6) if s > 0 else -1)

    # -- parameters -------------------------------------------------------------------
    def _param_value(self, idx: int):
        pid = self.params.ids[idx]
        value, ptype = params_wire.to_wire(pid, self.params.value(pid),
                                           self.control.firmware == PX4)
        return mav.MAVLink_param_value_message(pid.encode(), value, ptype, len(self.params), idx)

    def _param_set(self, link: Link, msg, addr, now: float) -> None:
        pid = _text(msg.param_id)
        idx = self.params.index(pid)
        if idx is None:
            self.counters["params_refused"] += 1
            self._notice(f"Unknown parameter {pid[:30]}", now)
            return          # PX4 answers nothing for a name it doesn't have
        before = self.params.autopilot
        reason = self.params.set(pid, params_wire.from_wire(
            pid, msg.param_value, msg.param_type, self.control.firmware == PX4))
        if reason is None:
            self.counters["params_set"] += 1
            if self.params.autopilot is not before:
                self.fleet.set_params(self.index, self.params.autopilot)
        else:
            self.counters["params_refused"] += 1
            self._notice(reason, now)
        # Accepted or not, the reply carries the value in force (PX4 does the same).
        self._send(link, self._param_value(idx), addr)


_HEARTBEAT = COLUMN[mav.MAVLINK_MSG_ID_HEARTBEAT]
_MISSION_MSGIDS = frozenset({
    mav.MAVLINK_MSG_ID_MISSION_COUNT, mav.MAVLINK_MSG_ID_MISSION_ITEM,
    mav.MAVLINK_MSG_ID_MISSION_ITEM_INT, mav.MAVLINK_MSG_ID_MISSION_REQUEST_LIST,
    mav.MAVLINK_MSG_ID_MISSION_REQUEST, mav.MAVLINK_MSG_ID_MISSION_REQUEST_INT,
    mav.MAVLINK_MSG_ID_MISSION_CLEAR_ALL, mav.MAVLINK_MSG_ID_MISSION_SET_CURRENT,
    mav.MAVLINK_MSG_ID_MISSION_ACK})


def _text(v) -> str:
    if isinstance(v, (bytes, bytearray)):
        v = v.decode("ascii", "replace")
    return str(v).rstrip("\x00")


def _is_int(x: float) -> bool:
    return x == x and abs(x) < 2**31 and float(x).is_integer()
