"""Reading a run's tlogs independently of swarm.report.logs and messages.frames: pymavlink's
mavutil for the records, pymap3d for the geodesy, as a third party would."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymavlink import mavutil

PAPER_ORIGIN = (47.397742, 8.545594, 0.0)     # every shipped scenario's [origin], AMSL


@dataclass
class Placed:
    """A vehicle's GLOBAL_POSITION_INT placed in the scenario's NED frame.

    utc_ms: its time_boot_ms put on UTC by the latest SYSTEM_TIME before it
    (round(time_unix_usec / 1000) - time_boot_ms); pos_ned_m, vel_ned_mps (n, 3);
    first_utc_ms: the first SYSTEM_TIME's UTC (the SITL sends one at the run's start);
    heartbeat: the last HEARTBEAT of the file."""
    utc_ms: np.ndarray
    boot_ms: np.ndarray
    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray
    first_utc_ms: int | None
    heartbeat: object | None


def read_placed(path: Path, sysid: int | None = None, origin=PAPER_ORIGIN) -> Placed:
    """Each vehicle's LOCAL_POSITION_NED is about its own origin, so positions come from
    GLOBAL_POSITION_INT; records before the first SYSTEM_TIME have no UTC and are skipped.
    ``sysid`` keeps only that vehicle's records (a distributed tlog holds both links)."""
    import pymap3d
    log = mavutil.mavlink_connection(str(path))
    utc, boot, pos, vel = [], [], [], []
    offset_ms = first = hb = None
    while (m := log.recv_match(type=["GLOBAL_POSITION_INT", "SYSTEM_TIME", "HEARTBEAT"])) is not None:
        if sysid is not None and m.get_srcSystem() != sysid:
            continue
        kind = m.get_type()
        if kind == "HEARTBEAT":
            hb = m
        elif kind == "SYSTEM_TIME":
            offset_ms = round(m.time_unix_usec / 1000) - m.time_boot_ms
            first = round(m.time_unix_usec / 1000) if first is None else first
        elif offset_ms is not None:
            utc.append(m.time_boot_ms + offset_ms)
            boot.append(m.time_boot_ms)
            pos.append(pymap3d.geodetic2ned(m.lat / 1e7, m.lon / 1e7, m.alt / 1000, *origin))
            vel.append((m.vx / 100, m.vy / 100, m.vz / 100))
    log.close()
    return Placed(np.array(utc), np.array(boot), np.array(pos, float).reshape(-1, 3),
                  np.array(vel, float).reshape(-1, 3), first, hb)
