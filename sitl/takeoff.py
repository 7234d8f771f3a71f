"""A fixed-wing takeoff as ArduPlane and PX4 fly one (docs/sitl.md, "Takeoff";
docs/references.md, "Takeoff"): wait for the launch, roll on the runway, rotate, climb
out at a pitch floor, level off, hand over.

Pure: ``Takeoff.update(now_s, pos_ned, vel_ned, airspeed, alt_amsl, roll, pitch,
armed, on_ground)`` returns the attitude setpoint flown (roll rad, pitch rad, throttle
0..1: both firmwares fly a takeoff as attitude and throttle, not as a path), and queues
the STATUSTEXT lines the firmware sends (``texts``). sitl.vehicle_logic owns one while
a takeoff runs (TAKEOFF mode / PX4 Takeoff, or a NAV_TAKEOFF item started on the
ground) and hands over when ``done``.

The phases, each firmware's rule for leaving it:
- WAIT: armed, throttle held at idle. ArduPlane (auto_takeoff_check): with
  TKOFF_THR_MINACC > 0 the speed along the heading must rise faster than that, then
  TKOFF_THR_DELAY (0.1 s units) pass with the attitude sane (pitch -30..45 deg, roll
  within 30) and the ground speed above TKOFF_THR_MINSPD; with TKOFF_THR_MINACC 0 only
  the delay. PX4 (LaunchDetector): with FW_LAUN_DETCN_ON the acceleration must stay
  above FW_LAUN_AC_THLD for FW_LAUN_AC_T, then FW_LAUN_MOT_DEL; a runway takeoff
  (RWTO_TKOFF) or no detection starts at once.
- ROLL (on the runway): wings level, the ground pitch held (TKOFF_GND_PITCH;
  RWTO_PSP), the throttle at the takeoff maximum (PX4 ramps it in over RWTO_RAMP_TIME),
  until the airspeed reaches TKOFF_ROTATE_SPD (0: no roll phase) or RWTO_ROT_AIRSPD
  (<= 0: 0.9 of the takeoff airspeed, FW_TKO_AIRSPD, itself FW_AIRSPD_MIN if unset).
- CLIMB: the pitch holds the takeoff airspeed but never drops below the takeoff pitch
  (the NAV_TAKEOFF item's param1, 4 deg if unset, or TKOFF_LVL_PITCH in TAKEOFF mode;
  PX4's FW_TKO_PITCH_MIN, ramped in from RWTO_PSP over RWTO_ROT_TIME) nor rises above
  the pitch limit. ArduPlane's throttle stays at TKOFF_THR_MAX (0: THR_MAX) and the
  floor is levelled off within TKOFF_PLIM_SEC of the target; PX4's TECS cuts the
  throttle back once the climb passes FW_T_CLMB_MAX. The roll follows the takeoff
  course (the line from the start along the heading, or to the item's position on
  PX4) within a limit near the ground: ArduPlane's LEVEL_ROLL_LIMIT up to TKOFF_LVL_ALT,
  widening to the roll limit by min(3 TKOFF_LVL_ALT, TKOFF_ALT); PX4's wing-tip
  clearance (FW_WING_SPAN, FW_WING_HEIGHT).
- DONE: ArduPlane's NAV_TAKEOFF above its altitude ("Takeoff complete at ..."), TAKEOFF
  mode within 2 m of TKOFF_ALT or TKOFF_DIST from the start; PX4 past the clearance
  altitude.
"""
from __future__ import annotations

import math

from sitl import navigation as nav

WAIT, ROLL, CLIMB, DONE = "wait", "roll", "climb", "done"

