"""Distributed run: one formation-sitl for every vehicle, one formation-companion each.

Real processes on real links: MAVLink 2 over UDP on loopback between each vehicle and
its companion, a Zenoh bus in peer mode between the companions (nothing to install or
start: companion 1 listens on a loopback TCP endpoint, the others connect to it and the
peers mesh by gossip; multicast scouting stays off so two runs on one machine never
meet). The launcher watches the bus (liveliness, states) for progress, starts the SITL
once every companion is on the bus, and ends every child on every exit path: the run's
end, an error, Ctrl-C. Children also die with the launcher (PR_SET_PDEATHSIG), so a
SIGKILLed launcher leaves no process behind.
"""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import zenoh

from companion.bus_node import ZenohOptions, as_arrays, zenoh_config
from messages.bus import all_alive_selector, all_states_selector, decode_state, parse_key
from swarm.progress import EVERY_S, follower_errors
from swarm.scenario import Scenario

START_TIMEOUT_S = 60.0     # companions on the bus (first start compiles nothing, but
                           # imports numpy, zenoh and pymavlink: a few seconds on CI)
STOP_GRACE_S = 5.0


@dataclass(frozen=True)
class Ports:
    companion_base: int     # vehicle K <-> its companion on companion_base + K - 1
    gcs: int
    zenoh: int              # companion 1's Zenoh listen port

    @classmethod
    def free(cls, n_vehicles: int) -> "Ports":
        """Ports nothing on this machine is bound to: a free run of n UDP ports, a free
        UDP port for the ground station and a free TCP port for Zenoh."""
        for _ in range(200):
            base = _free_port(socket.SOCK_DGRAM)
            if base + n_vehicles < 65535 and all(_bindable(base + k) for k in range(n_vehicles)):
                return cls(base, _free_port(socket.SOCK_DGRAM), _free_port(socket.SOCK_STREAM))
        raise RuntimeError("no free run of UDP ports on 127.0.0.1")


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _bindable(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
            return True
        except OSError:
            return False


def _endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def companion_cmd(scenario: Scenario, sysid: int, ports: Ports) -> list[str]:
    cmd = [sys.executable, "-m", "companion.cli", "--sysid", str(sysid), "--config",
           str(scenario.path), "--mavlink", f"udpin:127.0.0.1:{ports.companion_base + sysid - 1}",
           "--no-multicast", "--quiet"]
    if sysid == scenario.sysids[0]:
        return cmd + ["--zenoh-listen", _endpoint(ports.zenoh)]
    return cmd + ["--zenoh-connect", _endpoint(ports.zenoh)]


def sitl_cmd(scenario: Scenario, out_dir: Path, ports: Ports, duration_s: float,
             speedup: float) -> list[str]:
    return [sys.executable, "-m", "sitl.cli", "--scenario", str(scenario.path),
            "--speedup", str(speedup), "--duration", str(duration_s), "--log-dir", str(out_dir),
            "--companion-port-base", str(ports.companion_base), "--gcs-port", str(ports.gcs)]


class _Watcher:
    """The launcher's own Zenoh session: who is alive, and the latest state of each."""

    def __init__(self, scenario: Scenario, ports: Ports):
        opts = ZenohOptions(connect=[_endpoint(ports.zenoh)], multicast=False)
        self.swarm_id = scenario.companion.swarm_id
        self.session = zenoh.open(zenoh_config(opts, scenario.companion.settings.liveliness_lease_s))
        self.alive: set[int] = set()
        self.states: dict = {}
        self._alive_sub = self.session.liveliness().declare_subscriber(
            all_alive_selector(self.swarm_id), handler=zenoh.handlers.RingChannel(256), history=True)
        self._state_sub = self.session.declare_subscriber(
            all_states_selector(self.swarm_id), handler=zenoh.handlers.RingChannel(1024))

    def poll(self) -> None:
        while (s := self._alive_sub.try_recv()) is not None:
            key = parse_key(str(s.key_expr))
            if key is not None:
                (self.alive.add if s.kind == zenoh.SampleKind.PUT else self.alive.discard)(key.sysid)
        while (s := self._state_sub.try_recv()) is not None:
            st = decode_state(s.payload.to_bytes(), self.swarm_id)
            if st is not None:
                self.states[st.sysid] = as_arrays(st)

    def close(self) -> None:
        for sub in (self._alive_sub, self._state_sub):
            try:
                sub.undeclare()
            except Exception:  # noqa: BLE001 - closing on an error path
                pass
        self.session.close()


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + STOP_GRACE_S
    for p in procs:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def run_distributed(scenario: Scenario, out_dir: Path, duration_s: float | None = None,
                    speedup: float = 1.0, show=None, ports: Ports | None = None) -> None:
    duration = scenario.duration_s if duration_s is None else duration_s
    ports = ports or Ports.free(max(scenario.sysids))
    out_dir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    procs: list[subprocess.Popen] = []
    files = []
    watcher = None
    try:
        for s in scenario.sysids:
            f = open(out_dir / f"companion_{s}.log", "wb")
            files.append(f)
            procs.append(subprocess.Popen(companion_cmd(scenario, s, ports), stdout=f,
                                          stderr=subprocess.STDOUT, env=env))
        watcher = _Watcher(scenario, ports)
        deadline = time.monotonic() + START_TIMEOUT_S
        while watcher.alive != set(scenario.sysids):
            _check_alive(procs, out_dir)
            if time.monotonic() > deadline:
                missing = sorted(set(scenario.sysids) - watcher.alive)
                raise RuntimeError(f"companion(s) {missing} not on the bus after "
                                   f"{START_TIMEOUT_S:.0f} s (see {out_dir}/companion_*.log)")
            time.sleep(0.05)
            watcher.poll()
        if show:
            show(f"{len(procs)} companions on the bus; starting formation-sitl "
                 f"(x{speedup:g}, {duration:g} s simulated)")
        f = open(out_dir / "sitl.log", "wb")
        files.append(f)
        sitl = subprocess.Popen(sitl_cmd(scenario, out_dir, ports, duration, speedup),
                                stdout=f, stderr=subprocess.STDOUT, env=env)
        procs.append(sitl)
        next_show = 0.0
        while sitl.poll() is None:
            _check_alive(procs[:-1], out_dir)
            time.sleep(0.05)
            watcher.poll()
            t = min((st.time_s for st in watcher.states.values()), default=0.0)
            if show and watcher.states and t >= next_show:
                next_show = t + EVERY_S
                pos = {s: st.pos_ned_m for s, st in watcher.states.items()}
                vel = {s: st.vel_ned_mps for s, st in watcher.states.items()}
                show(f"t={t:5.1f}s  {follower_errors(scenario, pos, vel)}")
        if sitl.returncode != 0:
            raise RuntimeError(f"formation-sitl exited with {sitl.returncode} "
                               f"(see {out_dir}/sitl.log)")
    finally:
        if watcher is not None:
            watcher.close()
        _stop(procs)
        for f in files:
            f.close()


def _check_alive(procs: list[subprocess.Popen], out_dir: Path) -> None:
    for p in procs:
        if p.poll() is not None:
            raise RuntimeError(f"{' '.join(p.args[2:4])} exited with {p.returncode} "
                               f"(see the logs in {out_dir}/)")

