"""The companion's MAVLink adapter: one link (UDP socket or serial port) to one autopilot,
decoded at the edge.

Like ArduPilot's AP_Follow ``handle_msg``: only messages from our vehicle (sysid, compid 1)
are looked at, one decoder per message id turns each into a small record in SI units and
the shared NED frame, and the validity checks live here and nowhere else. Everything the
wire carries is distrusted: each UDP datagram is parsed on its own
(messages.mavlink_datagram), a serial byte stream by its StreamFramer (a false frame
start in line noise costs one byte, not the real frame behind it), a bad frame is
counted and dropped, and no exception from the wire reaches the loop.

Own position and time: GLOBAL_POSITION_INT and SYSTEM_TIME go through
companion.fix.FixSupervisor, which places the vehicle in the scenario's ``[origin]``
frame and on UTC, or refuses (and says why); an OwnFix record is only ever a placed
fix. LOCAL_POSITION_NED (about the autopilot's own origin) is not read.

URL syntax (mavproxy / MAVSDK style; ``udp`` is ``udpin``, ``udp://`` and ``udpin://``
forms are accepted too):

    udpin:HOST:PORT    bind HOST:PORT and answer whoever our vehicle sends from (PX4's
                       onboard link streams to us; the default, 127.0.0.1 only)
    udpout:HOST:PORT   send to HOST:PORT from an ephemeral port (an autopilot that listens)
    serial:DEVICE:BAUD a UART to the autopilot (e.g. serial:/dev/ttyAMA0:921600), raw
                       8N1, no flow control: PX4's TELEM2 / ArduPilot's SERIALn at the
                       same baud rate

Signing (a swarm key given: ``[security] key_file`` or ``--signing-key``): MAVLink 2
signing as PX4 does it (messages.signing): everything we send is signed (link_id
AUTOPILOT_LINK_ID, timestamp from the wall clock); unsigned input other than HEARTBEAT
and RADIO_STATUS is refused by the parser, and so is a bad signature or a replayed
timestamp (counted mav_unsigned / mav_bad_signature, both in mav_sig_refused). Stricter
than the parser: an unsigned HEARTBEAT is counted and ignored too, so a third process on
our port can neither move the link's peer address (where setpoints go) nor keep a dead
link up.

Times: an own fix carries the autopilot's UTC (companion.fix, "Clock"); link supervision
(HEARTBEAT timeout) is on the companion's wall clock, since a silent link has no vehicle
clock to read.

Over 400 lines: one class, the link, whose decoders share its clocks, counters and the
fix supervisor they feed.
"""
from __future__ import annotations

import math
import os
import socket
import struct
import termios
import time
import tty
from collections import Counter
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mav

from companion.fix import FixSupervisor, Origin, PlacedFix
from messages.config import ConfigError
from messages.mavlink_datagram import FrameFields, StreamFramer, datagram_messages, scalar_positions
from messages.mavlink_profile import (
    AUTOPILOT_COMPID,
    AUTOPILOT_PX4,
    COMPANION_COMPID,
    Px4Mode,
    advertises_accel_setpoints,
    attitude_target_frame,
    checked_setpoint_frame,
    decode_px4_custom_mode,
    encode_attitude_target,
    encode_setpoint,
    setpoint_accel,
)
from messages.signing import AUTOPILOT_LINK_ID, SignatureFirstMAVLink, keep_near_wall_clock, setup_signing

MAX_DATAGRAM = 2048
MAX_DATAGRAMS_PER_POLL = 256      # a flood can't starve the bus and the status
RCVBUF_BYTES = 1 << 20
SERIAL_READ_BYTES = 4096
_FLOAT32X3 = struct.Struct("<3f")  # a setpoint's acceleration as the wire carries it
_GPI = mav.MAVLink_global_position_int_message
_GPI_ID = _GPI.id
_GPI_BOOT, _GPI_LAT, _GPI_LON, _GPI_ALT, _GPI_VX, _GPI_VY, _GPI_VZ = scalar_positions(
    _GPI, "time_boot_ms", "lat", "lon", "alt", "vx", "vy", "vz")
MAX_MUTED_STREAMS = 64            # PX4's onboard link streams about a dozen
SYSTEM_TIME_HZ = 1.0              # asked of the autopilot: PX4's default, ArduPilot's EXTRA3
# termios speeds a companion's UART may run at (PX4 TELEM2 and ArduPilot SERIALn_BAUD
# offer 57600..921600; 1500000 for fast onboard links).
SERIAL_BAUDS = {b: getattr(termios, f"B{b}") for b in (9600, 19200, 38400, 57600, 115200, 230400,
                                                       460800, 500000, 921600, 1000000, 1500000)
                if hasattr(termios, f"B{b}")}


