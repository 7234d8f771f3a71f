"""Reading a run's .tlog files back into time series.

A .tlog is what QGroundControl writes: per record a big-endian uint64 timestamp (us)
then one raw MAVLink frame. pymavlink's mavutil reads these files (tests check it does);
here the records are split by their headers and only the messages the report needs are
decoded, by pymavlink's own MAVLink.decode (CRC checked, MAVLink 2 zero-truncation
undone), which is several times faster than mavutil.recv_match over every message.
A torn last record (a process killed mid-write) ends the reading; bad frames are
skipped and counted.

Frame and clock: positions come from GLOBAL_POSITION_INT placed in the scenario's
``[origin]`` frame by the companion's own conversion (companion.fix), because each
vehicle's LOCAL_POSITION_NED is about its own origin and its time_boot_ms about its own
boot. Times are the records' stamps (the SITL's simulated UTC of each message) less the
run's start, the earliest stamp of the run's logs: every vehicle's first record is its
SYSTEM_TIME at t = 0 (sitl.endpoint, swarm.lockstep).
"""
from __future__ import annotations

import multiprocessing
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mav

from companion.fix import Origin, place_global_position

_V2, _V1 = 0xFD, 0xFE
_SIGNED = 0x01


@dataclass
class Track:
    """One vehicle's GLOBAL_POSITION_INT history (in the shared NED frame) and setpoints."""
    sysid: int
    t_s: np.ndarray           # s since the run's start (simulated)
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


def first_stamp_us(path: str | Path) -> int | None:
    """The stamp of a log's first record: its vehicle's run start (see the module doc)."""
    return next((stamp for stamp, _ in frames(Path(path).read_bytes())), None)


def read_track(path: str | Path, sysid: int | None, origin: Origin,
               start_us: int | None = None) -> Track:
    """``start_us``: the run's start (default: this log's first record)."""
    data = Path(path).read_bytes()
    decoder = mav.MAVLink(None)
    decoder.robust_parsing = True
    rows: dict[int, tuple] = {}
    sps: dict[int, tuple] = {}
    bad = 0
    want = {mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED}
    for stamp, frame in frames(data):
        if start_us is None:
            start_us = stamp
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
        # per time_boot_ms, timed by its stamp.
        t_s = (stamp - start_us) / 1e6
        if msg.get_msgId() == mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            if msg.time_boot_ms not in rows:
                pos, vel, *_ = place_global_position(origin, msg.lat, msg.lon, msg.alt,
                                                     msg.vx, msg.vy, msg.vz)
                rows[msg.time_boot_ms] = (t_s, *pos, *vel)
        elif msg.type_mask & 0x0FFF == 0x0C3F:
            sps.setdefault(msg.time_boot_ms, (t_s, msg.afx, msg.afy, msg.afz))
    a = np.array([rows[k] for k in sorted(rows)], dtype=float).reshape(-1, 7)
    sp = np.array([sps[k] for k in sorted(sps)], dtype=float).reshape(-1, 4)
    return Track(sysid if sysid is not None else -1, a[:, 0], a[:, 1:4], a[:, 4:7],
                 sp[:, 0], sp[:, 1:4], bad)


# From this many logs on, half are read in a forked child on the other core: decoding a
# 101-vehicle run's logs took 3 s of its report.
PARALLEL_FROM = 16


def _read_tracks(jobs) -> list[Track]:
    return [read_track(*job) for job in jobs]


def read_run(out_dir: Path, sysids: list[int], origin: Origin) -> dict[int, Track]:
    paths = {s: Path(out_dir) / f"vehicle_{s}.tlog" for s in sysids}
    starts = [u for p in paths.values() if (u := first_stamp_us(p)) is not None]
    start = min(starts) if starts else None
    jobs = [(p, s, origin, start) for s, p in paths.items()]
    if len(jobs) >= PARALLEL_FROM:
        try:
            ctx = multiprocessing.get_context("fork")
        except ValueError:   # no fork on this platform: all of them here
            ctx = None
        if ctx is not None:
            with ctx.Pool(1) as pool:
                half = pool.apply_async(_read_tracks, (jobs[len(jobs) // 2:],))
                tracks = _read_tracks(jobs[:len(jobs) // 2]) + half.get(timeout=600)
            return dict(zip(paths, tracks))
    return {s: read_track(*job) for s, job in zip(paths, jobs)}
