"""A fixed wing's landing as ArduPlane and PX4 fly it: the approach on the firmware's
glide slope, the flare, the touchdown, the rollout and a touchdown too hard for the gear
(docs/sitl.md, "Landing"; docs/references.md, "Landing").

Pure: ``Landing`` holds one landing's stage and answers, once a guidance update, with
the longitudinal demand (``Demand``: a height and climb-rate demand, an airspeed, how
far the throttle is closed, pitch limits); sitl.mission_exec flies it with the lateral
guidance it flies every line and circle with, and ``longitudinal_accel`` turns it into
the vertical and along-track accelerations of the BTT path. ``watch`` runs every physics
step and sees the touchdown. Positions are the plant's NED frame, altitudes AMSL.

ArduPlane (AP_Landing_Slope.cpp, AP_TECS, is_flying.cpp):
- NAV_LAND is flown from the previous waypoint along the line to the land point and on
  past it. The altitude target runs linearly from the previous waypoint's altitude to an
  aim line: the point ``flare_distance`` short of the land point and ``aim_height``
  above it, projected 500 m on at the reported slope (``arduplane_glide_slope``).
- The approach stage starts once lined up (course within 10 deg, cross-track < 5 m) or
  past half the leg; the flare starts on approach below LAND_FLARE_ALT, or below
  LAND_FLARE_SEC times the sink rate past half the leg, or past the land point. The
  flare (AP_TECS, flaring) closes the throttle (the slope's FINAL stage suppresses it)
  and flies a sink rate blended linearly with height from the one at the flare's
  start to TECS_LAND_SINK at TECS_FLARE_HGT (held below it), the pitch at most
  TECS_LAND_PMAX and at least a floor moved with height from the approach's
  (PTCH_LIM_MIN_DEG) to LAND_PITCH_DEG at the ground; the approach flies
  TECS_LAND_ARSPD (< 0: cruise) with the height time constant TECS_LAND_TCONST.
  NAV_LAND never completes.
- Its words: "Landing approach start at ...m", "Landing glide slope ... degrees",
  "Flare ...m sink=... speed=... dist=...", after the disarm "Distance from LAND
  point=...m"; a crash near the land point "Hard Landing Detected - no action taken"
  (CRASH_DETECT 0, the default), MAV_SEVERITY_CRITICAL.
PX4 (FixedwingPositionControl control_auto_landing_straight / _circular):
- The glide slope runs from the previous waypoint (the approach entrance) to the land
  point, at most FW_LND_ANG: a steeper one is flattened about the land point (the
  vehicle, above it at the entrance, descends onto it); above the slope the altitude
  demand is the slope's, below it the current altitude (PX4 never climbs to the
  slope). Approach airspeed FW_LND_AIRSPD (<= 0: FW_AIRSPD_MIN).
- Land mode (MAVSDK action.land(): MAV_CMD_NAV_LAND) circles where it was entered at
  NAV_LOITER_RAD, sinking at FW_LND_AIRSPD sin(FW_LND_ANG) (the corkscrew).
- The flare starts below max(FW_LND_FL_TIME x sink rate, FW_LND_FLALT): the climb-rate
  demand, pitch limits (FW_LND_FL_PMIN, FW_LND_FL_PMAX) and throttle (to idle) are
  blended in over FW_LND_FL_TIME by the square root of the elapsed fraction, from what
  the approach had to -FW_LND_FL_SINK. "Landing, flaring", then commander's "Landing
  detected".

The ground is the SITL's own fact: a touchdown sinking faster than the gear's limit
(GEAR_SINK_LIMIT_MPS) is a crash, reported (``crashed``, a STATUSTEXT at
MAV_SEVERITY_EMERGENCY, HEARTBEAT MAV_STATE_EMERGENCY), never a silent bounce.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from sitl import navigation as nav

PX4, ARDUPILOT = "px4", "ardupilot"

# The gear's limit descent velocity: 14 CFR 23.473(d) (and CS-23.473) make a light
# aircraft's gear take V = 4.4 (W/S)^(1/4) ft/s (W/S in lb/ft^2), at least 7 ft/s and at
# most 10 ft/s. The paper MAV's 0.445 kg on 0.089 m^2 is 1.0 lb/ft^2: 4.4 ft/s, so 7 ft/s.
GEAR_SINK_LIMIT_MPS = 7.0 * 0.3048
ARDUPLANE_LAND_PROJECTION_M = 500.0     # the aim line's point past the land point
ARDUPLANE_L1_AHEAD_M = 200.0            # the line flown runs this far past the vehicle
ARDUPLANE_HARD_LANDING_M = 75.0         # a crash this near the land point: a hard landing
PITCH_TAU_S = 0.5                       # the pitch loop the limits act through (autopilot.toml)

# The firmware's parameters, names and defaults: (default, min, max).
ARDUPLANE_LANDING_PARAMS: dict[str, tuple[float, float, float]] = {
    "LAND_FLARE_ALT": (3.0, 0.0, 30.0),          # m above the land point
    "LAND_FLARE_SEC": (2.0, 0.0, 10.0),          # s to the ground at the sink rate
    "LAND_PITCH_DEG": (0.0, -20.0, 20.0),        # deg, the flare's least pitch
    "TECS_LAND_SINK": (0.25, 0.0, 2.0),          # m/s in the flare
    "TECS_LAND_ARSPD": (-1.0, -1.0, 127.0),      # m/s on approach, < 0: cruise
    "TECS_LAND_TCONST": (2.0, 1.0, 5.0),         # s, the height time constant landing
    "TECS_FLARE_HGT": (1.0, 0.0, 15.0),          # m: TECS_LAND_SINK reached, held below
    "TECS_LAND_PMAX": (10.0, -5.0, 40.0),        # deg, the flare's most pitch; 0: normal
    "RTL_AUTOLAND": (0.0, 0.0, 2.0),             # 1: home, then DO_LAND_START; 2: at once
}
PX4_LANDING_PARAMS: dict[str, tuple[float, float, float]] = {
    "FW_LND_ANG": (5.0, 1.0, 15.0),              # deg, the steepest glide slope
    "FW_LND_FLALT": (0.5, 0.0, 25.0),            # m, the least flare height
    "FW_LND_FL_TIME": (1.0, 0.1, 5.0),           # s: flare height = this x sink rate
    "FW_LND_FL_SINK": (0.25, 0.0, 2.0),          # m/s in the flare
    "FW_LND_FL_PMIN": (2.5, -5.0, 15.0),         # deg
    "FW_LND_FL_PMAX": (15.0, 0.0, 45.0),         # deg
    "FW_LND_AIRSPD": (-1.0, -1.0, 40.0),         # m/s, <= 0: FW_AIRSPD_MIN
}

APPROACH, FLARE, ROLLOUT = "approach", "flare", "rollout"


# --- the laws, as pure functions -------------------------------------------------------
@dataclass(frozen=True)
class Slope:
    """ArduPlane's glide slope (type_slope_setup_landing_glide_slope)."""
    slope: float              # reported: (sink height - aim height) / leg length
    aim_height_m: float
    flare_distance_m: float
    aim_alt_m: float          # AMSL of the aim line's point 500 m past the aim point
    aim_along_m: float        # that point's distance along the leg from its start


