"""The fix path for many rows at once, compiled: the one fast copy of the WGS-84
conversions a fix goes through, for the runners that work a whole fleet per call
(row-wise numpy, with math's sin, cos and atan2 through np.frompyfunc, cost a
101-vehicle lockstep run a fifth of its time in per-element Python calls).

- ``geodetic_rows``: the plant's NED points on WGS-84 and their velocities in the NED
  axes there (messages.frames.ned_to_geodetic and ned_vector_between, row by row): the
  SITL's GLOBAL_POSITION_INT and every other geodetic stream (sitl.telemetry_rows),
  the MCAP export's fixes (swarm.report.mcap_export).
- ``place_global_position_rows``: GLOBAL_POSITION_INT's fields placed back in the
  scenario frame (companion.fix.place_global_position, row by row): the report's
  tracks (swarm.report.logs).
- ``fleet_fixes``: both in one call, the fields quantised between them as the
  telemetry quantises them (sitl.telemetry_rows.ints): the lockstep's fix path,
  every tick (swarm.run.lockstep).

Each is bit for bit the plain per-vehicle functions (tests/test_fix_kernels.py, against
messages.frames, companion.fix and the per-vehicle builders of tests/stream_support.py),
so the lockstep flies the numbers a companion would: the same operations in the same
order, in numba, which calls the C library's sin, cos, atan2 and sqrt as CPython's math
does (no fast-math, no fused multiply-add). math.hypot is CPython's own algorithm, not
the C library's (they differ in 0.3 % of values), so p = hypot(x, y) stays math's,
through np.frompyfunc.

The geodesy is messages.frames' (WGS-84 through ECEF, Bowring's latitude and one
fixed-point step); the cleaning (NaN, Inf -> 0, clipped to VALUE_LIMIT) and
quantisation the telemetry's (sitl.telemetry_rows.finite_rows, ints).
"""
from __future__ import annotations

import functools
import math

import numpy as np
from numba import njit

from messages.frames import _ECEF_ITERATIONS, WGS84_A_M, WGS84_E2, WGS84_F, _origin
from sitl.telemetry_rows import VALUE_LIMIT

_hypot = np.frompyfunc(math.hypot, 2, 1)
_B = WGS84_A_M * (1.0 - WGS84_F)           # ecef_to_geodetic's constants, as it has them
_EP2 = WGS84_E2 / (1.0 - WGS84_E2)


@njit(cache=True)
def _ecef_to_geodetic_rows(x, y, z, p, a, e2, b, ep2, iterations):
    """messages.frames.ecef_to_geodetic after p = hypot(x, y), row by row: (lat deg,
    lon deg, alt m)."""
    n_rows = x.shape[0]
    lat_deg, lon_deg, alt = np.empty(n_rows), np.empty(n_rows), np.empty(n_rows)
    for i in range(n_rows):
        th = math.atan2(z[i] * a, p[i] * b)
        st, ct = math.sin(th), math.cos(th)
        lat = math.atan2(z[i] + ep2 * b * st * st * st, p[i] - e2 * a * ct * ct * ct)
        for _ in range(iterations):
            s = math.sin(lat)
            nn = a / math.sqrt(1.0 - e2 * s * s)
            h = p[i] / math.cos(lat) - nn
            lat = math.atan2(z[i], p[i] * (1.0 - e2 * nn / (nn + h)))
        s = math.sin(lat)
        nn = a / math.sqrt(1.0 - e2 * s * s)
        lat_deg[i] = math.degrees(lat)
        lon_deg[i] = math.degrees(math.atan2(y[i], x[i]))
        alt[i] = p[i] / math.cos(lat) - nn
    return lat_deg, lon_deg, alt


@njit(cache=True)
def _turn_to_rows(v, an, ae, ad, lat_deg, lon_deg):
    """messages.frames.ned_vector_between_xyz from one point's axes (an, ae, ad: the
    origin's, ae[2] = 0) to each row's own point's."""
    out = np.empty((v.shape[0], 3))
    for i in range(v.shape[0]):
        vn, ve, vd = v[i, 0], v[i, 1], v[i, 2]
        x = an[0] * vn + ae[0] * ve + ad[0] * vd
        y = an[1] * vn + ae[1] * ve + ad[1] * vd
        z = an[2] * vn + ae[2] * ve + ad[2] * vd
        lat, lon = math.radians(lat_deg[i]), math.radians(lon_deg[i])
        sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
        out[i, 0] = -sl * co * x + -sl * so * y + cl * z
        out[i, 1] = -so * x + co * y
        out[i, 2] = -cl * co * x + -cl * so * y + -sl * z
    return out