# The firmware's names and defaults: (default, min, max).
ARDUPLANE_TAKEOFF_PARAMS: dict[str, tuple[float, float, float]] = {
    "TKOFF_ALT": (50.0, 0.0, 200.0),          # m above the start, TAKEOFF mode
    "TKOFF_DIST": (200.0, 0.0, 500.0),        # m along the course to the loiter point
    "TKOFF_LVL_ALT": (10.0, 0.0, 50.0),       # m: wings held level below it
    "TKOFF_LVL_PITCH": (15.0, 0.0, 30.0),     # deg, TAKEOFF mode's pitch floor
    "TKOFF_GND_PITCH": (5.0, -5.0, 10.0),     # deg, on the runway before rotation
    "TKOFF_ROTATE_SPD": (0.0, 0.0, 30.0),     # m/s airspeed, 0: no ground roll phase
    "TKOFF_THR_MINACC": (0.0, 0.0, 30.0),     # m/s^2, 0: no launch acceleration needed
    "TKOFF_THR_DELAY": (2.0, 0.0, 127.0),     # 0.1 s after the trigger
    "TKOFF_THR_MINSPD": (0.0, 0.0, 30.0),     # m/s ground speed at the trigger
    "TKOFF_THR_MAX": (0.0, 0.0, 100.0),       # %, 0: THR_MAX
    "TKOFF_PLIM_SEC": (2.0, 0.0, 10.0),       # s before the target the floor levels off
    "LEVEL_ROLL_LIMIT": (5.0, 0.0, 45.0),     # deg
    "THR_MAX": (100.0, 0.0, 100.0),           # %
}
PX4_TAKEOFF_PARAMS: dict[str, tuple[float, float, float]] = {
    "MIS_TAKEOFF_ALT": (2.5, 0.0, 80.0),      # m above home, Takeoff's default and floor
    "FW_TKO_PITCH_MIN": (10.0, 0.0, 45.0),    # deg
    "FW_TKO_AIRSPD": (-1.0, -1.0, 40.0),      # m/s, <= 0: FW_AIRSPD_MIN
    "FW_THR_MAX": (1.0, 0.0, 1.0),
    "FW_THR_IDLE": (0.0, 0.0, 0.4),
    "FW_LAUN_DETCN_ON": (0.0, 0.0, 1.0),
    "FW_LAUN_AC_THLD": (30.0, 0.0, 200.0),    # m/s^2
    "FW_LAUN_AC_T": (0.05, 0.0, 5.0),         # s
    "FW_LAUN_MOT_DEL": (0.0, 0.0, 10.0),      # s
    "RWTO_TKOFF": (0.0, 0.0, 1.0),
    "RWTO_MAX_THR": (1.0, 0.0, 1.0),
    "RWTO_PSP": (0.0, -10.0, 20.0),           # deg
    "RWTO_RAMP_TIME": (2.0, 1.0, 15.0),       # s
    "RWTO_ROT_AIRSPD": (-1.0, -1.0, 40.0),    # m/s, <= 0: 0.9 FW_TKO_AIRSPD
    "RWTO_ROT_TIME": (1.0, 0.1, 10.0),        # s
    "FW_WING_SPAN": (3.0, 0.1, 100.0),        # m
    "FW_WING_HEIGHT": (0.5, 0.0, 100.0),      # m
}

# ArduPlane: TAKEOFF mode ends this far below TKOFF_ALT (ModeTakeoff::update).
TAKEOFF_MODE_ALT_MARGIN_M = 2.0
# The level-off starts only this high above the start (get_takeoff_pitch_min_cd).
LEVEL_OFF_MIN_ALT_M = 10.0
# Our speed-on-pitch and climb-on-throttle loops (TECS's roles in a takeoff): rad/s of
# pitch per m/s of airspeed error, and throttle per m/s of excess climb.
PITCH_SPEED_GAIN = 0.03
THROTTLE_CLIMB_GAIN = 0.25
G = nav.G


def arduplane_pitch_floor_deg(item_pitch_deg: float) -> float:
    """NAV_TAKEOFF's param1 as ArduPlane reads it (do_takeoff): whole degrees, 4 if <= 0."""
    deg = int(item_pitch_deg) if math.isfinite(item_pitch_deg) else 0
    return float(deg) if deg > 0 else 4.0


def roll_limit_arduplane_deg(height_m: float, lvl_alt_m: float, tkoff_alt_m: float,
                             level_limit_deg: float, roll_limit_deg: float) -> float:
    """takeoff_calc_roll: LEVEL_ROLL_LIMIT up to TKOFF_LVL_ALT, the full limit from
    min(3 TKOFF_LVL_ALT, TKOFF_ALT), linear between."""
    lo, hi = max(lvl_alt_m, 0.0), min(3.0 * lvl_alt_m, tkoff_alt_m)
    if height_m <= lo:
        return level_limit_deg
    if height_m >= hi:
        return roll_limit_deg
    return level_limit_deg + (roll_limit_deg - level_limit_deg) * (height_m - lo) / (hi - lo)


def roll_limit_wingtip_deg(height_m: float, span_m: float, wing_height_m: float,
                           roll_limit_deg: float) -> float:
    """The bank at which the lower wing tip touches the ground (PX4's near-ground roll
    constraint): sin(phi) = (height + wing height) / (span / 2)."""
    s = (max(height_m, 0.0) + wing_height_m) / (0.5 * span_m)
    return min(math.degrees(math.asin(min(max(s, 0.0), 1.0))), roll_limit_deg)