def arduplane_glide_slope(prev_alt_m: float, land_alt_m: float, leg_m: float,
                          groundspeed_mps: float, flare_sec: float, flare_alt_m: float,
                          land_sink_mps: float) -> Slope:
    """The aim point and the slope: the sink rate the leg needs at this ground speed,
    the height that many LAND_FLARE_SEC above the ground (within 2 LAND_FLARE_ALT), and
    the flare's distance at TECS_LAND_SINK (no more than half the leg)."""
    leg = max(leg_m, 1.0)
    sink_height = prev_alt_m - land_alt_m
    gs = max(groundspeed_mps, 0.5)
    sink_rate = sink_height / max(leg / gs, 0.5)
    aim = flare_sec * sink_rate
    if aim <= 0.0:
        aim = flare_alt_m
    if flare_alt_m > 0.0 and aim > 2.0 * flare_alt_m:
        aim = 2.0 * flare_alt_m
    slope = (sink_height - aim) / leg
    flare_time = aim / land_sink_mps if land_sink_mps > 0.0 else 0.0
    flare_distance = min(gs * flare_time, leg / 2.0)
    along = leg - flare_distance + ARDUPLANE_LAND_PROJECTION_M
    return Slope(slope, aim, flare_distance,
                 land_alt_m + aim - slope * ARDUPLANE_LAND_PROJECTION_M, along)


