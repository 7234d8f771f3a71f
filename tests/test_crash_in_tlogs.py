"""A crash as the tlogs carry it, both runners' way: HEARTBEAT system_status
MAV_STATE_EMERGENCY from the crash on (the SITL's endpoint sends it, the lockstep
writer packs it from VehicleControl.crashed), read back by swarm.report.logs as the
time the vehicle first said so, which fails the run (tests/test_metrics.py)."""
from __future__ import annotations

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav

from companion.fix import Origin
from messages.mavlink_profile import AUTOPILOT_PX4
from sitl.streams import Geo
from sitl.tlog import TlogWriter
from swarm.kernels import tlog_records
from swarm.report.logs import read_track

EPOCH_US = 1_767_225_600_000_000
ORIGIN = (47.397742, 8.545594, 0.0)


def _write(path, statuses, sysid=3):
    """One HEARTBEAT and GLOBAL_POSITION_INT a second, system_status ``statuses[k]`` at k s;
    the companion's own HEARTBEAT (compid 191, ACTIVE) beside each, as a SITL logs it."""
    w = TlogWriter(path, EPOCH_US)
    ap = mav.MAVLink(None, sysid, 1)
    comp = mav.MAVLink(None, sysid, 191)
    for k, status in enumerate(statuses):
        w.record(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_PX4,
                                               0, 0, status, 3).pack(ap), float(k))
        w.record(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_ONBOARD_CONTROLLER,
                                               mav.MAV_AUTOPILOT_INVALID, 0, 0,
                                               mav.MAV_STATE_ACTIVE, 3).pack(comp), float(k))
        w.record(mav.MAVLink_global_position_int_message(
            1000 * k, int(ORIGIN[0] * 1e7), int(ORIGIN[1] * 1e7), 0, 0, 0, 0, 0, 0).pack(ap),
            float(k))
    w.close()


def test_the_first_emergency_heartbeat_is_the_crash_time(tmp_path):
    st = [mav.MAV_STATE_ACTIVE] * 5 + [mav.MAV_STATE_EMERGENCY] * 3
    _write(tmp_path / "v.tlog", st)
    tr = read_track(tmp_path / "v.tlog", 3, Origin(*ORIGIN))
    assert tr.crash_t_s == 5.0                 # the record stamped 5 s after the first
    _write(tmp_path / "ok.tlog", [mav.MAV_STATE_ACTIVE] * 8)
    assert read_track(tmp_path / "ok.tlog", 3, Origin(*ORIGIN)).crash_t_s is None
    # Another vehicle's emergency is not this one's.
    assert read_track(tmp_path / "v.tlog", 4, Origin(*ORIGIN)).crash_t_s is None


def test_the_lockstep_writer_says_emergency_from_the_crash_on(tmp_path):
    n = 2
    fleet = dict(time_s=1.0, pos_ned_m=np.zeros((n, 3)), vel_ned_mps=np.zeros((n, 3)),
                 euler_rad=np.zeros((n, 3)), quat_wxyz=np.tile([1.0, 0, 0, 0], (n, 1)),
                 rates_body_rps=np.zeros((n, 3)), airspeed_mps=np.zeros(n),
                 throttle=np.zeros(n), on_ground=np.ones(n, bool))
    cmd = dict(mode=np.zeros(n, np.int8), armed=np.zeros(n, bool),
               accel_ned_mps2=np.zeros((n, 3)), hold_alt_m=np.zeros(n), hold_speed_mps=np.zeros(n))
    # Vehicle 1 crashed, vehicle 2 did not; the old (autopilot, custom_mode) pairs: none did.
    ticks = [(1.0, fleet, cmd, [(AUTOPILOT_PX4, 0, True), (AUTOPILOT_PX4, 0, False)]),
             (1.0, fleet, cmd, [(AUTOPILOT_PX4, 0), (AUTOPILOT_PX4, 0)])]
    rows = tlog_records.rows_of(ticks, EPOCH_US, [1, 2], np.zeros((n, 3)), np.zeros((n, 3)),
                                [0, 0])
    recs = tlog_records.records([(mav.MAVLINK_MSG_ID_HEARTBEAT, [0, 1])], rows, n,
                                [EPOCH_US, EPOCH_US + 1_000_000], Geo(*ORIGIN))
    for sysid, data, want in ((1, recs[0], [mav.MAV_STATE_EMERGENCY, mav.MAV_STATE_STANDBY]),
                              (2, recs[1], [mav.MAV_STATE_STANDBY, mav.MAV_STATE_STANDBY])):
        p = tmp_path / f"v{sysid}.tlog"
        p.write_bytes(data)
        log = mavutil.mavlink_connection(str(p))
        got = []
        while (m := log.recv_match(type="HEARTBEAT")) is not None:
            got.append(m.system_status)
        log.close()
        assert got == want           # PX4 disarmed: STANDBY (docs/sitl.md, On the ground)