class Takeoff:
    """One takeoff. ``start_ne`` (plant frame, m) and ``course_rad`` give the takeoff
    line; ``ground_alt_m`` the start's altitude and ``target_alt_m`` the one to reach
    (AMSL); ``pitch_floor_deg`` the pitch floor; ``mode_takeoff``: ArduPlane's TAKEOFF
    mode (its own end test and loiter point) rather than a NAV_TAKEOFF item; ``toward_ne``
    a PX4 item's position the course points at. ``params`` maps names to values (the
    vehicle's ParamTable ``nav``), the defaults above where absent; ``nav_p`` gives the
    navigation parameters the climb-out shares (sitl.mission_exec.Navigator.p). ``seq``:
    the NAV_TAKEOFF item flown, None in a takeoff mode."""

    def __init__(self, firmware: str, params: dict, nav_p, start_ne, course_rad: float,
                 ground_alt_m: float, target_alt_m: float, pitch_floor_deg: float,
                 mode_takeoff: bool = False, toward_ne=None, seq: int | None = None):
        self.ardupilot = firmware == "ardupilot"
        self.params, self.nav_p, self.seq = params, nav_p, seq
        self.start_ne = (float(start_ne[0]), float(start_ne[1]))
        if toward_ne is not None and math.hypot(toward_ne[0] - start_ne[0],
                                                toward_ne[1] - start_ne[1]) > 1.0:
            course_rad = math.atan2(toward_ne[1] - start_ne[1], toward_ne[0] - start_ne[0])
        self.course_rad = float(course_rad)
        self.ground_alt_m, self.target_alt_m = float(ground_alt_m), float(target_alt_m)
        self.pitch_floor_deg = float(pitch_floor_deg)
        self.mode_takeoff = mode_takeoff
        self.phase = WAIT
        self.texts: list[str] = []
        self.reset_integrators = True        # once at the start: the ground wound them up
        self._last_s: float | None = None
        self._last_speed = 0.0
        self._trigger_s: float | None = None  # ArduPlane's launch timer / PX4's motor delay
        self._accel_s = 0.0                   # PX4: time above the launch threshold
        self._phase_s = 0.0                   # when the current phase began
        self._pitch_dem: float | None = None
        self._level_off_m: float | None = None
        self._announced = False

    # -- parameters ----------------------------------------------------------------------
    def p(self, name: str) -> float:
        table = ARDUPLANE_TAKEOFF_PARAMS if self.ardupilot else PX4_TAKEOFF_PARAMS
        if name not in table:
            return float(self.nav_p(name))
        return float(self.params.get(name, table[name][0]))

    @property
    def takeoff_airspeed(self) -> float:
        if self.ardupilot:
            return self.p("AIRSPEED_CRUISE")
        tko = self.p("FW_TKO_AIRSPD")
        return tko if tko > 0 else self.p("FW_AIRSPD_MIN")

    @property
    def rotate_airspeed(self) -> float:
        """Where the ground roll ends (0: no roll phase)."""
        if self.ardupilot:
            return self.p("TKOFF_ROTATE_SPD")
        if self.p("RWTO_TKOFF") < 0.5:
            return 0.0
        rot = self.p("RWTO_ROT_AIRSPD")
        return min(rot, self.takeoff_airspeed) if rot > 0 else 0.9 * self.takeoff_airspeed

    @property
    def throttle_max(self) -> float:
        if self.ardupilot:
            pct = self.p("TKOFF_THR_MAX")
            return (pct if pct > 0 else self.p("THR_MAX")) / 100.0
        return self.p("RWTO_MAX_THR") if self.p("RWTO_TKOFF") >= 0.5 else self.p("FW_THR_MAX")

    @property
    def idle(self) -> float:
        return 0.0 if self.ardupilot else self.p("FW_THR_IDLE")

    @property
    def done(self) -> bool:
        return self.phase == DONE

    def loiter_point(self) -> tuple[float, float]:
        """Where ArduPlane's TAKEOFF mode loiters afterwards: TKOFF_DIST along the course
        from the start; PX4's Hold circles the start."""
        if not self.ardupilot:
            return self.start_ne
        d = self.p("TKOFF_DIST")
        return (self.start_ne[0] + d * math.cos(self.course_rad),
                self.start_ne[1] + d * math.sin(self.course_rad))

    # -- the loop ------------------------------------------------------------------------
    def update(self, now_s: float, pos, vel, airspeed: float, alt: float, roll: float,
               pitch: float, armed: bool, on_ground: bool) -> tuple[float, float, float]:
        dt = 0.0 if self._last_s is None else max(now_s - self._last_s, 0.0)
        speed = vel[0] * math.cos(self.course_rad) + vel[1] * math.sin(self.course_rad)
        accel = (speed - self._last_speed) / dt if dt > 0 else 0.0
        self._last_s, self._last_speed = now_s, speed
        height = alt - self.ground_alt_m
        if not armed:
            self.phase, self._trigger_s, self._accel_s = WAIT, None, 0.0
        if self.phase == WAIT:
            self._wait(now_s, dt, accel, math.hypot(vel[0], vel[1]), roll, pitch, armed,
                       on_ground)
        if self.phase == ROLL and airspeed >= self.rotate_airspeed:
            self._enter(CLIMB, now_s)
            if not self.ardupilot:
                self.texts.append("Takeoff airspeed reached, climbout")
        if self.phase == CLIMB and self._complete(pos, height):
            self.phase = DONE
        if self.ardupilot and self.mode_takeoff and not self._announced \
                and self.phase in (ROLL, CLIMB) \
                and math.hypot(vel[0], vel[1]) > 0.3 * self.p("AIRSPEED_MIN"):
            self._announced = True
            self.texts.append(f"Takeoff to {self.target_alt_m - self.ground_alt_m:.0f}m for "
                              f"{self.p('TKOFF_DIST'):.1f}m heading "
                              f"{math.degrees(self.course_rad) % 360.0:.1f} deg")
        return self._setpoint(now_s, dt, pos, vel, airspeed, height, on_ground)

    def _enter(self, phase: str, now_s: float) -> None:
        self.phase, self._phase_s = phase, now_s

    def _wait(self, now_s, dt, accel, ground_speed, roll, pitch, armed, on_ground) -> None:
        if not armed:
            return
        after = ROLL if on_ground and self.rotate_airspeed > 0 else CLIMB
        if self.ardupilot:
            minacc = self.p("TKOFF_THR_MINACC")
            wait_s = min(self.p("TKOFF_THR_DELAY"), 127.0) * 0.1
            if self._trigger_s is None:
                if minacc > 0 and accel < minacc:
                    return
                self._trigger_s = now_s
                self.texts.append(f"Armed AUTO, xaccel = {accel:.1f} m/s/s, waiting "
                                  f"{wait_s:.1f} sec")
            elapsed = now_s - self._trigger_s
            if elapsed > wait_s + 0.1:
                self.texts.append("Timeout AUTO")
                self._trigger_s = None
                return
            if abs(math.degrees(roll)) > 30.0 or not -30.0 < math.degrees(pitch) < 45.0:
                self.texts.append("Bad launch AUTO")
                self._trigger_s = None
                return
            minspd = self.p("TKOFF_THR_MINSPD")
            if elapsed >= wait_s and (minspd <= 0 or ground_speed > minspd):
                self.texts.append(f"Triggered AUTO. GPS speed = {ground_speed:.1f}")
                self._enter(after, now_s)
            return
        if self.p("RWTO_TKOFF") >= 0.5:
            self.texts.append("Takeoff on runway")
            self._enter(ROLL, now_s)          # the throttle ramp is the roll's start
            return
        if self.p("FW_LAUN_DETCN_ON") < 0.5:
            self._enter(CLIMB, now_s)         # no detection: the motor runs on arming
            return
        if self._trigger_s is None:
            self._accel_s = self._accel_s + dt if accel > self.p("FW_LAUN_AC_THLD") else 0.0
            if self._accel_s > self.p("FW_LAUN_AC_T"):
                self._trigger_s = now_s
                delay = self.p("FW_LAUN_MOT_DEL")
                self.texts.append(f"Launch detected: enablecontrol, waiting {delay:.1f}s until "
                                  "full throttle" if delay > 0 else
                                  "Launch detected: enable motors (no motor delay)")
        if self._trigger_s is not None and now_s - self._trigger_s >= self.p("FW_LAUN_MOT_DEL"):
            self._enter(CLIMB, now_s)

    def _complete(self, pos, height: float) -> bool:
        target = self.target_alt_m - self.ground_alt_m
        if self.ardupilot and self.mode_takeoff:
            gone = math.hypot(pos[0] - self.start_ne[0], pos[1] - self.start_ne[1])
            return height >= target - TAKEOFF_MODE_ALT_MARGIN_M or gone >= self.p("TKOFF_DIST")
        if height > target:
            if self.ardupilot:
                self.texts.append(f"Takeoff complete at {height:.2f}m")
            return True
        return False

    # -- what is flown ---------------------------------------------------------------------
    def _setpoint(self, now_s, dt, pos, vel, airspeed, height, on_ground):
        if self.phase == WAIT:
            pitch = (self.p("TKOFF_GND_PITCH") if self.ardupilot
                     else self.p("FW_TKO_PITCH_MIN"))
            return 0.0, math.radians(pitch), self.idle
        if self.phase == ROLL:
            if self.ardupilot:
                return 0.0, math.radians(self.p("TKOFF_GND_PITCH")), self.throttle_max
            ramp = min((now_s - self._phase_s) / self.p("RWTO_RAMP_TIME"), 1.0)
            thr = self.idle + ramp * (self.throttle_max - self.idle)
            return 0.0, math.radians(self.p("RWTO_PSP")), thr
        floor, ceiling = self._pitch_limits(now_s, height, vel)
        if self._pitch_dem is None:
            self._pitch_dem = floor
        self._pitch_dem += PITCH_SPEED_GAIN * (airspeed - self.takeoff_airspeed) * dt
        self._pitch_dem = min(max(self._pitch_dem, floor), ceiling)
        thr = self.throttle_max
        if not self.ardupilot:
            excess = -vel[2] - self.p("FW_T_CLMB_MAX")
            if excess > 0:
                thr = max(thr - THROTTLE_CLIMB_GAIN * excess, self.idle)
        return self._roll(pos, vel, height, on_ground), self._pitch_dem, thr

    def _pitch_limits(self, now_s, height, vel) -> tuple[float, float]:
        if self.ardupilot:
            floor = math.radians(self.pitch_floor_deg)
            ceiling = math.radians(self.p("PTCH_LIM_MAX_DEG"))
            return self._level_off(floor, height, -vel[2]), max(ceiling, floor)
        floor = math.radians(self.pitch_floor_deg)
        ceiling = math.radians(self.p("FW_P_LIM_MAX"))
        if self.p("RWTO_TKOFF") >= 0.5:       # rotation: the limits ramp in from RWTO_PSP
            k = min((now_s - self._phase_s) / self.p("RWTO_ROT_TIME"), 1.0)
            psp = math.radians(self.p("RWTO_PSP"))
            floor, ceiling = psp + k * (floor - psp), psp + k * (ceiling - psp)
        return floor, max(ceiling, floor)

    def _level_off(self, floor: float, height: float, climb: float) -> float:
        """ArduPlane's TKOFF_PLIM_SEC: within that many seconds of the target the floor
        falls in proportion to the height left."""
        plim = self.p("TKOFF_PLIM_SEC")
        if plim <= 0:
            return floor
        left = self.target_alt_m - self.ground_alt_m - height
        if self._level_off_m is None:
            if climb > 0.1 and height >= LEVEL_OFF_MIN_ALT_M and 0 < left / climb <= plim:
                self._level_off_m = left
                self.texts.append(f"Takeoff level-off starting at {int(left)}m")
            else:
                return floor
        return floor * max(left, 0.0) / self._level_off_m if self._level_off_m > 0 else 0.0

    def _roll(self, pos, vel, height, on_ground) -> float:
        if on_ground or self.phase != CLIMB:
            return 0.0
        a = self.start_ne
        b = (a[0] + 1000.0 * math.cos(self.course_rad), a[1] + 1000.0 * math.sin(self.course_rad))
        ne, v = (pos[0], pos[1]), (vel[0], vel[1])
        if self.ardupilot:
            lat = nav.l1_waypoint(ne, v, a, b, self.p("NAVL1_PERIOD"), self.p("NAVL1_DAMPING"))
            lim = roll_limit_arduplane_deg(height, self.p("TKOFF_LVL_ALT"), self.p("TKOFF_ALT"),
                                           self.p("LEVEL_ROLL_LIMIT"), self.p("ROLL_LIMIT_DEG"))
        else:
            lat = nav.npfg_line(ne, v, a, b, self.p("NPFG_PERIOD"), self.p("NPFG_DAMPING"))
            lim = roll_limit_wingtip_deg(height, self.p("FW_WING_SPAN"), self.p("FW_WING_HEIGHT"),
                                         self.p("FW_R_LIM"))
        lim_rad = math.radians(lim)
        return min(max(math.atan2(lat, G), -lim_rad), lim_rad)
