"""What watching costs a run (issue: the page's cost on a 31-vehicle run).

    python -m bench.watch_cost [--config configs/v31_leader.toml] [--duration 30] [--speedup 1]
                               [--baseline DIR] [--repeat N] [--no-alone]
    python -m bench.watch_cost --bus-only [--duration 20] [--repeat N] [--baseline DIR]

Flies the distributed run twice: alone, then with a `formation-swarm watch` process on
its bus (the run's router, its key) and a viewer reading the page's frame stream
(/events, as a browser's EventSource does). Prints the watcher's CPU over the run
(user + system, from /proc, after its start-up) as a share of one core, and both runs'
real-time factor (the launcher's Pace). A script that prints figures, not a test: the
machine is shared and noisy, so run it on a quiet one for a figure to quote.

``--baseline DIR`` (another checkout of this repository, e.g. ``git worktree add DIR
main``) starts a second watcher from DIR on the same run, with its own viewer: both see
the same bus under the same load, so their difference is the code's, not the machine's.
``--repeat N`` flies the watched run N times (each line printed as it ends).

``--bus-only`` flies no run: SwarmOnTheBus puts the scenario's swarm on a router here,
as its companions would at x1 (the same encoders, key and rates), and the watcher's CPU
is measured over ``--duration`` s of wall. A 31-vehicle run does not reach x1 on two
cores, and a watcher's work grows with the run's pace (the summaries come by the
vehicles' clocks), so this is the figure at x1; each line also says what the viewer's
last frame drew (vehicles, verified, slots), so a watcher that drew nothing cannot pass
for a cheap one.
"""
from __future__ import annotations

import argparse
import heapq
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
V31 = REPO / "configs" / "v31_leader.toml"


def cpu_s(pid: int) -> float:
    """utime + stime of a process, s (/proc/PID/stat fields 14 and 15)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class Viewer:
    """Reads the page's event stream to the end, counting frames (``last``: the newest
    frame's JSON)."""

    def __init__(self, url: str):
        self.frames = 0
        self.last: bytes = b""
        self.thread = threading.Thread(target=self._read, args=(url,), daemon=True)
        self.thread.start()

    def _read(self, url: str) -> None:
        try:
            with urllib.request.urlopen(url + "events", timeout=30) as r:
                frame = False
                for line in r:
                    if line.startswith(b"event: frame"):
                        self.frames += 1
                        frame = True
                    elif frame and line.startswith(b"data: "):
                        self.last, frame = line[6:], False
        except OSError:
            pass


def fly(config: Path, duration: float, speedup: float, watch: bool,
        baseline: Path | None = None) -> dict:
    from swarm.run.distributed import run_distributed
    from swarm.run.ports import Ports
    from swarm.run.security import run_keys
    from swarm.scenario import file as scenario_mod
    sc = scenario_mod.load(config)
    with tempfile.TemporaryDirectory() as d:
        out = Path(d)
        keys = run_keys(sc.companion.key_file, sc.companion.key_where, out, insecure=False)
        ports = Ports.free(max(sc.sysids))
        got: dict = {}

        def watcher(repo: Path) -> dict:
            cmd = [sys.executable, "-m", "swarm.cli", "watch", str(config), "--zenoh-connect",
                   endpoint_[0]]
            if keys.key_file is not None:
                cmd += ["--bus-key", str(keys.key_file)]
            env = dict(os.environ, PYTHONPATH=str(repo))
            p = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, cwd=repo, env=env)
            assert p.stdout is not None
            url = p.stdout.readline().split()[1]
            return {"proc": p, "viewer": Viewer(url)}

        endpoint_: list[str] = []

        def on_bus(endpoint: str, utc0: float) -> None:
            endpoint_.append(endpoint)
            ws = {"this": watcher(REPO)}
            if baseline is not None:
                ws["baseline"] = watcher(baseline)
            wall0 = time.monotonic()
            for w in ws.values():
                w.update(cpu0=cpu_s(w["proc"].pid), wall0=wall0)
            got.update(ws)
        pace = run_distributed(sc, out, duration, speedup, keys=keys, ports=ports,
                               on_bus=on_bus if watch else None)
        res: dict = {"achieved": pace.achieved, "requested": speedup, "sitl": pace.sitl_achieved}
        for name, w in got.items():
            p = w["proc"]
            wall = time.monotonic() - w["wall0"]
            res[name] = {"cpu_s": cpu_s(p.pid) - w["cpu0"], "wall_s": wall,
                         "frames": w["viewer"].frames}
            p.terminate()
            p.wait(timeout=10)
    return res


