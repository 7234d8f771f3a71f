"""The main leader's desired trajectory as a virtual leader (paper (34)).

The paper's main leader "carries the desired trajectory". We give that trajectory as a
virtual leader: a pure function of time returning a position and velocity in NED, and
the main leader flies it with the same behaviours as any follower (one code path):

    guidance_command(own..., vl.pos_ned_m, vl.vel_ned_mps, Slot(0.0), params)

With d_e = 0, (1) is a1 = f1 (|s| - 0) s/|s| = f1 s, which guidance computes without the
division: a linear spring, finite and smooth as |s| -> 0. Structure forming is off for
d_e = 0 (a point has no bearing), so a = f1 s + f2 v_LF: a damped double-integrator
tracker of the point (wn = sqrt(f1), zeta = f2/(2 sqrt f1), see guidance defaults).
Velocity alignment then feeds the trajectory's velocity forward, so a zero-error start
on (34) commands zero. In a turn this PD tracker lags (steady error R |s^2/(s^2 + f2 s +
f1)| at s = j w: 9.3 m for R = 150 m, w = 0.1 rad/s with the default gains); passing the
path's acc_ned_mps2 as guidance_command's a_ff_ned_mps2 (not in the paper) removes it.

Three kinds (TOML [trajectory], every key optional):
    kind = "straight"          # (34): docs/design.md reads it as straight and level north from
                               #   B1's initial position at 15 m/s
    kind = "turn"              # straight until turn_start_s, then a constant-rate level
    turn_rate_deg_s = 6.0      #   turn (> 0: to the right, clockwise seen from above)
    turn_start_s = 20.0
    turn_angle_deg = 360.0     #   optional: straight again after turning this much (an
                               #   orbit); without it the turn never ends
    kind = "waypoints"         # piecewise-linear through NED points at constant speed,
    waypoints_ned_m = [[0, 100, -100], [300, 100, -100], [300, 400, -100]]
    turn_radius_m = 100.0      #   corners filleted with arcs of this radius (a fixed
                               #   wing cannot turn in a point); after the last point it
                               #   flies on along the last leg
    speed_mps = 15.0           # all kinds
    course_deg = 0.0           # straight / turn: initial course (0 = north)
    start_ned_m = [0, 100, -100]  # straight / turn; default: the main leader's pos_ned_m
    kind = "autopilot"         # no virtual leader: the main leader's own autopilot flies it
    mission_file = "missions/survey.plan"  # optional: uploaded to it and flown in AUTO
                               #   from t = 0 (swarm.scenario.mission_file; relative to the scenario).
                               #   Its companion publishes state and status and sends no
                               #   setpoint and no mode change (companion.node
                               #   AutopilotLeaderNode); no other key goes with this kind
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from messages.config import ConfigError, Section

KINDS = ("straight", "turn", "waypoints", "autopilot")
AUTOPILOT = "autopilot"


@dataclass(frozen=True)
class VirtualLeaderState:
    """The virtual leader at time_s. acc_ned_mps2 is the path's own acceleration (zero on
    straight pieces, V^2/R towards the centre on arcs): the main leader may feed it forward
    (guidance_command's a_ff_ned_mps2), which removes the ~a/f1 lag of the PD tracker in
    turns; the paper has no such term, so it is optional."""
    time_s: float
    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray
    acc_ned_mps2: np.ndarray


@dataclass(frozen=True)
class StraightLevel:
    """(34): s(t) = start + V t (cos chi, sin chi, 0)."""
    start_ned_m: tuple[float, float, float]
    speed_mps: float = 15.0
    course_rad: float = 0.0

    def at(self, t_s: float) -> VirtualLeaderState:
        u = np.array([math.cos(self.course_rad), math.sin(self.course_rad), 0.0])
        return VirtualLeaderState(t_s, np.array(self.start_ned_m, float) + self.speed_mps * t_s * u,
                                  self.speed_mps * u, np.zeros(3))


@dataclass(frozen=True)
class ConstantRateTurn:
    """Straight and level until turn_start_s, then chi(t) = chi0 + w (t - t_turn), level.

    Position on the circle: p = p_turn + (V/w) (sin chi - sin chi0, cos chi0 - cos chi, 0),
    whose derivative is V (cos chi, sin chi, 0). w > 0 turns right (NED: east of north).
    """
    start_ned_m: tuple[float, float, float]
    speed_mps: float = 15.0
    course_rad: float = 0.0
    turn_rate_rad_s: float = math.radians(6.0)
    turn_start_s: float = 0.0
    turn_angle_rad: float | None = None   # None: the turn never ends

    def at(self, t_s: float) -> VirtualLeaderState:
        straight = StraightLevel(self.start_ned_m, self.speed_mps, self.course_rad)
        if t_s <= self.turn_start_s or self.turn_rate_rad_s == 0.0:
            return straight.at(t_s)
        if self.turn_angle_rad is not None:
            t_end = self.turn_start_s + self.turn_angle_rad / abs(self.turn_rate_rad_s)
            if t_s > t_end:
                end = self._on_circle(t_end)
                return VirtualLeaderState(t_s, end.pos_ned_m + (t_s - t_end) * end.vel_ned_mps,
                                          end.vel_ned_mps, np.zeros(3))
        return self._on_circle(t_s)

    def _on_circle(self, t_s: float) -> VirtualLeaderState:
        straight = StraightLevel(self.start_ned_m, self.speed_mps, self.course_rad)
        p0 = straight.at(self.turn_start_s).pos_ned_m
        c0, w, v = self.course_rad, self.turn_rate_rad_s, self.speed_mps
        dt = t_s - self.turn_start_s
        c = c0 + w * dt
        # The circle above as chord length x chord direction: (V/w)(sin c - sin c0, ...)
        # = V dt sinc(w dt / 2) (cos m, sin m, 0), m = (c + c0) / 2. Same value, but no
        # V/w, which overflows to inf (and inf * 0 = NaN) for a tiny turn rate.
        half, m = 0.5 * w * dt, 0.5 * (c + c0)
        chord = v * dt * (math.sin(half) / half if half != 0.0 else 1.0)
        pos = p0 + chord * np.array([math.cos(m), math.sin(m), 0.0])
        return VirtualLeaderState(t_s, pos, v * np.array([math.cos(c), math.sin(c), 0.0]),
                                  v * w * np.array([-math.sin(c), math.cos(c), 0.0]))


@dataclass(frozen=True)
class _Piece:
    """A line (arc_rad = 0) or an arc, parametrised by arc length from s0."""
    s0: float
    length: float
    start: np.ndarray
    u: np.ndarray                 # unit direction at the start
    n: np.ndarray | None = None   # unit normal towards the arc centre
    radius: float = 0.0

    def at(self, ds: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, unit tangent and curvature vector (1/R towards the centre) at ds."""
        if self.n is None:
            return self.start + ds * self.u, self.u, np.zeros(3)
        phi = ds / self.radius
        pos = self.start + self.radius * (math.sin(phi) * self.u + (1 - math.cos(phi)) * self.n)
        tangent = math.cos(phi) * self.u + math.sin(phi) * self.n
        return pos, tangent, (math.cos(phi) * self.n - math.sin(phi) * self.u) / self.radius


class WaypointPath:
    """Constant speed through NED waypoints, corners filleted with radius turn_radius_m.

    At a corner of turn angle theta between unit legs u1, u2 the arc starts
    T = R tan(theta/2) before the waypoint and ends T after it, in the plane of the legs.
    Before t = 0 and after the last waypoint the path extends along the first / last leg.
    """

    def __init__(self, waypoints_ned_m, speed_mps: float = 15.0, turn_radius_m: float = 100.0):
        wp = np.asarray(waypoints_ned_m, float)
        if wp.ndim != 2 or wp.shape[1] != 3 or wp.shape[0] < 2 or not np.isfinite(wp).all():
            raise ValueError("waypoints: need at least two finite [n, e, d] points")
        if speed_mps <= 0 or turn_radius_m <= 0:
            raise ValueError("speed and turn radius must be > 0")
        legs = np.diff(wp, axis=0)
        lengths = np.linalg.norm(legs, axis=1)
        if not np.isfinite(lengths).all():     # points finite, but a leg past float range
            raise ValueError("waypoints: a leg longer than a float can hold")
        if (lengths < 1e-6).any():
            raise ValueError(f"waypoints: point {int(np.argmin(lengths)) + 1} repeats the one before")
        units = legs / lengths[:, None]
        tangents = [0.0]  # fillet half-length at each waypoint
        for i in range(1, len(wp) - 1):
            cos_t = float(np.clip(units[i - 1] @ units[i], -1.0, 1.0))
            theta = math.acos(cos_t)
            if theta > math.radians(175):
                raise ValueError(f"waypoints: point {i} reverses the path "
                                 f"(turn of {math.degrees(theta):.0f} deg)")
            tangents.append(turn_radius_m * math.tan(theta / 2))
        tangents.append(0.0)
        self.speed_mps = speed_mps
        self.pieces: list[_Piece] = []
        s = 0.0
        for i in range(len(legs)):
            line_len = lengths[i] - tangents[i] - tangents[i + 1]
            if line_len < -1e-9:
                raise ValueError(f"waypoints: leg {i} to {i + 1} is too short for turns of radius "
                                 f"{turn_radius_m} m at both ends")
            start = wp[i] + tangents[i] * units[i]
            self.pieces.append(_Piece(s, max(line_len, 0.0), start, units[i]))
            s += max(line_len, 0.0)
            if i + 1 < len(legs) and tangents[i + 1] > 0.0:
                u1, u2 = units[i], units[i + 1]
                perp = u2 - (u1 @ u2) * u1
                theta = math.acos(float(np.clip(u1 @ u2, -1.0, 1.0)))
                arc = _Piece(s, turn_radius_m * theta, wp[i + 1] - tangents[i + 1] * u1, u1,
                             perp / np.linalg.norm(perp), turn_radius_m)
                self.pieces.append(arc)
                s += arc.length
        self.length_m = s

    def at(self, t_s: float) -> VirtualLeaderState:
        v = self.speed_mps
        s = v * t_s
        first, last = self.pieces[0], self.pieces[-1]
        if s <= 0.0:
            piece, ds = first, s   # extends backwards along the first leg (a line)
        elif s >= self.length_m:
            pos, u, _ = last.at(last.length)
            return VirtualLeaderState(t_s, pos + (s - self.length_m) * u, v * u, np.zeros(3))
        else:
            piece = next(p for p in reversed(self.pieces) if p.s0 <= s)
            ds = s - piece.s0
        pos, u, k = piece.at(ds)
        return VirtualLeaderState(t_s, pos, v * u, v * v * k)


@dataclass(frozen=True)
class AutopilotFlown:
    """kind = "autopilot": no trajectory of ours. The main leader flies whatever its own
    autopilot flies; ``mission_file`` (as written, relative to the scenario; "" for none)
    is what the launcher uploads to it. Has no ``at``: nothing may steer by it."""
    mission_file: str = ""


Trajectory = StraightLevel | ConstantRateTurn | WaypointPath | AutopilotFlown


def load_trajectory(sec: Section, main_start_ned_m) -> Trajectory:
    """From the [trajectory] table (keys in the module docstring); main_start_ned_m is
    the main leader's initial pos_ned_m, the default start."""
    kind = sec.string("kind", "straight", choices=KINDS)
    if kind == AUTOPILOT:
        mission = sec.string("mission_file", "")
        if "mission_file" in sec.table and not mission:
            raise ConfigError(f"{sec.where}.mission_file = '': expected the path of a .plan or "
                              ".waypoints file (relative to the scenario), or no key")
        others = sorted(set(sec.table) - {"kind", "mission_file"})
        if others:
            raise ConfigError(f"{sec.where}: {', '.join(others)}: not with kind = 'autopilot' "
                              "(the leader's autopilot flies its own path and speed; only "
                              "mission_file goes with it)")
        return AutopilotFlown(mission)
    if "mission_file" in sec.table:
        raise ConfigError(f"{sec.where}.mission_file: only with kind = 'autopilot' (kind is "
                          f"{kind!r}: the companion flies that path itself)")
    speed = sec.number("speed_mps", 15.0, positive=True, hi=100.0)
    if kind == "waypoints":
        # Section has no list-of-vectors getter; _raw marks the key read for check_no_unknown.
        raw = sec._raw("waypoints_ned_m", None)
        if not isinstance(raw, list) or len(raw) < 2:
            raise ConfigError(f"{sec.where}.waypoints_ned_m = {raw!r}: expected a list of at least "
                              "two [n, e, d] points")
        pts = [Section({"point": p}, f"{sec.where}.waypoints_ned_m[{i}]").vector("point", 3)
               for i, p in enumerate(raw)]
        radius = sec.number("turn_radius_m", 100.0, positive=True)
        sec.check_no_unknown()
        try:
            return WaypointPath(pts, speed, radius)
        except ValueError as e:
            raise ConfigError(f"{sec.where}.waypoints_ned_m: {e}") from None
    s0 = sec.vector("start_ned_m", 3, list(map(float, main_start_ned_m)))
    start = (float(s0[0]), float(s0[1]), float(s0[2]))
    course = math.radians(sec.number("course_deg", 0.0, lo=-360.0, hi=360.0))
    if kind == "straight":
        sec.check_no_unknown()
        return StraightLevel(start, speed, course)
    rate = math.radians(sec.number("turn_rate_deg_s", 6.0, lo=-90.0, hi=90.0))
    t_turn = sec.number("turn_start_s", 0.0, lo=0.0)
    angle = (math.radians(sec.number("turn_angle_deg", positive=True, hi=3600.0))
             if "turn_angle_deg" in sec.table else None)
    sec.check_no_unknown()
    return ConstantRateTurn(start, speed, course, rate, t_turn, angle)
