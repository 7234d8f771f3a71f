"""MAVProxy, ArduPilot's own ground station (pip mavproxy), against an ardupilot-
personality vehicle over real loopback UDP: its ``mode GUIDED`` / ``mode LOITER``, its
``param fetch`` and its arming display, driven through its shell (stdin). The mode is
checked in the vehicle's HEARTBEAT as a separate pymavlink client (on the companion
link) sees it, not in MAVProxy's own output alone.

MAVProxy decodes custom_mode by HEARTBEAT.autopilot (ArduPilot's mode numbers) and sends
``mode X`` as COMMAND_LONG MAV_CMD_DO_SET_MODE, param1 = 1 (custom mode), param2 = the
number (pymavlink mavutil.set_mode_apm)."""
from __future__ import annotations

import queue
import re
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from sitl_support import Client, ThreadedVehicles, one_vehicle

SYSID = 2
LOITER, GUIDED = 12, 15
MAVPROXY = Path(sys.executable).parent / "mavproxy.py"


class MavProxy:
    """mavproxy.py as a child process: commands on stdin, its output lines in a queue."""

    def __init__(self, port: int, cwd: Path, modules: str = "mode,param,arm,cmdlong,misc",
                 tlog: bool = False):
        # tlog: MAVProxy writes its telemetry log (cwd/mav.tlog), as it does by default.
        state = [] if tlog else ["--no-state"]
        self.proc = subprocess.Popen(
            [sys.executable, str(MAVPROXY), f"--master=udpin:127.0.0.1:{port}", *state,
             f"--target-system={SYSID}", "--default-modules=",
             f"--load-module={modules}"],
            cwd=cwd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, bufsize=1)
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.put(line.rstrip())

    def send(self, command: str) -> None:
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout_s: float = 10.0) -> str:
        """The first output line (from now on) matching ``pattern``."""
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self.lines.get(timeout=left)
            except queue.Empty:
                break
            self.seen.append(line)
            if re.search(pattern, line):
                return line
        raise AssertionError(f"MAVProxy printed no {pattern!r} in {timeout_s} s; "
                             f"last lines: {self.seen[-15:]}")

    def drain(self) -> list[str]:
        """Every line printed so far and not yet read (kept in ``seen``)."""
        while True:
            try:
                self.seen.append(self.lines.get_nowait())
            except queue.Empty:
                return self.seen

    def close(self) -> None:
        self.proc.kill()
        self.proc.wait(5.0)

    def quit(self, timeout_s: float = 10.0) -> None:
        """End of input, as a user's ctrl-D: MAVProxy exits and its tlog is complete."""
        self.proc.stdin.close()
        try:
            self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.close()


def _free_udp_port() -> int:
    # MAVProxy must listen (udpin) where the vehicle's GCS link streams; it binds the
    # port itself, so ask the kernel for one that is free now.
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def arduplane_and_mavproxy(tmp_path):
    if not MAVPROXY.exists() and shutil.which("mavproxy.py") is None:
        pytest.skip("mavproxy not installed (pip install -e '.[test]')")
    watcher = Client()
    port = _free_udp_port()
    vehicle = ThreadedVehicles(one_vehicle(SYSID, watcher.port, port), 1.0, firmware="ardupilot")
    mp = MavProxy(port, tmp_path)
    yield vehicle, mp, watcher
    mp.close()
    vehicle.stop()
    watcher.close()


def _heartbeat_mode(watcher: Client, mode: int):
    return watcher.wait("HEARTBEAT", 5.0, cond=lambda m: m.custom_mode == mode)


def test_mavproxy_flies_the_ardupilot_personality(arduplane_and_mavproxy):
    vehicle, mp, watcher = arduplane_and_mavproxy
    mp.expect(r"Detected vehicle 2:1")
    mp.expect(r"ARMED")                                  # the arming display
    mp.expect(r"Received \d+ parameters")                # fetched on connect
    assert _heartbeat_mode(watcher, LOITER).autopilot == 3
    mp.send("mode GUIDED")
    mp.expect(r"DO_SET_MODE: ACCEPTED")
    mp.expect(r"Mode GUIDED")
    _heartbeat_mode(watcher, GUIDED)
    mp.send("mode LOITER")
    mp.expect(r"Mode LOITER")
    _heartbeat_mode(watcher, LOITER)
    mp.send("param fetch")
    n = int(re.search(r"Received (\d+) parameters", mp.expect(r"Received \d+ parameters")).group(1))
    assert n == len(vehicle.endpoints[0].params)
    mp.send("param show GUIDED_TIMEOUT")
    mp.expect(r"GUIDED_TIMEOUT\s+3\.0")
    # Disarming in the air is refused; forced, it disarms, and MAVProxy shows it.
    mp.send("disarm")
    mp.expect(r"COMPONENT_ARM_DISARM: DENIED")
    mp.send("disarm force")
    mp.expect(r"DISARMED")
    assert watcher.wait("HEARTBEAT", 5.0, cond=lambda m: not m.base_mode & 128)
    mp.send("arm throttle")
    mp.expect(r"(?<!DIS)ARMED")
    assert watcher.wait("HEARTBEAT", 5.0, cond=lambda m: m.base_mode & 128)
