"""Frames and conventions shared by every process (docs/design.md, "Frames and conventions").

- L, the local-level frame, is NED about one scenario-wide origin (the paper's inertial
  frame E): the plane tangent to the WGS-84 ellipsoid at the scenario's ``[origin]``.
  Positions ``pos_ned_m``, velocities ``vel_ned_mps``. Every process places a vehicle in
  it from geodetic positions (GLOBAL_POSITION_INT), never from an autopilot's
  LOCAL_POSITION_NED, whose origin is that vehicle's own (its EKF origin).
- Body frame B: x forward, y right, z down.
- Attitude quaternions are scalar first, ``[w, x, y, z]``, and rotate body vectors into
  NED: ``v_ned = R(q) @ v_body``. Euler angles are 3-2-1 (yaw psi, pitch theta, roll phi).
- Gravity in NED is ``[0, 0, +g]`` (24).
- Angles are radians inside the code; degrees only at the edges (configs, reports, CLIs).

Plain functions of one vector each; the sitl's compiled kernel has scalar twins of
``dcm_body_to_ned`` and ``euler_from_quat``, and sitl.fix_kernels the geodesy below
for many rows at once, each tested against these.
"""
from __future__ import annotations

import functools
import math

import numpy as np

G_MPS2 = 9.80665
GRAVITY_NED_MPS2 = np.array([0.0, 0.0, G_MPS2])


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


def wrap_pi(angle_rad):
    """The angle in (-pi, pi]; unchanged where no wrap is needed. The one angle wrap of
    the product: plain float arithmetic, so companion.law's compiled twin
    (swarm.kernels.compiled_law) compiles it too."""
    if -math.pi < angle_rad <= math.pi:
        return angle_rad
    r = (angle_rad + math.pi) % (2.0 * math.pi) - math.pi
    return math.pi if r <= -math.pi else r


# WGS-84 (NIMA TR8350.2): the ellipsoid GPS positions, and so GLOBAL_POSITION_INT, refer to.
WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
_ECEF_ITERATIONS = 1    # fixed-point steps after Bowring's latitude (already ~1e-10 rad)


def geodetic_to_ecef(lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
    """Earth-centred, earth-fixed x, y, z (m) of a WGS-84 position (alt above the ellipsoid)."""
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    s = math.sin(lat)
    n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s * s)     # prime-vertical radius
    r = (n + alt_m) * math.cos(lat)
    return r * math.cos(lon), r * math.sin(lon), (n * (1.0 - WGS84_E2) + alt_m) * s


def ecef_to_geodetic(x: float, y: float, z: float) -> tuple[float, float, float]:
    """Inverse of ``geodetic_to_ecef`` (deg, deg, m): Bowring's (1976) closed form for the
    latitude, then one fixed-point step, exact to micrometres from the ground to 10 km
    (tests/test_frames.py), away from the poles' axis (|lat| < 89.9 deg)."""
    p = math.hypot(x, y)
    b = WGS84_A_M * (1.0 - WGS84_F)
    ep2 = WGS84_E2 / (1.0 - WGS84_E2)
    th = math.atan2(z * WGS84_A_M, p * b)
    st, ct = math.sin(th), math.cos(th)
    lat = math.atan2(z + ep2 * b * st * st * st, p - WGS84_E2 * WGS84_A_M * ct * ct * ct)
    for _ in range(_ECEF_ITERATIONS):
        s = math.sin(lat)
        n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s * s)
        h = p / math.cos(lat) - n
        lat = math.atan2(z, p * (1.0 - WGS84_E2 * n / (n + h)))
    s = math.sin(lat)
    n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s * s)
    return math.degrees(lat), math.degrees(math.atan2(y, x)), p / math.cos(lat) - n


@functools.lru_cache(maxsize=64)
def _ned_axes(lat_deg: float, lon_deg: float):
    """The ECEF unit vectors north, east, down at a geodetic point (rows of R_ecef->ned).
    Cached: one end of nearly every conversion is the swarm's origin (a velocity read at
    the aircraft turned into the origin's axes, or the other way)."""
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
    return (-sl * co, -sl * so, cl), (-so, co, 0.0), (-cl * co, -cl * so, -sl)


