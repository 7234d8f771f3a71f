"""The lockstep tlogs' records for every vehicle and many ticks at once.

What ``sitl.streams``' builders and pymavlink's ``pack`` make of one vehicle at one tick
(``swarm.lockstep`` logged every message that way: 67 a vehicle-second, 8.6 s of CPU for
a 101-vehicle minute), made here for (ticks x vehicles) rows with numpy: the same field
values by the same floating-point operations (math's own sin, cos and hypot, row by
row, where numpy's could differ in the last bit), packed into MAVLink 2 frames as
pymavlink packs them (payload in wire order, trailing zeros truncated, CRC-16/MCRF4XX
with the message's CRC extra), each behind its tlog stamp. Bit for bit the builders'
bytes: tests/test_tlog_rows.py packs hand-made fleets, hold, attitude and
non-finite rows included, both ways.

The 1 Hz streams (HEARTBEAT, SYSTEM_TIME) stay with the builders themselves
(``swarm.lockstep``): a tiny share of the messages.
"""
from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mav

from messages.mavlink_profile import ATTITUDE_TYPE_MASK, SETPOINT_FRAME, SETPOINT_TYPE_MASK
from sitl.modes import Mode
from sitl.streams import HOLD_TARGET_MASK, finite_rows
from swarm import fix_rows
from swarm.logs import x25_rows

_STAMP = 8                      # a tlog record's big-endian uint64 stamp
_HEADER = 10                    # MAVLink 2: magic, len, incompat, compat, seq, sys, comp, id x3
_SEQ = mav.MAVLink(None).seq    # pack() stamps the link's seq, which only send() advances


def _rowwise(fn, nargs: int):
    """A math function row by row: numpy's own sin, cos, hypot may differ from the
    builders' math ones in the last bit."""
    ufunc = np.frompyfunc(fn, nargs, 1)
    return lambda *a: ufunc(*a).astype(float)


_cos, _sin, _hypot = _rowwise(math.cos, 1), _rowwise(math.sin, 1), _rowwise(math.hypot, 2)
_clamp01 = _rowwise(lambda x: min(max(x, 0.0), 1.0), 1)   # the builders' min(max()) (signed zeros)