@njit(cache=True)
def _place_rows(lat_deg, lon_deg, alt, v, x0, y0, z0, an, ae, ad, a, e2):
    """messages.frames.geodetic_to_ned_xyz, then ned_vector_between_xyz from each row's
    point's axes to the origin's (an, ae, ad): (pos (N, 3), vel (N, 3))."""
    n_rows = lat_deg.shape[0]
    pos, vel = np.empty((n_rows, 3)), np.empty((n_rows, 3))
    for i in range(n_rows):
        lat, lon = math.radians(lat_deg[i]), math.radians(lon_deg[i])
        s = math.sin(lat)
        n = a / math.sqrt(1.0 - e2 * s * s)
        r = (n + alt[i]) * math.cos(lat)
        dx = r * math.cos(lon) - x0
        dy = r * math.sin(lon) - y0
        dz = (n * (1.0 - e2) + alt[i]) * s - z0
        pos[i, 0] = an[0] * dx + an[1] * dy + an[2] * dz
        pos[i, 1] = ae[0] * dx + ae[1] * dy
        pos[i, 2] = ad[0] * dx + ad[1] * dy + ad[2] * dz
        # The row's own axes (messages.frames._ned_axes: east's down component 0.0).
        sl, cl, so, co = s, math.cos(lat), math.sin(lon), math.cos(lon)
        vn, ve, vd = v[i, 0], v[i, 1], v[i, 2]
        x = -sl * co * vn + -so * ve + -cl * co * vd
        y = -sl * so * vn + co * ve + -cl * so * vd
        z = cl * vn + 0.0 * ve + -sl * vd
        vel[i, 0] = an[0] * x + an[1] * y + an[2] * z
        vel[i, 1] = ae[0] * x + ae[1] * y
        vel[i, 2] = ad[0] * x + ad[1] * y + ad[2] * z
    return pos, vel


@functools.lru_cache(maxsize=64)
def _axes(origin_lat: float, origin_lon: float, origin_alt: float):
    """An origin's ECEF point and NED axes as the kernels take them (a run has a few
    origins, placed against every tick: worked out once; the arrays are only read)."""
    (x0, y0, z0), axes = _origin(origin_lat, origin_lon, origin_alt)
    an, ae, ad = (np.array(a, float) for a in axes)
    for a in (an, ae, ad):
        a.flags.writeable = False
    return x0, y0, z0, an, ae, ad


@njit(cache=True)
def _finite(v, limit):
    """sitl.telemetry_rows.finite_rows of one value: NaN, +-Inf -> 0, then clipped to +-limit."""
    if not np.isfinite(v):
        return 0.0
    if v < -limit:
        return -limit
    if v > limit:
        return limit
    return v


@njit(cache=True)
def _ecef_rows(pos, x0, y0, z0, an, ae, ad, limit):
    """The cleaned plant positions' ECEF points, summed as ned_to_geodetic sums them."""
    n_rows = pos.shape[0]
    x, y, z = np.empty(n_rows), np.empty(n_rows), np.empty(n_rows)
    for i in range(n_rows):
        n, e, d = _finite(pos[i, 0], limit), _finite(pos[i, 1], limit), _finite(pos[i, 2], limit)
        x[i] = x0 + n * an[0] + e * ae[0] + d * ad[0]
        y[i] = y0 + n * an[1] + e * ae[1] + d * ad[1]
        z[i] = z0 + n * an[2] + e * ae[2] + d * ad[2]
    return x, y, z


@njit(cache=True)
def _clean_rows(a, limit):
    out = np.empty_like(a)
    for i in range(a.shape[0]):
        for k in range(a.shape[1]):
            out[i, k] = _finite(a[i, k], limit)
    return out


@njit(cache=True)
def _quantised(v, lo, hi):
    """sitl.telemetry_rows.ints of one scaled value: non-finite -> 0, round half to even, clamp."""
    if not np.isfinite(v):
        v = 0.0
    r = np.rint(v)
    if r < lo:
        r = lo
    elif r > hi:
        r = hi
    return np.int64(r)


@njit(cache=True)
def _gpi_fields(lat, lon, alt, vel, out):
    """GLOBAL_POSITION_INT's lat, lon (1e-7 deg), alt (mm), vx, vy, vz (cm/s) into
    out[:, 1:], clamped to int32 and int16 as the builder clamps them."""
    i32, i16 = 2.0**31, 2.0**15
    for i in range(lat.shape[0]):
        out[i, 1] = _quantised(lat[i] * 1e7, -i32, i32 - 1)
        out[i, 2] = _quantised(lon[i] * 1e7, -i32, i32 - 1)
        out[i, 3] = _quantised(alt[i] * 1000, -i32, i32 - 1)
        for k in range(3):
            out[i, 4 + k] = _quantised(vel[i, k] * 100, -i16, i16 - 1)


