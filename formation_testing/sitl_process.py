"""formation-sitl as a child process for someone else's tests: free ports, a readiness
check on the wire, pymavlink connections, and an end that always comes.

The vehicles (a generated line of them, or a scenario file's) are written to a small
scenario file of the SITL's own format with each vehicle's companion and GCS port in it,
so every vehicle gets ports of its own whatever the scenario said.
"""
from __future__ import annotations

import math
import os
import select
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

FIRMWARES_WITHOUT_OPTION = ("px4",)     # what formation-sitl is when it has no --firmware
START_TIMEOUT_S = 60.0                  # a cold numba cache compiles for some seconds
STOP_GRACE_S = 10.0
VEHICLE_SPACING_M = 50.0                # generated vehicles: a line abreast, 50 m apart
COMPANION_COMPID = 191                  # MAV_COMP_ID_ONBOARD_COMPUTER
GCS_SYSID, GCS_COMPID = 255, 190        # QGroundControl's ids


@dataclass(frozen=True)
class VehiclePorts:
    companion: int        # the vehicle streams here for its companion (udpin on it)
    gcs: int              # ... and here for a ground station


Ports = Sequence[int] | Mapping[int, int] | None


@dataclass
class _Start:
    sysid: int
    pos_ned_m: Sequence[float]
    speed_mps: float
    heading_rad: float
    file_ports: tuple[int | None, int | None] = (None, None)   # the scenario file's


def _port_for(given: Ports, index: int, sysid: int) -> int | None:
    if given is None:
        return None
    if isinstance(given, Mapping):
        return given.get(sysid)
    return given[index] if index < len(given) else None


def _reserve(port: int | None) -> socket.socket:
    """A bound loopback UDP socket on ``port`` (a free one if None). It holds the port
    while the SITL starts, the seconds in which another test choosing a free port could
    otherwise take it, and shows when the SITL's datagrams arrive."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", port or 0))
    except OSError as e:
        s.close()
        raise ValueError(f"port {port}: cannot bind 127.0.0.1:{port} ({e.strerror})") from None
    return s


def firmware_args(firmware: str) -> list[str]:
    """The formation-sitl options that choose ``firmware``, or ValueError if this
    formation-sitl cannot be it (rather than silently running another personality)."""
    from sitl.cli import _parser

    action = _parser()._option_string_actions.get("--firmware")
    if action is None:
        if firmware in FIRMWARES_WITHOUT_OPTION:
            return []
        raise ValueError(f"firmware={firmware!r}: this formation-sitl has no --firmware option; "
                         f"expected one of {list(FIRMWARES_WITHOUT_OPTION)}")
    if action.choices is not None and firmware not in action.choices:
        raise ValueError(f"firmware={firmware!r}: expected one of {sorted(action.choices)}")
    return ["--firmware", firmware]


def _scenario_text(origin: tuple[float, float, float], starts: list[_Start],
                   ports: dict[int, VehiclePorts], field=None) -> str:
    """The SITL's scenario format (sitl/scenario_file.py): origin, vehicles and the
    scenario's field conditions (sitl.field: [navigation], [environment])."""
    lines = ["[origin]", f"lat_deg = {origin[0]!r}", f"lon_deg = {origin[1]!r}",
             f"alt_m = {origin[2]!r}"]
    if field is not None:
        lines += ["", "[navigation]", f"seed = {field.seed}"]
        if field.gps is not None:
            lines.append(f"gps = {field.gps!r}".replace("'", '"'))
        if field.common_fraction is not None:
            lines.append(f"common_fraction = {field.common_fraction!r}")
        lines += ["", "[environment]", f"wind_speed_mps = {field.wind_speed_mps!r}",
                  f"wind_from_deg = {field.wind_from_deg!r}",
                  f'turbulence = "{field.turbulence}"']
    for v in starts:
        lines += ["", "[[vehicles]]", f"sysid = {v.sysid}",
                  f"pos_ned_m = [{', '.join(repr(float(x)) for x in v.pos_ned_m)}]",
                  f"vel_body_mps = [{float(v.speed_mps)!r}, 0.0, 0.0]",
                  f"heading_deg = {math.degrees(v.heading_rad)!r}",
                  f"companion_port = {ports[v.sysid].companion}",
                  f"gcs_port = {ports[v.sysid].gcs}"]
        if field is not None and v.sysid in field.vehicle_gps:
            lines.append(f'gps = "{field.vehicle_gps[v.sysid]}"')
    return "\n".join(lines) + "\n"