@dataclass(frozen=True)
class MavlinkUrl:
    mode: str           # "udpin" | "udpout" | "serial"
    host: str           # serial: the device path
    port: int           # serial: the baud rate

    def __str__(self) -> str:
        return f"{self.mode}:{self.host}:{self.port}"


def parse_mavlink_url(text: str) -> MavlinkUrl:
    scheme, sep, rest = text.partition(":")
    rest = rest[2:] if rest.startswith("//") else rest
    host, sep2, port_s = rest.rpartition(":")
    if scheme == "serial":
        if not sep2 or not host or not port_s.isdigit() or int(port_s) not in SERIAL_BAUDS:
            raise ConfigError(f"--mavlink {text!r}: expected serial:DEVICE:BAUD with BAUD one of "
                              f"{', '.join(map(str, sorted(SERIAL_BAUDS)))} "
                              "(e.g. serial:/dev/ttyAMA0:921600)")
        return MavlinkUrl("serial", host, int(port_s))
    mode = {"udp": "udpin", "udpin": "udpin", "udpout": "udpout"}.get(scheme)
    if not sep or not sep2 or mode is None or not port_s.isdigit() or not 1 <= int(port_s) <= 65535:
        raise ConfigError(f"--mavlink {text!r}: expected udpin:HOST:PORT, udpout:HOST:PORT or "
                          "serial:DEVICE:BAUD (e.g. udpin:127.0.0.1:14540)")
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
class OwnFix(PlacedFix):
    """GLOBAL_POSITION_INT placed by companion.fix (PlacedFix: our vehicle in the shared
    NED frame, at the UTC its autopilot measured it), and when its datagram was read."""
    rx_perf_s: float     # time.perf_counter() when its datagram was read (latency probe)


@dataclass(frozen=True)
class CommandAck:
    command: int
    result: int


# ------------------------------------------------------------------------------- link

