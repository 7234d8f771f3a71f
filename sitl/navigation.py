"""Lateral guidance, loiter and height/speed holding as ArduPlane and PX4 fly them: pure
functions of a vehicle's horizontal position and velocity (NE, metres, m/s) that give
the acceleration the BTT inner loop (sitl.autopilot) flies.

- ArduPlane: L1 (libraries/AP_L1_Control, Park, Deyst and How 2004). L1 distance
  L1 = damping * period * Vg / pi, gain K = 4 damping^2, a_lat = K Vg^2 / L1 sin(eta)
  with eta = eta1 + eta2: eta2 the velocity's angle to the track, sin(eta1) = cross-track
  / L1 clamped at 45 deg (the capture angle). Loiter: a PD on the radial error with
  omega = 2 pi / period plus the centripetal V^2 / R, or the L1 capture while outside.
- PX4: NPFG (src/lib/npfg). Track-error bound e_b = Vg period damping, look-ahead angle
  theta = pi/2 (min(|e| / e_b, 1) - 1)^2 (zero far off track: head straight for it; 90 deg
  on it: along it); the bearing blends the unit vector towards the track and the path
  tangent; a_lat = (4 pi damping / period) Vg sin(angle from velocity to bearing) plus
  the path curvature's Vg^2 k, weighted by how close the vehicle is to the track.
- Height and airspeed, TECS-style (AP_TECS, PX4 tecs): the height error becomes a climb
  rate demand through the height time constant, limited to the climb and sink maxima;
  the climb-rate error and the airspeed error become vertical and along-track
  accelerations, which the inner loop turns into pitch (the balance) and thrust (the
  total energy rate) as the axial and normal channels.

Conventions: NE vectors are (north, east); a positive lateral acceleration turns right
(clockwise seen from above); a loiter direction +1 is clockwise.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

G = 9.80665


def _cross(a, b) -> float:
    return a[0] * b[1] - a[1] * b[0]


def _dot(a, b) -> float:
    return a[0] * b[0] + a[1] * b[1]


def _norm(a) -> float:
    return math.hypot(a[0], a[1])


def _clip(x, lo, hi):
    return min(max(x, lo), hi)


def cross_track_m(pos, a, b) -> float:
    """Signed distance of ``pos`` from the line a->b, positive to the right of it."""
    ab = (b[0] - a[0], b[1] - a[1])
    n = _norm(ab)
    if n < 1e-9:
        return 0.0
    ap = (pos[0] - a[0], pos[1] - a[1])
    return _cross(ab, ap) / n


def along_track_m(pos, a, b) -> float:
    ab = (b[0] - a[0], b[1] - a[1])
    n = _norm(ab)
    if n < 1e-9:
        return 0.0
    return _dot((pos[0] - a[0], pos[1] - a[1]), ab) / n


# --- ArduPlane L1 -------------------------------------------------------------------------
def l1_distance(period_s: float, damping: float, ground_speed: float) -> float:
    return max(0.3183099 * damping * period_s * ground_speed, 0.1)


def l1_turn_distance(wp_radius_m: float, turn_angle_deg: float, period_s: float,
                     damping: float, ground_speed: float) -> float:
    """AP_L1_Control::turn_distance: min(WP_RADIUS, L1), scaled by the turn angle below 90."""
    d90 = min(wp_radius_m, l1_distance(period_s, damping, ground_speed))
    turn = abs(turn_angle_deg)
    return d90 if turn >= 90.0 else d90 * turn / 90.0


def l1_waypoint(pos, vel, a, b, period_s: float, damping: float) -> float:
    """AP_L1_Control::update_waypoint: the lateral acceleration (m/s^2, + right) to fly
    the line from ``a`` to ``b``."""
    gs = max(_norm(vel), 0.1)
    l1 = l1_distance(period_s, damping, gs)
    k = 4.0 * damping * damping
    ab = (b[0] - a[0], b[1] - a[1])
    ab_len = _norm(ab)
    a_air = (pos[0] - a[0], pos[1] - a[1])
    if ab_len < 1.0e-6:                      # a and b coincide: fly to b
        ab = (b[0] - pos[0], b[1] - pos[1])
        ab_len = max(_norm(ab), 1e-6)
    ab = (ab[0] / ab_len, ab[1] / ab_len)
    along = _dot(a_air, ab)
    if _norm(a_air) > l1 and along / max(_norm(a_air), 1.0) < -0.7071:
        # Far behind a, facing away: head for a first (capture of the leg's start).
        to_a = (-a_air[0], -a_air[1])
        nu = math.atan2(_cross(vel, to_a), _dot(vel, to_a))
    else:
        nu2 = math.atan2(_cross(vel, ab), _dot(vel, ab))
        sine_nu1 = _clip(_cross(a_air, ab) / l1, -0.7071, 0.7071)
        nu = math.asin(sine_nu1) + nu2
    nu = _clip(nu, -1.5708, 1.5708)
    return k * gs * gs / l1 * math.sin(nu)


def l1_loiter(pos, vel, center, radius_m: float, direction: int, period_s: float,
              damping: float) -> float:
    """AP_L1_Control::update_loiter: lateral acceleration (+ right) to circle ``center``
    at ``radius_m``, clockwise for ``direction`` +1."""
    omega = 2.0 * math.pi / period_s
    kx, kv = omega * omega, 2.0 * damping * omega
    k = 4.0 * damping * damping
    gs = max(_norm(vel), 0.1)
    l1 = l1_distance(period_s, damping, gs)
    a_air = (pos[0] - center[0], pos[1] - center[1])
    dist = _norm(a_air)
    u = (a_air[0] / dist, a_air[1] / dist) if dist > 0.1 else (1.0, 0.0)
    xtrack_vel_cap = _cross(u, vel)
    ltrack_vel_cap = -_dot(vel, u)
    nu = _clip(math.atan2(xtrack_vel_cap, ltrack_vel_cap), -1.5708, 1.5708)
    lat_cap = k * gs * gs / l1 * math.sin(nu)
    xtrack_vel_circ = -ltrack_vel_cap
    xtrack_err_circ = dist - radius_m
    pd = xtrack_err_circ * kx + xtrack_vel_circ * kv
    v_tan = xtrack_vel_cap * direction
    ctr = v_tan * v_tan / max(0.5 * radius_m, radius_m + xtrack_err_circ)
    lat_circ = direction * (pd + ctr)
    if xtrack_err_circ > 0.0 and direction * lat_cap < direction * lat_circ:
        return lat_cap
    return lat_circ


# --- PX4 NPFG -----------------------------------------------------------------------------
def npfg_track_error_bound(ground_speed: float, period_s: float, damping: float) -> float:
    return max(ground_speed, 1.0) * period_s * damping


def npfg_switch_distance(wp_radius_m: float, ground_speed: float, period_s: float,
                         damping: float, multiplier: float = 0.32) -> float:
    """npfg switchDistance: min(radius, e_b x NPFG_SW_DST_MLT)."""
    return min(wp_radius_m, npfg_track_error_bound(ground_speed, period_s, damping) * multiplier)


def _npfg(vel, signed_err, tangent, curvature, period_s, damping) -> float:
    gs = max(_norm(vel), 0.1)
    e_b = npfg_track_error_bound(gs, period_s, damping)
    norm_err = min(abs(signed_err) / e_b, 1.0)
    lah = 0.5 * math.pi * (norm_err - 1.0) ** 2
    # Unit vector towards the track: left of the tangent if we are right of it.
    right = (-tangent[1], tangent[0])
    s = -1.0 if signed_err > 0 else 1.0
    to_track = (s * right[0], s * right[1])
    bearing = (math.cos(lah) * to_track[0] + math.sin(lah) * tangent[0],
               math.cos(lah) * to_track[1] + math.sin(lah) * tangent[1])
    p_gain = 4.0 * math.pi * damping / period_s
    sin_err = _cross(vel, bearing) / (gs * max(_norm(bearing), 1e-9))
    cos_err = _dot(vel, bearing) / (gs * max(_norm(bearing), 1e-9))
    if cos_err < 0.0:                       # more than 90 deg off: turn at full rate
        sin_err = 1.0 if sin_err >= 0.0 else -1.0
    proximity = math.sin(lah) ** 2
    return p_gain * gs * sin_err + proximity * gs * gs * curvature


def npfg_line(pos, vel, a, b, period_s: float, damping: float) -> float:
    ab = (b[0] - a[0], b[1] - a[1])
    n = _norm(ab)
    if n < 1e-6:
        ab = (b[0] - pos[0], b[1] - pos[1])
        n = max(_norm(ab), 1e-6)
        a = pos
    t = (ab[0] / n, ab[1] / n)
    return _npfg(vel, cross_track_m(pos, a, b if n >= 1e-6 else (a[0] + t[0], a[1] + t[1])),
                 t, 0.0, period_s, damping)


def npfg_loiter(pos, vel, center, radius_m: float, direction: int, period_s: float,
                damping: float) -> float:
    d = (pos[0] - center[0], pos[1] - center[1])
    dist = _norm(d)
    u = (d[0] / dist, d[1] / dist) if dist > 0.1 else (1.0, 0.0)
    # Clockwise tangent at u is u rotated +90 deg (north -> east).
    tangent = (-u[1] * direction, u[0] * direction)
    # Right of a clockwise tangent is inward: outside is left of the track (negative).
    signed_err = -(dist - radius_m) * direction
    return _npfg(vel, signed_err, tangent, direction / max(radius_m, 0.5), period_s, damping)


# --- height and airspeed -------------------------------------------------------------------
@dataclass(frozen=True)
class SpeedHeight:
    """The TECS limits and time constants (the firmware's names in sitl.params)."""
    climb_max_mps: float = 5.0
    sink_max_mps: float = 5.0
    time_const_s: float = 5.0
    accel_max_mps2: float = 3.0


def vertical_accel(alt_m: float, climb_mps: float, alt_dem_m: float, sh: SpeedHeight) -> float:
    """Upward acceleration: a climb-rate demand (height error / time constant, within the
    climb and sink limits) tracked with the faster vertical loop (time constant / 5)."""
    climb_dem = _clip((alt_dem_m - alt_m) / sh.time_const_s, -sh.sink_max_mps, sh.climb_max_mps)
    return _clip((climb_dem - climb_mps) / (0.2 * sh.time_const_s), -sh.accel_max_mps2,
                 sh.accel_max_mps2)


def along_accel(airspeed: float, speed_dem: float, sh: SpeedHeight) -> float:
    return _clip((speed_dem - airspeed) / (0.2 * sh.time_const_s), -sh.accel_max_mps2,
                 sh.accel_max_mps2)


def accel_command(vel_ned, lateral_mps2: float, up_mps2: float, along_mps2: float,
                  bank_limit_rad: float) -> tuple[float, float, float]:
    """The NED acceleration for the BTT path: the lateral demand (within the bank limit,
    a_lat = g tan(bank)) at right angles to the ground track, the along-track demand
    along it, the vertical demand up."""
    lim = G * math.tan(bank_limit_rad)
    lat = _clip(lateral_mps2, -lim, lim)
    vn, ve = vel_ned[0], vel_ned[1]
    vh = math.hypot(vn, ve)
    if vh < 1e-3:
        return 0.0, 0.0, -up_mps2
    tn, te = vn / vh, ve / vh
    return (along_mps2 * tn - lat * te, along_mps2 * te + lat * tn, -up_mps2)
