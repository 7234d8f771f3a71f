"""A pilot flies the leader; the V follows (issue: a leader its companion does not steer).

A distributed run of the paper's V whose B1 is an ArduPlane flown by its own autopilot
([trajectory] kind = "autopilot", no mission). This test is the pilot: a script on the
SITL's ground-station port, as QGroundControl's virtual joystick would be, that puts B1
in FBWA and sends MANUAL_CONTROL at 25 Hz, holding 100 m and 15 m/s with the pitch and
throttle sticks and flying two 60 deg heading changes with the roll stick (right at
35 s, back left at 60 s). Judged from the tlogs: from 30 s every follower within 2 m of
its 10 m, the closest pair at least 3 m apart, the two turns really flown, and nothing
from B1's companion in B1's tlog.
"""
from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest
from judge_support import criteria_failures, judged
from pymavlink.dialects.v20 import common as mav
from repo_support import REPO

from messages.mavlink_profile import ARDUPLANE_MODE_FBWA
from swarm.report.logs import read_run
from swarm.report.run_report import SCENARIO_COPY, report
from swarm.run.distributed import run_distributed
from swarm.run.mission_client import companion_commands_in_tlog
from swarm.run.ports import Ports
from swarm.scenario import file as scenario_mod

pytestmark = [pytest.mark.slow, pytest.mark.timeout(240)]
# x1: in full suites on four workers the machine kept x1.83 of x3 and x1.84 of x2, and
# what a companion's wall-clock delay costs in simulated time grows with the speed-up
# (B2 2.88 m, B5 2.87 m off their distance; alone at x2 every follower kept within
# 1.01 m). At x1 the SITL keeps its clock beside the other workers.
SPEEDUP = 1.0
DURATION_S = 85.0
STICK_HZ = 25.0                   # wall clock: 25 a simulated second, far inside FS_SHORT_TIMEOUT
TURNS = ((35.0, 60.0), (60.0, 0.0))   # (from this simulated second, hold this heading, deg)


def _scenario(path) -> None:
    text = (REPO / "configs" / "paper_v5_mission.toml").read_text()
    text = text.replace('mission_file = "missions/paper_v5_survey.plan"\n', "")
    text = text.replace('id = "paper_v5_mission"', 'id = "pilot_v5"')
    text = text.replace("duration_s = 330.0", f"duration_s = {DURATION_S}")
    path.write_text(text)


def _wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


class Pilot:
    """B1's pilot on the ground-station port: FBWA, then the sticks (FBWA's roll is the
    stick times ROLL_LIMIT_DEG, 20 deg here; the pitch stick's forward is nose down)."""

    def __init__(self, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.01)
        self.mav = mav.MAVLink(None, 255, mav.MAV_COMP_ID_MISSIONPLANNER)
        self.mav.robust_parsing = True
        self.b1 = None                    # B1's address: its GCS stream comes from there
        self.t_s = 0.0                    # B1's clock (time_boot_ms), from its first fix
        self.t0_ms: int | None = None
        self.heading = self.alt = 0.0
        self.airspeed = 15.0
        self.mode_set = False

    def _send(self, msg) -> None:
        if self.b1 is not None:
            self.sock.sendto(msg.pack(self.mav), self.b1)

    def _read(self) -> None:
        try:
            data, addr = self.sock.recvfrom(65536)
        except socket.timeout:
            return
        for m in self.mav.parse_buffer(data) or []:
            if m.get_srcSystem() != 1 or isinstance(m, (mav.MAVLink_bad_data, mav.MAVLink_unknown)):
                continue
            self.b1 = addr
            kind = m.get_type()
            if kind == "GLOBAL_POSITION_INT":
                self.t0_ms = m.time_boot_ms if self.t0_ms is None else self.t0_ms
                self.t_s = (m.time_boot_ms - self.t0_ms) / 1000.0
                self.heading = m.hdg / 100.0
                self.alt = m.relative_alt / 1000.0
            elif kind == "VFR_HUD":
                self.airspeed = m.airspeed
            elif kind == "HEARTBEAT":
                self.mode_set = m.custom_mode == ARDUPLANE_MODE_FBWA

    def sticks(self) -> tuple[int, int, int]:
        """(x pitch, y roll, z throttle): a pilot holding a heading, 100 m and 15 m/s."""
        target = 0.0
        for at_s, hdg in TURNS:
            target = hdg if self.t_s >= at_s else target
        err = _wrap_deg(target - self.heading)
        y = max(-1000.0, min(1000.0, 1000.0 * err / 20.0))      # full bank 20 deg off
        x = max(-1000.0, min(1000.0, -60.0 * (100.0 - self.alt) - 100.0))
        z = max(0.0, min(1000.0, 210.0 + 150.0 * (15.0 - self.airspeed)))
        return int(x), int(y), int(z)

    def fly(self, done: threading.Event) -> None:
        next_s = 0.0
        while not done.is_set():
            self._read()
            now = time.monotonic()
            if now < next_s or self.b1 is None:
                continue
            next_s = now + 1.0 / STICK_HZ
            x, y, z = self.sticks()
            self._send(mav.MAVLink_manual_control_message(1, x, y, z, 0, 0))
            if not self.mode_set:
                self._send(mav.MAVLink_command_long_message(
                    1, 1, mav.MAV_CMD_DO_SET_MODE, 0, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                    ARDUPLANE_MODE_FBWA, 0, 0, 0, 0, 0))

    def close(self) -> None:
        self.sock.close()


