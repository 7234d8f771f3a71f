"""How long MAVProxy takes to get one vehicle's parameters, three ways: by MAVLink FTP
from the ardupilot personality (``@PARAM/param.pck``, sitl.ftp), by PARAM_REQUEST_LIST
(MAVProxy without its ftp module), and by FTP from a vehicle that does not serve it
(the px4 personality: MAVProxy waits for its FTP to time out, then falls back).

    python -m bench.param_download [--rounds 3]

Each round runs the three one after another, a fresh vehicle at 1x each and MAVProxy as
a child process on a free loopback port; the time is from MAVProxy's "Detected vehicle"
line to its "Received N parameters" line. Prints every measurement and each way's
range. A script, not a test.
"""
from __future__ import annotations

import argparse
import queue
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

MAVPROXY = Path(sys.executable).parent / "mavproxy.py"
WAYS = {   # name: (firmware, MAVProxy modules)
    "ftp": ("ardupilot", "param,ftp"),
    "param_list": ("ardupilot", "param"),
    "ftp_timeout": ("px4", "param,ftp"),
}


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def measure(firmware: str, modules: str, timeout_s: float = 60.0) -> tuple[float, str]:
    """(seconds from detection to the parameters, MAVProxy's line saying so)."""
    from messages.distribution import DEFAULT_AIRFRAME, DEFAULT_AUTOPILOT
    from sitl.airframe import load_airframe
    from sitl.autopilot import load_autopilot
    from sitl.launch import build_host
    from sitl.scenario_file import single_vehicle

    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)   # the companion link's remote
    sink.bind(("127.0.0.1", 0))
    port = _free_port()
    spec = single_vehicle(1, 47.397742, 8.545594, 0.0, 100.0, 0.0, 15.0)
    spec.vehicles[0].companion_port = sink.getsockname()[1]
    spec.vehicles[0].gcs_port = port
    host = build_host(spec, load_airframe(DEFAULT_AIRFRAME), load_autopilot(DEFAULT_AUTOPILOT),
                      speedup=1.0, firmware=firmware)
    runner = threading.Thread(target=host.run, daemon=True)
    runner.start()
    lines: queue.Queue[str] = queue.Queue()
    with tempfile.TemporaryDirectory() as cwd:
        mp = subprocess.Popen(
            [sys.executable, str(MAVPROXY), f"--master=udpin:127.0.0.1:{port}", "--no-state",
             "--target-system=1", "--default-modules=", f"--load-module={modules}"],
            cwd=cwd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, bufsize=1)
        out = mp.stdout
        assert out is not None

        def read() -> None:
            for x in out:
                lines.put(x.rstrip())

        threading.Thread(target=read, daemon=True).start()
        try:
            deadline = time.monotonic() + timeout_s
            detected = None
            while (left := deadline - time.monotonic()) > 0:
                line = lines.get(timeout=left)
                if detected is None and "Detected vehicle" in line:
                    detected = time.monotonic()
                elif detected is not None and re.search(r"Received \d+ parameters", line):
                    return time.monotonic() - detected, line
            raise RuntimeError(f"no parameters within {timeout_s} s")
        finally:
            mp.kill()
            mp.wait(5.0)
            host.stop.set()
            runner.join(10.0)
            host.close()
            sink.close()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.param_download", description=__doc__)
    p.add_argument("--rounds", type=int, default=3)
    args = p.parse_args(argv)
    if not MAVPROXY.exists():
        print(f"bench.param_download: {MAVPROXY} not found (pip install -e '.[test]')",
              file=sys.stderr)
        return 2
    times: dict[str, list[float]] = {w: [] for w in WAYS}
    for r in range(args.rounds):
        for way, (firmware, modules) in WAYS.items():
            s, line = measure(firmware, modules)
            times[way].append(s)
            print(f"round {r + 1}  {way:12s} {firmware:9s} {s:6.2f} s  {line}", flush=True)
    for way, ts in times.items():
        print(f"{way:12s} {min(ts):6.2f}-{max(ts):.2f} s over {len(ts)} rounds")
    return 0


if __name__ == "__main__":
    sys.exit(main())
