"""Wiring: a ScenarioSpec plus airframe and autopilot become a Fleet, one Endpoint per
vehicle and the Host that runs them. Used by the CLI, the tests (in a thread) and the
benchmark, so all three run the same objects.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from pathlib import Path

from messages import run_folder
from messages.config import ConfigError
from messages.lifecycle import StopEvent
from messages.mavlink_profile import SETPOINT_TIMEOUT_DEFAULT_S
from messages.signing import read_key_file
from sitl.endpoint import Endpoint, default_links
from sitl.field import Field, FieldParams
from sitl.host import Host
from sitl.params import param_table_for
from sitl.scenario_file import ScenarioSpec, apply_params
from sitl.tlog import TlogWriter
from sitl.vehicle_logic import PX4


@dataclass
class LinkOptions:
    companion_host: str = "127.0.0.1"
    gcs_host: str = "127.0.0.1"
    companion_port: int | None = None     # one vehicle only: overrides its port
    companion_port_base: int | None = None  # sysid k -> base + k - 1
    gcs_port: int | None = None           # every vehicle


def read_signing_key(path) -> bytes:
    return read_key_file(path, "--signing-key")


def build_host(spec: ScenarioSpec, airframe, autopilot, *, speedup: float = 1.0,
               links: LinkOptions | None = None, signing_key: bytes | None = None,
               log_dir=None, setpoint_timeout_s: float = SETPOINT_TIMEOUT_DEFAULT_S,
               stop: threading.Event | StopEvent | None = None, watchdog=None,
               firmware: str = PX4, utc_start_s: float | None = None) -> Host:
    """``firmware``: the personality of vehicles whose scenario entry names none.
    ``utc_start_s``: the simulated UTC at the run's start (default: the wall clock now).
    Simulated UTC then runs with simulated time, at any speedup."""
    from sitl.fleet import Commands, Fleet, InitialCondition  # numba compile: lazy

    links = links or LinkOptions()
    if links.companion_port is not None and len(spec.vehicles) != 1:
        raise ConfigError("--companion-port applies to one vehicle; use --companion-port-base")
    ics = [InitialCondition(pos_ned_m=v.pos_ned_m, speed_mps=v.speed_mps,
                            heading_rad=v.heading_rad, on_ground=v.on_ground)
           for v in spec.vehicles]
    fleet = Fleet(airframe, autopilot, ics, origin_alt_m=spec.origin.alt_amsl_m)
    # Load the compiled kernels now (tens of ms from numba's cache) so the first paced
    # tick isn't a missed deadline.
    warm = Fleet(airframe, autopilot, ics[:1], origin_alt_m=spec.origin.alt_amsl_m)
    warm.step(Commands.for_fleet(warm), warm.dt_s)
    cmd = Commands.for_fleet(fleet)
    field = Field(spec.field, [v.sysid for v in spec.vehicles])
    if log_dir is not None:
        field.write(log_dir)
    epoch_us = int(round((time.time() if utc_start_s is None else utc_start_s) * 1e6))
    if log_dir is not None:
        Path(log_dir).mkdir(parents=True, exist_ok=True)
    # The scenario's PARAMs, set before a socket opens or anything streams: a refused
    # one is a ConfigError (exit 2) with nothing to close.
    tables = []
    for i, v in enumerate(spec.vehicles):
        table = param_table_for(v.firmware or firmware, autopilot, setpoint_timeout_s)
        table.attach(FieldParams(field, i, spec.origin))   # SIM_* settable from the scenario too
        apply_params(table, v)
        if table.autopilot is not autopilot:
            fleet.set_params(i, table.autopilot)
        tables.append(table)
    endpoints = []
    try:
        for i, v in enumerate(spec.vehicles):
            cport, gport = v.ports()
            if links.companion_port is not None:
                cport = links.companion_port
            elif links.companion_port_base is not None and v.companion_port is None:
                cport = links.companion_port_base + v.sysid - 1
            if links.gcs_port is not None:
                gport = links.gcs_port
            cmd.armed[i] = v.armed
            tlog = (TlogWriter(Path(log_dir) / run_folder.tlog_name(v.sysid), epoch_us)
                    if log_dir is not None else None)
            fw = v.firmware or firmware
            params = tables[i]
            endpoints.append(Endpoint(
                v.sysid, i, fleet, cmd, params, spec.origin, v.home_ned_m,
                default_links((links.companion_host, cport), (links.gcs_host, gport)),
                epoch_us, signing_key, tlog, firmware=fw,
                local_origin_ned_m=v.local_origin_ned_m(spec.shared_frame),
                boot_age_s=v.boot_age_s(spec.shared_frame), nav=field.nav))
    except OSError as e:
        for ep in endpoints:
            ep.close()
        raise ConfigError(f"cannot open the vehicles' UDP sockets: {e}") from None
    return Host(fleet, cmd, endpoints, speedup=speedup, stop=stop, watchdog=watchdog, field=field)
