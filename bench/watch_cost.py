"""What watching costs a run (issue: the page's cost on a 31-vehicle run).

    python -m bench.watch_cost [--config configs/v31_leader.toml] [--duration 30] [--speedup 1]

Flies the distributed run twice: alone, then with a `formation-swarm watch` process on
its bus (the run's router, its key) and a viewer reading the page's frame stream
(/events, as a browser's EventSource does). Prints the watcher's CPU over the run
(user + system, from /proc, after its start-up) as a share of one core, and both runs'
real-time factor (the launcher's Pace). A script that prints figures, not a test: the
machine is shared and noisy, so run it on a quiet one for a figure to quote.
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


def fly(config: Path, duration: float, speedup: float, watch: bool) -> dict:
    from swarm import scenario as scenario_mod
    from swarm.distributed import Ports, run_distributed
    from swarm.security import run_keys
    sc = scenario_mod.load(config)
    with tempfile.TemporaryDirectory() as d:
        out = Path(d)
        keys = run_keys(sc.companion.key_file, sc.companion.key_where, out, insecure=False)
        ports = Ports.free(max(sc.sysids))
        got: dict = {}

        def on_bus(endpoint: str, utc0: float) -> None:
            cmd = [sys.executable, "-m", "swarm.cli", "watch", str(config), "--zenoh-connect",
                   endpoint]
            if keys.key_file is not None:
                cmd += ["--bus-key", str(keys.key_file)]
            p = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, cwd=REPO)
            assert p.stdout is not None
            url = p.stdout.readline().split()[1]
            got.update(proc=p, viewer=Viewer(url), cpu0=cpu_s(p.pid), wall0=time.monotonic())
        pace = run_distributed(sc, out, duration, speedup, keys=keys, ports=ports,
                               on_bus=on_bus if watch else None)
        res = {"achieved": pace.achieved, "requested": speedup, "sitl": pace.sitl_achieved}
        if watch:
            p = got["proc"]
            res["watch_cpu_s"] = cpu_s(p.pid) - got["cpu0"]
            res["watch_wall_s"] = time.monotonic() - got["wall0"]
            res["frames"] = got["viewer"].frames
            p.terminate()
            p.wait(timeout=10)
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", type=Path, default=V31)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--speedup", type=float, default=1.0)
    args = ap.parse_args()
    alone = fly(args.config, args.duration, args.speedup, watch=False)
    watched = fly(args.config, args.duration, args.speedup, watch=True)
    share = 100.0 * watched["watch_cpu_s"] / watched["watch_wall_s"]
    print(f"{args.config.name}: {args.duration:g} s simulated at x{args.speedup:g}")
    print(f"  alone:   real-time factor x{alone['achieved']:.3f} (SITL's own x{alone['sitl'] or 0:.3f})")
    print(f"  watched: real-time factor x{watched['achieved']:.3f} (SITL's own x{watched['sitl'] or 0:.3f})")
    print(f"  watcher: {watched['watch_cpu_s']:.2f} s CPU over {watched['watch_wall_s']:.1f} s wall = "
          f"{share:.1f} % of one core; {watched['frames']} frames to the viewer "
          f"({watched['frames'] / watched['watch_wall_s']:.1f} a second)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
