"""Distributed run: one formation-sitl for every vehicle, one formation-companion each.

Real processes on real links: MAVLink 2 over UDP on loopback between each vehicle and
its companion, a Zenoh bus between the companions through a router the launcher opens
on a free loopback TCP port (swarm.run.router: eclipse-zenoh's own, nothing to install);
every companion is a client of it, as on several hosts; multicast scouting stays off
so two runs on one machine never meet. Why not peers: peers that meet at one entry
peer mesh by gossip, so each companion held a link to every other one, and the links'
keep-alives alone cost a companion of a 31-vehicle swarm 1-2 % of a core more than
one with a single link (docs/references.md, Zenoh): its cost grew with the swarm. The launcher
watches the bus (liveliness, states) for progress, starts the SITL once every companion
is on the bus, and ends every child on every exit path: the run's
end, an error, Ctrl-C. Children also die with the launcher (PR_SET_PDEATHSIG), so a
SIGKILLed launcher leaves no process behind.

The launcher picks the SITL's simulated UTC at its start (``--utc-start``), so it can
read the run's simulated time off the bus states' UTC stamps.

Faults (swarm.scenario.faults) are applied by the launcher on the simulated clock it reads from
the bus states (the slowest clock of the vehicles still reporting, so no fault fires
before every vehicle has reached its time): kill_companion sends SIGKILL to that
companion, lose_vehicle sends SIGSTOP (its states stop and its liveliness token lapses
at its lease, as for a node out of range), link_cut opens a swarm.run.relay.UdpRelay between
that vehicle and its companion before the start and drops everything in it, both ways,
for the cut. Bus and plant faults are lockstep-only and refused here. What was applied,
and when, goes to faults.json in the run folder.

The radio (``[radio]``, companion.radio): every companion applies it in its own bus
session, the loss and latency of what it hears and the budget of what it sends, so it
holds as well on several hosts. The launcher writes radio.json at the end: the radio,
its seed and what the companions saw (their last statuses' radio_* counters).

Several hosts (``Hosting``; docs/design.md, "Several hosts"): this launcher flies only
its share of the vehicles (a formation-sitl --only for them, their companions), every
Zenoh session of the host (companions and the launcher's own) is a client of the
swarm's router (swarm.run.router), and the SITL starts at the instant every host was given
(formation-sitl --start-at), which is also the simulated UTC of its t = 0. Faults are
applied by the host that flies their vehicle, timed on its own vehicles' clock.

Signing (swarm.run.security): the bus states are always signed unless the caller passes
keys that say otherwise (formation-swarm run --insecure): with the scenario's key, as
are the vehicle links; without one, with a fresh key the run writes into its folder.

The run's pace is judged in swarm.run.pace, its ports and hosting are swarm.run.ports,
its timed faults swarm.run.distributed_faults, its ground station (a mission-led
leader's mission, a sortie's schedule) swarm.run.ground_station.

Over 400 lines: its processes, bus watcher and ground station share one lifecycle
(start, watch, stop); its timed faults are swarm.run.distributed_faults.
"""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import zenoh

from companion.bus_node import as_arrays, zenoh_config
from companion.radio import RADIO_FILE
from companion.radio import seen as radio_seen
from messages import run_folder
from messages.bus import (
    all_alive_selector,
    all_status_selector,
    all_summaries_selector,
    decode_state,
    decode_status,
    parse_key,
)
from messages.config import ConfigError
from messages.lifecycle import PACING_FILE, PARENT_PID_ENV
from messages.signing import BusSigner
from swarm.run.distributed_faults import Injector
from swarm.run.gcs_link import GcsLink
from swarm.run.ground_station import GroundStation
from swarm.run.pace import Pace
from swarm.run.ports import Hosting, Ports, endpoint, free_port
from swarm.run.progress import EVERY_S, progress_line
from swarm.run.relay import UdpRelay
from swarm.run.router import Router
from swarm.run.security import RunKeys, run_keys
from swarm.scenario.faults import JOURNAL, GpsGlitch, LeaderRtl, LinkCut
from swarm.scenario.file import Scenario

GROUND_JOURNAL = run_folder.GROUND_STATION   # what the run's ground station did (a mission)
START_TIMEOUT_S = 60.0     # companions on the bus (first start compiles nothing, but
                           # imports numpy, zenoh and pymavlink: a few seconds on CI)
