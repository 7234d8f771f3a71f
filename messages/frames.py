"""Frames and conventions shared by every process (docs/design.md, "Frames and conventions").

- L, the local-level frame, is NED about one scenario-wide origin (the paper's inertial
  frame E). Positions ``pos_ned_m``, velocities ``vel_ned_mps``.
- Body frame B: x forward, y right, z down.
- Attitude quaternions are scalar first, ``[w, x, y, z]``, and rotate body vectors into
  NED: ``v_ned = R(q) @ v_body``. Euler angles are 3-2-1 (yaw psi, pitch theta, roll phi).
- Gravity in NED is ``[0, 0, +g]`` (24).
- Angles are radians inside the code; degrees only at the edges (configs, reports, CLIs).

Pure numpy; the sitl's compiled kernel has scalar twins of ``dcm_body_to_ned`` and
``euler_from_quat`` that tests compare against these.
"""
from __future__ import annotations

import math

import numpy as np

G_MPS2 = 9.80665
GRAVITY_NED_MPS2 = np.array([0.0, 0.0, G_MPS2])
EARTH_RADIUS_M = 6378137.0  # WGS-84 equatorial radius, for the flat-earth geodetic map


def dcm_body_to_ned(q: np.ndarray) -> np.ndarray:
    """R such that v_ned = R @ v_body, for a unit quaternion q = [w, x, y, z]."""
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def quat_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Quaternion [w, x, y, z] of the 3-2-1 Euler angles."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return np.array([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ])


def euler_from_quat(q: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in radians, 3-2-1, yaw in (-pi, pi]."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - x * z))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def course_and_flight_path(vel_ned_mps: np.ndarray) -> tuple[float, float]:
    """Heading chi (6) and flight-path angle gamma (7) of a NED velocity.

    Paper erratum: (6) is written with atan; atan2 covers every heading.
    """
    u, v, w = vel_ned_mps
    return math.atan2(v, u), math.atan2(-w, math.hypot(u, v))


def ned_to_geodetic(pos_ned_m: np.ndarray, lat0_deg: float, lon0_deg: float,
                    alt0_m: float) -> tuple[float, float, float]:
    """Flat-earth map of a NED offset about the origin (lat0, lon0, alt0 AMSL).

    Good to centimetres over the few kilometres a formation covers.
    """
    n, e, d = pos_ned_m
    lat = lat0_deg + math.degrees(n / EARTH_RADIUS_M)
    lon = lon0_deg + math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(lat0_deg))))
    return lat, lon, alt0_m - d


def geodetic_to_ned(lat_deg: float, lon_deg: float, alt_m: float, lat0_deg: float,
                    lon0_deg: float, alt0_m: float) -> np.ndarray:
    """Inverse of ``ned_to_geodetic``."""
    n = math.radians(lat_deg - lat0_deg) * EARTH_RADIUS_M
    e = math.radians(lon_deg - lon0_deg) * EARTH_RADIUS_M * math.cos(math.radians(lat0_deg))
    return np.array([n, e, alt0_m - alt_m])
