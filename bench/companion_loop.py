"""Benchmark of one formation-companion process: latency, CPU share, memory.

    python -m bench.companion_loop [--seconds 10] [--peers 10] [--rate 50] [--rounds 3]
                              [--vs-zenoh-defaults] [--mesh-links N] [--baseline WORKTREE]

Runs the real program (``python -m companion.cli``) as a child process, with a fake
autopilot on loopback UDP feeding it GLOBAL_POSITION_INT (+ LOCAL_POSITION_NED, which it
ignores, and SYSTEM_TIME once a second) at ``--rate`` Hz and a second Zenoh session
publishing ``--peers`` other vehicles' states at the same rate (a leader-mode formation,
so every peer is in its graph and is checked for collision avoidance). Measured:

- latency from the GLOBAL_POSITION_INT datagram leaving the fake autopilot to the
  setpoint it caused arriving back (paired by time_boot_ms, which the setpoint carries):
  an upper bound on the companion's own latency, since it adds two loopback UDP hops
  (~30 us each, docs/references.md);
- CPU: utime + stime of the child from /proc/<pid>/stat over the measurement window,
  as a share of one core;
- resident memory (VmRSS, VmHWM) from /proc/<pid>/status.

Each round also runs the I/O-only floor (bench.companion_floor: the same sockets,
subscriptions and message flow, none of the work) in the same harness, just before the
companion, so the companion's share is read against what its I/O alone costs on the
same machine at the same moment.

Figures only, no pass/fail; on a 2-core machine the bench itself competes for the CPU.
"""
from __future__ import annotations

import argparse
import math
import os
import re
import select
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import zenoh

from companion.guidance import GuidanceParams
from companion.interest import CellGeometry, interest_radius_m
from companion.scenario import CompanionSettings
from formation_testing.fake_autopilot import FakeAutopilot
from messages.bus import VehicleState, encode_state, state_key

SWARM = "bench"
SYSID = 2
WARMUP_S = 3.0
FLOOR = "I/O-only floor (bench.companion_floor)"


def _scenario(path: Path, peers: int, port: int, state_rate_hz: float) -> None:
    parts = [f'[swarm]\nid = "{SWARM}"\n', f"[companion]\nstate_rate_hz = {state_rate_hz}\n",
             "[origin]\nlat_deg = 47.397742\nlon_deg = 8.545594\n"
             "alt_m = 0.0\n", '[formation]\nmode = "leader"\nd_e_m = 10.0\n',
             '[trajectory]\nkind = "straight"\nspeed_mps = 15.0\n',
             "[[vehicles]]\nsysid = 1\nname = \"B1\"\npos_ned_m = [0.0, 0.0, -100.0]\n"
             "vel_body_mps = [15.0, 0.0, 0.0]\n"]
    for k in range(2, peers + 2):
        side = 1 if k % 2 else -1
        parts.append(f"[[vehicles]]\nsysid = {k}\nname = \"B{k}\"\nleader = 1\n"
                     f"az_cmd_deg = {side * (10 + 5 * (k // 2))}\nd_e_m = {10.0 * (k // 2)}\n"
                     f"pos_ned_m = {_pos(k).tolist()}\nvel_body_mps = [15.0, 0.0, 0.0]\n"
                     + (f"companion_port = {port}\n" if k == SYSID else ""))
    path.write_text("\n".join(parts))