STOP_GRACE_S = 5.0


def companion_cmd(scenario: Scenario, sysid: int, ports: Ports,
                  mavlink_port: int | None = None, keys: RunKeys | None = None) -> list[str]:
    """``mavlink_port``: listen there instead of companion_base + K - 1 (behind a relay).
    ``keys``: a key of the run's own signs the bus only (a scenario's key the companion
    reads from the scenario, links included)."""
    port = ports.companion_base + sysid - 1 if mavlink_port is None else mavlink_port
    cmd = [sys.executable, "-m", "companion.cli", "--sysid", str(sysid), "--config",
           str(scenario.path), "--mavlink", f"udpin:127.0.0.1:{port}",
           "--no-multicast", "--quiet",
           # The run's SITL link serves this companion alone: what it does not read
           # would only wake it (~270 messages/s in all, ~50 read).
           "--mute-unread-streams"]
    if keys is not None and keys.origin in ("run", "given"):
        cmd += ["--bus-key", str(keys.key_file)]
    # A client talks to its router only: one link whatever the swarm's size, and no
    # session tries the other hosts' addresses (a peer would, from gossip).
    assert ports.router is not None
    if ports.zenoh_config is not None:
        cmd += ["--zenoh-config", ports.zenoh_config]
    return cmd + ["--zenoh-connect", ports.router, "--zenoh-mode", "client"]


def sitl_cmd(scenario: Scenario, out_dir: Path, ports: Ports, duration_s: float,
             speedup: float, utc_start_s: float, keys: RunKeys | None = None,
             hosting: Hosting | None = None) -> list[str]:
    cmd = [sys.executable, "-m", "sitl.cli", "--scenario", str(scenario.path),
           "--speedup", str(speedup), "--duration", str(duration_s), "--log-dir", str(out_dir),
           "--utc-start", f"{utc_start_s:.6f}",
           "--companion-port-base", str(ports.companion_base), "--gcs-port", str(ports.gcs)]
    if hosting is not None:
        cmd += ["--only", ",".join(map(str, hosting.sysids)),
                "--start-at", f"{hosting.start_utc_s:.6f}"]
    if keys is not None and keys.links_signed:     # [security]: signed vehicle links
        cmd += ["--signing-key", str(keys.key_file)]
    return cmd


