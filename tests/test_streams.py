"""sitl.telemetry_rows.global_position_int: every vehicle's GLOBAL_POSITION_INT fields at
once, from the host's rows (sitl.telemetry.FleetRows), are the plain per-vehicle
builder's (tests/stream_support.py), bit for bit, for 200 vehicles, and so are the
fields the lockstep's fix path is checked against (tests/test_fix_kernels.py)."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import stream_support as streams

from sitl import telemetry, telemetry_rows


def test_fields_equal_the_builders_for_every_vehicle():
    rng = np.random.default_rng(11)
    n = 200
    fleet = SimpleNamespace(
        time_s=12.345678, pos_ned_m=np.column_stack([rng.uniform(-3e3, 3e3, (n, 2)),
                                                     rng.uniform(-500, 0, n)]),
        vel_ned_mps=rng.normal(0, 20, (n, 3)), euler_rad=rng.uniform(-3, 3, (n, 3)),
        quat_wxyz=rng.normal(size=(n, 4)), rates_body_rps=np.zeros((n, 3)),
        airspeed_mps=np.full(n, 15.0), throttle=np.full(n, 0.5))
    fleet.pos_ned_m[0] = [np.nan, 1e12, -100.0]      # cleaned as view_of cleans it
    fleet.vel_ned_mps[1] = [400.0, -np.inf, 0.0]     # and clamped to int16 cm/s
    cmd = SimpleNamespace(mode=[0] * n, armed=[True] * n, accel_ned_mps2=np.zeros((n, 3)),
                          hold_alt_m=np.zeros(n), hold_speed_mps=np.zeros(n))
    origin = streams.Geo(47.397742, 8.545594, 488.0)
    boot = rng.integers(0, 10**8, n).tolist()
    fields = streams.global_position_int_fields(fleet, origin, boot)
    rows = telemetry.FleetRows(fleet, cmd, 0, np.zeros((n, 3)), np.zeros((n, 3)), boot,
                               np.arange(1, n + 1), np.zeros(n))
    fast = telemetry_rows.global_position_int(rows, origin)
    snap = streams.FleetSnapshot(fleet, cmd, 1_767_225_600_000_000)
    for i in range(n):
        g = streams.global_position_int(streams.view_of(snap, i, origin, (0.0, 0.0, 0.0),
                                                        (0.0, 0.0, 0.0), boot[i]))
        assert fields[i] == (g.time_boot_ms, g.lat, g.lon, g.alt, g.vx, g.vy, g.vz)
        assert tuple(int(fast[k][i]) for k in ("time_boot_ms", "lat", "lon", "alt", "relative_alt",
                                               "vx", "vy", "vz", "hdg")) == \
            (g.time_boot_ms, g.lat, g.lon, g.alt, g.relative_alt, g.vx, g.vy, g.vz, g.hdg)
