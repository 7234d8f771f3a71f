"""Helpers for the companion tests: free ports, trimmed scenarios in tmp_path, raw Zenoh
sessions that watch the bus, companion processes, and waits with deadlines.

Isolation: every Zenoh session here uses explicit tcp/127.0.0.1 endpoints with multicast
scouting off, every test its own swarm id, and every UDP port is picked by the kernel.
Nothing sleeps to synchronise: waits are for a sample or a message, with a deadline.
"""
from __future__ import annotations

import itertools
import os
import signal
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path

import zenoh

from messages.bus import all_states_selector, all_status_selector, decode_status, parse_key

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "configs" / "paper_v5.toml"

# The paper's initial conditions (29)-(33), by sysid: (leader, az_deg, pos, speed).
# A cell far from every test's vehicles: a state keyed there reaches a follower only
# through its leader-chain subscription, by sysid (companion.interest).
FAR_CELL = (9999, 9999)

PAPER_VEHICLES = {
    1: (None, 0.0, [0.0, 100.0, -100.0], 15.0),
    2: (1, 20.0, [-20.0, 95.0, -90.0], 16.0),
    3: (1, -20.0, [-20.0, 105.0, -85.0], 16.0),
    4: (2, 20.0, [-35.0, 70.0, -85.0], 15.5),
    5: (3, -20.0, [-40.0, 130.0, -90.0], 15.5),
}


# Test ports come from below the kernel's ephemeral range (32768-60999 by default), one
# band per xdist worker: a port the OS hands out for bind(0) and that the test closes
# before its Zenoh session or SITL binds it could meanwhile be handed to another
# worker's bind(0) or outgoing connection ("Address already in use", seen once on four
# workers). Below that range nothing else is handed out, and the bands never overlap.
PORT_BASE = 20000
PORT_BAND = 1500                 # ports a worker cycles through (8 workers fit under 32768)
_next_port: dict[int, int] = {}


def _band() -> int:
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    k = int(worker[2:]) if worker[2:].isdigit() else 0
    return PORT_BASE + PORT_BAND * (k % 8)


def free_port(kind=socket.SOCK_STREAM) -> int:
    """A loopback port of this worker's band that nothing holds now (bound and closed
    once to check; a port in TIME_WAIT or still bound is passed over)."""
    base = _band()
    for _ in range(PORT_BAND):
        offset = _next_port.get(base, 0)
        _next_port[base] = (offset + 1) % PORT_BAND
        port = base + offset
        with socket.socket(socket.AF_INET, kind) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return port
    raise RuntimeError(f"no free port in {base}..{base + PORT_BAND - 1}")


def swarm_id() -> str:
    return "t" + uuid.uuid4().hex[:12]


def write_scenario(path: Path, swarm: str, sysids, ports: dict[int, int] | None = None,
                   gcs_port: int | None = None, companion: dict | None = None) -> Path:
    """A trimmed paper scenario: the vehicles ``sysids`` (their leaders must be among
    them), companion_port per vehicle from ``ports``, one gcs_port for all."""
    lines = [f'[swarm]\nid = "{swarm}"\n', "[origin]\nlat_deg = 47.397742\n"
             "lon_deg = 8.545594\nalt_m = 0.0\n", '[formation]\nmode = "front"\nd_e_m = 10.0\n',
             '[trajectory]\nkind = "straight"\nspeed_mps = 15.0\n',
             # The paper's figures: exact positions (docs/sitl.md, "Navigation errors").
             '[navigation]\ngps = "ideal"\n']
    if companion:
        lines.append("[companion]\n" + "".join(f"{k} = {v}\n" for k, v in companion.items()))
    for k in sysids:
        leader, az, pos, speed = PAPER_VEHICLES[k]
        v = [f"[[vehicles]]\nsysid = {k}\nname = \"B{k}\"\npos_ned_m = {pos}\n"
             f"vel_body_mps = [{speed}, 0.0, 0.0]\n"]
        if leader is not None:
            v.append(f"leader = {leader}\naz_cmd_deg = {az}\nel_cmd_deg = 0.0\n")
        if ports:
            v.append(f"companion_port = {ports[k]}\n")
        if gcs_port:
            v.append(f"gcs_port = {gcs_port}\n")
        lines.append("".join(v))
    path.write_text("\n".join(lines))
    return path