HARD_LANDING = """QGC WPL 110
0\t1\t0\t16\t0\t0\t0\t0\t47.3977420\t8.5455940\t0.000000\t1
1\t0\t3\t22\t0\t0\t0\t0\t47.4004404\t8.5455940\t40.000000\t1
2\t0\t3\t16\t0\t0\t0\t0\t47.4031387\t8.5455940\t40.000000\t1
3\t0\t3\t21\t0\t0\t0\t0\t47.4049376\t8.5455940\t0.000000\t1
"""
CRASH_SCENARIO = """[swarm]
id = "crash1"
[origin]
lat_deg = 47.397742
lon_deg = 8.545594
alt_m = 0.0
[run]
duration_s = 70.0
[trajectory]
kind = "autopilot"
mission_file = "hard.waypoints"
[navigation]
gps = "ideal"
[[vehicles]]
sysid = 1
name = "B1"
pos_ned_m = [0.0, 0.0, -1.0]
start = "ground"
runway_ne_m = [[0.0, 0.0], [400.0, 0.0]]
firmware = "ardupilot"
params = { LAND_FLARE_ALT = 0, LAND_FLARE_SEC = 0 }
"""


def test_a_lockstep_sortie_that_lands_too_hard_fails_the_run(tmp_path, capsys):
    # An ArduPlane off its runway to 40 m, 600 m north, then NAV_LAND 200 m on with no
    # flare (LAND_FLARE_ALT and _SEC 0): 40 m over 200 m is 11.3 deg, at ~15 m/s a sink
    # of 15 sin(11.3 deg) = 2.9 m/s, over the gear's 2.13 m/s (docs/sitl.md, Landing).
    from swarm.cli import main
    (tmp_path / "hard.waypoints").write_text(HARD_LANDING)
    (tmp_path / "crash.toml").write_text(CRASH_SCENARIO)
    out = tmp_path / "run"
    assert main(["run", str(tmp_path / "crash.toml"), "--lockstep", "--out", str(out),
                 "--quiet"]) == 1
    said = capsys.readouterr().out
    log = mavutil.mavlink_connection(str(out / "vehicle_1.tlog"))
    t0, up, down, sink, hb = None, False, None, 0.0, []
    while (m := log.recv_match(type=["GLOBAL_POSITION_INT", "HEARTBEAT"])) is not None:
        t0 = m._timestamp if t0 is None else t0
        t = m._timestamp - t0
        if m.get_type() == "HEARTBEAT":
            hb.append((t, m.system_status))
        elif m.relative_alt > 1000:
            up, sink = True, m.vz / 100
        elif up and down is None and m.relative_alt < 50:
            down = t
    log.close()
    assert down is not None and sink > 2.13          # the last sink in the air: too fast
    emergency = [t for t, st in hb if st == mav.MAV_STATE_EMERGENCY]
    # From the first HEARTBEAT after the touchdown (1 Hz) to the end, and never before.
    assert emergency and down <= emergency[0] <= down + 1.0
    assert all(st == mav.MAV_STATE_EMERGENCY for t, st in hb if t >= emergency[0])
    assert f"B1: crashed at {emergency[0]:.1f} s" in said, said
