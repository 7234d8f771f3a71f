"""The companion's MAVLink adapter: one UDP socket to one autopilot, decoded at the edge.

Like ArduPilot's AP_Follow ``handle_msg``: only messages from our vehicle (sysid, compid 1)
are looked at, one decoder per message id turns each into a small record in SI units and
the shared NED frame, and the validity checks live here and nowhere else. Everything a
datagram carries is distrusted: each datagram is parsed on its own
(messages.mavlink_datagram), a bad frame is counted and dropped, and no exception from
the wire reaches the loop.

URL syntax (mavproxy / MAVSDK style; ``udp`` is ``udpin``, ``udp://`` and ``udpin://``
forms are accepted too):

    udpin:HOST:PORT    bind HOST:PORT and answer whoever our vehicle sends from (PX4's
                       onboard link streams to us; the default, 127.0.0.1 only)
    udpout:HOST:PORT   send to HOST:PORT from an ephemeral port (an autopilot that listens)

Signing (a swarm key given: ``[security] key_file`` or ``--signing-key``): MAVLink 2
signing as PX4 does it (messages.signing): everything we send is signed (link_id
AUTOPILOT_LINK_ID, timestamp from the wall clock); unsigned input other than HEARTBEAT
and RADIO_STATUS is refused by the parser, and so is a bad signature or a replayed
timestamp (counted mav_unsigned / mav_bad_signature, both in mav_sig_refused). Stricter
than the parser: an unsigned HEARTBEAT is counted and ignored too, so a third process on
our port can neither move the link's peer address (where setpoints go) nor keep a dead
link up.

Times: the autopilot's ``time_boot_ms`` is the vehicle clock (simulated time in our SITL);
link supervision (HEARTBEAT timeout) is on the companion's wall clock, since a silent link
has no vehicle clock to read.
"""
from __future__ import annotations

import math
import socket
import time
from collections import Counter
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mav

from messages.bus import MAX_POS_M, MAX_SPEED_MPS
from messages.config import ConfigError
from messages.mavlink_datagram import datagram_messages
from messages.mavlink_profile import (
    AUTOPILOT_COMPID,
    AUTOPILOT_PX4,
    COMPANION_COMPID,
    Px4Mode,
    accel_refusal,
    advertises_accel_setpoints,
    decode_px4_custom_mode,
    encode_attitude_target,
    encode_setpoint,
)
from messages.signing import AUTOPILOT_LINK_ID, SignatureFirstMAVLink, keep_near_wall_clock, setup_signing

MAX_DATAGRAM = 2048
MAX_DATAGRAMS_PER_POLL = 256      # a flood can't starve the bus and the status
GLOBAL_MAX_AGE_S = 1.0            # vehicle clock: a GLOBAL_POSITION_INT older than the
                                  # local fix by more than this is not paired with it
RCVBUF_BYTES = 1 << 20
STALE_RESYNC = 10                 # this many older fixes in a row: the vehicle's clock is
                                  # the one they carry (see _local_position)


@dataclass(frozen=True)
class MavlinkUrl:
    mode: str           # "udpin" | "udpout"
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.mode}:{self.host}:{self.port}"


def parse_mavlink_url(text: str) -> MavlinkUrl:
    scheme, sep, rest = text.partition(":")
    rest = rest[2:] if rest.startswith("//") else rest
    host, sep2, port_s = rest.rpartition(":")
    mode = {"udp": "udpin", "udpin": "udpin", "udpout": "udpout"}.get(scheme)
    if not sep or not sep2 or mode is None or not port_s.isdigit() or not 1 <= int(port_s) <= 65535:
        raise ConfigError(f"--mavlink {text!r}: expected udpin:HOST:PORT or udpout:HOST:PORT "
                          "(e.g. udpin:127.0.0.1:14540)")
    if not host:
        host = "0.0.0.0" if mode == "udpin" else "127.0.0.1"
    return MavlinkUrl(mode, host, int(port_s))


# ---------------------------------------------------------------------------- records

@dataclass(frozen=True)
class LinkUp:
    """First HEARTBEAT after start or after a loss: ask for streams again."""


@dataclass(frozen=True)
class LinkLost:
    silent_s: float


@dataclass(frozen=True)
class Heartbeat:
    armed: bool
    mode: Px4Mode
    autopilot: int = AUTOPILOT_PX4      # HEARTBEAT.autopilot: how custom_mode reads
    custom_mode: int = 0                # raw (0 without MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)


@dataclass(frozen=True)
class AutopilotVersion:
    """AUTOPILOT_VERSION: whether the vehicle flies acceleration-only setpoints
    (messages.mavlink_profile.ACCEL_SETPOINT_MARKER)."""
    accel_setpoints: bool


@dataclass(frozen=True)
class OwnFix:
    """LOCAL_POSITION_NED: our vehicle in the shared NED frame, at vehicle time."""
    time_boot_ms: int
    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray
    rx_perf_s: float     # time.perf_counter() when its datagram was read (latency probe)


