"""MAVProxy's mission commands against the ardupilot personality, over real loopback
UDP: ``wp load`` (a QGC WPL 110 file, as MAVProxy and Mission Planner write it), ``wp
list`` back equal, ``wp set``, ``mode AUTO``, then the flight judged from a separate
pymavlink listener on the companion link: every NAV item reached in order
(MISSION_ITEM_REACHED), the cross-track error on each straight leg from its first 200 m,
the end of the mission in RTL (ArduPlane's rule), and ``mode RTL`` circling home at
WP_LOITER_RAD (60 m)."""
from __future__ import annotations

import re
import shutil

import pytest
from mission_support import FlightLog, circles_home, latlon, leg_errors
from pymavlink.dialects.v20 import common as mav
from sitl_support import Client, ThreadedVehicles, one_vehicle
from test_mavproxy import MAVPROXY, SYSID, MavProxy, _free_udp_port

pytestmark = pytest.mark.timeout(150)
AUTO, RTL, LOITER = 10, 11, 12
SPEEDUP = 8.0

# (command, n, e, p1, p2): a 450 m square flown from home, two speed changes and a
# timed loiter at the end: 8 items after home.
WP, SPEED, LOITER_TIME = (mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_DO_CHANGE_SPEED,
                          mav.MAV_CMD_NAV_LOITER_TIME)
PLAN = [(WP, 450, 0, 0, 0), (SPEED, 0, 0, 0, 17), (WP, 450, 450, 0, 0), (WP, 0, 450, 0, 0),
        (SPEED, 0, 0, 0, 15), (WP, 0, 0, 0, 0), (WP, 450, 0, 0, 0), (LOITER_TIME, 450, 0, 3, 0)]


def _wpl(path) -> list[tuple]:
    """The mission as a QGC WPL 110 file; returns its rows (seq, frame, cmd, p1, p2, lat,
    lon, alt)."""
    rows = [(0, 0, WP, 0, 0, 47.397742, 8.545594, 0.0)]          # home, AMSL
    for k, (cmd, n, e, p1, p2) in enumerate(PLAN, 1):
        if cmd == SPEED:
            rows.append((k, 2, cmd, p1, p2, 0.0, 0.0, 0.0))
        else:
            lat, lon = latlon(n, e)
            rows.append((k, 3, cmd, p1, p2, lat, lon, 100.0))
    lines = ["QGC WPL 110"]
    for seq, frame, cmd, p1, p2, lat, lon, alt in rows:
        lines.append(f"{seq}\t{int(seq == 0)}\t{frame}\t{cmd}\t{p1}\t{p2}\t0\t0\t"
                     f"{lat:.8f}\t{lon:.8f}\t{alt}\t1")
    path.write_text("\n".join(lines) + "\n")
    return rows


@pytest.mark.slow         # ~30 s: a 2.5 km mission at x8, from MAVProxy's start
def test_mavproxy_loads_lists_and_flies_a_mission(tmp_path):
    if not MAVPROXY.exists() and shutil.which("mavproxy.py") is None:
        pytest.skip("mavproxy not installed (pip install -e '.[test]')")
    rows = _wpl(tmp_path / "square.txt")
    watcher = Client()
    port = _free_udp_port()
    vehicle = ThreadedVehicles(one_vehicle(SYSID, watcher.port, port), SPEEDUP,
                               firmware="ardupilot")
    mp = MavProxy(port, tmp_path, modules="mode,wp,cmdlong,misc,fence")
    try:
        mp.expect(r"Detected vehicle 2:1")
        mp.send(f"wp load {tmp_path / 'square.txt'}")
        mp.expect(r"Flight plan received", 20.0)
        mp.send("wp list")
        listed = [mp.expect(r"^\d+ \d+ -?[\d.]+ -?[\d.]+ -?[\d.]+ p1=") for _ in rows]
        for line, (seq, frame, cmd, p1, p2, lat, lon, alt) in zip(listed, rows):
            c, f, x, y, z = line.split()[:5]
            assert (int(c), int(f)) == (cmd, frame), line
            if seq == 0:
                continue                      # home: the vehicle's own, as ArduPlane
            assert abs(float(x) - lat) < 2e-7 and abs(float(y) - lon) < 2e-7, line
            assert abs(float(z) - alt) < 1e-3 and f"p1={p1:.1f}" in line, line
        assert not any("fence breach" in s for s in mp.drain())
        mp.send("wp set 3")
        watcher.wait("MISSION_CURRENT", 5.0, cond=lambda m: m.seq == 3)
        mp.send("wp set 1")
        watcher.wait("MISSION_CURRENT", 5.0, cond=lambda m: m.seq == 1)
        mp.send("mode AUTO")
        watcher.wait("HEARTBEAT", 5.0, cond=lambda m: m.custom_mode == AUTO)
        log = FlightLog()
        nav_seqs = [k for k, p in enumerate(PLAN, 1) if p[0] != SPEED]
        log.listen(watcher, lambda lg: RTL in lg.modes and lg.reached[-1:] == nav_seqs[-1:],
                   90.0)
        assert log.reached == nav_seqs
        assert any("Mission complete, changing mode to RTL" in t for t in log.texts)
        corners = {k: (p[1], p[2]) for k, p in enumerate(PLAN, 1) if p[0] == WP}
        legs, prev = [], corners[1]
        for seq in (3, 4, 6, 7):
            legs.append((prev, corners[seq], seq))
            prev = corners[seq]
        worst = leg_errors(log.track, legs)
        assert max(worst) < 5.0, worst
        # mode LOITER circles where it is, mode RTL goes home and circles it at 60 m.
        mp.send("mode LOITER")
        watcher.wait("HEARTBEAT", 5.0, cond=lambda m: m.custom_mode == LOITER)
        mp.send("mode RTL")
        watcher.wait("HEARTBEAT", 5.0, cond=lambda m: m.custom_mode == RTL)
        circles_home(watcher, 60.0, 100.0, SPEEDUP)
    finally:
        mp.close()
        vehicle.stop()
        watcher.close()




def test_mavproxy_sees_no_fence_breach(tmp_path):
    if not MAVPROXY.exists() and shutil.which("mavproxy.py") is None:
        pytest.skip("mavproxy not installed (pip install -e '.[test]')")
    watcher = Client()
    port = _free_udp_port()
    vehicle = ThreadedVehicles(one_vehicle(SYSID, watcher.port, port), 4.0,
                               firmware="ardupilot")
    mp = MavProxy(port, tmp_path, modules="mode,fence")
    try:
        mp.expect(r"Detected vehicle 2:1")
        # SYS_STATUS comes at 1 Hz: three of them (0.75 s wall at x4) without a breach.
        for _ in range(3):
            watcher.wait("SYS_STATUS", 5.0)
        # MAVProxy prints its fence module's news as it reads each SYS_STATUS.
        watcher.wait("HEARTBEAT", 5.0)
        assert not any(re.search("fence breach", s) for s in mp.drain()), mp.seen[-10:]
    finally:
        mp.close()
        vehicle.stop()
        watcher.close()
