"""Lockstep: a whole scenario in one process, no network, deterministic.

The same objects as a distributed run: the SITL's Fleet (plant + BTT autopilot) and one
FormationController per vehicle. Each guidance tick (rate_hz, 50 by default) every
vehicle "publishes" its state (the bus model hands it to the others at once, unless a
fault drops or delays it), every controller decides, and the fleet steps one tick. The
vehicles fly OFFBOARD from t = 0. Telemetry goes to one .tlog per vehicle, built by the
SITL's own message builders, so the report reads both modes' logs the same way.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mav

from messages.bus import VehicleState
from messages.frames import ned_to_geodetic
from messages.mavlink_profile import AUTOPILOT_COMPID
from sitl import streams
from sitl.airframe import load_airframe
from sitl.autopilot import load_autopilot
from sitl.fleet import Commands, Fleet, InitialCondition, Mode
from sitl.launch import DEFAULT_AIRFRAME, DEFAULT_AUTOPILOT
from sitl.tlog import TlogWriter
from swarm.scenario import Scenario

# What the lockstep tlogs hold, as (builder, Hz): enough for the figures and metrics and
# for a person opening the log in a ground station.
LOG_STREAMS = ((streams.local_position_ned, 25.0), (streams.attitude, 10.0),
               (streams.position_target_local_ned, 10.0), (streams.global_position_int, 5.0),
               (streams.vfr_hud, 5.0), (streams.heartbeat, 1.0))


# Lockstep logs are stamped from a fixed date, not the wall clock, so that two runs of a
# scenario write byte-identical files (2026-01-01T00:00:00Z + simulated time).
LOCKSTEP_EPOCH_US = 1_767_225_600_000_000


@dataclass
class LockstepResult:
    out_dir: Path
    sim_s: float
    wall_s: float
    ticks: int


class _VehicleLog:
    def __init__(self, path: Path, sysid: int, epoch_us: int):
        self.writer = TlogWriter(path, epoch_us)
        self.mav = mav.MAVLink(None, srcSystem=sysid, srcComponent=AUTOPILOT_COMPID)

    def write(self, msg, sim_s: float) -> None:
        self.writer.record(msg.pack(self.mav), sim_s)


def run_lockstep(scenario: Scenario, out_dir: Path, duration_s: float | None = None,
                 progress=None, bus=None) -> LockstepResult:
    """Fly the scenario; write vehicle_<sysid>.tlog files into out_dir.

    ``bus`` (optional) is a fault model with ``deliver(sender_index, receiver_index,
    state, time_s) -> list[VehicleState]`` returning what arrives now; None is a perfect
    bus. ``progress(time_s, fleet)`` is called about once a simulated second.
    """
    t0 = time.perf_counter()
    duration = scenario.duration_s if duration_s is None else duration_s
    spec = scenario.sitl
    fleet = Fleet(load_airframe(DEFAULT_AIRFRAME), load_autopilot(DEFAULT_AUTOPILOT),
                  [InitialCondition(v.pos_ned_m, v.speed_mps, v.heading_rad)
                   for v in spec.vehicles], origin_alt_m=spec.origin.alt_amsl_m)
    cmd = Commands.for_fleet(fleet)
    cmd.mode[:] = Mode.OFFBOARD
    sysids = scenario.sysids
    controllers = [scenario.companion.controller(s) for s in sysids]
    out_dir.mkdir(parents=True, exist_ok=True)
    epoch_us = LOCKSTEP_EPOCH_US
    logs = [_VehicleLog(out_dir / f"vehicle_{s}.tlog", s, epoch_us) for s in sysids]
    homes = [v.home_ned_m for v in spec.vehicles]
    origin = spec.origin
    dt = 1.0 / scenario.rate_hz
    n_ticks = int(round(duration / dt))
    every = {b: max(1, int(round(scenario.rate_hz / hz))) for b, hz in LOG_STREAMS}
    per_second = int(round(scenario.rate_hz))
    try:
        for k in range(n_ticks + 1):
            t = fleet.time_s
            pos = fleet.pos_ned_m.copy()
            vel = fleet.vel_ned_mps.copy()
            states = []
            for i, s in enumerate(sysids):
                lat, lon, alt = ned_to_geodetic(pos[i], origin.lat_deg, origin.lon_deg,
                                                origin.alt_amsl_m)
                states.append(VehicleState(s, k + 1, t, pos[i], vel[i], lat, lon, alt, True))
            for i, ctrl in enumerate(controllers):
                for j, st in enumerate(states):
                    if j == i:
                        continue
                    arrived = [st] if bus is None else bus.deliver(j, i, st, t)
                    for a in arrived:
                        ctrl.on_state(a)
                cmd.accel_ned_mps2[i] = ctrl.update(t, pos[i], vel[i]).accel_ned_mps2
            _log_tick(k, t, fleet, cmd, logs, homes, origin, epoch_us, every)
            if progress is not None and k % per_second == 0:
                progress(t, fleet)
            if k < n_ticks:
                fleet.step(cmd, dt)
    finally:
        for log in logs:
            log.writer.close()
    return LockstepResult(out_dir, fleet.time_s, time.perf_counter() - t0, n_ticks)


def _log_tick(k, t, fleet, cmd, logs, homes, origin, epoch_us, every) -> None:
    due = [b for b, n in every.items() if k % n == 0]
    if not due:
        return
    snap = streams.FleetSnapshot(fleet, cmd, epoch_us)
    for i, log in enumerate(logs):
        view = streams.view_of(snap, i, origin, homes[i])
        for builder in due:
            log.write(builder(view), t)