@dataclass(frozen=True)
class GlobalFix:
    time_boot_ms: int
    lat_deg: float
    lon_deg: float
    alt_m: float         # AMSL


@dataclass(frozen=True)
class CommandAck:
    command: int
    result: int


# ------------------------------------------------------------------------------- link

class AutopilotLink:
    """One vehicle's MAVLink link. ``poll`` drains the socket into records; ``tick``
    reports a lost link; ``send_*`` never raise and never send a non-finite number."""

    def __init__(self, url: MavlinkUrl, sysid: int, link_timeout_s: float,
                 clock=time.monotonic, signing_key: bytes | None = None):
        self.url, self.sysid, self.link_timeout_s, self.clock = url, sysid, link_timeout_s, clock
        self.counters: Counter = Counter()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
            self.sock.bind((url.host, url.port) if url.mode == "udpin" else ("", 0))
        except OSError as e:
            self.sock.close()
            raise ConfigError(f"--mavlink {url}: cannot bind: {e.strerror}") from None
        self.sock.setblocking(False)
        self.peer: tuple[str, int] | None = (url.host, url.port) if url.mode == "udpout" else None
        self.mav = SignatureFirstMAVLink(None, sysid, COMPANION_COMPID)
        self.signed = signing_key is not None
        if self.signed:
            setup_signing(self.mav, signing_key, AUTOPILOT_LINK_ID)
        self.up = False
        self.last_heartbeat_s: float | None = None
        self.last_fix_ms: int | None = None
        self._stale_run = 0
        self.last_global: GlobalFix | None = None
        self.last_time_boot_ms = 0
        self.last_setpoint_ned_mps2: tuple[float, float, float] | None = None   # as sent (float32)
        self._decoders = {
            mav.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
            mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position,
            mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position,
            mav.MAVLINK_MSG_ID_COMMAND_ACK: self._command_ack,
            mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._autopilot_version,
        }

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        self.sock.close()

    # -- receiving --------------------------------------------------------------------
    def poll(self) -> list:
        out: list = []
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM + 1)
            except BlockingIOError:
                break
            except OSError:            # ICMP port unreachable from an earlier send
                self.counters["mav_sock_err"] += 1
                continue
            rx_perf_s = time.perf_counter()
            self.counters["mav_datagrams"] += 1
            if len(data) > MAX_DATAGRAM:
                self.counters["mav_bad"] += 1
                continue
            self._datagram(data, addr, rx_perf_s, out)
        return out

    def _datagram(self, data: bytes, addr, rx_perf_s: float, out: list) -> None:
        msgs, cut_short = datagram_messages(self.mav, data)
        if cut_short:
            self.counters["mav_bad"] += 1
        for msg in msgs:
            if isinstance(msg, mav.MAVLink_bad_data) and msg.reason == "Invalid signature":
                # Unsigned (not HEARTBEAT/RADIO_STATUS), or signed but not with our key,
                # or an old timestamp (a replay).
                signed = len(msg.data) > 2 and msg.data[2] & mav.MAVLINK_IFLAG_SIGNED
                self.counters["mav_bad_signature" if signed else "mav_unsigned"] += 1
                self.counters["mav_sig_refused"] += 1
                continue
            if isinstance(msg, (mav.MAVLink_bad_data, mav.MAVLink_unknown)):
                self.counters["mav_bad"] += 1
                continue
            if self.signed and not msg.get_signed():
                # Let through by PX4's rule (HEARTBEAT, RADIO_STATUS), but our vehicle
                # signs: an unsigned one is not from it.
                self.counters["mav_unsigned"] += 1
                self.counters["mav_sig_refused"] += 1
                continue
            if msg.get_srcSystem() != self.sysid or msg.get_srcComponent() != AUTOPILOT_COMPID:
                self.counters["mav_other_src"] += 1
                continue
            decoder = self._decoders.get(msg.get_msgId())
            if decoder is None:
                continue
            self.counters["mav_msgs"] += 1
            try:
                record = decoder(msg, addr, rx_perf_s, out)
            except Exception:  # noqa: BLE001 - a malformed field must not stop the loop
                self.counters["mav_invalid"] += 1
                continue
            if record is not None:
                out.append(record)

    def _heartbeat(self, msg, addr, _rx, out: list):
        self.last_heartbeat_s = self.clock()
        if self.url.mode == "udpin":
            self.peer = addr           # PX4 answers from the socket it streams from; so do we
        if not self.up:
            self.up = True
            self.last_fix_ms = None    # the vehicle may have rebooted: its clock restarts
            out.append(LinkUp())
        armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        custom = msg.custom_mode if msg.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED else 0
        return Heartbeat(armed, decode_px4_custom_mode(custom), int(msg.autopilot), int(custom))

    def _autopilot_version(self, msg, *_):
        return AutopilotVersion(advertises_accel_setpoints(msg.flight_custom_version))

    def _local_position(self, msg, _addr, rx_perf_s: float, _out):
        pos = (msg.x, msg.y, msg.z)
        vel = (msg.vx, msg.vy, msg.vz)
        if not all(math.isfinite(v) for v in (*pos, *vel)) \
                or math.hypot(*pos) > MAX_POS_M or math.hypot(*vel) > MAX_SPEED_MPS:
            self.counters["mav_invalid"] += 1
            return None
        if self.last_fix_ms is not None and msg.time_boot_ms <= self.last_fix_ms:
            self.counters["mav_stale"] += 1      # reordered or repeated datagram
            self._stale_run += 1
            # One bogus fix far ahead (a corrupt frame whose CRC holds, a spoofer) or a
            # reboot without a link loss would otherwise make every later fix "stale"
            # while the link stays up: after a run of them, follow the clock they carry.
            if self._stale_run < STALE_RESYNC:
                return None
            self.counters["mav_clock_resync"] += 1
            self.last_time_boot_ms = msg.time_boot_ms
        self._stale_run = 0
        self.last_fix_ms = msg.time_boot_ms
        self.last_time_boot_ms = max(self.last_time_boot_ms, msg.time_boot_ms)
        return OwnFix(msg.time_boot_ms, np.array(pos, float), np.array(vel, float), rx_perf_s)

    def _global_position(self, msg, *_):
        lat, lon, alt = msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1000.0
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and abs(alt) <= MAX_POS_M):
            self.counters["mav_invalid"] += 1
            return None
        self.last_global = GlobalFix(msg.time_boot_ms, lat, lon, alt)
        return None

    def _command_ack(self, msg, *_):
        if msg.target_system not in (0, self.sysid) or \
                msg.target_component not in (0, COMPANION_COMPID):
            return None
        return CommandAck(msg.command, msg.result)

    def global_for(self, fix: OwnFix) -> GlobalFix | None:
        """The newest geodetic fix if it is close enough in vehicle time to ``fix``."""
        g = self.last_global
        if g is None or abs(fix.time_boot_ms - g.time_boot_ms) > GLOBAL_MAX_AGE_S * 1000:
            return None
        return g

    def tick(self) -> LinkLost | None:
        """LinkLost once, when no HEARTBEAT came for link_timeout_s (wall clock)."""
        if not self.up:
            return None
        silent_s = self.clock() - self.last_heartbeat_s
        if silent_s <= self.link_timeout_s:
            return None
        self.up = False
        self.counters["link_lost"] += 1
        if self.url.mode == "udpin":
            self.peer = None           # keep listening; the next HEARTBEAT names the sender
        return LinkLost(silent_s)

    # -- sending ----------------------------------------------------------------------
    def _send(self, msg) -> bool:
        if self.peer is None:
            return False
        if self.signed:
            keep_near_wall_clock(self.mav)
        try:
            buf = msg.pack(self.mav)
            self.sock.sendto(buf, self.peer)
        except (OSError, ValueError, TypeError, OverflowError):   # struct errors, ICMP
            self.counters["mav_tx_err"] += 1
            return False
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        return True

    def send_setpoint(self, accel_ned_mps2) -> bool:
        """SET_POSITION_TARGET_LOCAL_NED (messages.mavlink_profile); False if refused
        (non-finite or absurd: never on the wire) or not sent."""
        if accel_refusal(accel_ned_mps2) is not None:
            self.counters["setpoints_refused"] += 1
            return False
        msg = encode_setpoint(accel_ned_mps2, self.last_time_boot_ms, self.sysid, AUTOPILOT_COMPID)
        ok = self._send(msg)
        if ok:
            self.counters["setpoints_tx"] += 1
            self.last_setpoint_ned_mps2 = tuple(float(np.float32(a)) for a in (msg.afx, msg.afy, msg.afz))
        return ok

    def send_attitude(self, roll_rad: float, pitch_rad: float, throttle: float) -> bool:
        """SET_ATTITUDE_TARGET (messages.mavlink_profile); False if not finite (never on
        the wire) or not sent. Counted as a setpoint too."""
        try:
            msg = encode_attitude_target(roll_rad, pitch_rad, throttle, self.last_time_boot_ms,
                                         self.sysid, AUTOPILOT_COMPID)
        except ValueError:
            self.counters["setpoints_refused"] += 1
            return False
        ok = self._send(msg)
        if ok:
            self.counters["setpoints_tx"] += 1
            self.counters["attitude_tx"] += 1
        return ok

    def send_command(self, command: int, params: tuple[float, ...], confirmation: int = 0) -> bool:
        p = (list(params) + [0.0] * 7)[:7]
        return self._send(mav.MAVLink_command_long_message(self.sysid, AUTOPILOT_COMPID, command,
                                                           confirmation & 0xFF, *p))

    def send_heartbeat(self) -> bool:
        """Our own presence (MAVSDK and QGC list the companion as a component)."""
        return self._send(mav.MAVLink_heartbeat_message(
            mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0,
            mav.MAV_STATE_ACTIVE, 3))
