"""The launcher as a ground station on the SITL's GCS port: it learns each vehicle's
address from the streams it sends there, and sends it PARAM_SETs, as a test or a user
would from QGroundControl or MAVProxy (how a distributed run applies a gps_glitch:
SIM_GPS1_GLTCH_*, sitl.field). Signed with the run's MAVLink key when the links are.
Sockets only; the datagrams it reads are not trusted beyond the header's sysid.
"""
from __future__ import annotations

import math
import socket

from pymavlink.dialects.v20 import common as mav

from messages.mavlink_profile import AUTOPILOT_COMPID
from messages.signing import keep_near_wall_clock, setup_signing

GCS_SYSID = 255
_METRES_PER_DEG = 6_371_000.0 * math.pi / 180.0   # spherical: a glitch's size, not a survey


def glitch_params(offset_ned_m, lat_deg: float) -> dict[str, float]:
    """SIM_GPS1_GLTCH_X/Y/Z (latitude, longitude offsets in deg, altitude in m, as
    ArduPilot's SITL takes them) for an offset in NED metres at latitude ``lat_deg``."""
    n, e, d = offset_ned_m
    return {"SIM_GPS1_GLTCH_X": n / _METRES_PER_DEG,
            "SIM_GPS1_GLTCH_Y": e / (_METRES_PER_DEG * math.cos(math.radians(lat_deg))),
            "SIM_GPS1_GLTCH_Z": -d}


class GcsLink:
    def __init__(self, port: int, key: bytes | None = None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.setblocking(False)
        self.mav = mav.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=mav.MAV_COMP_ID_MISSIONPLANNER)
        self.signed = key is not None
        if key is not None:
            setup_signing(self.mav, key, 0)
        self.addr: dict[int, tuple[str, int]] = {}
        self.sent = 0

    def poll(self) -> None:
        """Drain what the vehicles sent; remember where each sysid sends from."""
        while True:
            try:
                data, addr = self.sock.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                continue
            if len(data) > 5 and data[0] == 0xFD:
                self.addr[data[5]] = addr

    def param_set(self, sysid: int, name: str, value: float) -> bool:
        """Send one PARAM_SET; False if the vehicle has not been heard yet."""
        addr = self.addr.get(sysid)
        if addr is None:
            return False
        if self.signed:
            keep_near_wall_clock(self.mav)
        msg = mav.MAVLink_param_set_message(sysid, AUTOPILOT_COMPID, name.encode(), float(value),
                                            mav.MAV_PARAM_TYPE_REAL32)
        self.sock.sendto(msg.pack(self.mav), addr)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        self.sent += 1
        return True

    def close(self) -> None:
        self.sock.close()