def arduplane_target_alt(prev_alt_m: float, s: Slope, along_m: float) -> float:
    """The approach's altitude target ``along_m`` along the leg: linear from the
    previous waypoint's altitude to the aim line's far point, within the two."""
    p = min(max(along_m / s.aim_along_m, 0.0), 1.0)
    target = prev_alt_m + (s.aim_alt_m - prev_alt_m) * p
    return min(max(target, min(s.aim_alt_m, prev_alt_m)), max(s.aim_alt_m, prev_alt_m))


def arduplane_flare_due(on_approach: bool, height_m: float, sink_mps: float,
                        wp_proportion: float, flare_alt_m: float, flare_sec: float) -> bool:
    """type_slope_verify_land's flare conditions (no rangefinder)."""
    below_alt = height_m <= flare_alt_m
    below_sec = flare_sec > 0.0 and height_m <= sink_mps * flare_sec
    return ((on_approach and below_alt) or (on_approach and below_sec and wp_proportion > 0.5)
            or wp_proportion >= 1.0)


def arduplane_flare_progress(h0_m: float, height_m: float, holdoff_m: float) -> float:
    """How far into the flare by height, 0 at its start (height ``h0_m``) .. 1 at
    TECS_FLARE_HGT (``holdoff_m``) and below: AP_TECS's sink-rate blend."""
    if h0_m <= holdoff_m:
        return 1.0
    return min(max((h0_m - height_m) / (h0_m - holdoff_m), 0.0), 1.0)


def arduplane_flare_pitch_min_deg(h0_m: float, height_m: float, holdoff_m: float,
                                  entry_min_deg: float, land_pitch_deg: float) -> float:
    """The flare's pitch floor, moved from the approach's to LAND_PITCH_DEG in
    proportion to the height lost of the flare's start height (AP_TECS)."""
    p = min(max((h0_m - height_m) / h0_m, 0.0), 1.0) if h0_m > holdoff_m else 1.0
    return (1.0 - p) * entry_min_deg + p * land_pitch_deg


def px4_glide_slope(entrance_rel_alt_m: float, entrance_m: float, max_angle_deg: float
                    ) -> tuple[float, float]:
    """(slope, approach length): the entrance's own slope, or FW_LND_ANG's with the
    entrance pushed back to where that slope meets its height (initializeAutoLanding)."""
    rel = max(entrance_rel_alt_m, 1e-6)
    length = max(entrance_m, 1e-6)
    max_slope = math.tan(math.radians(max_angle_deg))
    if rel / length > max_slope:
        length = rel / max_slope
    return rel / length, length


def px4_target_alt(land_alt_m: float, entrance_rel_alt_m: float, slope: float,
                   to_touchdown_m: float, alt_m: float) -> float:
    """Above the slope its altitude (never above the entrance), below it the current
    altitude: PX4 descends to the slope and never climbs to it."""
    on_slope = land_alt_m + min(to_touchdown_m * slope, entrance_rel_alt_m)
    return on_slope if alt_m > on_slope else alt_m


def px4_flare_height_m(fl_time_s: float, sink_mps: float, flalt_m: float) -> float:
    return max(fl_time_s * sink_mps, flalt_m)


def px4_flare_blend(since_s: float, fl_time_s: float) -> float:
    """The flare's blend weight: the square root of the elapsed part of FW_LND_FL_TIME."""
    return math.sqrt(min(max(since_s / fl_time_s, 0.0), 1.0))


def is_crash(touchdown_sink_mps: float, limit_mps: float = GEAR_SINK_LIMIT_MPS) -> bool:
    return touchdown_sink_mps > limit_mps


@dataclass(frozen=True)
class Demand:
    """What the longitudinal loops fly: the height ``alt_m`` with the climb-rate feed
    forward ``climb_ff_mps`` through ``time_const_s``, the airspeed, the throttle
    closed by ``throttle_off`` (0 open .. 1 closed), and pitch limits (rad)."""
    alt_m: float
    climb_ff_mps: float
    speed_mps: float
    time_const_s: float
    throttle_off: float = 0.0
    pitch_min_rad: float = -math.pi / 2
    pitch_max_rad: float = math.pi / 2
    hold_down: bool = False     # on the wheels: the most downward demand the loops take