def test_a_v_follows_a_leader_a_pilot_flies_through_two_60_degree_turns(tmp_path):
    path = tmp_path / "pilot_v5.toml"
    _scenario(path)
    sc = scenario_mod.load(path)
    assert sc.companion.flown_by_autopilot(1) and sc.mission is None
    out = tmp_path / "run"
    out.mkdir()
    (out / SCENARIO_COPY).write_text(path.read_text())
    ports = Ports.free(max(sc.sysids))
    pilot = Pilot(ports.gcs)
    done = threading.Event()
    flying = threading.Thread(target=pilot.fly, args=(done,), daemon=True)
    flying.start()
    try:
        pace = run_distributed(sc, out, DURATION_S, SPEEDUP, ports=ports)
    finally:
        done.set()
        flying.join(5.0)
        pilot.close()
    assert pilot.mode_set, "B1 never reported FBWA"
    # The pilot flies on B1's clock (its time_boot_ms), so a machine that kept less than
    # x3 flies the same turns: judged are the formation's criteria, the pace printed.
    m = report(out, "distributed", pace=pace.as_dict(), extra_failure=pace.failure(),
               figures=False)

    tracks = read_run(out, sc.sysids, sc.companion.origin)
    t = np.arange(30.0, min(tr.t_s[-1] for tr in tracks.values()), 0.1)
    vel_b1 = tracks[1].at(t)[1]
    heading = np.degrees(np.unwrap(np.arctan2(vel_b1[:, 1], vel_b1[:, 0])))
    # The pilot's two turns, seen in B1's own track: 60 deg right, then back.
    right = heading[(t > 50.0) & (t < 58.0)].mean() - heading[t < 34.0].mean()
    back = heading[t > 78.0].mean() - heading[(t > 50.0) & (t < 58.0)].mean()
    assert right == pytest.approx(60.0, abs=6.0) and back == pytest.approx(-60.0, abs=6.0)
    worst, closest = judged(sc, tracks, 30.0)
    print(f"\nworst distance error from 30 s {worst}, closest pair {closest:.2f} m, "
          f"pace x{pace.achieved:.2f}")
    assert max(worst.values()) <= 2.0, worst
    assert closest >= 3.0
    assert criteria_failures(m) == [], m["failures"]
    sent = companion_commands_in_tlog(out / "vehicle_1.tlog", 1)
    assert (sent["setpoints"], sent["attitude_targets"], sent["mode_changes"]) == (0, 0, 0), sent
