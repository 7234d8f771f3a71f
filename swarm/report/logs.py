"""Reading a run's .tlog files back into time series.

A .tlog is what QGroundControl writes: per record a big-endian uint64 timestamp (us)
then one raw MAVLink frame. pymavlink's mavutil reads these files (tests check it does);
here the records are split by their headers and only the messages the report needs are
decoded, all frames of a type at once by numpy as pymavlink's MAVLink.decode does (CRC
checked, MAVLink 2 zero-truncation undone; any frame that is not plain unsigned MAVLink 2
with a good CRC by MAVLink.decode itself), the walk from record to record and the CRC
compiled (numba), ten times faster than mavutil.recv_match over every message.
A torn last record (a process killed mid-write) ends the reading; bad frames are
skipped and counted.

Frame and clock: positions come from GLOBAL_POSITION_INT placed in the scenario's
``[origin]`` frame by the companion's own conversion (companion.fix, compiled for
rows in sitl.fix_kernels), because each vehicle's LOCAL_POSITION_NED is about its own
origin and its time_boot_ms about its own boot. Times are the records' stamps (the
SITL's simulated UTC of each message) less the run's start, the earliest stamp of the
run's logs: every vehicle's first record is its SYSTEM_TIME at t = 0 (sitl.endpoint,
swarm.run.lockstep).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit
from pymavlink.dialects.v20 import common as mav

from companion.fix import Origin
from sitl.fix_kernels import place_global_position_rows
from sitl.mavlink_pack import x25_rows
from swarm import children

_V2, _V1 = 0xFD, 0xFE
_SIGNED = 0x01


@dataclass
class TlogTrack:
    """One vehicle's GLOBAL_POSITION_INT history (in the shared NED frame) and setpoints."""
    sysid: int
    t_s: np.ndarray           # s since the run's start (simulated)
    pos_ned_m: np.ndarray     # (n, 3)
    vel_ned_mps: np.ndarray   # (n, 3)
    sp_t_s: np.ndarray        # POSITION_TARGET_LOCAL_NED times
    sp_accel_ned_mps2: np.ndarray  # (m, 3) acceleration setpoint in force (OFFBOARD rows)
    bad_frames: int = 0
    # What the plant flew (SIM_STATE: the SITL's GCS link, or a lockstep log of a run
    # with field conditions), a TlogTrack of its own; None where the log has none.
    truth: "TlogTrack | None" = None
    # When the vehicle first said it crashed (its HEARTBEAT's system_status
    # MAV_STATE_EMERGENCY, sitl.landing), s since the run's start; None: it never did.
    crash_t_s: float | None = None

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


def first_stamp_us(path: str | Path) -> int | None:
    """The stamp of a log's first record: its vehicle's run start (see the module doc)."""
    return next((stamp for stamp, _ in frames(Path(path).read_bytes())), None)


def read_track(path: str | Path, sysid: int | None, origin: Origin,
               start_us: int | None = None) -> TlogTrack:
    """``start_us``: the run's start (default: this log's first record)."""
    return track_of(Path(path).read_bytes(), sysid, origin, start_us)


def tracks_of(logs: dict[int, bytes], origin: Origin) -> dict[int, TlogTrack]:
    """``read_run`` of logs held in memory (swarm.run.lockstep's, out_dir None), sysid -> bytes."""
    starts = [u for data in logs.values() if (u := next((st for st, _ in frames(data)), None))
              is not None]
    start = min(starts) if starts else None
    return {s: track_of(data, s, origin, start) for s, data in logs.items()}


