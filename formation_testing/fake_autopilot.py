"""A minimal MAVLink "autopilot" on a loopback UDP socket, for tests and the benchmark.

It sends what the companion reads (HEARTBEAT, GLOBAL_POSITION_INT, SYSTEM_TIME) and
LOCAL_POSITION_NED with the numbers the caller chooses, ACKs COMMAND_LONG, answers
AUTOPILOT_VERSION as our SITL's PX4 personality does (acceleration setpoints flown),
takes OFFBOARD only while setpoints arrive (PX4's rule, as the SITL does), and records
every setpoint it gets. No physics and no clock of its own: the caller says what time it
is (``time_s``, seconds since the test's start), and the fake maps it as a real
autopilot would: ``time_boot_ms`` from its own boot ``boot_age_s`` earlier, UTC from
``utc_start_s``. Positions are in the scenario frame about ORIGIN; GLOBAL_POSITION_INT
carries them exactly (WGS-84), LOCAL_POSITION_NED about the fake's own EKF origin,
LOCAL_ORIGIN_NED_M away, so a companion that read it would be visibly wrong.
"""
from __future__ import annotations

import socket
import time

from pymavlink.dialects.v20 import common as mav

from messages.frames import ned_to_geodetic, ned_vector_between
from messages.mavlink_profile import (
    ACCEL_SETPOINT_MARKER,
    ARDUPLANE_MODE_GUIDED,
    ARDUPLANE_MODE_LOITER,
    AUTOPILOT_COMPID,
    HOLD_MODE,
    OFFBOARD_MODE,
    PX4_MAIN_MODE_OFFBOARD,
    encode_px4_custom_mode,
)

ORIGIN = (47.397742, 8.545594, 0.0)
UTC_START_S = 1_767_225_600.0          # 2026-01-01T00:00:00Z
LOCAL_ORIGIN_NED_M = (350.0, -1200.0, 0.0)


def boot_age_s(sysid: int) -> float:
    """Each fake boots at its own time: vehicles' boot clocks differ by seconds."""
    return 30.0 + 7.25 * sysid


