"""The navigation modes of one vehicle: AUTO / Mission (the stored mission flown item by
item), RTL, LOITER / Hold and ArduPlane's GUIDED position, as ArduPlane and PX4 fly them
(docs/sitl.md, "Navigation modes"; docs/references.md, "Missions").

``Navigator.update(now_s, pos_ned, vel_ned, airspeed, alt_amsl)`` returns the NED
acceleration the BTT inner loop flies (sitl.navigation), and queues what the vehicle
says about it (``events``: MISSION_ITEM_REACHED seqs, STATUSTEXT lines, a mode change
the firmware makes by itself). Pure: no sockets, clocks or fleet; positions are in the
plant's NED frame, items converted with the scenario origin.

Item rules kept:
- NAV_WAYPOINT: done within its acceptance radius (param2, else ArduPlane's L1 turn
  distance: min(WP_RADIUS, L1) scaled by the turn angle below 90 deg; PX4's max(NAV_ACC_RAD,
  NPFG switch distance)) or, ArduPlane, once past the leg's finish line (the line
  through the waypoint at right angles to the leg).
- NAV_LOITER_UNLIM forever; NAV_LOITER_TURNS p1 turns once on the circle, then (ArduPlane)
  out when the course points at the next waypoint; NAV_LOITER_TIME p1 s from arrival.
  Radius |p3| (0: WP_LOITER_RAD / NAV_LOITER_RAD), p3 < 0 counter-clockwise.
- NAV_RETURN_TO_LAUNCH: ArduPlane flies home and loiters (in AUTO); PX4 switches to
  Return. DO_JUMP p1 target, p2 repeats (-1 forever); DO_CHANGE_SPEED airspeed (p1 0,
  p2 m/s, within the airspeed limits; other types ignored). Other commands: ArduPlane
  skips them ("Skipping invalid cmd"); PX4 refused them at upload.
- In the air ArduPlane's NAV_TAKEOFF above its height is done at once, as
  verify_takeoff has it ("Takeoff complete at N.NNm"); below it, where ArduPlane climbs
  to it at the takeoff pitch, it is skipped ("already flying": not modelled yet). PX4
  flies it as a waypoint (as PX4 treats a takeoff item in the air); from the ground
  sitl.vehicle_logic flies it as a takeoff (sitl.takeoff) and hands the mission back
  with ``item_done``.
- NAV_LAND is flown by sitl.landing from the previous waypoint (or where the item
  began) to the land point; it never completes on ArduPlane; on PX4 the touchdown
  reaches it and ends the mission. DO_LAND_START marks a landing sequence (flown past
  as a DO item; ``landing_sequence_start`` finds one to jump to). PX4's Land mode
  (``start_land_here``) lands circling where it was entered.
- End of mission: ArduPlane changes to RTL, PX4 loiters at the last item's position.
- RTL (the mode, the item, ArduPlane's end of mission) flies to the rally point the
  firmware picks (sitl.geofence.arduplane_rally: the nearest, RALLY_LIMIT_KM,
  RALLY_INCL_HOME; PX4's closest safe point, sitl.geofence.px4_safe_point), else home,
  and loiters there. ArduPlane flies to a rally point at its own altitude.

Over 400 lines: one navigator for every navigation mode, since they hand over to each
other in flight (mission, RTL, loiter, GUIDED) and share the goal they fly to.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from messages import mission as mi
from messages.frames import geodetic_to_ned_xyz, wrap_pi
from messages.mission import MissionItem
from sitl import geofence, landing
from sitl import navigation as nav
from sitl.params import ARDUPLANE_FENCE_PARAMS

NAV_RATE_HZ = 50.0
LOITER_EXIT_HEADING_DEG = 10.0

AUTO, RTL, LOITER, GUIDED, LAND = "auto", "rtl", "loiter", "guided", "land"

ARDUPLANE_DEFAULTS = {"WP_RADIUS": 90.0, "WP_LOITER_RAD": 60.0, "RTL_RADIUS": 0.0,
                      "NAVL1_PERIOD": 17.0, "NAVL1_DAMPING": 0.75, "ROLL_LIMIT_DEG": 45.0,
                      "RTL_ALTITUDE": 100.0, "AIRSPEED_CRUISE": 15.0, "AIRSPEED_MIN": 9.0,
                      "AIRSPEED_MAX": 22.0, "TECS_CLMB_MAX": 5.0, "TECS_SINK_MAX": 5.0,
                      "TECS_TIME_CONST": 5.0, "PTCH_LIM_MAX_DEG": 20.0, "PTCH_LIM_MIN_DEG": -25.0,
                      "THR_FAILSAFE": 1.0, "FS_SHORT_TIMEOUT": 1.5, "FS_LONG_TIMEOUT": 5.0,
                      **{k: v[0] for k, v in ARDUPLANE_FENCE_PARAMS.items()},
                      **{k: v[0] for k, v in landing.ARDUPLANE_LANDING_PARAMS.items()}}
PX4_DEFAULTS = {"NAV_ACC_RAD": 10.0, "NAV_LOITER_RAD": 80.0, "NPFG_PERIOD": 10.0,
                "NPFG_DAMPING": 0.7, "NPFG_SW_DST_MLT": 0.32, "FW_R_LIM": 50.0,
                "RTL_RETURN_ALT": 60.0, "FW_AIRSPD_TRIM": 15.0, "FW_AIRSPD_MIN": 10.0,
                "FW_AIRSPD_MAX": 20.0, "FW_T_CLMB_MAX": 5.0, "FW_T_SINK_MAX": 5.0,
                "FW_T_ALT_TC": 5.0, "FW_P_LIM_MAX": 30.0, "FW_P_LIM_MIN": -30.0,
                "COM_RC_LOSS_T": 0.5, "NAV_RCL_ACT": 2.0,
                **{k: v[0] for k, v in landing.PX4_LANDING_PARAMS.items()}}


def _int(v: float, default: int = 0) -> int:
    """An item's parameter as an integer; NaN, Inf or absurd: ``default``."""
    return int(v) if math.isfinite(v) and abs(v) < 2**31 else default


