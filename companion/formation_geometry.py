"""Formation-error geometry over many samples at once: the reports' side of (5)-(12).

The law itself works on one vehicle's 3-tuples (companion.law); the metrics, the live
view, the progress lines and the Foxglove export look at whole logs and fleets, where a
Python call per sample cost a 101-vehicle report over a second. These are the same
formulas over (N, 3) rows, each tested against companion.law's plain function
(tests/test_formation_geometry.py). One angle-wrap convention throughout: (-pi, pi].
"""
from __future__ import annotations

import math

import numpy as np


def velocity_frames(vel_ned_mps: np.ndarray) -> np.ndarray:
    """[T]^{vL L} of (8) for each row's leader velocity: (N, 3, 3)."""
    vel = np.asarray(vel_ned_mps, float).reshape(-1, 3)
    u, v, w = vel[:, 0], vel[:, 1], vel[:, 2]
    chi, gamma = np.arctan2(v, u), np.arctan2(-w, np.hypot(u, v))          # (6), (7)
    cc, sc, cg, sg = np.cos(chi), np.sin(chi), np.cos(gamma), np.sin(gamma)
    T = np.empty((len(u), 3, 3))
    T[:, 0, 0], T[:, 0, 1], T[:, 0, 2] = cg * cc, cg * sc, -sg
    T[:, 1, 0], T[:, 1, 1], T[:, 1, 2] = -sc, cc, 0.0
    T[:, 2, 0], T[:, 2, 1], T[:, 2, 2] = sg * cc, sg * sc, cg
    return T


def wrap_pi(angle_rad):
    """Angles in (-pi, pi], as companion.law.wrap_pi, over arrays."""
    a = np.asarray(angle_rad, float)
    r = np.remainder(a + math.pi, 2 * math.pi) - math.pi
    r = np.where((a > -math.pi) & (a <= math.pi), a, r)      # exact where no wrap is needed
    return np.where(r <= -math.pi, math.pi, r)
