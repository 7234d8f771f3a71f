"""The whole ArduPlane flight, ground to ground, flown with MAVProxy as a user flies it
(issue 32): against an ardupilot-personality vehicle started on the ground (as
``formation-sitl --firmware ardupilot --on-ground``), ``param set TKOFF_ALT``, ``wp
load`` of a QGC WPL 110 mission NAV_TAKEOFF, waypoint, DO_LAND_START, the final's start,
NAV_LAND, then ``arm throttle``, ``mode TAKEOFF``, ``mode AUTO``: landed and disarmed
at the end. On connect MAVProxy's ftp module fetches the parameters by MAVLink FTP,
which must complete without its time-out on the ground too.

The flight is judged from MAVProxy's own telemetry log (mav.tlog, read with pymavlink):
HEARTBEAT's armed flag and mode, EXTENDED_SYS_STATE's landed_state, GLOBAL_POSITION_INT
at the touchdown and at rest, and the STATUSTEXTs. A separate pymavlink client on the
companion link only tells the test when to send the next command."""
from __future__ import annotations

import math
import re
import shutil

import pytest
from mission_support import latlon, ne_of
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav
from sitl_support import Client, ThreadedVehicles
from test_mavproxy import MAVPROXY, SYSID, MavProxy, _free_udp_port
from test_sitl_ground import _ground_spec
from test_sitl_mavsdk import _until

AUTO, TAKEOFF = 10, 13                    # ArduPlane's mode numbers
SPEEDUP = 8.0
ARMED = mav.MAV_MODE_FLAG_SAFETY_ARMED
GEAR_SINK_LIMIT_MPS = 7 * 0.3048          # 14 CFR 23.473's 7 ft/s (docs/sitl.md, Landing)
TKOFF_ALT_M = 30.0
LAND_DISARMDELAY_S = 20.0                 # ArduPlane's default
GPI_PERIOD_S, HEARTBEAT_PERIOD_S = 0.2, 1.0   # the GCS link's stream rates (5 Hz, 1 Hz)
# The touchdown's time from the last sample in the air, its height over its sink: the
# sink eases in the flare, so a little later than that, by a few physics steps.
TOUCHDOWN_EST_S = 0.05

# (command, north m, east m, alt m above home): the runway points east from home; the
# final is 30 m over 400 m (4.3 deg), its land point 1100 m east of home.
TKOFF, WP, LAND_START, LAND = (mav.MAV_CMD_NAV_TAKEOFF, mav.MAV_CMD_NAV_WAYPOINT,
                               mav.MAV_CMD_DO_LAND_START, mav.MAV_CMD_NAV_LAND)
NAV_TAKEOFF_ALT_M = 20.0                  # below TKOFF_ALT: done at once when AUTO starts
PLAN = [(TKOFF, 0, 0, NAV_TAKEOFF_ALT_M), (WP, 0, 450, 30.0), (LAND_START, 0, 600, 0.0),
        (WP, 0, 700, 30.0), (LAND, 0, 1100, 0.0)]
LAND_NE = (0.0, 1100.0)


def _wpl(path) -> None:
    """The mission as MAVProxy and Mission Planner write it (QGC WPL 110): home AMSL,
    the rest above home (frame 3)."""
    lines = ["QGC WPL 110", "0\t1\t0\t16\t0\t0\t0\t0\t47.39774200\t8.54559400\t0.0\t1"]
    for seq, (cmd, n, e, alt) in enumerate(PLAN, 1):
        lat, lon = latlon(n, e)
        lines.append(f"{seq}\t0\t3\t{cmd}\t0\t0\t0\t0\t{lat:.8f}\t{lon:.8f}\t{alt}\t1")
    path.write_text("\n".join(lines) + "\n")


def _read_tlog(path) -> list:
    """The vehicle's messages in MAVProxy's tlog, in the order MAVProxy logged them."""
    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    out = []
    while (m := log.recv_match()) is not None:
        if m.get_srcSystem() == SYSID and m.get_type() in (
                "HEARTBEAT", "EXTENDED_SYS_STATE", "GLOBAL_POSITION_INT", "STATUSTEXT"):
            out.append(m)
    return out