def track_of(data: bytes, sysid: int | None, origin: Origin,
             start_us: int | None = None) -> TlogTrack:
    """``read_track`` of a log's bytes."""
    starts, stamps, msgids = _records(data)
    if start_us is None and len(stamps):
        start_us = int(stamps[0])
    buf = np.frombuffer(data, np.uint8)
    gpi = _decoded(buf, data, starts[msgids == mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT],
                   mav.MAVLink_global_position_int_message)
    ptl = _decoded(buf, data, starts[msgids == mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED],
                   mav.MAVLink_position_target_local_ned_message)
    bad = gpi.bad + ptl.bad

    def rows(dec: _Decoded, keep: np.ndarray):
        # The vehicle sends the same stream on two links (companion, GCS): keep one row
        # per time_boot_ms (the first in the file), timed by its stamp.
        keep = keep & (dec.sysid == sysid) if sysid is not None else keep
        at = np.flatnonzero(keep)
        _, first = np.unique(dec.fields["time_boot_ms"][at], return_index=True)
        at = at[first]                                  # sorted by time_boot_ms
        t_s = (stamps[msgids == dec.msgid][at] - (0 if start_us is None else start_us)) / 1e6
        return at, t_s

    at, t_s = rows(gpi, gpi.ok)
    f = gpi.fields[at]
    pos, vel, *_ = place_global_position_rows(origin, f["lat"], f["lon"], f["alt"],
                                              f["vx"], f["vy"], f["vz"])
    sp_at, sp_t = rows(ptl, ptl.ok & (ptl.fields["type_mask"] & 0x0FFF == 0x0C3F))
    sp = ptl.fields[sp_at]
    acc = np.column_stack([sp["afx"], sp["afy"], sp["afz"]]).astype(float).reshape(-1, 3)
    sid = sysid if sysid is not None else -1
    track = TlogTrack(sid, t_s, np.asarray(pos, float).reshape(-1, 3),
                  np.asarray(vel, float).reshape(-1, 3), sp_t, acc, bad,
                  crash_t_s=_crash_time(buf, data, starts, stamps, msgids, sysid, start_us))
    sim = _decoded(buf, data, starts[msgids == mav.MAVLINK_MSG_ID_SIM_STATE],
                   mav.MAVLink_sim_state_message)
    keep = sim.ok & (sim.sysid == sysid) if sysid is not None else sim.ok
    if np.count_nonzero(keep) >= 2:
        g = sim.fields[keep]
        st = (stamps[msgids == sim.msgid][keep] - (0 if start_us is None else start_us)) / 1e6
        # The integer lat/lon (1e-7 deg); the float ones are 0.4 m coarse.
        tpos, tvel, *_ = place_global_position_rows(
            origin, g["lat_int"], g["lon_int"], g["alt"].astype(float) * 1000.0,
            g["vn"].astype(float) * 100.0, g["ve"].astype(float) * 100.0,
            g["vd"].astype(float) * 100.0)
        track.truth = TlogTrack(sid, st, np.asarray(tpos, float).reshape(-1, 3),
                            np.asarray(tvel, float).reshape(-1, 3), sp_t, acc, sim.bad)
    return track


def _crash_time(buf, data, starts, stamps, msgids, sysid, start_us) -> float | None:
    """The first HEARTBEAT of ``sysid`` whose system_status is MAV_STATE_EMERGENCY, what
    both firmwares (and this SITL after a crash) say from then on: s since the start.
    Only the vehicle says it (a companion's HEARTBEAT, logged by the SITL, never does)."""
    hb = _decoded(buf, data, starts[msgids == mav.MAVLINK_MSG_ID_HEARTBEAT],
                  mav.MAVLink_heartbeat_message)
    keep = hb.ok & (hb.fields["system_status"] == mav.MAV_STATE_EMERGENCY)
    if sysid is not None:
        keep &= hb.sysid == sysid
    at = np.flatnonzero(keep)
    if not len(at):
        return None
    first = int(stamps[msgids == mav.MAVLINK_MSG_ID_HEARTBEAT][at].min())
    return (first - (0 if start_us is None else start_us)) / 1e6