class _Watcher:
    """The launcher's own Zenoh session: who is alive, and the latest state of each, from
    the summary keys (messages.bus SUMMARY_RATE_HZ): the launcher needs every vehicle,
    not every state, and so stays off the companions' full-rate streams."""

    def __init__(self, scenario: Scenario, ports: Ports, bus_key: bytes | None):
        opts = ports.bus_options()
        self.swarm_id = scenario.companion.swarm_id
        # A signed bus: only signed states count, so a forger cannot fake the progress
        # or the simulated clock the faults are timed on.
        self.signer = BusSigner(bus_key) if bus_key is not None else None
        self.session = zenoh.open(zenoh_config(opts, scenario.companion.settings.liveliness_lease_s))
        self.alive: set[int] = set()
        self.states: dict = {}
        self.statuses: dict = {}      # the latest VehicleStatus of each companion
        self._alive_sub = self.session.liveliness().declare_subscriber(
            all_alive_selector(self.swarm_id), handler=zenoh.handlers.RingChannel(256), history=True)
        self._state_sub = self.session.declare_subscriber(
            all_summaries_selector(self.swarm_id), handler=zenoh.handlers.RingChannel(1024))
        # Statuses come at ~2 Hz a companion: cheap, and they say what each one sent.
        self._status_sub = self.session.declare_subscriber(
            all_status_selector(self.swarm_id), handler=zenoh.handlers.RingChannel(256))

    def poll(self) -> None:
        while (s := self._alive_sub.try_recv()) is not None:
            key = parse_key(str(s.key_expr))
            if key is not None:
                (self.alive.add if s.kind == zenoh.SampleKind.PUT else self.alive.discard)(key.sysid)
        while (s := self._state_sub.try_recv()) is not None:
            st = decode_state(s.payload.to_bytes(), self.swarm_id, signer=self.signer)
            if st is not None:
                self.states[st.sysid] = as_arrays(st)
        while (s := self._status_sub.try_recv()) is not None:
            status = decode_status(s.payload.to_bytes(), self.swarm_id)
            if status is not None:
                self.statuses[status.sysid] = status

    def close(self) -> None:
        for sub in (self._alive_sub, self._state_sub, self._status_sub):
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
                    speedup: float = 1.0, show=None, ports: Ports | None = None,
                    keys: RunKeys | None = None, hosting: Hosting | None = None,
                    on_bus=None) -> Pace:
    """Fly the scenario (``hosting``: this host's share of it); the pace the simulation
    achieved. ``on_bus(router_endpoint, utc_start_s)`` is called once the SITL is
    started (the watch page's live feed, swarm.watch.feeds, joins the bus there: ``run --watch``). ``keys``:
    swarm.run.security.run_keys; by default the scenario's key, or else a fresh one made in
    out_dir (a signed bus unless the caller chose otherwise)."""
    duration = scenario.duration_s if duration_s is None else duration_s
    scenario.fault_plan.check_mode("distributed", str(scenario.path))
    main = scenario.companion.graph.main_leader
    if scenario.fault_plan.of(GpsGlitch) and scenario.companion.flown_by_autopilot(main) and (
            scenario.mission is not None or scenario.fault_plan.of(LeaderRtl)):
        # The glitch's PARAM_SETs and the mission's ground station would both take the
        # SITL's ground-station port.
        raise ConfigError(f"{scenario.path}: a gps_glitch fault beside a mission-led leader "
                          "in one distributed run: expected one of them (lockstep flies both)")
    if scenario.sortie and (hosting is not None or scenario.fault_plan.of(GpsGlitch)):
        # The sortie's ground station is this launcher's, on the one SITL's GCS port.
        raise ConfigError(f"{scenario.path}: start = \"ground\" vehicles (a sortie) fly on "
                          "one host, without gps_glitch faults (expected neither "
                          "--only/--zenoh-connect nor a gps_glitch fault)")
    out_dir.mkdir(parents=True, exist_ok=True)
    if keys is None:
        keys = run_keys(scenario.companion.key_file, scenario.companion.key_where, out_dir,
                        insecure=False)
    ports = ports or Ports.free(max(scenario.sysids))
    router = None
    if hosting is not None:
        ports = replace(ports, router=hosting.router, zenoh_config=hosting.zenoh_config)
    else:
        router = Router([endpoint(ports.zenoh)], scenario.companion.settings.liveliness_lease_s)
        ports = replace(ports, router=endpoint(ports.zenoh))
    try:
        return _fly(scenario, out_dir, duration, speedup, show, ports, keys, hosting, on_bus)
    finally:
        if router is not None:         # after every companion is gone (run.close)
            router.close()


def _fly(scenario: Scenario, out_dir: Path, duration: float, speedup: float, show,
         ports: Ports, keys: RunKeys, hosting: Hosting | None, on_bus=None) -> Pace:
    run = _DistributedRun(scenario, out_dir, ports, keys, show, hosting)
    try:
        run.start_companions()
        if hosting is None:
            run.wait_for_bus()
            if show:
                show(f"{len(run.procs)} companions on the bus; starting formation-sitl "
                     f"(x{speedup:g}, {duration:g} s simulated)")
            sitl = run.start_sitl(duration, speedup)
        else:
            # The SITL starts at once and waits for the shared instant by itself, so
            # its start-up overlaps the companions'; both must be ready by then.
            sitl = run.start_sitl(duration, speedup)
            run.wait_for_bus(until_utc_s=hosting.start_utc_s)
            if show:
                show(f"{len(run.companions)} companions on the bus, "
                     f"{hosting.start_utc_s - time.time():.1f} s before the start instant "
                     f"{hosting.start_utc_s:.3f} (x{speedup:g}, {duration:g} s simulated)")
        if on_bus is not None:
            assert ports.router is not None
            on_bus(ports.router, run.utc_start_s)
        if run.ground is not None:
            run.ground.start_mission(show)    # AUTO at the first HEARTBEAT: t = 0 + a few ms
        while sitl.poll() is None:
            run.watch()
        if sitl.returncode != 0:
            raise RuntimeError(f"formation-sitl exited with {sitl.returncode} "
                               f"(see {out_dir}/sitl.log)")
    finally:
        run.close()
    return run.pace(speedup)