def _ints(x: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """``sitl.streams._clampi``: round half to even as round() does, then clamp (inputs
    finite)."""
    return np.clip(np.rint(x), lo, hi).astype(np.int64)


class FramePacker:
    """pymavlink's ``msg.pack(MAVLink(None, srcSystem, srcComponent))`` for many rows of
    one message type: the payload by the message's own struct layout (wire order,
    arrays in place), MAVLink 2 zero truncation (at least one byte kept), header with
    seq 0, CRC over header and payload plus the CRC extra."""

    def __init__(self, msgtype):
        self.msgtype = msgtype
        codes = re.findall(r"(\d*)([a-zA-Z])", msgtype.unpacker.format)
        fields = []
        for name, (count, code), n in zip(msgtype.ordered_fieldnames, codes,
                                          msgtype.array_lengths):
            assert (int(count) if count else 1) == max(n, 1), msgtype   # one code per field
            fields.append((name, "<" + code, (n,)) if n else (name, "<" + code))
        self.dtype = np.dtype(fields)
        self.size = self.dtype.itemsize
        assert self.size == msgtype.unpacker.size

    def records(self, stamps_us: np.ndarray, sysids: np.ndarray, compid: int,
                **values) -> list[bytes]:
        """One tlog record (stamp + frame) a row; ``values``: every field by name, an
        array of rows (or a scalar for all), as the message's constructor takes them."""
        m = len(stamps_us)
        payload = np.zeros(m, self.dtype)
        for name in self.msgtype.ordered_fieldnames:
            payload[name] = values[name]
        body = payload.view(np.uint8).reshape(m, self.size)
        nonzero = body != 0
        last = np.where(nonzero.any(axis=1), self.size - np.argmax(nonzero[:, ::-1], axis=1), 0)
        plen = np.maximum(last, 1)
        width = _STAMP + _HEADER + self.size + 2
        rec = np.zeros((m, width), np.uint8)
        rec[:, :_STAMP] = np.asarray(stamps_us, ">u8").reshape(m, 1).view(np.uint8)
        msgid = self.msgtype.id
        rec[:, 8] = mav.PROTOCOL_MARKER_V2
        rec[:, 9] = plen
        rec[:, 12] = _SEQ
        rec[:, 13] = sysids
        rec[:, 14] = compid
        rec[:, 15], rec[:, 16], rec[:, 17] = msgid & 0xFF, (msgid >> 8) & 0xFF, msgid >> 16
        cols = np.arange(self.size)
        rec[:, 18:18 + self.size] = np.where(cols[None, :] < plen[:, None], body, 0)
        # CRC over header[1:] + payload, then the CRC extra right after it.
        crc_in = np.zeros((m, _HEADER - 1 + self.size + 1), np.uint8)
        crc_in[:, :_HEADER - 1 + self.size] = rec[:, 9:18 + self.size]
        crc_in[np.arange(m), _HEADER - 1 + plen] = self.msgtype.crc_extra
        crc = x25_rows(crc_in, _HEADER - 1 + plen + 1)     # swarm.logs: MAVLink's CRC
        end = _STAMP + _HEADER + plen
        rows = np.arange(m)
        rec[rows, end] = crc & 0xFF
        rec[rows, end + 1] = crc >> 8
        flat = rec.tobytes()
        return [flat[r * width:r * width + e + 2] for r, e in enumerate(end.tolist())]


@dataclass
class Rows:
    """(ticks x vehicles) rows of what ``streams.FleetSnapshot`` and ``view_of`` read,
    cleaned as they clean them (``finite_rows``); row r is tick r // n, vehicle r % n."""
    stamps_us: np.ndarray     # the tlog stamp of the row's tick
    boot_ms: np.ndarray       # time_boot_ms (the vehicle's own boot clock), u32
    pos: np.ndarray
    vel: np.ndarray
    euler: np.ndarray
    rates: np.ndarray
    airspeed: np.ndarray
    throttle: np.ndarray
    mode: np.ndarray
    accel_sp: np.ndarray
    hold_alt: np.ndarray
    hold_speed: np.ndarray
    attitude_sp: np.ndarray
    home: np.ndarray          # the vehicle's home, plant frame
    local_origin: np.ndarray  # its LOCAL_POSITION_NED origin, plant frame
    sysid: np.ndarray


def rows_of(ticks, epoch_us: int, sysids, homes, local_origins, boot_offsets_us) -> Rows:
    """``ticks``: (sim time s, fleet arrays, command arrays) per tick, the arrays as
    ``swarm.lockstep._Logs`` sends them (names of Fleet and Commands)."""
    n = len(sysids)
    t = np.repeat(np.asarray([f["time_s"] for _, f, _ in ticks], float), n)
    sim_us = np.rint(np.where(np.isfinite(t), t, 0.0) * 1e6).astype(np.int64)  # FleetSnapshot's
    boot = ((sim_us + np.tile(np.asarray(boot_offsets_us, np.int64), len(ticks))) // 1000) \
        & 0xFFFFFFFF

    def stack(get, width=None):
        a = finite_rows(np.concatenate([np.asarray(get(f, c), float).reshape(n, -1)
                                        for _, f, c in ticks]))
        return a if width else a.reshape(-1)

    def attitude(c):    # FleetSnapshot: the command's attitude when it has one a vehicle
        att = c.get("attitude")
        return att if att is not None and len(att) == n else np.zeros((n, 3))

    stamps = epoch_us + np.array([int(ts * 1e6) for ts, _, _ in ticks], np.int64)  # TlogWriter
    return Rows(
        stamps_us=np.repeat(stamps, n), boot_ms=boot,
        pos=stack(lambda f, c: f["pos_ned_m"], 3), vel=stack(lambda f, c: f["vel_ned_mps"], 3),
        euler=stack(lambda f, c: f["euler_rad"], 3),
        rates=stack(lambda f, c: f["rates_body_rps"], 3),
        airspeed=stack(lambda f, c: f["airspeed_mps"]), throttle=stack(lambda f, c: f["throttle"]),
        mode=np.concatenate([np.asarray(c["mode"], np.int64) for _, _, c in ticks]),
        accel_sp=stack(lambda f, c: c["accel_ned_mps2"], 3),
        hold_alt=stack(lambda f, c: c["hold_alt_m"]), hold_speed=stack(lambda f, c: c["hold_speed_mps"]),
        attitude_sp=stack(lambda f, c: attitude(c), 3),
        home=np.tile(np.asarray(homes, float).reshape(n, 3), (len(ticks), 1)),
        local_origin=np.tile(np.asarray(local_origins, float).reshape(n, 3), (len(ticks), 1)),
        sysid=np.tile(np.asarray(sysids, np.int64), len(ticks)))


_I32, _I16 = (-2**31, 2**31 - 1), (-2**15, 2**15 - 1)


def global_position_int(r: Rows, origin) -> dict:
    """streams.global_position_int: the WGS-84 point of the plant's position (messages.frames'
    conversions, compiled: swarm.fix_rows, bit for bit), the velocity in the NED axes
    there, the altitude above home, the heading."""
    lat, lon, alt, vel = fix_rows.geodetic_rows(r.pos, r.vel, origin)
    return dict(time_boot_ms=r.boot_ms, lat=_ints(lat * 1e7, *_I32), lon=_ints(lon * 1e7, *_I32),
                alt=_ints(alt * 1000, *_I32),
                relative_alt=_ints((r.home[:, 2] - r.pos[:, 2]) * 1000, *_I32),
                vx=_ints(vel[:, 0] * 100, *_I16), vy=_ints(vel[:, 1] * 100, *_I16),
                vz=_ints(vel[:, 2] * 100, *_I16),
                hdg=_ints(np.degrees(r.euler[:, 2]) % 360.0 * 100.0, 0, 35999))


def local_position_ned(r: Rows) -> dict:
    p = r.pos - r.local_origin
    return dict(time_boot_ms=r.boot_ms, x=p[:, 0], y=p[:, 1], z=p[:, 2],
                vx=r.vel[:, 0], vy=r.vel[:, 1], vz=r.vel[:, 2])


def attitude(r: Rows) -> dict:
    return dict(time_boot_ms=r.boot_ms, roll=r.euler[:, 0], pitch=r.euler[:, 1],
                yaw=r.euler[:, 2], rollspeed=r.rates[:, 0], pitchspeed=r.rates[:, 1],
                yawspeed=r.rates[:, 2])


def position_target_local_ned(r: Rows, origin) -> dict:
    """The acceleration in OFFBOARD; in any other mode the hold targets (altitude as z
    in the vehicle's local frame, the hold speed along the heading)."""
    off = r.mode == Mode.OFFBOARD
    yaw = r.euler[:, 2]
    z = origin.alt_amsl_m - r.hold_alt - r.local_origin[:, 2]
    zero = np.zeros(len(off))
    return dict(time_boot_ms=r.boot_ms, coordinate_frame=SETPOINT_FRAME,
                type_mask=np.where(off, SETPOINT_TYPE_MASK, HOLD_TARGET_MASK),
                x=0.0, y=0.0, z=np.where(off, 0.0, z),
                vx=np.where(off, 0.0, r.hold_speed * _cos(yaw)),
                vy=np.where(off, 0.0, r.hold_speed * _sin(yaw)), vz=0.0,
                afx=np.where(off, r.accel_sp[:, 0], zero), afy=np.where(off, r.accel_sp[:, 1], zero),
                afz=np.where(off, r.accel_sp[:, 2], zero), yaw=0.0, yaw_rate=0.0)


def attitude_target(r: Rows) -> dict:
    """The companion's attitude in the attitude mode; wings level at the pitch and
    throttle flown in hold; the attitude flown otherwise. Quaternion by
    messages.frames.quat_from_euler's expressions, yaw 0."""
    att, hold = r.mode == Mode.ATTITUDE, r.mode == Mode.HOLD
    roll = np.where(att, r.attitude_sp[:, 0], np.where(hold, 0.0, r.euler[:, 0]))
    pitch = np.where(att, r.attitude_sp[:, 1], r.euler[:, 1])
    thrust = np.where(att, r.attitude_sp[:, 2], _clamp01(r.throttle))
    cr, sr, cp, sp = _cos(roll / 2), _sin(roll / 2), _cos(pitch / 2), _sin(pitch / 2)
    cy, sy = math.cos(0.0 / 2), math.sin(0.0 / 2)
    q = np.column_stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                         cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])
    return dict(time_boot_ms=r.boot_ms, type_mask=ATTITUDE_TYPE_MASK, q=q, body_roll_rate=0.0,
                body_pitch_rate=0.0, body_yaw_rate=0.0, thrust=thrust)