def geodetic_rows(pos: np.ndarray, vel: np.ndarray, origin):
    """messages.frames.ned_to_geodetic of each of N plant positions (N, 3) about
    ``origin`` (a streams.Geo), and ned_vector_between of each velocity from the
    origin's axes to its point's, bit for bit, both cleaned first as
    sitl.telemetry_rows.finite_rows cleans them: (lat deg, lon deg, alt m, vel (N, 3))."""
    x0, y0, z0, an, ae, ad = _axes(origin.lat_deg, origin.lon_deg, origin.alt_amsl_m)
    x, y, z = _ecef_rows(np.asarray(pos, float).reshape(-1, 3), x0, y0, z0, an, ae, ad,
                         VALUE_LIMIT)
    p = _hypot(x, y).astype(float)
    lat, lon, alt = _ecef_to_geodetic_rows(x, y, z, p, WGS84_A_M, WGS84_E2, _B, _EP2,
                                           _ECEF_ITERATIONS)
    v = _clean_rows(np.asarray(vel, float).reshape(-1, 3), VALUE_LIMIT)
    return lat, lon, alt, _turn_to_rows(v, an, ae, ad, lat, lon)


def place_global_position_rows(origin, lat_e7, lon_e7, alt_mm, vx_cms, vy_cms, vz_cms):
    """companion.fix.place_global_position of N messages' fields (arrays of N), bit for
    bit: (pos (N, 3), vel (N, 3), lat, lon, alt)."""
    lat = np.asarray(lat_e7, float) * 1e-7
    lon = np.asarray(lon_e7, float) * 1e-7
    alt = np.asarray(alt_mm, float) * 1e-3
    v = np.column_stack([np.asarray(vx_cms, float) * 0.01, np.asarray(vy_cms, float) * 0.01,
                         np.asarray(vz_cms, float) * 0.01])
    x0, y0, z0, an, ae, ad = _axes(origin.lat_deg, origin.lon_deg, origin.alt_m)
    pos, vel = _place_rows(lat, lon, alt, v, x0, y0, z0, an, ae, ad, WGS84_A_M, WGS84_E2)
    return pos, vel, lat, lon, alt


@njit(cache=True)
def _fields_placed(x, y, z, p, vel, an, ae, ad, a, e2, b, ep2, iterations, limit, out,
                   px0, py0, pz0, pan, pae, pad):
    """GLOBAL_POSITION_INT's fields of geodetic_rows' points after p = hypot(x, y), into
    ``out``, and their placement (place_global_position_rows), in one call: the same
    kernels in the same order."""
    lat, lon, alt = _ecef_to_geodetic_rows(x, y, z, p, a, e2, b, ep2, iterations)
    v = _clean_rows(vel, limit)
    _gpi_fields(lat, lon, alt, _turn_to_rows(v, an, ae, ad, lat, lon), out)
    n_rows = out.shape[0]
    f_lat, f_lon, f_alt, f_vel = np.empty(n_rows), np.empty(n_rows), np.empty(n_rows), np.empty((n_rows, 3))
    for i in range(n_rows):
        f_lat[i] = float(out[i, 1]) * 1e-7
        f_lon[i] = float(out[i, 2]) * 1e-7
        f_alt[i] = float(out[i, 3]) * 1e-3
        for k in range(3):
            f_vel[i, k] = float(out[i, 4 + k]) * 0.01
    pos, placed_vel = _place_rows(f_lat, f_lon, f_alt, f_vel, px0, py0, pz0, pan, pae, pad, a, e2)
    return pos, placed_vel, f_lat, f_lon, f_alt


def fleet_fixes(fleet, origin, boot_offsets_us: np.ndarray, place_origin):
    """Every vehicle's fix: GLOBAL_POSITION_INT's fields of the fleet about ``origin``
    (a streams.Geo; sitl.telemetry_rows.global_position_int's, bit for bit) as one (N, 7)
    int64 array (time_boot_ms, lat, lon, alt, vx, vy, vz), and those fields placed about
    ``place_origin`` (a companion.fix.Origin) as companion.fix.place_global_position
    places them, in two compiled calls: (fields, pos, vel, lat, lon, alt).
    ``boot_offsets_us``: an int64 array."""
    t = float(fleet.time_s)
    sim_us = int(round(t * 1e6)) if math.isfinite(t) else 0
    x0, y0, z0, an, ae, ad = _axes(origin.lat_deg, origin.lon_deg, origin.alt_amsl_m)
    x, y, z = _ecef_rows(np.asarray(fleet.pos_ned_m, float).reshape(-1, 3), x0, y0, z0, an, ae,
                         ad, VALUE_LIMIT)
    p = _hypot(x, y).astype(float)
    out = np.empty((len(x), 7), np.int64)
    out[:, 0] = (sim_us + boot_offsets_us) // 1000 & 0xFFFFFFFF
    placed = _fields_placed(x, y, z, p, np.asarray(fleet.vel_ned_mps, float).reshape(-1, 3),
                            an, ae, ad, WGS84_A_M, WGS84_E2, _B, _EP2, _ECEF_ITERATIONS,
                            VALUE_LIMIT, out,
                            *_axes(place_origin.lat_deg, place_origin.lon_deg, place_origin.alt_m))
    return (out, *placed)
