"""swarm.tlog_rows: the lockstep tlogs' records for many vehicles and ticks at once are
the builders' messages packed by pymavlink, byte for byte, in every mode and for
values the builders clean or clamp; the CRC is MAVLink's."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from pymavlink.dialects.v20 import common as mav

from sitl import streams
from sitl.modes import Mode
from sitl.tlog import TlogWriter
from swarm import tlog_rows
from swarm.logs import x25_rows

EPOCH_US = 1_767_225_600_000_000
ORIGIN = streams.Geo(47.397742, 8.545594, 488.0)


def test_x25_is_crc16_mcrf4xx():
    # The catalogued check value of CRC-16/MCRF4XX: "123456789" -> 0x6F91; and the
    # empty prefix leaves the initial 0xFFFF.
    rows = np.frombuffer(b"123456789", np.uint8).reshape(1, 9).repeat(2, axis=0)
    assert x25_rows(rows, np.array([9, 0])).tolist() == [0x6F91, 0xFFFF]


def _tick(rng, n, t):
    fleet = dict(
        time_s=t, pos_ned_m=np.column_stack([rng.uniform(-3e3, 3e3, (n, 2)), rng.uniform(-500, 0, n)]),
        vel_ned_mps=rng.normal(0, 20, (n, 3)), euler_rad=rng.uniform(-7, 7, (n, 3)),
        quat_wxyz=rng.normal(size=(n, 4)), rates_body_rps=rng.normal(0, 1, (n, 3)),
        airspeed_mps=rng.uniform(10, 20, n), throttle=rng.uniform(-0.2, 1.2, n))
    cmd = dict(mode=np.array([Mode.OFFBOARD, Mode.HOLD, Mode.ATTITUDE] * (n // 3), np.int8),
               armed=np.ones(n, bool), accel_ned_mps2=rng.normal(0, 3, (n, 3)),
               hold_alt_m=rng.uniform(400, 700, n), hold_speed_mps=rng.uniform(12, 18, n),
               attitude=rng.uniform(-0.5, 0.5, (n, 3)))
    # What the builders clean or clamp: non-finite values, beyond int16 cm/s, signed
    # zeros, an exact 0 and 1 of throttle, a payload that truncates to one byte.
    fleet["pos_ned_m"][0] = [np.nan, 1e12, -100.0]
    fleet["vel_ned_mps"][1] = [400.0, -np.inf, -0.0]
    fleet["throttle"][:4] = [-0.0, 0.0, 1.0, np.nan]
    fleet["euler_rad"][2] = [-0.0, 0.0, -1e-300]
    fleet["euler_rad"][3] = [0.0, 0.0, -2 * np.pi]
    fleet["rates_body_rps"][4] = 0.0
    return fleet, cmd


def test_records_equal_the_builders_packed_by_pymavlink():
    rng = np.random.default_rng(5)
    n = 12
    sysids = list(range(1, n + 1))
    homes = rng.uniform(-50, 50, (n, 3))
    local = rng.uniform(-50, 50, (n, 3))
    boots = rng.integers(0, 10**8, n).tolist()
    ticks = [(t, *_tick(rng, n, t)) for t in (0.0, 0.02, 12.345678, 4.5e6)]
    rows = tlog_rows.rows_of(ticks, EPOCH_US, sysids, homes, local, boots)
    writer = TlogWriter("/dev/null", EPOCH_US)
    for name in tlog_rows.MAKERS:
        got = tlog_rows.records(name, rows, ORIGIN, 1)
        want = []
        for t, fleet, cmd in ticks:
            snap = streams.FleetSnapshot(SimpleNamespace(**fleet), SimpleNamespace(**cmd), EPOCH_US)
            for i, s in enumerate(sysids):
                view = streams.view_of(snap, i, ORIGIN, homes[i], local[i], boots[i])
                msg = getattr(streams, name)(view)
                want.append(writer.stamped(msg.pack(mav.MAVLink(None, srcSystem=s, srcComponent=1)), t))
        assert got == want, name
    writer.close()
