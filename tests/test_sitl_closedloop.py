"""Closed loop over UDP: a client holding a constant lateral acceleration a sees the
vehicle fly a circle of radius V^2 / a (V = 15 m/s, a = 3 m/s^2: 75 m), read back from
LOCAL_POSITION_NED."""
from __future__ import annotations

import math

import numpy as np
import pytest

SYSID = 4
T = (SYSID, 1)
A_LAT = 3.0


def fit_circle(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Least-squares circle (Kasa): x^2 + y^2 + D x + E y + F = 0."""
    m = np.column_stack([x, y, np.ones_like(x)])
    d, e, f = np.linalg.lstsq(m, -(x * x + y * y), rcond=None)[0]
    cx, cy = -d / 2, -e / 2
    return cx, cy, math.sqrt(cx * cx + cy * cy - f)


def test_constant_lateral_acceleration_flies_the_predicted_circle(vehicles):
    # The watchdog is the protocol tests' business; here a client starved of CPU for
    # 100 ms of wall time (0.5 s simulated at 5x) must not end the turn. At 10x this
    # test failed once in a loaded full-suite run: the client could not keep up.
    v, comp, _ = vehicles(speedup=5.0, sysid=SYSID, setpoint_timeout_s=5.0)

    def lateral(m) -> list[float]:
        # Right of the velocity, horizontal: (-ve, vn) / |v| * a. Re-aimed at every
        # LOCAL_POSITION_NED, so the command stays lateral as the heading turns.
        h = math.hypot(m.vx, m.vy)
        return [-m.vy / h * A_LAT, m.vx / h * A_LAT, 0.0]

    for _ in range(3):
        comp.setpoint(lateral(comp.wait("LOCAL_POSITION_NED")), target=T)
    assert comp.command(176, 1, 6, target=T).result == 0
    track = []
    t_end_ms = None
    while True:
        m = comp.wait("LOCAL_POSITION_NED", 5.0)
        comp.setpoint(lateral(m), target=T)
        t_end_ms = t_end_ms or m.time_boot_ms + 40_000      # 40 s simulated, ~1.3 turns
        track.append((m.time_boot_ms, m.x, m.y, m.z, m.vx, m.vy))
        if m.time_boot_ms >= t_end_ms:
            break
    tr = np.array(track)
    steady = tr[tr[:, 0] >= tr[0, 0] + 8_000]                # after the roll-in transient
    speed = np.hypot(steady[:, 4], steady[:, 5])
    cx, cy, radius = fit_circle(steady[:, 1], steady[:, 2])
    predicted = speed.mean() ** 2 / A_LAT
    print(f"V {speed.mean():.2f} m/s, fitted radius {radius:.1f} m, V^2/a {predicted:.1f} m")
    assert speed.mean() == pytest.approx(15.0, abs=1.5)
    assert radius == pytest.approx(predicted, rel=0.07)
    assert radius == pytest.approx(75.0, rel=0.15)
    # Turning right from north: the centre is to the east; altitude held meanwhile.
    assert cy > 0 and abs(cx) < radius
    assert np.abs(steady[:, 3] + 100.0).max() < 10.0
    residual = np.hypot(steady[:, 1] - cx, steady[:, 2] - cy) - radius
    assert np.abs(residual).max() < 0.1 * radius           # a circle, not a spiral