class _DistributedRun:
    """The children, relays and watchers of one distributed run: setup in the order
    ``run_distributed`` calls it, ``watch`` once per 50 ms poll, ``close`` always."""

    def __init__(self, scenario: Scenario, out_dir: Path, ports: Ports, keys: RunKeys, show,
                 hosting: Hosting | None = None):
        self.scenario, self.out_dir, self.ports, self.show = scenario, out_dir, ports, show
        self.keys, self.hosting = keys, hosting
        self.sysids = scenario.sysids if hosting is None else hosting.sysids   # flown here
        out_dir.mkdir(parents=True, exist_ok=True)
        self.env = dict(os.environ, PYTHONUNBUFFERED="1", **{PARENT_PID_ENV: str(os.getpid())})
        self.procs: list[subprocess.Popen] = []
        self.companions: dict[int, subprocess.Popen] = {}
        self.relays: dict[int, UdpRelay] = {}
        self.files: list = []
        self.watcher: _Watcher | None = None
        self.injector: Injector | None = None
        self.ground: GroundStation | None = None
        self.t = 0.0
        self.next_show = 0.0
        self._first: tuple[float, float] | None = None   # (wall, newest state time)
        self._last: tuple[float, float] | None = None
        self.utc_start_s = 0.0         # the SITL's simulated UTC at its t = 0

    def start_companions(self) -> None:
        scenario, ports = self.scenario, self.ports
        for c in scenario.fault_plan.of(LinkCut):
            if c.sysid in self.sysids and c.sysid not in self.relays:
                self.relays[c.sysid] = UdpRelay(ports.companion_base + c.sysid - 1,
                                                free_port(socket.SOCK_DGRAM))
        for s in self.sysids:
            f = open(self.out_dir / run_folder.companion_log_name(s), "wb")
            self.files.append(f)
            port = self.relays[s].companion_addr[1] if s in self.relays else None
            self.companions[s] = subprocess.Popen(companion_cmd(scenario, s, ports, port, self.keys),
                                                  stdout=f, stderr=subprocess.STDOUT, env=self.env)
            self.procs.append(self.companions[s])
        main = scenario.companion.graph.main_leader
        if scenario.sortie or (main in self.sysids and scenario.companion.flown_by_autopilot(main)
                and (scenario.mission is not None or scenario.fault_plan.of(LeaderRtl))):
            self.ground = GroundStation(scenario, ports.gcs)
        self.injector = Injector(scenario, self.companions, self.relays, self.show, self.ground)
        if self.injector.glitches:
            key = (self.keys.key_file.read_bytes() if self.keys.links_signed
                   and self.keys.key_file is not None else None)
            self.injector.gcs = GcsLink(ports.gcs, key)
        self.watcher = _Watcher(scenario, ports, self.keys.bus_key)

    def wait_for_bus(self, until_utc_s: float | None = None) -> None:
        """Until the liveliness token of every companion of this host is seen, or
        START_TIMEOUT_S, or the wall clock reads ``until_utc_s`` (the start instant)."""
        assert self.watcher is not None
        limit_s = START_TIMEOUT_S
        if until_utc_s is not None:
            limit_s = min(limit_s, until_utc_s - time.time())
        deadline = time.monotonic() + limit_s
        while not set(self.sysids) <= self.watcher.alive:
            _check_alive(self.procs, self.out_dir)
            if time.monotonic() > deadline:
                missing = sorted(set(self.sysids) - self.watcher.alive)
                when = (f"after {START_TIMEOUT_S:.0f} s" if limit_s == START_TIMEOUT_S
                        else "by the start instant (give one further ahead)")
                raise RuntimeError(f"companion(s) {missing} not on the bus {when} "
                                   f"(see {self.out_dir}/companion_*.log)")
            time.sleep(0.05)
            self.watcher.poll()

    def start_sitl(self, duration: float, speedup: float) -> subprocess.Popen:
        f = open(self.out_dir / run_folder.SITL_LOG, "wb")
        self.files.append(f)
        self.utc_start_s = (round(time.time(), 3) if self.hosting is None
                            else self.hosting.start_utc_s)
        sitl = subprocess.Popen(sitl_cmd(self.scenario, self.out_dir, self.ports, duration, speedup,
                                         self.utc_start_s, self.keys, self.hosting),
                                stdout=f, stderr=subprocess.STDOUT, env=self.env)
        self.procs.append(sitl)
        return sitl

    def watch(self) -> None:
        """One poll: children alive, bus states read, faults applied, progress shown."""
        watcher, injector = self.watcher, self.injector
        assert watcher is not None and injector is not None
        _check_alive([self.companions[s] for s in self.sysids
                      if s not in injector.departed], self.out_dir)
        time.sleep(0.05)
        watcher.poll()
        if self.ground is not None:
            self.ground.drain()       # the GCS streams: read only while a command waits
        silent = injector.silent(self.t)
        # This host's own vehicles time its faults: another host's states stop
        # whenever the network between them does.
        clocks = [st.time_utc_s - self.utc_start_s for s, st in watcher.states.items()
                  if s not in silent and s in self.sysids]
        self.t = max(self.t, min(clocks, default=self.t))
        injector.apply(self.t)
        if self.ground is not None:
            self.ground.schedule(self.t, self.show)
        if watcher.states:
            sample = (time.monotonic(), max(st.time_utc_s for st in watcher.states.values()))
            if self._first is None:
                self._first = sample
            self._last = sample
        if self.show and watcher.states and self.t >= self.next_show:
            self.next_show = self.t + EVERY_S
            # States arrive at their senders' pace: dead-reckon each to the newest
            # one's time, or the errors shown mix samples tens of ms apart.
            t_ref = max(st.time_utc_s for st in watcher.states.values())
            pos = {s: st.pos_ned_m + st.vel_ned_mps * (t_ref - st.time_utc_s)
                   for s, st in watcher.states.items()}
            vel = {s: st.vel_ned_mps for s, st in watcher.states.items()}
            self.show(progress_line(self.t, self.scenario, pos, vel))

    def pace(self, requested: float) -> Pace:
        try:
            sitl = json.loads((self.out_dir / PACING_FILE).read_text())
        except (OSError, ValueError):      # killed before it wrote one
            sitl = None
        if self._first is None or self._last is None:
            return Pace(requested, 0.0, 0.0, sitl)
        return Pace(requested, self._last[1] - self._first[1], self._last[0] - self._first[0], sitl)

    def close(self) -> None:
        if self.watcher is not None:
            self.watcher.close()

        if self.injector is not None:
            for s in self.injector.stopped:          # a stopped process cannot act on SIGTERM
                self.companions[s].kill()
        _stop(self.procs)
        if self.ground is not None:       # after the SITL: its tlogs are complete
            self.ground.close(self.out_dir, self.watcher.statuses.get(self.ground.sysid)
                              if self.watcher is not None else None)
            (self.out_dir / GROUND_JOURNAL).write_text(json.dumps(self.ground.journal, indent=2)
                                                       + "\n")
        for r in self.relays.values():
            r.close()
        if self.injector is not None and self.injector.gcs is not None:
            self.injector.gcs.close()
        for f in self.files:
            f.close()
        radio = self.scenario.companion.radio
        if radio is not None and self.watcher is not None:
            # What the companions saw, from their last statuses: the launcher's own
            # session is not behind a radio.
            ours = {s: st.counters for s, st in self.watcher.statuses.items() if s in self.sysids}
            (self.out_dir / RADIO_FILE).write_text(json.dumps(
                {**radio.as_dict(), "swarm_size": len(self.scenario.sysids),
                 "seen": radio_seen(ours)}, indent=2) + "\n")
        if self.injector is not None and self.scenario.fault_plan:
            (self.out_dir / JOURNAL).write_text(json.dumps(self.injector.journal(), indent=2) + "\n")


def _check_alive(procs: list[subprocess.Popen], out_dir: Path) -> None:
    for p in procs:
        if p.poll() is not None:
            args = p.args if isinstance(p.args, list) else [p.args]
            what = " ".join(str(a) for a in args[2:4])   # e.g. "companion.cli --sysid"
            raise RuntimeError(f"{what} exited with {p.returncode} "
                               f"(see the logs in {out_dir}/)")
