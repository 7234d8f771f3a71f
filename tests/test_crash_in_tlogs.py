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