@dataclass
class Goal:
    """What is flown now: a line a->b, or a circle; at ``alt`` (AMSL), ``speed`` (m/s)."""
    kind: str                                 # "line" or "circle"
    a: tuple[float, float] = (0.0, 0.0)
    b: tuple[float, float] = (0.0, 0.0)
    radius: float = 0.0
    direction: int = 1
    alt: float = 0.0


@dataclass
class Events:
    reached: list[int] = field(default_factory=list)
    text: list[str] = field(default_factory=list)
    mode: str | None = None                   # a mode the firmware switches to itself


class Navigator:
    """``params`` maps firmware parameter names to values (sitl.params.ParamTable.nav);
    ``protocol`` is the vehicle's sitl.mission_protocol.MissionProtocol; ``origin`` the
    scenario's Geo; ``home_ned`` the home in the plant frame."""

    def __init__(self, firmware: str, protocol, params: dict, origin, home_ned):
        self.ardupilot = firmware == "ardupilot"
        self.protocol, self.params = protocol, params
        self.origin, self.home_ned = origin, tuple(home_ned)
        self.mode: str | None = None
        self.goal: Goal | None = None
        self.events = Events()
        self.started = False                  # the mission has been started at least once
        self.complete = False
        self._version = -1
        self._seq = -1                        # the item the goal was built for
        self._prev_ne: tuple[float, float] | None = None
        self._item_start_s = 0.0
        self._loiter: dict = {}
        self._jumps: dict[int, int] = {}
        self._speed: float | None = None      # DO_CHANGE_SPEED's airspeed, None: cruise
        self._next_s = -1e9
        self._cmd = (0.0, 0.0, 0.0)
        self.last_reached: int | None = None
        self.landing: landing.Landing | None = None   # a landing being flown (sitl.landing)
        self.rtl_arrived = False              # RTL reached its destination (RTL_AUTOLAND)
        self._prev_alt: float | None = None   # the previous waypoint's altitude (AMSL)
        self._now_alt, self._now_gs, self._now_pitch = 0.0, 0.0, 0.0
        self._ne_cache: dict[tuple[int, int], tuple[float, float]] = {}

    # -- parameters ------------------------------------------------------------------
    def p(self, name: str) -> float:
        defaults = ARDUPLANE_DEFAULTS if self.ardupilot else PX4_DEFAULTS
        return float(self.params.get(name, defaults[name]))

    @property
    def home_alt(self) -> float:
        return self.origin.alt_amsl_m - self.home_ned[2]

    def loiter_radius(self, item_radius: float = 0.0) -> tuple[float, int]:
        if not math.isfinite(item_radius):
            item_radius = 0.0
        r = item_radius if item_radius else (self.p("WP_LOITER_RAD") if self.ardupilot
                                             else self.p("NAV_LOITER_RAD"))
        return max(abs(r), 1.0), (-1 if r < 0 else 1)

    def cruise(self) -> float:
        if self._speed is not None:
            return self._speed
        return self.p("AIRSPEED_CRUISE") if self.ardupilot else self.p("FW_AIRSPD_TRIM")

    def speed_height(self) -> nav.SpeedHeight:
        if self.ardupilot:
            return nav.SpeedHeight(self.p("TECS_CLMB_MAX"), self.p("TECS_SINK_MAX"),
                                   self.p("TECS_TIME_CONST"))
        return nav.SpeedHeight(self.p("FW_T_CLMB_MAX"), self.p("FW_T_SINK_MAX"),
                               self.p("FW_T_ALT_TC"))

    def bank_limit_rad(self) -> float:
        return math.radians(self.p("ROLL_LIMIT_DEG") if self.ardupilot else self.p("FW_R_LIM"))

    # -- frames ------------------------------------------------------------------------
    def item_ne(self, it: MissionItem) -> tuple[float, float]:
        key = (it.x, it.y)
        ne = self._ne_cache.get(key)
        if ne is None:
            n, e, _ = geodetic_to_ned_xyz(it.lat_deg, it.lon_deg, self.origin.alt_amsl_m,
                                          self.origin.lat_deg, self.origin.lon_deg,
                                          self.origin.alt_amsl_m)
            ne = self._ne_cache[key] = (n, e)
            if len(self._ne_cache) > 4096:      # a mission is at most a few hundred items
                self._ne_cache.clear()
        return ne

    def item_alt(self, it: MissionItem, here_alt: float) -> float:
        if it.frame in mi.AMSL_FRAMES:
            return it.z
        if it.frame in mi.RELATIVE_FRAMES:
            return self.home_alt + it.z
        return here_alt

    def _has_position(self, it: MissionItem) -> bool:
        return it.frame in mi.POSITION_FRAMES and not (it.x == 0 and it.y == 0)

    has_position = _has_position

    def item_done(self, seq: int, pos) -> None:
        """Item ``seq`` was flown elsewhere (a takeoff, sitl.takeoff): on to the next."""
        self._done(seq, pos)
        self._prev_ne = (pos[0], pos[1])

    # -- mode entry ---------------------------------------------------------------------
    def start_auto(self, pos, alt) -> bool:
        """Enter AUTO / Mission at the current item; False with no mission."""
        if not self.protocol.mission:
            return False
        self.mode, self.started, self.complete = AUTO, True, False
        self.landing, self._prev_alt = None, alt
        if self.protocol.current_seq >= self.protocol.count:
            self.protocol.set_current(self.protocol.first_seq)
        self._seq, self._prev_ne = -1, (pos[0], pos[1])
        self._version = self.protocol.version
        return True

    def start_loiter(self, center_ne, alt, item_radius: float = 0.0, mode: str = LOITER) -> None:
        r, d = self.loiter_radius(item_radius)
        self.mode, self.landing = mode, None
        self.goal = Goal("circle", a=tuple(center_ne), radius=r, direction=d, alt=alt)

    def start_rtl(self, pos, alt) -> None:
        self.mode, self.landing, self.rtl_arrived = RTL, None, False
        self._rtl_goal(pos, alt)

    def start_land_here(self, pos, alt) -> None:
        """PX4's Land mode: the corkscrew about where it was entered, down to home's
        altitude (the ground PX4 assumes without a distance sensor)."""
        r, d = self.loiter_radius()
        here = (pos[0], pos[1])
        self._now_alt = alt
        self.mode, self.goal = LAND, Goal("circle", a=here, radius=r, direction=d,
                                          alt=self.home_alt)
        self.landing = self._new_landing(landing.Leg(here, here, alt, self.home_alt, r, d))

    def _new_landing(self, leg: landing.Leg) -> landing.Landing:
        speeds = ((self.p("AIRSPEED_CRUISE"), self.p("AIRSPEED_MIN")) if self.ardupilot
                  else (self.p("FW_AIRSPD_TRIM"), self.p("FW_AIRSPD_MIN")))
        ld = landing.Landing("ardupilot" if self.ardupilot else "px4", leg, self.p, *speeds)
        ld.begin(self._now_alt - self.home_alt, self._now_gs)
        return ld

    def landing_sequence_start(self, pos) -> int | None:
        """The DO_LAND_START a landing sequence jump goes to: the nearest one with a
        position, else the first (AP_Mission::get_landing_sequence_start); None if the
        mission has none."""
        best, best_d = None, math.inf
        for it in self.protocol.mission:
            if it.command != mi.DO_LAND_START:
                continue
            if self._has_position(it):
                n, e = self.item_ne(it)
                d = math.hypot(n - pos[0], e - pos[1])
            else:
                d = math.inf
            if best is None or d < best_d:
                best, best_d = it.seq, d
        return best

    def _rtl_goal(self, pos, alt) -> None:
        dest, rtl_alt = self.rtl_destination(pos, alt)
        self.goal = Goal("line", a=(pos[0], pos[1]), b=dest, alt=rtl_alt)
        self._loiter = {"home": True}

    def rtl_destination(self, pos, alt) -> tuple[tuple[float, float], float]:
        """Where RTL goes from ``pos`` and at what altitude (AMSL): a rally point the
        firmware picks, else home at its return altitude."""
        home = (self.home_ned[0], self.home_ned[1])
        if self.ardupilot:
            above_m = self.p("RTL_ALTITUDE")
            rtl_alt = alt if above_m < 0 else self.home_alt + above_m
        else:
            rtl_alt = max(alt, self.home_alt + self.p("RTL_RETURN_ALT"))
        rally = getattr(self.protocol, "rally", None)
        if not rally:
            return home, rtl_alt
        points = [self.item_ne(r) for r in rally]
        if self.ardupilot:
            k = geofence.arduplane_rally(points, home, pos[0], pos[1], self.p("RALLY_LIMIT_KM"),
                                         self.p("RALLY_INCL_HOME") > 0)
        else:
            k = geofence.px4_safe_point(points, home, pos[0], pos[1])
        if k < 0:
            return home, rtl_alt
        return points[k], (self.item_alt(rally[k], alt) if self.ardupilot else rtl_alt)

    def stop(self) -> None:
        """Leave the navigation modes (the vehicle flies something else)."""
        self.mode, self.goal, self.landing = None, None, None

    # -- the mission ---------------------------------------------------------------------
    def _begin_item(self, now_s, pos, alt) -> None:
        """Make the current item the goal, running DO items and skips on the way."""
        proto = self.protocol
        for _ in range(proto.count + 1):          # at most one pass over the list
            seq = proto.current_seq
            if seq >= proto.count:
                self._end_of_mission(pos, alt)
                return
            it = proto.items[seq]
            if it.command == mi.DO_JUMP:
                self._do_jump(it)
                continue
            if it.command == mi.DO_LAND_START:       # a marker: nothing to do in flight
                if seq + 1 < proto.count:
                    proto.set_current(seq + 1)
                else:
                    self._past_end(seq)
                continue
            if it.command == mi.DO_CHANGE_SPEED:
                if _int(it.param1) == mi.SPEED_TYPE_AIRSPEED and it.param2 > 0:
                    lo, hi = ((self.p("AIRSPEED_MIN"), self.p("AIRSPEED_MAX")) if self.ardupilot
                              else (self.p("FW_AIRSPD_MIN"), self.p("FW_AIRSPD_MAX")))
                    self._speed = min(max(it.param2, lo), hi)
                    self.events.text.append(f"Set airspeed {self._speed:.0f} m/s")
                if seq + 1 < proto.count:
                    proto.set_current(seq + 1)
                else:
                    self._past_end(seq)
                continue
            if it.command not in mi.NAV_COMMANDS:
                if self.ardupilot:
                    self.events.text.append(f"Skipping invalid cmd #{seq}")
                if seq + 1 < proto.count:
                    proto.set_current(seq + 1)
                    continue
                self._past_end(seq)
                continue
            if it.command == mi.NAV_TAKEOFF and self.ardupilot:
                if not self._takeoff_complete(seq, pos, alt):
                    self.events.text.append(f"Takeoff #{seq}: already flying, skipped")
                    self._done(seq, pos)
                continue
            self._seq = seq
            self._item_start_s = now_s
            self._loiter = {}
            self.landing = None
            self._goal_for(it, pos, alt)
            return

    def _takeoff_complete(self, seq: int, pos, alt) -> bool:
        """ArduPlane's verify_takeoff in the air: above the item's height, done; the leg
        after it starts where the vehicle is (no cross-track after a takeoff)."""
        it = self.protocol.items[seq]
        height = alt - self.home_alt
        if height <= self.item_alt(it, alt) - self.home_alt:
            return False
        self.events.text.append(f"Takeoff complete at {height:.2f}m")
        self._done(seq, pos)
        self._prev_ne = (pos[0], pos[1])
        return True

    def _past_end(self, seq: int) -> None:
        self.protocol.current_seq = self.protocol.count     # sentinel: past the last item

    def _do_jump(self, it: MissionItem) -> None:
        proto = self.protocol
        target, repeats = _int(it.param1, -1), _int(it.param2, 0)
        left = self._jumps.get(it.seq, repeats)
        if (left > 0 or repeats < 0) and proto.first_seq <= target < proto.count:
            if repeats >= 0:
                self._jumps[it.seq] = left - 1
            self.events.text.append(f"Jump to #{target}, {left - 1 if repeats >= 0 else -1} left")
            proto.set_current(target)
        elif it.seq + 1 < proto.count:
            proto.set_current(it.seq + 1)
        else:
            self._past_end(it.seq)

    def _goal_for(self, it: MissionItem, pos, alt) -> None:
        here = (pos[0], pos[1])
        target = self.item_ne(it) if self._has_position(it) else here
        tgt_alt = self.item_alt(it, alt)
        if it.command in (mi.NAV_WAYPOINT, mi.NAV_TAKEOFF):
            a = self._prev_ne if self._prev_ne is not None else here
            self.goal = Goal("line", a=a, b=target, alt=tgt_alt)
        elif it.command in mi.LOITER_COMMANDS:
            r, d = self.loiter_radius(it.param3)
            self.goal = Goal("circle", a=target, radius=r, direction=d, alt=tgt_alt)
        elif it.command == mi.NAV_RETURN_TO_LAUNCH:
            if self.ardupilot:
                self._rtl_goal(pos, alt)
            else:
                self.events.mode = RTL
                self.start_rtl(pos, alt)
        elif it.command == mi.NAV_LAND:
            a = self._prev_ne if self._prev_ne is not None else here
            prev_alt = self._prev_alt if self._prev_alt is not None else alt
            self.goal = Goal("line", a=a, b=target, alt=tgt_alt)
            self.landing = self._new_landing(landing.Leg(a, target, prev_alt, tgt_alt))

    def _done(self, seq: int, pos) -> None:
        """Item ``seq`` complete: reached, and on to the next."""
        it = self.protocol.items[seq]
        self.events.reached.append(seq)
        self.last_reached = seq
        if self._has_position(it):
            self._prev_ne = self.item_ne(it)
        else:
            self._prev_ne = (pos[0], pos[1])
        self._prev_alt = self.item_alt(it, self._now_alt)
        if seq + 1 < self.protocol.count:
            self.protocol.set_current(seq + 1)
        else:
            self._past_end(seq)
        self._seq = -1

    def _end_of_mission(self, pos, alt) -> None:
        self.complete = True
        if self.ardupilot:
            self.events.text.append("Mission complete, changing mode to RTL")
            self.events.mode = RTL
            self.start_rtl(pos, alt)
            return
        last = self.protocol.mission[-1] if self.protocol.mission else None
        center = self.item_ne(last) if last is not None and self._has_position(last) \
            else (pos[0], pos[1])
        # PX4 keeps the last item as current and loiters there (still in Mission).
        self.protocol.current_seq = max(self.protocol.count - 1, 0)
        self.start_loiter(center, alt if last is None else self.item_alt(last, alt), mode=AUTO)

    def _next_nav_bearing_turn(self, seq: int, a, b) -> float:
        """The turn at b between this leg and the next waypoint's (deg); 90 if none."""
        items = self.protocol.items
        for k in range(seq + 1, len(items)):
            it = items[k]
            if it.command in mi.NAV_COMMANDS:
                if it.command != mi.NAV_WAYPOINT or not self._has_position(it):
                    return 90.0
                c = self.item_ne(it)
                h1 = math.atan2(b[1] - a[1], b[0] - a[0])
                h2 = math.atan2(c[1] - b[1], c[0] - b[0])
                return abs(math.degrees(wrap_pi(h2 - h1)))
        return 90.0

    def _next_position(self, seq: int):
        items = self.protocol.items
        for k in range(seq + 1, len(items)):
            if items[k].command in mi.NAV_COMMANDS and self._has_position(items[k]):
                return self.item_ne(items[k])
        return None

    def _verify(self, now_s, pos, vel, alt) -> None:
        """Is the current item done?"""
        seq = self._seq
        it = self.protocol.items[seq]
        g = self.goal
        if g is None:
            return
        gs = max(math.hypot(vel[0], vel[1]), 0.1)
        if g.kind == "line" and it.command in (mi.NAV_WAYPOINT, mi.NAV_TAKEOFF):
            dist = math.hypot(g.b[0] - pos[0], g.b[1] - pos[1])
            if self.ardupilot:
                if it.param2 > 0:
                    acc = it.param2
                else:
                    turn = self._next_nav_bearing_turn(seq, g.a, g.b)
                    acc = nav.l1_turn_distance(self.p("WP_RADIUS"), turn, self.p("NAVL1_PERIOD"),
                                               self.p("NAVL1_DAMPING"), gs)
                if dist <= acc:
                    self.events.text.append(f"Reached waypoint #{seq} dist {dist:.0f}m")
                    self._done(seq, pos)
                elif nav.along_track_m(pos, g.a, g.b) >= math.hypot(g.b[0] - g.a[0],
                                                                     g.b[1] - g.a[1]) > 1.0:
                    self.events.text.append(f"Passed waypoint #{seq} dist {dist:.0f}m")
                    self._done(seq, pos)
            else:
                acc = max(it.param2 if it.param2 > 0 else self.p("NAV_ACC_RAD"),
                          nav.npfg_switch_distance(500.0, gs, self.p("NPFG_PERIOD"),
                                                   self.p("NPFG_DAMPING"),
                                                   self.p("NPFG_SW_DST_MLT")))
                if dist <= acc:
                    self._done(seq, pos)
            return
        if g.kind != "circle" or it.command not in (mi.NAV_LOITER_TURNS, mi.NAV_LOITER_TIME):
            return
        d = math.hypot(pos[0] - g.a[0], pos[1] - g.a[1])
        on_circle = abs(d - g.radius) < max(0.1 * g.radius, 5.0)
        lo = self._loiter
        ang = math.atan2(pos[1] - g.a[1], pos[0] - g.a[0])
        if "arrived_s" not in lo:
            if on_circle:
                lo["arrived_s"], lo["last_ang"], lo["sum"] = now_s, ang, 0.0
            return
        step = wrap_pi(ang - lo["last_ang"])
        lo["sum"] += step * g.direction
        lo["last_ang"] = ang
        if it.command == mi.NAV_LOITER_TIME:
            done = now_s - lo["arrived_s"] >= it.param1
        else:
            done = lo["sum"] >= 2 * math.pi * max(it.param1, 0.0)
        if done and self.ardupilot:
            nxt = self._next_position(seq)
            if nxt is not None:
                course = math.atan2(vel[1], vel[0])
                bearing = math.atan2(nxt[1] - pos[1], nxt[0] - pos[0])
                off = abs(math.degrees(wrap_pi(course - bearing)))
                done = off <= LOITER_EXIT_HEADING_DEG
        if done:
            self.events.text.append(f"Reached command #{seq}")
            self._done(seq, pos)

    # -- the loop -------------------------------------------------------------------------
    def update(self, now_s: float, pos, vel, airspeed: float, alt: float, pitch: float = 0.0):
        """The acceleration (N, E, D m/s^2) to fly now, or None outside the navigation
        modes. Guidance runs at NAV_RATE_HZ; between its updates the last command holds."""
        if self.mode is None:
            return None
        if now_s < self._next_s:
            return self._cmd
        self._next_s = now_s + 1.0 / NAV_RATE_HZ - 1e-9
        self._now_alt, self._now_gs, self._now_pitch = alt, math.hypot(vel[0], vel[1]), pitch
        if self.mode == AUTO and not self.complete:
            if self.protocol.version != self._version:
                # Changed from outside (an upload, MISSION_SET_CURRENT): fly the current
                # item afresh from here, as both firmwares restart a leg from where the
                # vehicle is.
                self._version = self.protocol.version
                self._seq = -1
                self._prev_ne = (pos[0], pos[1])
            if not self.protocol.mission:
                self.start_loiter((pos[0], pos[1]), alt)
            else:
                if self._seq < 0:
                    self._begin_item(now_s, pos, alt)
                    self._version = self.protocol.version
                if self.mode == AUTO and not self.complete and self._seq >= 0:
                    self._verify(now_s, pos, vel, alt)
                    if self._seq < 0:
                        self._begin_item(now_s, pos, alt)
                    self._version = self.protocol.version
        if self.mode == RTL or (self.mode == AUTO and self._loiter.get("home")):
            self._rtl_arrival(pos)
        ld = self.landing
        if ld is not None and ld.stage == landing.ROLLOUT and not self.complete \
                and not self.ardupilot and self.mode == AUTO and self._seq >= 0:
            # PX4: the landed vehicle has reached its land item, the last it flies.
            self.events.reached.append(self._seq)
            self.last_reached, self.complete = self._seq, True
        self._cmd = self._fly(pos, vel, airspeed, alt, now_s)
        return self._cmd

    def _rtl_arrival(self, pos) -> None:
        """RTL: once home is within the loiter radius (ArduPlane) or the acceptance
        radius (PX4), circle it."""
        g = self.goal
        if g is None or g.kind != "line":
            return
        dist = math.hypot(g.b[0] - pos[0], g.b[1] - pos[1])
        if self.ardupilot:
            rr = self.p("RTL_RADIUS")
            r, d = self.loiter_radius(rr)
        else:
            r, d = self.loiter_radius()
        if dist <= max(r, 2.0 * self.p("NAV_ACC_RAD") if not self.ardupilot else r):
            self.goal = Goal("circle", a=g.b, radius=r, direction=d, alt=g.alt)
            self.rtl_arrived = True

    def _fly(self, pos, vel, airspeed, alt, now_s: float = 0.0):
        g = self.goal
        if g is None:
            return (0.0, 0.0, 0.0)
        ne, v = (pos[0], pos[1]), (vel[0], vel[1])
        if self.landing is not None:
            return self._fly_landing(now_s, ne, v, pos, vel, airspeed, alt)
        if self.ardupilot:
            period, damp = self.p("NAVL1_PERIOD"), self.p("NAVL1_DAMPING")
            lat = (nav.l1_waypoint(ne, v, g.a, g.b, period, damp) if g.kind == "line"
                   else nav.l1_loiter(ne, v, g.a, g.radius, g.direction, period, damp))
        else:
            period, damp = self.p("NPFG_PERIOD"), self.p("NPFG_DAMPING")
            lat = (nav.npfg_line(ne, v, g.a, g.b, period, damp) if g.kind == "line"
                   else nav.npfg_loiter(ne, v, g.a, g.radius, g.direction, period, damp))
        sh = self.speed_height()
        up = nav.vertical_accel(alt, -vel[2], g.alt, sh)
        along = nav.along_accel(airspeed, self.cruise(), sh)
        return nav.accel_command(vel, lat, up, along, self.bank_limit_rad())

    def _fly_landing(self, now_s, ne, v, pos, vel, airspeed, alt):
        """A landing: its line (ArduPlane's runs 200 m past the vehicle, PX4's is the
        line through the entrance and the land point) or circle, laterally as every
        line and circle; the height, speed and throttle of sitl.landing."""
        ld = self.landing
        assert ld is not None
        leg = ld.leg
        if leg.circle_radius_m > 0.0:
            g = self.goal
            assert g is not None
            lat = nav.npfg_loiter(ne, v, g.a, g.radius, g.direction, self.p("NPFG_PERIOD"),
                                  self.p("NPFG_DAMPING"))
            course_err, xtrack = 0.0, 0.0
        else:
            b = leg.ahead(pos, landing.ARDUPLANE_L1_AHEAD_M) if self.ardupilot else leg.b
            if self.ardupilot:
                lat = nav.l1_waypoint(ne, v, leg.a, b, self.p("NAVL1_PERIOD"),
                                      self.p("NAVL1_DAMPING"))
            else:
                lat = nav.npfg_line(ne, v, leg.a, b, self.p("NPFG_PERIOD"),
                                    self.p("NPFG_DAMPING"))
            u = leg.unit()
            course_err = math.atan2(v[0] * u[1] - v[1] * u[0], v[0] * u[0] + v[1] * u[1])
            xtrack = nav.cross_track_m(ne, leg.a, leg.b) if leg.length_m > 1e-6 else 0.0
        d = ld.demand(now_s, pos, vel, alt, course_err, xtrack)
        sh = self.speed_height()
        up, along = landing.longitudinal_accel(d, alt, -vel[2], airspeed, self._now_pitch, sh)
        if ld.stage == landing.ROLLOUT:          # the wheels hold the heading
            lat = 0.0
        return nav.accel_command(vel, lat, up, along, self.bank_limit_rad())

    # -- what MISSION_CURRENT says --------------------------------------------------------
    def mission_status(self) -> tuple[int, int]:
        """(mission_state, mission_mode) for MISSION_CURRENT."""
        if not self.protocol.mission:
            return mi.STATE_NO_MISSION, 0
        in_mission = 1 if self.mode == AUTO else 2
        if self.complete:
            return mi.STATE_COMPLETE, in_mission
        if not self.started:
            return mi.STATE_NOT_STARTED, in_mission
        return (mi.STATE_ACTIVE if self.mode == AUTO else mi.STATE_PAUSED), in_mission

    def take_events(self) -> Events:
        ev, self.events = self.events, Events()
        return ev