class Sitl:
    """One running formation-sitl. ``ports[sysid]`` says where each vehicle streams;
    ``connect(sysid)`` listens there with pymavlink; ``stop()`` ends the process."""

    def __init__(self, workdir: Path, vehicles: int | None = 1, firmware: str = "px4",
                 speedup: float = 1.0, signing_key: bytes | str | Path | None = None,
                 scenario: str | Path | None = None, companion_ports: Ports = None,
                 gcs_ports: Ports = None, duration_s: float | None = None, tlogs: bool = False,
                 extra_args: Sequence[str] = (), start_timeout_s: float = START_TIMEOUT_S,
                 gps: str | None = None):
        from messages.distribution import resolve_scenario
        from sitl.scenario_file import DEFAULT_ORIGIN, load_scenario

        self.workdir = workdir
        workdir.mkdir(parents=True, exist_ok=True)
        args = firmware_args(firmware)
        # Field conditions (docs/sitl.md): standard GNSS unless the scenario or ``gps``
        # says otherwise ("ideal": the plant's exact position).
        if gps is not None:
            args += ["--gps", gps]
        field = None
        if scenario is not None:
            spec = load_scenario(resolve_scenario(scenario))
            field = spec.field
            origin = (spec.origin.lat_deg, spec.origin.lon_deg, spec.origin.alt_amsl_m)
            starts = [_Start(v.sysid, [float(x) for x in v.pos_ned_m], v.speed_mps, v.heading_rad,
                             (v.companion_port, v.gcs_port)) for v in spec.vehicles]
            if vehicles is not None and vehicles != len(starts):
                raise ValueError(f"vehicles={vehicles}: the scenario {scenario} has {len(starts)}")
        else:
            if vehicles is None or not 1 <= vehicles <= 250:
                raise ValueError(f"vehicles={vehicles}: expected 1..250")
            origin = (DEFAULT_ORIGIN.lat_deg, DEFAULT_ORIGIN.lon_deg, DEFAULT_ORIGIN.alt_amsl_m)
            starts = [_Start(k, (0.0, VEHICLE_SPACING_M * (k - 1), -100.0), 15.0, 0.0)
                      for k in range(1, vehicles + 1)]
        self.signing_key = self._key(signing_key)
        self._held: dict[int, socket.socket] = {}      # port -> its socket, until ready
        self.process: subprocess.Popen | None = None
        self._conns: list[Any] = []
        self._log = None
        try:
            self.ports: dict[int, VehiclePorts] = {}
            for i, v in enumerate(starts):
                c = _port_for(companion_ports, i, v.sysid) or v.file_ports[0]
                g = _port_for(gcs_ports, i, v.sysid) or v.file_ports[1]
                self.ports[v.sysid] = VehiclePorts(self._hold(c), self._hold(g))
            self.scenario_path = workdir / "vehicles.toml"
            self.scenario_path.write_text(_scenario_text(origin, starts, self.ports, field))
            cmd = [sys.executable, "-m", "sitl.cli", "--scenario", str(self.scenario_path),
                   "--speedup", repr(float(speedup)), *args]
            if self.signing_key is not None:
                key_file = workdir / "signing.key"
                key_file.write_bytes(self.signing_key)
                key_file.chmod(0o600)
                cmd += ["--signing-key", str(key_file)]
            if duration_s is not None:
                cmd += ["--duration", repr(float(duration_s))]
            self.tlog_dir = workdir / "tlogs" if tlogs else None
            if self.tlog_dir is not None:
                cmd += ["--log-dir", str(self.tlog_dir)]
            cmd += list(extra_args)
            self.log_path = workdir / "sitl.log"
            self._log = self.log_path.open("wb")
            self.process = subprocess.Popen(cmd, stdout=self._log, stderr=subprocess.STDOUT,
                                            env=dict(os.environ, PYTHONUNBUFFERED="1"))
            self._wait_streaming(start_timeout_s)
        except BaseException:
            self.stop()
            raise
        finally:
            self._release()

    @staticmethod
    def _key(key: bytes | str | Path | None) -> bytes | None:
        if key is None or isinstance(key, bytes):
            data = key
        else:
            data = Path(key).read_bytes()
        if data is not None and len(data) != 32:
            raise ValueError(f"signing_key: {len(data)} bytes; expected 32")
        return data

    def _hold(self, port: int | None) -> int:
        if port is None or port not in self._held:   # one port may serve several vehicles
            sock = _reserve(port)
            port = sock.getsockname()[1]
            self._held[port] = sock
        return port

    @property
    def sysids(self) -> list[int]:
        return list(self.ports)

    def _wait_streaming(self, timeout_s: float) -> None:
        """Ready means datagrams reach every port the vehicles stream to."""
        waiting = set(self._held.values())
        deadline = time.monotonic() + timeout_s
        while waiting:
            assert self.process is not None
            if self.process.poll() is not None:
                raise RuntimeError(f"formation-sitl exited with {self.process.returncode} "
                                   f"before streaming:\n{self.output()}")
            if time.monotonic() > deadline:
                raise RuntimeError(f"formation-sitl not streaming to every port within "
                                   f"{timeout_s:g} s:\n{self.output()}")
            readable, _, _ = select.select(list(waiting), [], [], 0.1)
            for sock in readable:
                sock.recv(65536)
                waiting.discard(sock)

    def _release(self) -> None:
        for sock in self._held.values():
            sock.close()
        self._held = {}

    def connect(self, sysid: int = 1, link: str = "companion", timeout_s: float = 10.0,
                **mavutil_kwargs: Any) -> Any:
        """A pymavlink connection listening where vehicle ``sysid`` streams (its companion
        port, or with link="gcs" its ground-station port), once a HEARTBEAT from it has
        come; signed with the SITL's key if it has one. Closed at the end of the test."""
        if link not in ("companion", "gcs"):
            raise ValueError(f"link={link!r}: expected 'companion' or 'gcs'")
        if sysid not in self.ports:
            raise ValueError(f"sysid={sysid}: expected one of {self.sysids}")
        os.environ.setdefault("MAVLINK20", "1")     # before pymavlink picks its dialect
        from pymavlink import mavutil

        port = getattr(self.ports[sysid], link)
        ids = (sysid, COMPANION_COMPID) if link == "companion" else (GCS_SYSID, GCS_COMPID)
        mavutil_kwargs.setdefault("source_system", ids[0])
        mavutil_kwargs.setdefault("source_component", ids[1])
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", **mavutil_kwargs)
        self._conns.append(conn)
        if self.signing_key is not None:
            conn.setup_signing(self.signing_key, sign_outgoing=True)
        if conn.wait_heartbeat(timeout=timeout_s) is None:
            raise AssertionError(f"no HEARTBEAT from sysid {sysid} on 127.0.0.1:{port} within "
                                 f"{timeout_s:g} s:\n{self.output()}")
        return conn

    def output(self) -> str:
        """What formation-sitl has printed so far."""
        try:
            return self.log_path.read_text(errors="replace")
        except (AttributeError, OSError):
            return ""

    def tlog(self, sysid: int) -> Path:
        if self.tlog_dir is None:
            raise ValueError("no tlogs: start it with tlogs=True")
        return self.tlog_dir / f"vehicle_{sysid}.tlog"

    def stop(self) -> int | None:
        """SIGTERM (logs flushed, summary printed), SIGKILL after a grace; the exit code."""
        for conn in self._conns:
            conn.close()
        self._conns = []
        p = self.process
        if p is not None and p.poll() is None:
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(STOP_GRACE_S)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        if self._log is not None:
            self._log.close()
            self._log = None
        return None if p is None else p.returncode