class SwarmOnTheBus:
    """What a swarm's companions put on the bus for a watcher, at x1 by the wall clock:
    each vehicle's summary (the state frame, signed, SUMMARY_RATE_HZ by its UTC, phases
    spread as the companions' are), its status (every STATUS_INTERVAL_S, all of
    STATUS_COUNTERS) and its liveliness token, from one client session of a router here.
    The vehicles fly their scenario's initial V north at 15 m/s. The same encoders and
    rates as companion.bus_node's, so the watcher does per second what it does on a run
    flying at x1, whatever pace this machine could fly the run itself at."""

    SPEED_MPS = 15.0

    def __init__(self, sc, key: bytes):
        import zenoh

        from companion.bus_node import ZenohOptions, zenoh_config
        from messages.signing import BusSigner
        from swarm.run.router import Router
        self.sc, self.signer = sc, BusSigner(key)
        with socket.socket() as s:           # a free loopback port for the router
            s.bind(("127.0.0.1", 0))
            self.endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
        self.router = Router([self.endpoint])
        opts = ZenohOptions(connect=[self.endpoint], multicast=False, mode="client")
        self.session = zenoh.open(zenoh_config(opts, 1.0))
        self.sent = {"summary": 0, "status": 0}
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="swarm on the bus", daemon=True)

    def start(self) -> "SwarmOnTheBus":
        self.thread.start()
        return self

    def _run(self) -> None:
        from companion.node import STATUS_COUNTERS, STATUS_INTERVAL_S
        from messages.bus import (
            SUMMARY_RATE_HZ,
            VehicleState,
            VehicleStatus,
            alive_key,
            encode_state,
            encode_status,
            status_key,
            summary_key,
        )
        from swarm.report.metrics import formation_segments
        sc, swarm = self.sc, self.sc.companion.swarm_id
        vs = sc.sitl.vehicles
        n = len(vs)
        summ = [self.session.declare_publisher(summary_key(swarm, v.sysid)) for v in vs]
        stat = [self.session.declare_publisher(status_key(swarm, v.sysid)) for v in vs]
        tokens = [self.session.liveliness().declare_token(alive_key(swarm, v.sysid)) for v in vs]
        p0 = np.array([v.pos_ned_m for v in vs], float)
        vel = (self.SPEED_MPS, 0.0, 0.0)
        graph = formation_segments(sc)[0][1]
        leaders = {v.sysid: graph.node(v.sysid).leader for v in vs}
        period, t0 = 1.0 / SUMMARY_RATE_HZ, time.time()
        seq = [0] * n
        # (due wall s, vehicle, kind): summaries spread over a period, statuses likewise.
        due = [(t0 + period * k / n, k, "summary") for k in range(n)] + \
              [(t0 + STATUS_INTERVAL_S * k / n, k, "status") for k in range(n)]
        counters = {c: 0 for c in STATUS_COUNTERS}
        try:
            heapq.heapify(due)
            while not self.stop.is_set():
                when, k, kind = heapq.heappop(due)
                wait = when - time.time()
                if wait > 0 and self.stop.wait(wait):
                    break
                now = time.time()
                v, seq[k] = vs[k], (seq[k] + 1) & 0xFFFFFFFF
                if kind == "summary":
                    p = p0[k] + np.array(vel) * (now - t0)
                    st = VehicleState(v.sysid, seq[k], now, tuple(p.tolist()), vel,
                                      sc.companion.origin.lat_deg, sc.companion.origin.lon_deg,
                                      sc.companion.origin.alt_m - p[2])
                    summ[k].put(encode_state(st, swarm, self.signer))
                    heapq.heappush(due, (when + period, k, kind))
                else:
                    counters["state_tx"] += 25
                    lead = leaders.get(v.sysid)
                    status = VehicleStatus(v.sysid, seq[k], now,
                                           "follower" if lead else "main_leader", lead,
                                           (0.5, 0.2, 0.1, 0.0), 0.6, counters)
                    stat[k].put(encode_status(status, swarm))
                    heapq.heappush(due, (when + STATUS_INTERVAL_S, k, kind))
                self.sent[kind] += 1
        finally:
            for t in tokens:
                t.undeclare()

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=5.0)
        self.session.close()
        self.router.close()