def _pos(k: int) -> np.ndarray:
    """The companion at (-20, -24); its peers on rings of 12 m and 15 m around it, ten to
    a ring, the second turned by 18 deg (5.2 m apart at least, beyond d_N): all within
    the 16 m its bus interest surely takes in at the default 25 Hz (companion.interest),
    so it hears every one of them."""
    centre = np.array([-20.0, -24.0, -100.0])
    if k == SYSID:
        return centre
    j = k - 1 if k < SYSID else k - 2
    a = math.radians(36.0 * (j % 10) + 18.0 * (j // 10))
    r = 12.0 + 3.0 * (j // 10)
    return centre + np.array([r * math.cos(a), r * math.sin(a), 0.0])


def _free_tcp() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(") ", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _mem_kib(pid: int) -> dict[str, int]:
    out = {}
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith(("VmRSS", "VmHWM")):
                name, value = line.split(":")
                out[name] = int(value.split()[0])
    return out


def run(seconds: float, peers: int, rate_hz: float, zenoh_runtime: str | None = None,
        floor: bool = False, peer_every: int = 1, idle_links: int = 0,
        checkout: Path | None = None) -> dict:
    """One measurement. ``zenoh_runtime``: the child's ZENOH_RUNTIME (None: the
    companion's own choice, companion.bus_node.zenoh_runtime; "()": Zenoh's
    defaults). ``floor``: run bench.companion_floor instead of the companion.
    ``peer_every``: the peers publish every that many own fixes (the state rate is
    rate_hz / peer_every). ``idle_links``: that many more Zenoh sessions connected to
    the companion that publish nothing (the links a peer mesh gives each member).
    ``checkout``: run the companion of that source tree (an older commit's worktree)."""
    with tempfile.TemporaryDirectory() as tmp:
        udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        udp.bind(("127.0.0.1", 0))
        port = udp.getsockname()[1]
        udp.close()
        path = Path(tmp) / "bench.toml"
        _scenario(path, peers, port, rate_hz / peer_every)
        zport = _free_tcp()
        if floor:
            cmd = [sys.executable, "-m", "bench.companion_floor", "--sysid", str(SYSID),
                   "--config", str(path), "--mavlink", f"udpin:127.0.0.1:{port}",
                   "--zenoh-listen", f"tcp/127.0.0.1:{zport}"]
        else:
            cmd = [sys.executable, "-m", "companion.cli", "--sysid", str(SYSID), "--config", str(path),
                   "--mavlink", f"udpin:127.0.0.1:{port}", "--no-multicast",
                   "--zenoh-listen", f"tcp/127.0.0.1:{zport}"]
        env = _child_env(zenoh_runtime)
        if checkout is not None:       # -m puts the working directory first on sys.path
            env["PYTHONPATH"] = str(checkout)
        child = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, cwd=checkout,
            stderr=subprocess.PIPE, text=True, env=env)
        cfg = zenoh.Config()
        cfg.insert_json5("mode", '"peer"')
        cfg.insert_json5("scouting/multicast/enabled", "false")
        cfg.insert_json5("connect/endpoints", f'["tcp/127.0.0.1:{zport}"]')
        fake = FakeAutopilot(SYSID, ("127.0.0.1", port))
        session = zenoh.open(cfg)
        idle = [zenoh.open(cfg) for _ in range(idle_links)]
        try:
            return _drive(child, fake, session, seconds, peers, rate_hz, peer_every)
        finally:
            for s in idle:
                s.close()
            session.close()
            fake.close()
            child.terminate()
            _, err = child.communicate(timeout=10)
            _print_child_figures(err)


def _print_child_figures(err: str) -> None:
    """What the child said of the whole run: its latency, and the states it took in (the
    floor must take in as many as the companion, or it is no floor)."""
    received = None
    for line in err.splitlines():
        if "latency" in line:
            print("  companion's own figure (whole run):", line.split(": ", 1)[1])
        elif (m := re.search(r"states tx \d+ rx (\d+)", line)) or \
                (m := re.search(r"floor: (\d+) states received", line)):
            received = m.group(1)      # the last status line is the whole run's
    if received is not None:
        print(f"  states received      {received} (whole run)")


def _child_env(zenoh_runtime: str | None) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "ZENOH_RUNTIME"}
    if zenoh_runtime is not None:
        env["ZENOH_RUNTIME"] = zenoh_runtime
    return env


def _drive(child, fake, session, seconds, peers, rate_hz, peer_every) -> dict:
    period = 1.0 / rate_hz
    # Each peer's state on the key of the cell it is in, as a companion publishes it.
    # The bench's scenario leaves [guidance] and the rest of [companion] at their defaults.
    geometry = CellGeometry.for_radius(interest_radius_m(
        GuidanceParams().d_n_m, CompanionSettings().speed_max_mps, rate_hz / peer_every))
    pubs = [k for k in range(1, peers + 2) if k != SYSID]
    own = _pos(SYSID) + np.array([0.0, 3.0, 0.0])
    vel = np.array([15.0, 0.0, 0.0])
    sent: dict[int, float] = {}
    lat: list[float] = []
    paired = 0                       # fake.setpoints[:paired] are accounted for

    def listen_until(t_mono: float, fix_ms: int | None = None) -> None:
        """Read setpoints as they come, each paired with the fix whose time_boot_ms it
        carries (the time it was read is its arrival: we are always listening), until
        t_mono or, given fix_ms, until that fix's setpoint is in. Pairing by time, not
        by order: one setpoint late past a wait must not shift every later sample by a
        period (it did, in 3 of ~60 rounds, before this was so)."""
        nonlocal paired
        while (left := t_mono - time.monotonic()) > 0 and (fix_ms is None or fix_ms in sent):
            select.select([fake.sock], [], [], left)
            fake.poll()
            for rx, m in fake.setpoints[paired:]:
                if m.time_boot_ms in sent:
                    lat.append(rx - sent.pop(m.time_boot_ms))
            paired = len(fake.setpoints)

    t0 = time.monotonic()
    next_s, seq, cpu0, w0, measuring, hb_s = t0, 0, 0.0, t0, False, -1.0
    while (now := time.monotonic()) < t0 + WARMUP_S + seconds:
        if child.poll() is not None:
            raise RuntimeError(f"companion exited with {child.returncode}")
        if not measuring and now >= t0 + WARMUP_S:
            measuring, cpu0, w0 = True, _cpu_s(child.pid), now
            lat.clear()
        t_s = now - t0 + 1.0
        if now - hb_s >= 1.0:
            hb_s = now
            fake.heartbeat()
        seq += 1
        t_ms = fake.boot_ms(t_s)        # what the setpoint it causes carries
        sent[t_ms] = fake.fix(t_s, own + vel * t_s, vel)
        listen_until(time.monotonic() + period * 0.4, t_ms)
        # Peers publish half a period later: their phases are independent of ours.
        listen_until(next_s + period / 2)
        t_peer_s = time.monotonic() - t0 + 1.0
        for k in (pubs if seq % peer_every == 0 else ()):
            p = _pos(k) + vel * t_peer_s
            session.put(state_key(SWARM, k, geometry.cell_of(p)),
                        encode_state(VehicleState(k, seq, fake.utc_s(t_peer_s), tuple(p),
                                                  tuple(vel), 47.4, 8.5, 100.0), SWARM),
                        express=True)
        next_s += period
        listen_until(next_s)
        # A fix whose setpoint never came is not a sample (the count says so).
        sent = {k: v for k, v in sent.items() if k >= t_ms - 1000}
    wall = time.monotonic() - w0
    cpu = _cpu_s(child.pid) - cpu0
    out = {"samples": len(lat), "expected": int(seconds * rate_hz), "cpu_share": cpu / wall,
           **_mem_kib(child.pid)}
    if lat:                          # the floor's ready-made setpoint pairs with no fix
        lat_us = np.array(lat) * 1e6
        out.update(lat_median_us=float(np.median(lat_us)), lat_p99_us=float(np.percentile(lat_us, 99)),
                   lat_max_us=float(lat_us.max()))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.companion_loop", description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=10.0, help="measurement window (after 3 s warm-up)")
    p.add_argument("--peers", type=int, default=10)
    p.add_argument("--rate", type=float, default=50.0, help="own-fix (and guidance) rate, Hz")
    p.add_argument("--state-rate", type=float, default=CompanionSettings().state_rate_hz,
                   help="the state rate of the companion and its peers, Hz, a divisor of "
                        "--rate (default: the companion's, [companion] state_rate_hz)")
    p.add_argument("--rounds", type=int, default=3,
                   help="repeat the measurement (the machine's noise only adds: the "
                        "lowest round is the closest to the companion's own cost)")
    p.add_argument("--vs-zenoh-defaults", action="store_true",
                   help="in every round, also measure with Zenoh's default runtimes "
                        "(ZENOH_RUNTIME='()') instead of the companion's own")
    p.add_argument("--mesh-links", type=int, default=0, metavar="N",
                   help="in every round, also measure the companion with N more Zenoh "
                        "sessions linked to it that publish nothing: what a peer mesh of "
                        "N + 2 members costs each one in keep-alives alone")
    p.add_argument("--baseline", type=Path, metavar="WORKTREE",
                   help="in every round, also measure the companion of an older checkout "
                        "(git worktree add /tmp/base COMMIT), beside this one's")
    a = p.parse_args(argv)
    peer_every = max(1, round(a.rate / a.state_rate))
    # (label, ZENOH_RUNTIME, floor): the floor first, so each companion round has its
    # floor measured just before it, under the same load.
    runs: list[tuple[str, str | None, bool, int, Path | None]] = [
        (FLOOR, None, True, 0, None),
        ("companion, its own Zenoh runtime", None, False, 0, None)]
    if a.vs_zenoh_defaults:
        runs.append(("companion, Zenoh's default runtimes", "()", False, 0, None))
    if a.mesh_links:
        runs.append((f"companion with {a.mesh_links} idle mesh links", None, False, a.mesh_links,
                     None))
    if a.baseline:
        runs.append((f"companion of {a.baseline}", None, False, 0, a.baseline.resolve()))
    print(f"formation-companion at {a.rate:g} Hz, {a.peers} peers at {a.rate / peer_every:g} Hz, "
          f"{a.seconds:g} s window "
          f"(after {WARMUP_S:g} s warm-up)")
    cpu: dict[str, list[float]] = {label: [] for label, *_ in runs}
    for k in range(a.rounds):
        for label, runtime, floor, links, checkout in runs:
            print(f" round {k + 1}, {label}")
            r = run(a.seconds, a.peers, a.rate, runtime, floor, peer_every, links, checkout)
            cpu[label].append(r["cpu_share"])
            _print(r)
    for label, shares in cpu.items():
        pct = 100 * np.array(shares)
        print(f"CPU, {label}, {len(pct)} rounds: lowest {pct.min():.1f} %, median "
              f"{np.median(pct):.1f} %, highest {pct.max():.1f} %")
    floor_cpu = np.array(cpu[FLOOR])
    for label, *_ in runs[1:]:
        mine = np.array(cpu[label])
        print(f"CPU, {label} / floor, round by round: {', '.join(f'{x:.2f}' for x in mine / floor_cpu)};"
              f" above the floor: {', '.join(f'{100 * x:.1f}' for x in mine - floor_cpu)} %"
              f"   (target: companion <= 4 %)")
    if a.baseline:
        ours, base = np.array(cpu[runs[1][0]]), np.array(cpu[runs[-1][0]])
        print(f"CPU, companion of {a.baseline} / this one, round by round: "
              f"{', '.join(f'{x:.2f}' for x in base / ours)}")
    return 0


def _print(r: dict) -> None:
    if "lat_median_us" in r:
        print(f"  setpoints paired     {r['samples']} of ~{r['expected']}")
        print(f"  latency own state -> setpoint (incl. 2 UDP hops): median {r['lat_median_us']:.0f} us, "
              f"p99 {r['lat_p99_us']:.0f} us, max {r['lat_max_us']:.0f} us   (target p99 < 2000 us)")
    print(f"  CPU                  {100 * r['cpu_share']:.1f} % of one core")
    print(f"  memory               RSS {r.get('VmRSS', 0) / 1024:.1f} MiB, "
          f"peak {r.get('VmHWM', 0) / 1024:.1f} MiB")


if __name__ == "__main__":
    sys.exit(main())