def _records(data: bytes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(offset of each complete record's frame, its stamp in us, its message id), as
    ``frames`` splits them, all at once (a 101-vehicle run's report reads 400,000)."""
    buf = np.frombuffer(data, np.uint8)
    rec = _walk(buf)
    # Big-endian uint64 stamps; a run's are far below 2**63.
    stamps = np.zeros(len(rec), np.int64)
    for k in range(8):
        stamps = (stamps << 8) | buf[rec + k]
    f = rec + 8
    v2 = buf[f] == _V2 if len(f) else np.zeros(0, bool)
    ids = np.where(v2, buf[np.minimum(f + 7, len(buf) - 1)].astype(np.int64)
                   | (buf[np.minimum(f + 8, len(buf) - 1)].astype(np.int64) << 8)
                   | (buf[np.minimum(f + 9, len(buf) - 1)].astype(np.int64) << 16),
                   buf[np.minimum(f + 5, len(buf) - 1)].astype(np.int64))
    return f, stamps, ids


@njit(cache=True)
def _walk(buf):
    """``frames``' walk from record to record, compiled: the offset of every complete
    record (stamp first), up to a torn last record or a lost sync."""
    out = np.empty(len(buf) // 16 + 1, np.int64)
    count, i, n = 0, 0, len(buf)
    while i + 16 <= n:
        magic = buf[i + 8]
        if magic == 0xFD:
            length = 12 + int(buf[i + 9]) + (13 if buf[i + 10] & 0x01 else 0)
        elif magic == 0xFE:
            length = 8 + int(buf[i + 9])
        else:
            break
        if i + 8 + length > n:
            break
        out[count] = i
        count += 1
        i += 8 + length
    return out[:count]


@dataclass
class _Decoded:
    msgid: int
    fields: np.ndarray        # structured, one row per frame (zeros where not ok)
    sysid: np.ndarray
    ok: np.ndarray            # decoded (CRC good, or pymavlink took it)
    bad: int


def _decoded(buf: np.ndarray, data: bytes, at: np.ndarray, msgtype) -> _Decoded:
    """The frames of one message type starting at offsets ``at``, decoded all at once:
    unsigned MAVLink 2 frames whose CRC checks (every frame a run writes) by numpy, as
    pymavlink's MAVLink.decode would (zero-truncated payloads padded back); any other
    (MAVLink 1, signed, bad CRC) by MAVLink.decode itself, a raise counted as bad."""
    names = msgtype.ordered_fieldnames
    codes = msgtype.unpacker.format.lstrip("<")
    dtype = np.dtype([(nm, "<" + code) for nm, code in zip(names, codes)])
    size = dtype.itemsize
    m = len(at)
    fields = np.zeros(m, dtype)
    sysid = np.zeros(m, np.int64)
    ok = np.zeros(m, bool)
    if m == 0:
        return _Decoded(msgtype.id, fields, sysid, ok, 0)
    last = len(buf) - 1
    mlen = buf[np.minimum(at + 1, last)].astype(np.int64)
    fast = (buf[at] == _V2) & (buf[np.minimum(at + 2, last)] & _SIGNED == 0)
    # CRC over header[1:] + payload, then crc_extra.
    span = 9 + mlen
    cols = np.arange(9 + 255 + 1)[: int(span.max()) + 1]
    idx = np.minimum(at[:, None] + 1 + cols[None, :], last)
    rows = buf[idx]
    rows[np.arange(m), span] = msgtype.crc_extra
    crc_at = np.minimum(at + 10 + mlen, last - 1)
    crc = buf[crc_at].astype(np.int64) | (buf[crc_at + 1].astype(np.int64) << 8)
    fast &= x25_rows(rows, span + 1) == crc
    pc = np.arange(size)
    payload = np.where(pc[None, :] < mlen[:, None],
                       buf[np.minimum(at[:, None] + 10 + pc[None, :], last)], 0).astype(np.uint8)
    fields[fast] = np.ascontiguousarray(payload[fast]).view(dtype).reshape(-1)
    sysid[fast] = buf[at[fast] + 5]
    ok[fast] = True
    bad = 0
    slow = np.flatnonzero(~fast)
    if len(slow):
        decoder = mav.MAVLink(None)
        decoder.robust_parsing = True
        for r in slow.tolist():
            a = int(at[r])
            v2 = data[a] == _V2
            length = (12 + data[a + 1] + (13 if data[a + 2] & _SIGNED else 0)) if v2 \
                else 8 + data[a + 1]
            try:
                msg = decoder.decode(bytearray(data[a:a + length]))
            except Exception:  # noqa: BLE001 - pymavlink raises MAVError, struct and index errors
                bad += 1
                continue
            if msg.get_msgId() != msgtype.id:
                continue
            fields[r] = tuple(getattr(msg, nm) for nm in names)
            sysid[r] = msg.get_srcSystem()
            ok[r] = True
    return _Decoded(msgtype.id, fields, sysid, ok, bad)


# From this many logs on, half are read in a child (swarm.children) on the other core: a
# 101-vehicle run's logs take 0.25 s to read (3 s when each frame went through pymavlink).
PARALLEL_FROM = 16


def _read_tracks(jobs) -> list[TlogTrack]:
    return [read_track(*job) for job in jobs]


def read_run(out_dir: Path, sysids: list[int], origin: Origin) -> dict[int, TlogTrack]:
    paths = {s: Path(out_dir) / f"vehicle_{s}.tlog" for s in sysids}
    starts = [u for p in paths.values() if (u := first_stamp_us(p)) is not None]
    start = min(starts) if starts else None
    jobs = [(p, s, origin, start) for s, p in paths.items()]
    if len(jobs) >= PARALLEL_FROM:
        ctx = children.context()
        if ctx is not None:       # else no fork server on this platform: all of them here
            with ctx.Pool(1) as pool:
                half = pool.apply_async(_read_tracks, (jobs[len(jobs) // 2:],))
                tracks = _read_tracks(jobs[:len(jobs) // 2]) + half.get(timeout=600)
            return dict(zip(paths, tracks))
    return {s: read_track(*job) for s, job in zip(paths, jobs)}