def _runs(values) -> list:
    """The values with repeats collapsed: [1, 1, 2, 2, 1] -> [1, 2, 1]."""
    out: list = []
    for v in values:
        if not out or out[-1] != v:
            out.append(v)
    return out


def _touchdown(gpis):
    """(time s, north m, east m, sink m/s) where the wheels first touched after the
    flight: the last sample in the air, carried on along its velocity for the time its
    height takes at its sink rate (a 5 Hz stream: the samples are about 2 m apart)."""
    airborne = False
    for before, after in zip(gpis, gpis[1:]):
        airborne = airborne or before.relative_alt > 5_000
        if airborne and after.relative_alt <= 10 and after.vz == 0:
            h, sink = before.relative_alt / 1000.0, before.vz / 100.0
            dt = min(h / sink, GPI_PERIOD_S) if sink > 0 else 0.0
            n, e = ne_of(before.lat * 1e-7, before.lon * 1e-7)
            return (before.time_boot_ms / 1000.0 + dt, n + before.vx / 100.0 * dt,
                    e + before.vy / 100.0 * dt, sink)
    raise AssertionError("no touchdown in the tlog")


@pytest.mark.timeout(90)
def test_mavproxy_flies_an_arduplane_from_the_ground_to_the_ground(tmp_path):
    if not MAVPROXY.exists() and shutil.which("mavproxy.py") is None:
        pytest.skip("mavproxy not installed (pip install -e '.[test]')")
    _wpl(tmp_path / "flight.txt")
    watcher = Client()
    port = _free_udp_port()
    vehicle = ThreadedVehicles(_ground_spec(SYSID, watcher.port, port, "ardupilot"),
                               speedup=SPEEDUP)
    mp = MavProxy(port, tmp_path, modules="mode,param,ftp,arm,cmdlong,misc,wp", tlog=True)
    try:
        mp.expect(r"Detected vehicle 2:1")
        mp.send("set flushlogs True")     # the tlog on disk as it goes, read at the end
        # The fetch on connect, by FTP: MAVProxy's fall-back would say no "(ftp)".
        n = len(vehicle.endpoints[0].params)
        line = mp.expect(r"Received \d+ parameters", 20.0)     # after a prompt, maybe
        assert line.endswith(f"Received {n} parameters (ftp)"), mp.seen[-10:]
        mp.send(f"param set TKOFF_ALT {TKOFF_ALT_M:.0f}")
        params = vehicle.endpoints[0].params
        _until(lambda: params.value("TKOFF_ALT") == TKOFF_ALT_M, 5.0, "TKOFF_ALT set")
        mp.send(f"wp load {tmp_path / 'flight.txt'}")
        mp.expect(r"Flight plan received", 20.0)
        mp.send("arm throttle")
        mp.expect(r"(?<!DIS)ARMED")
        mp.send("mode TAKEOFF")
        mp.expect(r"Mode TAKEOFF")
        # TAKEOFF mode is done 2 m below TKOFF_ALT; then the mission flies the rest.
        watcher.wait("GLOBAL_POSITION_INT", 30.0,
                     cond=lambda m: m.relative_alt >= (TKOFF_ALT_M - 2.0) * 1000)
        mp.send("mode AUTO")
        mp.expect(r"Mode AUTO")
        # ArduPlane's text and MAVProxy's own line from the HEARTBEAT, in either order.
        said = {mp.expect(r"Auto disarmed|^DISARMED", 60.0).endswith("DISARMED")}
        said.add(mp.expect(r"Auto disarmed|^DISARMED", 10.0).endswith("DISARMED"))
        assert said == {True, False}, mp.seen[-10:]
        mp.expect(r"Distance from LAND point=", 10.0)
        # Two more HEARTBEATs: what came before them is in the tlog.
        for _ in range(2):
            watcher.wait("HEARTBEAT", 5.0)
    finally:
        mp.quit()
        vehicle.stop()
        watcher.close()

    msgs = _read_tlog(tmp_path / "mav.tlog")
    beats = [m for m in msgs if m.get_type() == "HEARTBEAT"]
    gpis = [m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]
    texts = [m.text for m in msgs if m.get_type() == "STATUSTEXT"]
    # Disarmed on the ground, armed for the flight, disarmed at the end; the modes
    # MAVProxy asked for, in order.
    assert _runs(bool(m.base_mode & ARMED) for m in beats) == [False, True, False]
    modes = _runs(m.custom_mode for m in beats)
    assert modes.index(TAKEOFF) < modes.index(AUTO) and modes[-1] == AUTO, modes
    # ArduPlane's landed states of a landing flown in AUTO: on the ground, in the air,
    # landing (the LAND flight stage), on the ground.
    states = _runs(m.landed_state for m in msgs if m.get_type() == "EXTENDED_SYS_STATE")
    assert states == [mav.MAV_LANDED_STATE_ON_GROUND, mav.MAV_LANDED_STATE_IN_AIR,
                      mav.MAV_LANDED_STATE_LANDING, mav.MAV_LANDED_STATE_ON_GROUND], states
    assert f"Takeoff to {TKOFF_ALT_M:.0f}m for 200.0m heading 90.0 deg" in texts
    # AUTO's NAV_TAKEOFF (20 m) is done at once above its height (ArduPlane's
    # verify_takeoff): TAKEOFF mode had climbed past 28 m before the mode change.
    done = next(t for t in texts if t.startswith("Takeoff complete at "))
    assert float(done[len("Takeoff complete at "):-1]) >= TKOFF_ALT_M - 2.0
    assert "Landing approach start at 30.0m" in texts
    flare = next(t for t in texts if t.startswith("Flare "))
    assert float(flare.split("m ")[0][len("Flare "):]) <= 3.0 + 0.1     # LAND_FLARE_ALT
    assert not any(t.startswith("Crash") or "Hard Landing" in t for t in texts), texts

    # The touchdown: within 10 m of the land point along the (eastward) final, 3 m
    # across it, sinking slower than the gear's limit.
    t_td, n_td, e_td, sink = _touchdown(gpis)
    assert abs(e_td - LAND_NE[1]) <= 10.0 and abs(n_td - LAND_NE[0]) <= 3.0, (n_td, e_td)
    assert 0.0 < sink < GEAR_SINK_LIMIT_MPS
    # LAND_DISARMDELAY after it: the first disarmed HEARTBEAT, timed by the last
    # GLOBAL_POSITION_INT before it (the vehicle's clock), is late by at most a period
    # of each stream, early by at most a GPI period, either give or take the touchdown
    # estimate's error (TOUCHDOWN_EST_S).
    first_off = next(k for k, m in enumerate(msgs) if m.get_type() == "HEARTBEAT"
                     and not m.base_mode & ARMED and any(
                         b.base_mode & ARMED for b in beats[:beats.index(m)]))
    t_off = next(m.time_boot_ms / 1000.0 for m in reversed(msgs[:first_off])
                 if m.get_type() == "GLOBAL_POSITION_INT")
    late = t_off - t_td - LAND_DISARMDELAY_S
    assert -GPI_PERIOD_S - TOUCHDOWN_EST_S <= late <= \
        HEARTBEAT_PERIOD_S + GPI_PERIOD_S + TOUCHDOWN_EST_S, late
    # At rest on the runway's line, past the point by the rollout, and ArduPlane's
    # statistics line says how far: ne_of's sphere of the equatorial radius is 0.2 %
    # short of WGS-84's east-west radius of curvature at 47 deg (a / sqrt(1 - e^2
    # sin^2 lat), e^2 = 0.00669), which the vehicle's frames use; the text has 1 cm.
    rest = gpis[-1]
    n_rest, e_rest = ne_of(rest.lat * 1e-7, rest.lon * 1e-7)
    assert (rest.vx, rest.vy, rest.vz, rest.relative_alt) == (0, 0, 0, 0)
    assert abs(n_rest) <= 3.0 and e_rest > e_td
    said = float(re.search(r"Distance from LAND point=([\d.]+)m",
                           next(t for t in texts if t.startswith("Distance from"))).group(1))
    assert said == pytest.approx(math.hypot(n_rest - LAND_NE[0], e_rest - LAND_NE[1]),
                                  rel=2.5e-3, abs=0.01)
