"""messages.frames geodesy: hand-worked WGS-84 numbers, and agreement with pymap3d (a
well-kept geodesy library) to 1 mm over 10 km, which is why the hand-written conversion
may stand in for it (it is 30x cheaper: the SITL converts every vehicle at 50 Hz)."""
from __future__ import annotations

import math

import numpy as np
import pymap3d
import pytest

from messages.frames import (
    ecef_to_geodetic,
    geodetic_to_ecef,
    geodetic_to_ned,
    ned_to_geodetic,
    ned_vector_between,
)

LAT0, LON0, ALT0 = 47.397742, 8.545594, 488.0
A, F = 6378137.0, 1 / 298.257223563
E2 = F * (2 - F)


def test_ecef_of_hand_worked_points():
    # On the equator at the prime meridian: x = a. At the pole: z = b = a (1 - f).
    assert geodetic_to_ecef(0.0, 0.0, 0.0) == pytest.approx((A, 0.0, 0.0), abs=1e-6)
    assert geodetic_to_ecef(90.0, 0.0, 0.0)[2] == pytest.approx(A * (1 - F), abs=1e-6)
    # 100 m up at 45 N, 90 E: N = a / sqrt(1 - e2/2); y = (N + h) cos 45, z = (N(1-e2) + h) sin 45
    n = A / math.sqrt(1 - E2 / 2)
    x, y, z = geodetic_to_ecef(45.0, 90.0, 100.0)
    assert (x, y, z) == pytest.approx((0.0, (n + 100) / math.sqrt(2), (n * (1 - E2) + 100) / math.sqrt(2)),
                                      abs=1e-6)
    assert ecef_to_geodetic(x, y, z) == pytest.approx((45.0, 90.0, 100.0), abs=1e-9)


def test_one_kilometre_north_along_the_meridian():
    # Meridian radius of curvature M = a (1 - e2) / (1 - e2 sin^2 lat)^1.5; at height h
    # 1000 m of arc is 1000 / (M + h) rad of latitude. The chord is the arc to 1e-6 m;
    # the tangent plane falls below it by s^2 / (2 (M + h)): 7.85 cm.
    s = math.sin(math.radians(LAT0))
    m = A * (1 - E2) / (1 - E2 * s * s) ** 1.5
    lat = LAT0 + math.degrees(1000.0 / (m + ALT0))
    ned = geodetic_to_ned(lat, LON0, ALT0, LAT0, LON0, ALT0)
    assert ned[0] == pytest.approx(1000.0, abs=1e-3)
    assert ned[1] == pytest.approx(0.0, abs=1e-9)
    assert ned[2] == pytest.approx(1000.0 ** 2 / (2 * (m + ALT0)), abs=1e-3)
    # Straight up is straight up.
    up = geodetic_to_ned(LAT0, LON0, ALT0 + 100.0, LAT0, LON0, ALT0)
    assert up == pytest.approx([0, 0, -100], abs=1e-9)


def test_agrees_with_pymap3d_to_1_mm_over_10_km():
    rng = np.random.default_rng(10)
    worst = 0.0
    for _ in range(300):
        ned = rng.uniform(-10_000, 10_000, 3) * [1, 1, 0.1]
        lat, lon, alt = ned_to_geodetic(ned, LAT0, LON0, ALT0)
        lat_r, lon_r, alt_r = pymap3d.ned2geodetic(*ned, LAT0, LON0, ALT0)
        back_r = np.array(pymap3d.geodetic2ned(lat_r, lon_r, alt_r, LAT0, LON0, ALT0))
        mine = geodetic_to_ned(lat_r, lon_r, alt_r, LAT0, LON0, ALT0)
        # the geodetic answer, as metres on the ground, and the inverse
        err = max(abs(lat - lat_r) * 111_320, abs(lon - lon_r) * 111_320 * math.cos(math.radians(LAT0)),
                  abs(alt - alt_r), *np.abs(mine - back_r))
        worst = max(worst, err)
    assert worst < 1e-3


def test_velocity_axes_turn_with_distance():
    # 10 km east at 47.4 N the meridians converge: north there is turned about the
    # local vertical by dlon * sin(lat) = (10 km / (N cos lat)) * sin(lat) rad.
    lat, lon, _ = ned_to_geodetic([0.0, 10_000.0, 0.0], LAT0, LON0, ALT0)
    v = ned_vector_between([15.0, 0.0, 0.0], lat, lon, LAT0, LON0)
    s = math.sin(math.radians(LAT0))
    nn = A / math.sqrt(1 - E2 * s * s)
    turn = math.radians(lon - LON0) * s
    r = (nn + ALT0) * math.cos(math.radians(LAT0))          # radius of the parallel
    assert math.radians(lon - LON0) == pytest.approx(math.atan(10_000 / r), rel=1e-9)
    assert v[0] == pytest.approx(15 * math.cos(turn), abs=1e-4)
    assert v[1] == pytest.approx(-15 * math.sin(turn), abs=1e-3)   # 1.73 cm/s
    assert abs(v[1]) > 0.015
    assert np.linalg.norm(v) == pytest.approx(15.0, abs=1e-9)