@functools.lru_cache(maxsize=256)
def _origin(lat0_deg: float, lon0_deg: float, alt0_m: float):
    """An origin's ECEF position and NED axes: a swarm has one origin (and each SITL
    vehicle its own), converted against at 50 Hz, so they are worked out once."""
    return geodetic_to_ecef(lat0_deg, lon0_deg, alt0_m), _ned_axes(lat0_deg, lon0_deg)


def ned_to_geodetic(pos_ned_m, lat0_deg: float, lon0_deg: float,
                    alt0_m: float) -> tuple[float, float, float]:
    """The geodetic (WGS-84) position of a point ``pos_ned_m`` in the NED frame tangent
    to the ellipsoid at the origin (lat0, lon0, alt0). Exact: through ECEF, no flat-earth
    approximation (tests/test_frames.py compares it with pymap3d to 1 mm over 10 km)."""
    n, e, d = map(float, pos_ned_m)
    (x0, y0, z0), (an, ae, ad) = _origin(lat0_deg, lon0_deg, alt0_m)
    return ecef_to_geodetic(x0 + n * an[0] + e * ae[0] + d * ad[0],
                            y0 + n * an[1] + e * ae[1] + d * ad[1],
                            z0 + n * an[2] + e * ae[2] + d * ad[2])


def geodetic_to_ned(lat_deg: float, lon_deg: float, alt_m: float, lat0_deg: float,
                    lon0_deg: float, alt0_m: float) -> np.ndarray:
    """Inverse of ``ned_to_geodetic``: a geodetic position in the NED frame of the origin."""
    return np.array(geodetic_to_ned_xyz(lat_deg, lon_deg, alt_m, lat0_deg, lon0_deg, alt0_m))


def geodetic_to_ned_xyz(lat_deg: float, lon_deg: float, alt_m: float, lat0_deg: float,
                        lon0_deg: float, alt0_m: float) -> tuple[float, float, float]:
    """``geodetic_to_ned`` as a tuple of floats (a 50 Hz loop that reads the numbers)."""
    x, y, z = geodetic_to_ecef(lat_deg, lon_deg, alt_m)
    (x0, y0, z0), (an, ae, ad) = _origin(lat0_deg, lon0_deg, alt0_m)
    dx, dy, dz = x - x0, y - y0, z - z0
    return (an[0] * dx + an[1] * dy + an[2] * dz, ae[0] * dx + ae[1] * dy,
            ad[0] * dx + ad[1] * dy + ad[2] * dz)


def ned_vector_between(vec_ned, lat_from_deg: float, lon_from_deg: float,
                       lat_to_deg: float, lon_to_deg: float) -> np.ndarray:
    """A vector (a velocity) given in the NED axes at one point, in the NED axes at
    another. The axes turn by about distance / 6371 km: 0.09 deg over 10 km, 2.4 cm/s
    at 15 m/s, so a velocity read at the aircraft is turned into the origin's frame."""
    return np.array(ned_vector_between_xyz(vec_ned, lat_from_deg, lon_from_deg, lat_to_deg,
                                           lon_to_deg))


def ned_vector_between_xyz(vec_ned, lat_from_deg: float, lon_from_deg: float,
                           lat_to_deg: float, lon_to_deg: float) -> tuple[float, float, float]:
    """``ned_vector_between`` as a tuple of floats."""
    vn, ve, vd = map(float, vec_ned)
    an, ae, ad = _ned_axes(lat_from_deg, lon_from_deg)
    x, y, z = (an[j] * vn + ae[j] * ve + ad[j] * vd for j in range(3))
    bn, be, bd = _ned_axes(lat_to_deg, lon_to_deg)
    return (bn[0] * x + bn[1] * y + bn[2] * z, be[0] * x + be[1] * y,
            bd[0] * x + bd[1] * y + bd[2] * z)