class AutopilotLink:
    """One vehicle's MAVLink link. ``poll`` drains the socket into records; ``tick``
    reports a lost link; ``send_*`` never raise and never send a non-finite number."""

    def __init__(self, url: MavlinkUrl, sysid: int, link_timeout_s: float, origin: Origin,
                 clock=time.monotonic, signing_key: bytes | None = None, utc_clock=time.time):
        self.url, self.sysid, self.link_timeout_s, self.clock = url, sysid, link_timeout_s, clock
        self.utc_clock = utc_clock
        self.counters: Counter = Counter()
        self.fix = FixSupervisor(origin)
        self.sock: socket.socket | None = None
        self.serial_fd: int | None = None
        if url.mode == "serial":
            self.serial_fd = _open_serial(url)
        else:
            self.sock = _open_udp(url)
        self.peer: tuple[str, int] | None = (url.host, url.port) if url.mode != "udpin" else None
        self.mav = SignatureFirstMAVLink(None, sysid, COMPANION_COMPID)
        self.framer = StreamFramer(self.mav)    # a serial stream's frames
        self.signed = signing_key is not None
        if signing_key is not None:
            setup_signing(self.mav, signing_key, AUTOPILOT_LINK_ID)
        self.up = False
        self.last_heartbeat_s: float | None = None
        self.last_time_boot_ms = 0
        self.last_setpoint_ned_mps2: tuple[float, float, float] | None = None   # as sent (float32)
        self.airspeed_mps: float | None = None    # VFR_HUD's: the attitude law's, in a wind
        # GPS_RAW_INT's h_acc as a 1-sigma error per horizontal axis (h_acc / sqrt 2, h_acc
        # being the radial 1-sigma), m; 0: not reported. What we publish (VehicleState).
        self.pos_sigma_m = 0.0
        # EXTENDED_SYS_STATE's landed_state (None: none heard): a sortie's gate reads it.
        self.landed_state: int | None = None
        self._decoders = {
            mav.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
            mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position,
            mav.MAVLINK_MSG_ID_SYSTEM_TIME: self._system_time,
            mav.MAVLINK_MSG_ID_COMMAND_ACK: self._command_ack,
            mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._autopilot_version,
            mav.MAVLINK_MSG_ID_VFR_HUD: self._vfr_hud,
            mav.MAVLINK_MSG_ID_GPS_RAW_INT: self._gps_raw,
            mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._extended_sys_state,
        }
        self._wanted = frozenset(self._decoders)
        # The 50 Hz ones read without pymavlink's message object (messages.mavlink_datagram);
        # a signed link's frames all go through pymavlink's signature check.
        self._as_fields = frozenset() if self.signed else frozenset({_GPI_ID})
        # Message ids that came and were not read since the last mute_unread_streams;
        # None: not collected (the node does not mute streams).
        self.unread_ids: set[int] | None = None

    def fileno(self) -> int:
        if self.serial_fd is not None:
            return self.serial_fd
        assert self.sock is not None
        return self.sock.fileno()

    def close(self) -> None:
        if self.serial_fd is not None:
            os.close(self.serial_fd)
            self.serial_fd = None
        if self.sock is not None:
            self.sock.close()

    # -- receiving --------------------------------------------------------------------
    def poll(self) -> list:
        out: list = []
        if self.serial_fd is not None:
            self._poll_serial(out)
            return out
        assert self.sock is not None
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

    def _poll_serial(self, out: list) -> None:
        assert self.serial_fd is not None
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                data = os.read(self.serial_fd, SERIAL_READ_BYTES)
            except BlockingIOError:
                return
            except OSError:            # the other end went away (a pty closed, a USB unplug)
                self.counters["mav_sock_err"] += 1
                return
            if not data:
                return
            self.counters["mav_datagrams"] += 1
            self._messages(self.framer.feed(data), None, time.perf_counter(), out)

    def _datagram(self, data: bytes, addr, rx_perf_s: float, out: list) -> None:
        msgs, cut_short = datagram_messages(self.mav, data, self._wanted, self.unread_ids,
                                            self._as_fields)
        if cut_short:
            self.counters["mav_bad"] += 1
        self._messages(msgs, addr, rx_perf_s, out)

    def _messages(self, msgs, addr, rx_perf_s: float, out: list) -> None:
        for msg in msgs:
            if type(msg) is FrameFields:   # an unsigned GLOBAL_POSITION_INT (as_fields)
                if msg.src_system != self.sysid or msg.src_component != AUTOPILOT_COMPID:
                    self.counters["mav_other_src"] += 1
                    continue
                self.counters["mav_msgs"] += 1
                t = msg.fields
                record = self._place(t[_GPI_BOOT], t[_GPI_LAT], t[_GPI_LON], t[_GPI_ALT],
                                     t[_GPI_VX], t[_GPI_VY], t[_GPI_VZ], rx_perf_s)
                if record is not None:
                    out.append(record)
                continue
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
            out.append(LinkUp())
        armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        custom = msg.custom_mode if msg.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED else 0
        return Heartbeat(armed, decode_px4_custom_mode(custom), int(msg.autopilot), int(custom))

    def _autopilot_version(self, msg, *_):
        return AutopilotVersion(advertises_accel_setpoints(msg.flight_custom_version))

    def _global_position(self, msg, _addr, rx_perf_s: float, _out):
        return self._place(msg.time_boot_ms, msg.lat, msg.lon, msg.alt, msg.vx, msg.vy, msg.vz,
                           rx_perf_s)

    def _place(self, time_boot_ms, lat, lon, alt, vx, vy, vz, rx_perf_s: float) -> OwnFix | None:
        fix = self.fix.on_global_position(time_boot_ms, lat, lon, alt, vx, vy, vz, self.clock())
        if fix is None:
            return None
        self.last_time_boot_ms = fix.time_boot_ms
        return OwnFix(fix.time_utc_s, fix.time_boot_ms, fix.pos_ned_m, fix.vel_ned_mps,
                      fix.lat_deg, fix.lon_deg, fix.alt_m, rx_perf_s)

    def _gps_raw(self, msg, *_):
        h_acc = getattr(msg, "h_acc", 0)         # a MAVLink 2 extension: 0 if absent
        ok = msg.fix_type >= mav.GPS_FIX_TYPE_3D_FIX and 0 < h_acc < 1_000_000
        self.pos_sigma_m = h_acc / 1000.0 / math.sqrt(2.0) if ok else 0.0
        return None

    def _vfr_hud(self, msg, *_):
        a = float(msg.airspeed)
        self.airspeed_mps = a if math.isfinite(a) and 0.0 <= a < 200.0 else None
        return None

    def _extended_sys_state(self, msg, *_):
        self.landed_state = int(msg.landed_state)
        return None

    def _system_time(self, msg, *_):
        self.fix.on_system_time(msg.time_unix_usec, msg.time_boot_ms, self.utc_clock())
        return None

    def _command_ack(self, msg, *_):
        if msg.target_system not in (0, self.sysid) or \
                msg.target_component not in (0, COMPANION_COMPID):
            return None
        return CommandAck(msg.command, msg.result)

    def tick(self) -> LinkLost | None:
        """LinkLost once, when no HEARTBEAT came for link_timeout_s (wall clock)."""
        self.fix.check_absent(self.clock())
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

    def mute_unread_streams(self, submit, muted: set[int]) -> None:
        """Ask the autopilot to stop each stream that came and is not read (interval -1),
        once per id in ``muted`` (the caller's; cleared at link-up), at most
        MAX_MUTED_STREAMS of them: anyone on the link can make up ids. Only for a link that
        serves the companion alone: a stream switched off is off for everyone on it."""
        assert self.unread_ids is not None
        for msgid in sorted(self.unread_ids - muted)[:max(0, MAX_MUTED_STREAMS - len(muted))]:
            muted.add(msgid)
            submit(mav.MAV_CMD_SET_MESSAGE_INTERVAL, (msgid, -1))
        self.unread_ids.clear()

    def request_streams(self, submit, rate_hz: float) -> None:
        """Ask for what the companion reads: its position at the guidance rate, UTC at 1 Hz."""
        submit(mav.MAV_CMD_SET_MESSAGE_INTERVAL, (mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 1e6 / rate_hz))
        submit(mav.MAV_CMD_SET_MESSAGE_INTERVAL, (mav.MAVLINK_MSG_ID_SYSTEM_TIME, 1e6 / SYSTEM_TIME_HZ))

    # -- sending ----------------------------------------------------------------------
    def _send(self, msg) -> bool:
        if self.peer is None:
            return False
        if self.signed:
            keep_near_wall_clock(self.mav)
        try:
            buf = msg.pack(self.mav)
        except (ValueError, TypeError, OverflowError, struct.error):   # a field out of range
            self.counters["mav_tx_err"] += 1
            return False
        return self._write(buf)

    def _write(self, buf: bytes) -> bool:
        """One frame out, numbered with our next sequence number (self.mav.seq)."""
        if self.peer is None:
            return False
        try:
            if self.serial_fd is not None:
                if os.write(self.serial_fd, buf) != len(buf):
                    raise BlockingIOError       # UART buffer full: a frame cut is a frame lost
            else:
                assert self.sock is not None
                self.sock.sendto(buf, self.peer)
        except OSError:                # ICMP port unreachable, a full UART
            self.counters["mav_tx_err"] += 1
            return False
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        return True

    def send_setpoint(self, accel_ned_mps2) -> bool:
        """SET_POSITION_TARGET_LOCAL_NED (messages.mavlink_profile); False if refused
        (non-finite or absurd: never on the wire) or not sent."""
        boot_ms = self.last_time_boot_ms
        try:
            a = setpoint_accel(accel_ned_mps2)
            if self.signed:
                ok = self._send(encode_setpoint(a, boot_ms, self.sysid, AUTOPILOT_COMPID))
            else:
                ok = self._write(checked_setpoint_frame(a, boot_ms, self.sysid, AUTOPILOT_COMPID,
                                                        self.mav.seq, self.sysid, COMPANION_COMPID))
        except ValueError:
            self.counters["setpoints_refused"] += 1
            return False
        if ok:
            self.counters["setpoints_tx"] += 1
            self.last_setpoint_ned_mps2 = _FLOAT32X3.unpack(_FLOAT32X3.pack(*a))
        return ok

    def send_attitude(self, roll_rad: float, pitch_rad: float, throttle: float) -> bool:
        """SET_ATTITUDE_TARGET (messages.mavlink_profile); False if not finite (never on
        the wire) or not sent. Counted as a setpoint too."""
        boot_ms = self.last_time_boot_ms
        try:
            if self.signed:
                ok = self._send(encode_attitude_target(roll_rad, pitch_rad, throttle, boot_ms,
                                                       self.sysid, AUTOPILOT_COMPID))
            else:
                ok = self._write(attitude_target_frame(
                    roll_rad, pitch_rad, throttle, boot_ms, self.sysid, AUTOPILOT_COMPID,
                    self.mav.seq, self.sysid, COMPANION_COMPID))
        except ValueError:
            self.counters["setpoints_refused"] += 1
            return False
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


def _open_udp(url: MavlinkUrl) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        sock.bind((url.host, url.port) if url.mode == "udpin" else ("", 0))
    except OSError as e:
        sock.close()
        raise ConfigError(f"--mavlink {url}: cannot bind: {e.strerror}") from None
    sock.setblocking(False)
    return sock


def _open_serial(url: MavlinkUrl) -> int:
    """The UART raw (8N1, no echo, no flow control, no line discipline) at the baud rate."""
    try:
        fd = os.open(url.host, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    except OSError as e:
        raise ConfigError(f"--mavlink {url}: cannot open {url.host}: {e.strerror}") from None
    try:
        tty.setraw(fd)
        attrs = termios.tcgetattr(fd)
        attrs[2] = (attrs[2] & ~(termios.CRTSCTS | termios.CSTOPB | termios.PARENB)) \
            | termios.CLOCAL | termios.CREAD | termios.CS8
        attrs[4] = attrs[5] = SERIAL_BAUDS[url.port]
        termios.tcsetattr(fd, termios.TCSANOW, attrs)
    except (OSError, termios.error) as e:
        os.close(fd)
        raise ConfigError(f"--mavlink {url}: {url.host} is not a serial port: {e}") from None
    return fd