class FakeAutopilot:
    """``firmware="ardupilot"``: an ArduPlane instead (HEARTBEAT autopilot 3, LOITER 12 /
    GUIDED 15, GUIDED entered without a stream, no acceleration marker); ``offboard``
    then means GUIDED."""

    def __init__(self, sysid: int, companion_addr: tuple[str, int], firmware: str = "px4"):
        self.sysid, self.addr = sysid, companion_addr
        self.ardupilot = firmware == "ardupilot"
        self.attitudes: list = []           # SET_ATTITUDE_TARGET (perf_counter, msg)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.mav = mav.MAVLink(None, sysid, AUTOPILOT_COMPID)
        self.rx = mav.MAVLink(None)
        self.rx.robust_parsing = True
        self.offboard = False
        self.setpoints: list = []           # (perf_counter, msg)
        self.commands: list = []            # COMMAND_LONG messages, in order
        self.boot_age_s = boot_age_s(sysid)
        self.utc_start_s = UTC_START_S
        self.last_system_time_s: float | None = None

    def close(self) -> None:
        self.sock.close()

    def send(self, msg) -> None:
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        self.sock.sendto(buf, self.addr)

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.addr)

    def heartbeat(self) -> None:
        base = (mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_SAFETY_ARMED
                | mav.MAV_MODE_FLAG_GUIDED_ENABLED)
        if self.ardupilot:
            custom = ARDUPLANE_MODE_GUIDED if self.offboard else ARDUPLANE_MODE_LOITER
            autopilot = mav.MAV_AUTOPILOT_ARDUPILOTMEGA
        else:
            custom = encode_px4_custom_mode(OFFBOARD_MODE if self.offboard else HOLD_MODE)
            autopilot = mav.MAV_AUTOPILOT_PX4
        self.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_FIXED_WING, autopilot, base, custom,
                                                mav.MAV_STATE_ACTIVE, 3))

    def boot_ms(self, time_s: float) -> int:
        return int(round((self.boot_age_s + time_s) * 1000))

    def utc_s(self, time_s: float) -> float:
        return self.utc_start_s + time_s

    def system_time(self, time_s: float, utc_error_s: float = 0.0, unix_usec: int | None = None) -> None:
        """SYSTEM_TIME at time_s; ``utc_error_s`` shifts its UTC (a clock step)."""
        self.last_system_time_s = time_s
        usec = (int(round((self.utc_s(time_s) + utc_error_s) * 1e6)) if unix_usec is None
                else unix_usec)
        self.send(mav.MAVLink_system_time_message(usec, self.boot_ms(time_s)))

    def global_position(self, time_s: float, pos_ned_m, vel_ned_mps, boot_ms: int | None = None) -> None:
        lat, lon, alt = ned_to_geodetic(pos_ned_m, *ORIGIN)
        # The velocity in the NED axes where the aircraft is, as a GNSS receiver gives it.
        vn, ve, vd = (int(round(v * 100)) for v in
                      ned_vector_between(vel_ned_mps, ORIGIN[0], ORIGIN[1], lat, lon))
        self.send(mav.MAVLink_global_position_int_message(
            self.boot_ms(time_s) if boot_ms is None else boot_ms, int(round(lat * 1e7)),
            int(round(lon * 1e7)), int(round(alt * 1000)), int(round(-pos_ned_m[2] * 1000)),
            vn, ve, vd, 0))

    def fix(self, time_s: float, pos_ned_m, vel_ned_mps, with_global: bool = True,
            with_time: bool | None = None) -> float:
        """SYSTEM_TIME (``with_time``; by default the first time and then once a second),
        LOCAL_POSITION_NED (about the fake's own origin: never what the companion should
        use), then GLOBAL_POSITION_INT; returns perf_counter at the send of the global
        one (what the companion acts on)."""
        if with_time is None:
            with_time = self.last_system_time_s is None or time_s - self.last_system_time_s >= 1.0
        if with_time:
            self.system_time(time_s)
        local = [p - o for p, o in zip(map(float, pos_ned_m), LOCAL_ORIGIN_NED_M)]
        self.send(mav.MAVLink_local_position_ned_message(self.boot_ms(time_s), *local,
                                                         *map(float, vel_ned_mps)))
        sent = time.perf_counter()
        if with_global:
            self.global_position(time_s, pos_ned_m, vel_ned_mps)
        return sent

    def poll(self) -> list:
        """Read what the companion sent; ACK its commands. Returns the messages."""
        out: list = []
        while True:
            try:
                data, addr = self.sock.recvfrom(4096)
            except (BlockingIOError, ConnectionRefusedError):
                return out
            now = time.perf_counter()
            for m in self.rx.parse_buffer(data) or []:
                if isinstance(m, (mav.MAVLink_bad_data, mav.MAVLink_unknown)):
                    continue
                out.append(m)
                t = m.get_type()
                if t == "SET_POSITION_TARGET_LOCAL_NED":
                    self.setpoints.append((now, m))
                elif t == "SET_ATTITUDE_TARGET":
                    self.attitudes.append((now, m))
                elif t == "COMMAND_LONG":
                    self.commands.append(m)
                    self._ack(m)

    def _ack(self, m) -> None:
        result = mav.MAV_RESULT_ACCEPTED
        if self.ardupilot:
            if m.command == mav.MAV_CMD_DO_SET_MODE and int(m.param2) == ARDUPLANE_MODE_GUIDED:
                self.offboard = True
        elif m.command == mav.MAV_CMD_DO_SET_MODE and int(m.param2) == PX4_MAIN_MODE_OFFBOARD:
            if self.setpoints:
                self.offboard = True
            else:
                result = mav.MAV_RESULT_TEMPORARILY_REJECTED
        self.send(mav.MAVLink_command_ack_message(m.command, result, 0, 0, m.get_srcSystem(),
                                                  m.get_srcComponent()))
        if m.command == mav.MAV_CMD_REQUEST_MESSAGE and not self.ardupilot \
                and int(m.param1) == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            # Like our SITL's PX4 personality: it flies acceleration setpoints.
            self.send(mav.MAVLink_autopilot_version_message(
                0, 0, 0, 0, 0, list(ACCEL_SETPOINT_MARKER), [0] * 8, [0] * 8, 0, 0, 0))
