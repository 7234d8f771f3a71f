"""swarm.fix_rows: the lockstep's compiled fix path gives, bit for bit, what the
builder's fields and the companion's placement give (sitl.streams, companion.fix): row
functions and scalar ones alike, over positions from the ground to 10 km, 500 km out,
velocities to beyond the int16 cm/s range, and values the builders clean."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import stream_support as streams

from companion.fix import Origin, place_global_position, place_global_position_rows
from swarm import fix_rows

GEO = streams.Geo(47.397742, 8.545594, 488.0)
ORIGIN = Origin(47.397742, 8.545594, 488.0)


def _fleet(rng, n):
    pos = np.column_stack([rng.uniform(-5e5, 5e5, (n, 2)), rng.uniform(-1e4, 50.0, n)])
    fleet = SimpleNamespace(time_s=12.345678, pos_ned_m=pos, vel_ned_mps=rng.normal(0, 40, (n, 3)))
    fleet.pos_ned_m[0] = [np.nan, 1e12, -100.0]
    fleet.vel_ned_mps[1] = [400.0, -np.inf, -0.0]
    fleet.pos_ned_m[2] = [0.0, 0.0, 0.0]
    fleet.vel_ned_mps[3] = [0.0, -0.0, 0.0]
    return fleet


def test_fields_equal_the_builders_row_function():
    rng = np.random.default_rng(3)
    fleet = _fleet(rng, 5000)
    boot = rng.integers(0, 10**8, 5000)
    rows = fix_rows.placed_global_position_rows(fleet, GEO, boot, ORIGIN)[0]
    assert rows.dtype == np.int64
    want = streams.global_position_int_fields(fleet, GEO, boot.tolist())
    assert [tuple(r) for r in rows.tolist()] == want


def test_placement_equals_the_companions_row_and_scalar_functions():
    rng = np.random.default_rng(4)
    fleet = _fleet(rng, 5000)
    fields = np.array(streams.global_position_int_fields(fleet, GEO, [0] * 5000)).T[1:]
    fields[:, 5] = [0, 0, 0, 0, 0, 0]          # a vehicle at rest, signed zeros
    got = fix_rows.place_global_position_rows(ORIGIN, *fields)
    want = place_global_position_rows(ORIGIN, *fields)
    for g, w in zip(got, want):
        assert g.tobytes() == w.tobytes()
    for i in range(0, 5000, 97):
        pos, vel, lat, lon, alt = place_global_position(ORIGIN, *(int(f[i]) for f in fields))
        assert got[0][i].tobytes() == pos.tobytes() and got[1][i].tobytes() == vel.tobytes()
        assert (got[2][i], got[3][i], got[4][i]) == (lat, lon, alt)


def test_the_fused_path_places_the_builders_fields_as_the_companion_does_bit_for_bit():
    """The lockstep's fix path: the companion's placement of the builder's own fields,
    every float's bits, cleaned values and clamps included."""
    rng = np.random.default_rng(5)
    fleet = _fleet(rng, 5000)
    boot = rng.integers(0, 10**8, 5000)
    _, pos, vel, lat, lon, alt = fix_rows.placed_global_position_rows(fleet, GEO, boot, ORIGIN)
    fields = np.array(streams.global_position_int_fields(fleet, GEO, boot.tolist())).T[1:]
    for got, expected in zip((pos, vel, lat, lon, alt), place_global_position_rows(ORIGIN, *fields)):
        assert np.array_equal(got.view(np.int64), np.asarray(expected, float).view(np.int64))