def longitudinal_accel(d: Demand, alt_m: float, climb_mps: float, airspeed_mps: float,
                       pitch_rad: float, sh: nav.SpeedHeight) -> tuple[float, float]:
    """(up, along) accelerations for ``d``: the TECS height law of every navigation mode
    (sitl.navigation.vertical_accel) with the demand's time constant and feed forward,
    the pitch kept within its limits through the pitch loop (the flight path follows
    the pitch: gamma_dot = V (theta_c - theta) / tau), the throttle closed by blending
    the along-track demand towards the largest deceleration (thrust clips at zero)."""
    along = nav.along_accel(airspeed_mps, d.speed_mps, sh)
    along = (1.0 - d.throttle_off) * along - d.throttle_off * sh.accel_max_mps2
    if d.hold_down:
        return -sh.accel_max_mps2, along
    law = nav.SpeedHeight(sh.climb_max_mps, sh.sink_max_mps, d.time_const_s, sh.accel_max_mps2)
    up = nav.vertical_accel(alt_m, climb_mps, d.alt_m + d.climb_ff_mps * d.time_const_s, law)
    v = max(airspeed_mps, 1.0)
    if pitch_rad < d.pitch_min_rad:
        up = max(up, v * (d.pitch_min_rad - pitch_rad) / PITCH_TAU_S)
    elif pitch_rad > d.pitch_max_rad:
        up = min(up, v * (d.pitch_max_rad - pitch_rad) / PITCH_TAU_S)
    return up, along


# --- one landing ------------------------------------------------------------------------
@dataclass
class Leg:
    """Where the landing goes: the line from ``a`` (the previous waypoint, or where the
    landing began) to the land point ``b``, or (PX4 Land mode) the circle about ``b``."""
    a: tuple[float, float]
    b: tuple[float, float]
    prev_alt_m: float
    land_alt_m: float
    circle_radius_m: float = 0.0          # > 0: the corkscrew about b
    direction: int = 1

    @property
    def length_m(self) -> float:
        return math.hypot(self.b[0] - self.a[0], self.b[1] - self.a[1])

    def unit(self) -> tuple[float, float]:
        n = max(self.length_m, 1e-9)
        return ((self.b[0] - self.a[0]) / n, (self.b[1] - self.a[1]) / n)

    def along_m(self, pos) -> float:
        u = self.unit()
        return (pos[0] - self.a[0]) * u[0] + (pos[1] - self.a[1]) * u[1]

    def ahead(self, pos, metres: float) -> tuple[float, float]:
        """The point on the line ``metres`` past the vehicle's along-track position."""
        u, s = self.unit(), self.along_m(pos) + metres
        return (self.a[0] + u[0] * s, self.a[1] + u[1] * s)


