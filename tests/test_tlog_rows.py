"""swarm.tlog_rows: the lockstep tlogs' records are the SITL's own frames of the same
state (sitl.telemetry's rows, packed by pymavlink for a log: seq 0, unsigned), in
every mode, mission and RTL (NAV) included, for values the telemetry cleans or clamps;
POSITION_TARGET_LOCAL_NED carries the setpoint in force, worked out by hand."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from messages.mavlink_profile import AUTOPILOT_ARDUPILOT, AUTOPILOT_PX4, SETPOINT_TYPE_MASK
from sitl import telemetry
from sitl.modes import Mode
from sitl.streams import Geo
from sitl.telemetry_rows import FIELDS, HOLD_TARGET_MASK
from sitl.tlog import TlogWriter
from swarm import lockstep, tlog_rows

EPOCH_US = 1_767_225_600_000_000
ORIGIN = Geo(47.397742, 8.545594, 488.0)
MODES = list(Mode)


def _tick(rng, n, t, truth):
    fleet = dict(
        time_s=t, pos_ned_m=np.column_stack([rng.uniform(-3e3, 3e3, (n, 2)), rng.uniform(-500, 0, n)]),
        vel_ned_mps=rng.normal(0, 20, (n, 3)), euler_rad=rng.uniform(-7, 7, (n, 3)),
        quat_wxyz=rng.normal(size=(n, 4)), rates_body_rps=rng.normal(0, 1, (n, 3)),
        airspeed_mps=rng.uniform(10, 20, n), throttle=rng.uniform(-0.2, 1.2, n))
    # Every mode on some vehicle, mission and RTL (NAV) included.
    cmd = dict(mode=np.array([MODES[(i + int(t)) % len(MODES)] for i in range(n)], np.int8),
               armed=np.ones(n, bool), accel_ned_mps2=rng.normal(0, 3, (n, 3)),
               hold_alt_m=rng.uniform(400, 700, n), hold_speed_mps=rng.uniform(12, 18, n),
               attitude=rng.uniform(-0.5, 0.5, (n, 3)))
    fleet["pos_ned_m"][0] = [np.nan, 1e12, -100.0]
    fleet["vel_ned_mps"][1] = [400.0, -np.inf, -0.0]
    fleet["throttle"][:4] = [-0.0, 0.0, 1.0, np.nan]
    fleet["euler_rad"][2] = [-0.0, 0.0, -1e-300]
    if truth:
        fleet |= dict(true_pos=fleet["pos_ned_m"] + rng.normal(0, 2, (n, 3)),
                      true_vel=fleet["vel_ned_mps"] + 0.1, accel_body_mps2=rng.normal(0, 5, (n, 3)),
                      wind_ned_mps=np.zeros((n, 3)), gnss=np.zeros((n, 13)))
        g = fleet["gnss"]
        g[:, 0], g[:, 1], g[:, 2:5], g[:, 5:8] = 3, 0.12, fleet["pos_ned_m"] + 1.0, 3.0
        g[:, 8:] = [12, 0.8, 1.7, 2.5, 0.2]
        g[0::3] = np.nan
        g[0, 0] = 0.0
    personalities = [(AUTOPILOT_PX4 if i % 2 else AUTOPILOT_ARDUPILOT, 1000 + i) for i in range(n)]
    return fleet, cmd, personalities


class _Field:
    """What telemetry.FleetRows reads of a sitl.field.Field, from a logged tick."""

    def __init__(self, fleet):
        g = fleet["gnss"]
        self.modelled = True
        self.nav = SimpleNamespace(est_pos=fleet["pos_ned_m"], est_vel=fleet["vel_ned_mps"],
                                   gnss_rows=lambda now: g.copy())


@pytest.mark.parametrize("truth", [False, True])
def test_lockstep_records_are_the_sitl_frames_in_every_mode(truth):
    rng = np.random.default_rng(5)
    n = 2 * len(MODES) + 1
    sysids = list(range(1, n + 1))
    homes, local = rng.uniform(-50, 50, (n, 3)), rng.uniform(-50, 50, (n, 3))
    boots = rng.integers(0, 10**8, n).tolist()
    ticks = [(t, *_tick(rng, n, t, truth)) for t in (0.0, 0.02, 1.0, 12.345678, 4.5e6)]
    rows = tlog_rows.rows_of(ticks, EPOCH_US, sysids, homes, local, boots)
    streams = lockstep.LOG_STREAMS + (lockstep.FIELD_LOG_STREAMS if truth else ())
    due = [(msgid, list(range(len(ticks)))) for msgid, _ in streams]
    stamps = [EPOCH_US + int(t * 1e6) for t, *_ in ticks]
    got = tlog_rows.records(due, rows, n, stamps, ORIGIN)
    writer = TlogWriter("/dev/null", EPOCH_US)
    for i, s in enumerate(sysids):
        want = []
        for t, fleet, cmd, personalities in ticks:
            # The SITL's rows of the same state: the plant's arrays where it flies them,
            # the logged (reported) ones as its estimate.
            f = SimpleNamespace(**fleet)
            field = None
            if truth:
                f.pos_ned_m, f.vel_ned_mps = fleet["true_pos"], fleet["true_vel"]
                field = _Field(fleet)
            sitl = telemetry.FleetRows(f, SimpleNamespace(**cmd), EPOCH_US, homes, local, boots,
                                       sysids, [p for p, _ in personalities], field=field)
            sitl.custom_mode = np.array([c for _, c in personalities])
            for msgid, _ in streams:
                msg = telemetry.message(msgid, sitl, ORIGIN, i)
                want.append(writer.stamped(msg.pack(mav.MAVLink(None, srcSystem=s, srcComponent=1)), t))
        assert got[i] == b"".join(want), s
    writer.close()


def test_position_target_is_the_setpoint_in_force_in_every_mode():
    """OFFBOARD and NAV (mission, RTL): the acceleration flown; any other mode the hold
    targets: z the held altitude in the vehicle's own frame, the hold speed along the
    heading. Both the lockstep's and the SITL's rows."""
    n = len(MODES)
    yaw = 0.5
    fleet = dict(time_s=3.0, pos_ned_m=np.zeros((n, 3)), vel_ned_mps=np.zeros((n, 3)),
                 euler_rad=np.tile([0.0, 0.0, yaw], (n, 1)), quat_wxyz=np.tile([1.0, 0, 0, 0], (n, 1)),
                 rates_body_rps=np.zeros((n, 3)), airspeed_mps=np.full(n, 15.0),
                 throttle=np.full(n, 0.5))
    cmd = dict(mode=np.array(MODES, np.int8), armed=np.ones(n, bool),
               accel_ned_mps2=np.tile([1.5, -2.0, 0.25], (n, 1)), hold_alt_m=np.full(n, 600.0),
               hold_speed_mps=np.full(n, 16.0))
    local = np.tile([0.0, 0.0, -12.0], (n, 1))
    rows = tlog_rows.rows_of([(3.0, fleet, cmd, [(AUTOPILOT_PX4, 0)] * n)], EPOCH_US,
                             list(range(1, n + 1)), np.zeros((n, 3)), local, [0] * n)
    sitl = telemetry.FleetRows(SimpleNamespace(**fleet), SimpleNamespace(**cmd), EPOCH_US,
                               np.zeros((n, 3)), local, [0] * n, list(range(1, n + 1)),
                               [AUTOPILOT_PX4] * n)
    msgid = mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED
    for i, mode in enumerate(MODES):
        for r in (rows, sitl):
            pt = telemetry.message(msgid, r, ORIGIN, i)
            if mode in (Mode.OFFBOARD, Mode.NAV):
                assert pt.type_mask == SETPOINT_TYPE_MASK == 3135, mode.name
                assert (pt.afx, pt.afy, pt.afz) == (1.5, -2.0, 0.25)
                assert (pt.x, pt.y, pt.z, pt.vx, pt.vy) == (0, 0, 0, 0, 0)
            else:
                assert pt.type_mask == HOLD_TARGET_MASK, mode.name
                # 488 m AMSL origin, 600 m held: 112 m above it, z = -112; the vehicle's
                # frame is 12 m above the origin's: -100 there.
                assert pt.z == pytest.approx(-100.0)
                assert (pt.vx, pt.vy) == pytest.approx((16 * math.cos(yaw), 16 * math.sin(yaw)))
                assert (pt.afx, pt.afy, pt.afz) == (0, 0, 0)
    assert set(FIELDS) >= {m for m, _ in lockstep.LOG_STREAMS + lockstep.FIELD_LOG_STREAMS}