def vfr_hud(r: Rows, origin) -> dict:
    _, _, alt, _ = fix_rows.geodetic_rows(r.pos, r.vel, origin)
    return dict(airspeed=r.airspeed, groundspeed=_hypot(r.vel[:, 0], r.vel[:, 1]),
                heading=_ints(np.degrees(r.euler[:, 2]) % 360.0, 0, 359),
                throttle=_ints(_clamp01(r.throttle) * 100, 0, 2**16 - 1), alt=alt,
                climb=-r.vel[:, 2])


# The streams made here, by builder name: (message class, field maker, takes the origin).
MAKERS: dict[str, tuple[Any, Callable[..., dict], bool]] = {
    "global_position_int": (mav.MAVLink_global_position_int_message, global_position_int, True),
    "local_position_ned": (mav.MAVLink_local_position_ned_message, local_position_ned, False),
    "attitude": (mav.MAVLink_attitude_message, attitude, False),
    "position_target_local_ned": (mav.MAVLink_position_target_local_ned_message,
                                  position_target_local_ned, True),
    "attitude_target": (mav.MAVLink_attitude_target_message, attitude_target, False),
    "vfr_hud": (mav.MAVLink_vfr_hud_message, vfr_hud, True),
}
_PACKERS: dict[str, FramePacker] = {}


def records(name: str, r: Rows, origin, compid: int) -> list[bytes]:
    """Stream ``name``'s record for every row of ``r``."""
    msgtype, make, with_origin = MAKERS[name]
    packer = _PACKERS.get(name) or _PACKERS.setdefault(name, FramePacker(msgtype))
    values = make(r, origin) if with_origin else make(r)
    return packer.records(r.stamps_us, r.sysid, compid, **values)
