"""sitl.fix_kernels, the compiled fix path, against the plain per-vehicle functions it
copies, bit for bit: messages.frames' geodesy, the GLOBAL_POSITION_INT builder
(tests/stream_support.py) and companion.fix.place_global_position, over positions from
the ground to 10 km, 500 km out, velocities to beyond the int16 cm/s range, and values
the builders clean (NaN, Inf, beyond VALUE_LIMIT, signed zeros)."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import stream_support as streams

from companion.fix import Origin, place_global_position
from messages.frames import ned_to_geodetic, ned_vector_between
from sitl import fix_kernels

GEO = streams.Geo(47.397742, 8.545594, 488.0)
ORIGIN = Origin(47.397742, 8.545594, 488.0)
N = 3000


def _fleet(rng, n):
    pos = np.column_stack([rng.uniform(-5e5, 5e5, (n, 2)), rng.uniform(-1e4, 50.0, n)])
    fleet = SimpleNamespace(time_s=12.345678, pos_ned_m=pos, vel_ned_mps=rng.normal(0, 40, (n, 3)))
    fleet.pos_ned_m[0] = [np.nan, 1e12, -100.0]
    fleet.vel_ned_mps[1] = [400.0, -np.inf, -0.0]
    fleet.pos_ned_m[2] = [0.0, 0.0, 0.0]
    fleet.vel_ned_mps[3] = [0.0, -0.0, 0.0]
    return fleet


def _bits(a) -> list:
    return np.asarray(a, float).view(np.int64).tolist()


def test_geodetic_rows_are_the_scalar_conversions_of_each_row():
    rng = np.random.default_rng(2)
    fleet = _fleet(rng, N)
    lat, lon, alt, vel = fix_kernels.geodetic_rows(fleet.pos_ned_m, fleet.vel_ned_mps, GEO)
    clean = streams.finite_rows
    for i, (p, v) in enumerate(zip(clean(fleet.pos_ned_m), clean(fleet.vel_ned_mps))):
        want = ned_to_geodetic(p, GEO.lat_deg, GEO.lon_deg, GEO.alt_amsl_m)
        assert _bits([lat[i], lon[i], alt[i]]) == _bits(want), i
        turned = ned_vector_between(v, GEO.lat_deg, GEO.lon_deg, want[0], want[1])
        assert _bits(vel[i]) == _bits(turned), i


def test_fields_equal_the_per_vehicle_builders():
    rng = np.random.default_rng(3)
    fleet = _fleet(rng, N)
    boot = rng.integers(0, 10**8, N)
    rows = fix_kernels.fleet_fixes(fleet, GEO, boot, ORIGIN)[0]
    assert rows.dtype == np.int64
    assert [tuple(r) for r in rows.tolist()] == streams.global_position_int_fields(
        fleet, GEO, boot.tolist())


def _placed_one_by_one(fields):
    """companion.fix.place_global_position of each message's fields."""
    return [place_global_position(ORIGIN, *(int(f[i]) for f in fields)) for i in range(len(fields[0]))]


def test_placement_equals_the_companions_for_every_message():
    rng = np.random.default_rng(4)
    fleet = _fleet(rng, N)
    fields = np.array(streams.global_position_int_fields(fleet, GEO, [0] * N)).T[1:]
    fields[:, 5] = [0, 0, 0, 0, 0, 0]          # a vehicle at rest, signed zeros
    pos, vel, lat, lon, alt = fix_kernels.place_global_position_rows(ORIGIN, *fields)
    for i, (p, v, la, lo, al) in enumerate(_placed_one_by_one(fields)):
        assert _bits(pos[i]) == _bits(p) and _bits(vel[i]) == _bits(v), i
        assert _bits([lat[i], lon[i], alt[i]]) == _bits([la, lo, al]), i


def test_the_lockstep_fix_path_places_the_builders_fields_as_the_companion_does():
    """fleet_fixes in one call: the companion's placement of the builder's own fields,
    every float's bits, cleaned values and clamps included."""
    rng = np.random.default_rng(5)
    fleet = _fleet(rng, N)
    boot = rng.integers(0, 10**8, N)
    _, pos, vel, lat, lon, alt = fix_kernels.fleet_fixes(fleet, GEO, boot, ORIGIN)
    fields = np.array(streams.global_position_int_fields(fleet, GEO, boot.tolist())).T[1:]
    for i, (p, v, la, lo, al) in enumerate(_placed_one_by_one(fields)):
        assert _bits(pos[i]) == _bits(p) and _bits(vel[i]) == _bits(v), i
        assert _bits([lat[i], lon[i], alt[i]]) == _bits([la, lo, al]), i