def bus_only(config: Path, duration: float, baseline: Path | None, settle_s: float = 3.0) -> dict:
    """The watcher(s) on SwarmOnTheBus for ``duration`` s of wall, after ``settle_s``."""
    from messages.signing import write_new_key_file
    from swarm.scenario import file as scenario_mod
    sc = scenario_mod.load(config)
    with tempfile.TemporaryDirectory() as d:
        key_file = Path(d) / "bus.key"
        bus = SwarmOnTheBus(sc, write_new_key_file(key_file, "the benchmark's key")).start()
        ws: dict = {}
        try:
            for name, repo in (("this", REPO), ("baseline", baseline)):
                if repo is None:
                    continue
                cmd = [sys.executable, "-m", "swarm.cli", "watch", str(config), "--zenoh-connect",
                       bus.endpoint, "--bus-key", str(key_file)]
                p = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, cwd=repo,
                                     env=dict(os.environ, PYTHONPATH=str(repo)))
                assert p.stdout is not None
                ws[name] = {"proc": p, "viewer": Viewer(p.stdout.readline().split()[1])}
            time.sleep(settle_s)       # the watchers' start-up is not what they cost a run
            sent0 = dict(bus.sent)
            for w in ws.values():
                w.update(cpu0=cpu_s(w["proc"].pid), wall0=time.monotonic(),
                         frames0=w["viewer"].frames)
            time.sleep(duration)
            res: dict = {}
            for name, w in ws.items():
                res[name] = {"cpu_s": cpu_s(w["proc"].pid) - w["cpu0"],
                             "wall_s": time.monotonic() - w["wall0"],
                             "frames": w["viewer"].frames - w["frames0"],
                             "last": w["viewer"].last}
            res["rates"] = {k: (bus.sent[k] - sent0[k]) / duration for k in sent0}
        finally:
            for w in ws.values():
                w["proc"].terminate()
                w["proc"].wait(timeout=10)
            bus.close()
    return res


def watcher_line(name: str, w: dict) -> str:
    share = 100.0 * w["cpu_s"] / w["wall_s"]
    return (f"  {name + ':':9s}{w['cpu_s']:.2f} s CPU over {w['wall_s']:.1f} s wall = "
            f"{share:.2f} % of one core; {w['frames']} frames to the viewer "
            f"({w['frames'] / w['wall_s']:.1f} a second)")


def drawn(last: bytes) -> str:
    """What the viewer's newest frame shows: vehicles, verified, with a slot."""
    try:
        vs = json.loads(last)["vehicles"]
    except (ValueError, KeyError, TypeError):
        return "no frame read"
    return (f"last frame: {len(vs)} vehicles, {sum(v['verified'] is True for v in vs)} "
            f"verified, {sum(v['slot'] is not None for v in vs)} slots")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", type=Path, default=V31)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--speedup", type=float, default=1.0)
    ap.add_argument("--baseline", type=Path, default=None,
                    help="another checkout whose watcher runs beside this one's, on the same run")
    ap.add_argument("--repeat", type=int, default=1, help="watched runs to fly")
    ap.add_argument("--no-alone", action="store_true", help="skip the run without a watcher")
    ap.add_argument("--bus-only", action="store_true",
                    help="no run: the scenario's swarm put on the bus at x1 (SwarmOnTheBus)")
    args = ap.parse_args()
    if args.baseline is not None and not (args.baseline / "swarm" / "cli.py").is_file():
        ap.error(f"--baseline {args.baseline}: not a checkout of this repository")
    if args.repeat < 1:
        ap.error(f"--repeat {args.repeat}: expected at least 1")
    if args.bus_only:
        print(f"{args.config.name}'s swarm on the bus at x1 (SwarmOnTheBus), {args.duration:g} s "
              f"of wall a round", flush=True)
        for _ in range(args.repeat):
            r = bus_only(args.config, args.duration, args.baseline)
            print(f"  sent {r['rates']['summary']:.0f} summaries and {r['rates']['status']:.0f} "
                  f"statuses a second; load average {os.getloadavg()[0]:.1f}")
            for name in ("this", "baseline"):
                if name in r:
                    print(watcher_line("watcher" if name == "this" else name, r[name]) +
                          "; " + drawn(r[name]["last"]))
            sys.stdout.flush()
        return 0
    print(f"{args.config.name}: {args.duration:g} s simulated at x{args.speedup:g}", flush=True)
    if not args.no_alone:
        alone = fly(args.config, args.duration, args.speedup, watch=False)
        print(f"  alone:   real-time factor x{alone['achieved']:.3f} "
              f"(SITL's own x{alone['sitl'] or 0:.3f})", flush=True)
    for _ in range(args.repeat):
        watched = fly(args.config, args.duration, args.speedup, watch=True, baseline=args.baseline)
        print(f"  watched: real-time factor x{watched['achieved']:.3f} (SITL's own "
              f"x{watched['sitl'] or 0:.3f}); load average {os.getloadavg()[0]:.1f}")
        print(watcher_line("watcher", watched["this"]))
        if "baseline" in watched:
            print(watcher_line("baseline", watched["baseline"]))
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