@dataclass
class Landing:
    """One landing. ``p(name)`` reads the firmware's parameters (the navigator's);
    ``cruise_mps`` and ``airspeed_min_mps`` are its cruise and least airspeed."""
    firmware: str
    leg: Leg
    p: Callable[[str], float]
    cruise_mps: float
    airspeed_min_mps: float
    stage: str = APPROACH
    texts: list[str] = field(default_factory=list)
    critical: list[str] = field(default_factory=list)     # MAV_SEVERITY_CRITICAL
    emergency: list[str] = field(default_factory=list)    # MAV_SEVERITY_EMERGENCY
    crashed: bool = False
    touchdown_ne: tuple[float, float] | None = None
    touchdown_sink_mps: float | None = None
    _ap_stage_approach: bool = False
    _slope: Slope | None = None
    _px4: tuple[float, float] | None = None   # (slope, approach length)
    _flare_s: float = 0.0
    _flare_climb_mps: float = 0.0
    _flare_h0_m: float = 0.0
    _last_sink_mps: float = 0.0
    _last_ne: tuple[float, float] = (0.0, 0.0)
    _stats_due: bool = False

    @property
    def ardupilot(self) -> bool:
        return self.firmware == ARDUPILOT

    @property
    def in_progress(self) -> bool:
        """Approaching or flaring: EXTENDED_SYS_STATE says LANDING."""
        return self.stage in (APPROACH, FLARE)

    def begin(self, rel_alt_m: float, groundspeed_mps: float) -> None:
        """The firmware's first words, and ArduPlane's slope at this ground speed."""
        if self.ardupilot:
            self.texts.append(f"Landing approach start at {rel_alt_m:.1f}m")
            self._slope = self._arduplane_slope(groundspeed_mps)
            self.texts.append(f"Landing glide slope {math.degrees(math.atan(self._slope.slope)):.1f}"
                              " degrees")
        elif self.leg.circle_radius_m <= 0.0:
            self._px4 = px4_glide_slope(self.leg.prev_alt_m - self.leg.land_alt_m,
                                        self.leg.length_m, self.p("FW_LND_ANG"))

    def _arduplane_slope(self, gs: float) -> Slope:
        p = self.p
        return arduplane_glide_slope(self.leg.prev_alt_m, self.leg.land_alt_m, self.leg.length_m,
                                     gs, p("LAND_FLARE_SEC"), p("LAND_FLARE_ALT"),
                                     p("TECS_LAND_SINK"))

    def demand(self, now_s: float, pos, vel, alt_m: float, course_err_rad: float,
               xtrack_m: float) -> Demand:
        """The longitudinal demand now (a guidance update)."""
        gs = math.hypot(vel[0], vel[1])
        sink = vel[2]
        height = alt_m - self.leg.land_alt_m
        if self.stage != APPROACH:
            return self._flare_demand(now_s, alt_m)
        if self.ardupilot:
            return self._arduplane_approach(now_s, pos, gs, sink, height, alt_m, course_err_rad,
                                            xtrack_m)
        return self._px4_approach(now_s, pos, gs, sink, height, alt_m)

    def _arduplane_approach(self, now_s, pos, gs, sink, height, alt_m, course_err, xtrack):
        p, leg = self.p, self.leg
        # The ground speed changes the aim point; the firmware works it out afresh.
        self._slope = s = self._arduplane_slope(gs)
        along = leg.along_m(pos)
        prop = along / max(leg.length_m, 1.0)
        lined_up = abs(math.degrees(course_err)) < 10.0
        if not self._ap_stage_approach and ((prop >= 0 and lined_up and abs(xtrack) < 5.0)
                                            or (prop > 0.15 and lined_up and alt_m < leg.prev_alt_m)
                                            or prop > 0.5):
            self._ap_stage_approach = True
        if arduplane_flare_due(self._ap_stage_approach, height, sink, prop, p("LAND_FLARE_ALT"),
                               p("LAND_FLARE_SEC")):
            dist = math.hypot(leg.b[0] - pos[0], leg.b[1] - pos[1])
            self.texts.append(f"Flare {height:.1f}m sink={sink:.2f} speed={gs:.1f} dist={dist:.1f}")
            return self._start_flare(now_s, -sink, alt_m)
        target = arduplane_target_alt(leg.prev_alt_m, s, along)
        # The target moves down the slope at the ground speed: TECS feeds its rate forward.
        rate = -(leg.prev_alt_m - s.aim_alt_m) / s.aim_along_m * gs if target > s.aim_alt_m else 0.0
        land_speed = p("TECS_LAND_ARSPD")
        speed = land_speed if land_speed >= 0 and self._ap_stage_approach else self.cruise_mps
        return Demand(target, rate, min(speed, self.cruise_mps), p("TECS_LAND_TCONST"))

    def _px4_approach(self, now_s, pos, gs, sink, height, alt_m):
        p, leg = self.p, self.leg
        if height < px4_flare_height_m(p("FW_LND_FL_TIME"), sink, p("FW_LND_FLALT")):
            self.texts.append("Landing, flaring")
            return self._start_flare(now_s, -sink, alt_m)
        speed = self._px4_land_speed()
        if leg.circle_radius_m > 0.0:     # the corkscrew: a sink rate, no height target
            rate = -speed * math.sin(math.radians(p("FW_LND_ANG")))
            return Demand(alt_m, rate, speed, self._px4_tc())
        assert self._px4 is not None
        slope = self._px4[0]
        entrance = leg.prev_alt_m - leg.land_alt_m
        to_touchdown = leg.length_m - leg.along_m(pos)
        target = px4_target_alt(leg.land_alt_m, entrance, slope, to_touchdown, alt_m)
        # On the slope the target moves down it at the ground speed: fed forward.
        rate = -gs * slope if target < alt_m and to_touchdown * slope < entrance else 0.0
        return Demand(target, rate, speed, self._px4_tc())

    def _px4_land_speed(self) -> float:
        s = self.p("FW_LND_AIRSPD")
        return s if s > 0.0 else self.airspeed_min_mps

    def _px4_tc(self) -> float:
        return self.p("FW_T_ALT_TC")

    def _start_flare(self, now_s: float, climb_mps: float, alt_m: float) -> Demand:
        self.stage, self._flare_s, self._flare_climb_mps = FLARE, now_s, climb_mps
        self._flare_h0_m = alt_m - self.leg.land_alt_m
        return self._flare_demand(now_s, alt_m)

    def _flare_demand(self, now_s: float, alt_m: float) -> Demand:
        """The flare: a sink rate, the throttle closed; once down, the rollout: the
        throttle closed, the nose held down so the wing does not lift it off again (the
        plant's contact has no nose-gear moment to do it)."""
        p, since = self.p, now_s - self._flare_s
        if self.stage == ROLLOUT:
            return Demand(alt_m, 0.0, 0.0, 1.0, 1.0, hold_down=True)
        if self.ardupilot:
            h0, height, holdoff = self._flare_h0_m, alt_m - self.leg.land_alt_m, p("TECS_FLARE_HGT")
            w = arduplane_flare_progress(h0, height, holdoff)
            rate = (1.0 - w) * self._flare_climb_mps - w * p("TECS_LAND_SINK")
            land_speed = p("TECS_LAND_ARSPD")
            speed = land_speed if land_speed >= 0 else self.cruise_mps
            pmin = arduplane_flare_pitch_min_deg(h0, height, holdoff, p("PTCH_LIM_MIN_DEG"),
                                                 p("LAND_PITCH_DEG"))
            pmax = p("TECS_LAND_PMAX") or p("PTCH_LIM_MAX_DEG")
            return Demand(alt_m, rate, min(speed, self.cruise_mps), p("TECS_LAND_TCONST"), 1.0,
                          math.radians(pmin), math.radians(max(pmax, pmin)))
        w = px4_flare_blend(since, p("FW_LND_FL_TIME"))
        rate = (1.0 - w) * self._flare_climb_mps - w * p("FW_LND_FL_SINK")
        pmin = w * math.radians(p("FW_LND_FL_PMIN")) + (1 - w) * math.radians(p("FW_P_LIM_MIN"))
        pmax = w * math.radians(p("FW_LND_FL_PMAX")) + (1 - w) * math.radians(p("FW_P_LIM_MAX"))
        return Demand(alt_m, rate, self._px4_land_speed(), self._px4_tc(), w, pmin, pmax)

    def watch(self, on_ground: bool, pos, sink_mps: float, armed: bool) -> None:
        """Every physics step: the touchdown (the first step in contact: its sink rate is
        the last one seen in the air), and ArduPlane's statistics once disarmed."""
        if self.touchdown_ne is None:
            if not on_ground:
                self._last_sink_mps, self._last_ne = sink_mps, (pos[0], pos[1])
                return
            self.touchdown_ne, self.touchdown_sink_mps = self._last_ne, self._last_sink_mps
            self.stage = ROLLOUT
            self._stats_due = self.ardupilot
            if is_crash(self._last_sink_mps):
                self._crash(pos)
            elif not self.ardupilot:
                self.texts.append("Landing detected")
            return
        if self._stats_due and not armed:
            self._stats_due = False
            d = math.hypot(pos[0] - self.leg.b[0], pos[1] - self.leg.b[1])
            self.texts.append(f"Distance from LAND point={d:.2f}m")

    def _crash(self, pos) -> None:
        self.crashed = True
        sink = self._last_sink_mps
        self.emergency.append(f"Crash: touchdown {sink:.1f} m/s, gear limit "
                              f"{GEAR_SINK_LIMIT_MPS:.1f} m/s")
        if self.ardupilot:
            near = math.hypot(pos[0] - self.leg.b[0], pos[1] - self.leg.b[1]) \
                < ARDUPLANE_HARD_LANDING_M
            if near:
                self.critical.append("Hard Landing Detected - no action taken")
            else:
                self.emergency.append("Crash Detected - no action taken")