def zenoh_config(listen: list[int] = (), connect: list[int] = ()) -> zenoh.Config:
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"peer"')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("listen/endpoints", str([f"tcp/127.0.0.1:{p}" for p in listen]).replace("'", '"'))
    cfg.insert_json5("connect/endpoints", str([f"tcp/127.0.0.1:{p}" for p in connect]).replace("'", '"'))
    return cfg


def wait_for(cond, timeout_s: float, what: str, step=None):
    """cond() until truthy before the deadline (step() between tries, e.g. a node step)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = cond()
        if value:
            return value
        if step is not None:
            step()
        else:
            time.sleep(0.002)       # polling interval only, not a synchronisation
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


class BusWatcher:
    """A raw Zenoh session on the test's side: watches statuses and states, publishes
    whatever it is asked to (garbage included)."""

    def __init__(self, swarm: str, connect: list[int]):
        self.swarm = swarm
        self.session = zenoh.open(zenoh_config(connect=connect))
        self._status = self.session.declare_subscriber(all_status_selector(swarm),
                                                       zenoh.handlers.RingChannel(4096))
        self._states = self.session.declare_subscriber(all_states_selector(swarm),
                                                       zenoh.handlers.RingChannel(4096))
        self.statuses: dict[int, object] = {}
        self.state_payloads: dict[int, list[bytes]] = {}

    def drain(self) -> None:
        while (s := self._status.try_recv()) is not None:
            st = decode_status(s.payload.to_bytes(), self.swarm)
            if st is not None:
                self.statuses[st.sysid] = st
        while (s := self._states.try_recv()) is not None:
            key = parse_key(str(s.key_expr))      # the contract's parser: None if malformed
            if key is not None:
                self.state_payloads.setdefault(key.sysid, []).append(s.payload.to_bytes())

    def status(self, sysid: int):
        self.drain()
        return self.statuses.get(sysid)

    def wait_status(self, sysid: int, cond, timeout_s: float, what: str):
        def check():
            st = self.status(sysid)
            return st if st is not None and cond(st) else None
        return wait_for(check, timeout_s, f"status of {sysid}: {what}")

    def put(self, key: str, payload: bytes) -> None:
        self.session.put(key, payload)

    def close(self) -> None:
        self._status.undeclare()
        self._states.undeclare()
        self.session.close()


class Processes:
    """Child processes of a test, killed (and their pipes closed) in teardown."""

    def __init__(self, log_dir: Path):
        self.log_dir = log_dir
        self.procs: list[subprocess.Popen] = []
        self._n = itertools.count()

    def start(self, args: list[str], name: str) -> subprocess.Popen:
        log = open(self.log_dir / f"{name}-{next(self._n)}.log", "wb")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        p = subprocess.Popen([sys.executable, *args], stdout=log, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, cwd=REPO, env=env)
        p.log_path = log.name
        log.close()
        self.procs.append(p)
        return p

    def companion(self, sysid: int, scenario: Path, mavlink_port: int, listen: int,
                  connect: list[int]) -> subprocess.Popen:
        args = ["-m", "companion.cli", "--sysid", str(sysid), "--config", str(scenario),
                "--mavlink", f"udpin:127.0.0.1:{mavlink_port}", "--no-multicast",
                "--zenoh-listen", f"tcp/127.0.0.1:{listen}"]
        for p in connect:
            args += ["--zenoh-connect", f"tcp/127.0.0.1:{p}"]
        return self.start(args, f"companion{sysid}")

    def sitl(self, scenario: Path, speedup: float = 1.0) -> subprocess.Popen:
        return self.start(["-m", "sitl.cli", "--scenario", str(scenario), "--speedup",
                           str(speedup)], "sitl")

    def logs(self) -> str:
        return "\n".join(f"--- {p.args[2:4]}\n" + Path(p.log_path).read_text(errors="replace")[-3000:]
                         for p in self.procs)

    def stop_all(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGCONT)
                p.terminate()
        for p in self.procs:
            try:
                p.wait(5.0)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5.0)
