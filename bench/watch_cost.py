"""What watching costs a run (issue: the page's cost on a 31-vehicle run).

    python -m bench.watch_cost [--config configs/v31_leader.toml] [--duration 30] [--speedup 1]
                               [--baseline DIR] [--repeat N] [--no-alone]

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
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
V31 = REPO / "configs" / "v31_leader.toml"


def cpu_s(pid: int) -> float:
    """utime + stime of a process, s (/proc/PID/stat fields 14 and 15)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class Viewer:
    """Reads the page's event stream to the end, counting frames."""

    def __init__(self, url: str):
        self.frames = 0
        self.thread = threading.Thread(target=self._read, args=(url,), daemon=True)
        self.thread.start()

    def _read(self, url: str) -> None:
        try:
            with urllib.request.urlopen(url + "events", timeout=30) as r:
                for line in r:
                    if line.startswith(b"event: frame"):
                        self.frames += 1
        except OSError:
            pass


def fly(config: Path, duration: float, speedup: float, watch: bool,
        baseline: Path | None = None) -> dict:
    from swarm import scenario as scenario_mod
    from swarm.distributed import Ports, run_distributed
    from swarm.security import run_keys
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


def watcher_line(name: str, w: dict) -> str:
    share = 100.0 * w["cpu_s"] / w["wall_s"]
    return (f"  {name + ':':9s}{w['cpu_s']:.2f} s CPU over {w['wall_s']:.1f} s wall = "
            f"{share:.2f} % of one core; {w['frames']} frames to the viewer "
            f"({w['frames'] / w['wall_s']:.1f} a second)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", type=Path, default=V31)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--speedup", type=float, default=1.0)
    ap.add_argument("--baseline", type=Path, default=None,
                    help="another checkout whose watcher runs beside this one's, on the same run")
    ap.add_argument("--repeat", type=int, default=1, help="watched runs to fly")
    ap.add_argument("--no-alone", action="store_true", help="skip the run without a watcher")
    args = ap.parse_args()
    if args.baseline is not None and not (args.baseline / "swarm" / "watch.py").is_file():
        ap.error(f"--baseline {args.baseline}: not a checkout of this repository")
    if args.repeat < 1:
        ap.error(f"--repeat {args.repeat}: expected at least 1")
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
