"""Reading a run's .tlog files back into time series.

A .tlog is what QGroundControl writes: per record a big-endian uint64 timestamp (us)
then one raw MAVLink frame. pymavlink's mavutil reads these files (tests check it does);
here the records are split by their headers and only the messages the report needs are
decoded, by pymavlink's own MAVLink.decode (CRC checked, MAVLink 2 zero-truncation
undone), which is several times faster than mavutil.recv_match over every message.
A torn last record (a process killed mid-write) ends the reading; bad frames are
skipped and counted.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mav

_V2, _V1 = 0xFD, 0xFE
_SIGNED = 0x01


@dataclass
class Track:
    """One vehicle's LOCAL_POSITION_NED history (the shared NED frame) and setpoints."""
    sysid: int
    t_s: np.ndarray           # time_boot_ms / 1000: the run's simulated clock
    pos_ned_m: np.ndarray     # (n, 3)
    vel_ned_mps: np.ndarray   # (n, 3)
    sp_t_s: np.ndarray        # POSITION_TARGET_LOCAL_NED times
    sp_accel_ned_mps2: np.ndarray  # (m, 3) acceleration setpoint in force (OFFBOARD rows)
    bad_frames: int = 0

    def at(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity linearly interpolated at the given times."""
        pos = np.column_stack([np.interp(t_s, self.t_s, self.pos_ned_m[:, k]) for k in range(3)])
        vel = np.column_stack([np.interp(t_s, self.t_s, self.vel_ned_mps[:, k]) for k in range(3)])
        return pos, vel


def frames(data: bytes):
    """(timestamp_us, frame bytes) for every complete record."""
    i, n = 0, len(data)
    while i + 8 + 8 <= n:
        stamp = int.from_bytes(data[i:i + 8], "big")
        magic = data[i + 8]
        if magic == _V2:
            length = 12 + data[i + 9] + (13 if data[i + 10] & _SIGNED else 0)
        elif magic == _V1:
            length = 8 + data[i + 9]
        else:
            return  # lost sync: not a tlog record boundary
        if i + 8 + length > n:
            return  # torn last record
        yield stamp, data[i + 8:i + 8 + length]
        i += 8 + length


def _msgid(frame: bytes) -> int:
    if frame[0] == _V2:
        return frame[7] | (frame[8] << 8) | (frame[9] << 16)
    return frame[5]


def read_track(path: str | Path, sysid: int | None = None) -> Track:
    data = Path(path).read_bytes()
    decoder = mav.MAVLink(None)
    decoder.robust_parsing = True
    rows: dict[int, tuple] = {}
    sps: dict[int, tuple] = {}
    bad = 0
    want = {mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED}
    for _, frame in frames(data):
        if _msgid(frame) not in want:
            continue
        try:
            msg = decoder.decode(bytearray(frame))
        except Exception:  # noqa: BLE001 - pymavlink raises MAVError, struct and index errors
            bad += 1
            continue
        if sysid is not None and msg.get_srcSystem() != sysid:
            continue
        # The vehicle sends the same stream on two links (companion, GCS): keep one row
        # per time stamp.
        if msg.get_msgId() == mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            rows[msg.time_boot_ms] = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
        elif msg.type_mask & 0x0FFF == 0x0C3F:
            sps[msg.time_boot_ms] = (msg.afx, msg.afy, msg.afz)
    t = np.array(sorted(rows), dtype=float)
    a = np.array([rows[k] for k in sorted(rows)], dtype=float).reshape(-1, 6)
    ts = np.array(sorted(sps), dtype=float)
    sp = np.array([sps[k] for k in sorted(sps)], dtype=float).reshape(-1, 3)
    return Track(sysid if sysid is not None else -1, t / 1000.0, a[:, 0:3], a[:, 3:6],
                 ts / 1000.0, sp, bad)


def read_run(out_dir: Path, sysids: list[int]) -> dict[int, Track]:
    return {s: read_track(Path(out_dir) / f"vehicle_{s}.tlog", s) for s in sysids}
