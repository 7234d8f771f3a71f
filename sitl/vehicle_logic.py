"""One vehicle's modes, arming and setpoint watchdog, as PX4's commander would run them.

No sockets: the endpoint decodes a message and calls one method here, which writes row i
of the Fleet's ``Commands`` and returns a MAV_RESULT (and, where the user should be told,
a STATUSTEXT line). Times are simulated seconds (``fleet.time_s``), so a sped-up run
times out exactly like a real-time one.

PX4 rules kept:
- OFFBOARD needs a live setpoint stream to be entered (TEMPORARILY_REJECTED otherwise,
  as commander answers a mode switch it refuses) and falls back to hold when the stream
  has been silent for longer than COM_OF_LOSS_T (the wings-level hold, Mode.HOLD).
- Disarming in the air is DENIED unless forced (param2 = 21196). Arming runs the
  firmware's pre-arm checks, and a vehicle on the ground auto-disarms after the
  firmware's delay (sitl.arming); ``in_air`` is the ground contact's (sitl.ground).
- Hold (AUTO/LOITER) entered by a mode change circles where it was entered at
  NAV_LOITER_RAD; Mission (AUTO/MISSION) flies the stored mission (TEMPORARILY_REJECTED
  with none); Return (AUTO/RTL) flies home (sitl.mission_exec).
- Takeoff (AUTO/TAKEOFF) and MAV_CMD_NAV_TAKEOFF (ACCEPTED armed or not), and a
  mission's NAV_TAKEOFF started on the ground, fly a takeoff (sitl.takeoff) with
  landed_state TAKEOFF, then Hold or the next item.
- Stabilized and Altitude fly MANUAL_CONTROL's sticks (sitl.pilot) and need them live
  to be entered; their loss for COM_RC_LOSS_T is NAV_RCL_ACT (Return).
- OFFBOARD flies the kind of setpoint that came last: an acceleration
  (SET_POSITION_TARGET_LOCAL_NED, our BTT autopilot) or an attitude (SET_ATTITUDE_TARGET,
  as PX4 fixed-wing flies it); either keeps the stream live.

The ``ardupilot`` personality is an ArduPlane as a client sees it (ArduPlane/
GCS_Mavlink.cpp, mode.h):
- its own custom_mode numbers (messages.mavlink_profile.ARDUPLANE_MODES); every one is
  accepted. AUTO flies the mission (with none it ends at once in RTL, as ArduPlane's
  exit_mission_callback), TAKEOFF (and AUTO at a NAV_TAKEOFF on the ground) takes off
  (sitl.takeoff; NAV_TAKEOFF as a command is FAILED, as on a fixed-wing ArduPlane),
  RTL flies home, LOITER, CIRCLE and GUIDED circle where they
  were entered, FBWA flies MANUAL_CONTROL's sticks (with the short and long RC
  failsafes); the other modes fly the wings-level hold.
- GUIDED flies SET_ATTITUDE_TARGET; one that is older than GUIDED_TIMEOUT (default 3 s)
  is dropped and the vehicle navigates again (its GUIDED circle), still in GUIDED.
  GUIDED needs no stream to be entered; DO_REPOSITION and a MISSION_ITEM with
  current = 2 move its circle.
- SET_ATTITUDE_TARGET outside GUIDED, and acceleration-only setpoints in any mode, are
  not flown (ArduPlane ignores them; we count them).

The lockstep runner drives missions through the same object: ``VehicleControl(...,
origin=spec.origin, home_ned_m=v.home_ned_m)``, ``vc.mission.load(items)`` (ArduPlane's
with item 0 = home), ``vc.start_mission(t)``; each ``vc.tick(t)`` then flies it.

Over 500 lines: one class, the vehicle's mode and failsafe state machine, whose rules
(modes, setpoint watchdog, missions, takeoffs, landings, the pilot's sticks, fence
actions, injected failures) read and change the same mode; what flies a mode is
elsewhere (mission_exec, autopilot, fence_monitor, takeoff, landing, pilot)."""
from __future__ import annotations

import logging
import math

from pymavlink.dialects.v20 import common as mav

from messages import mission as mi
from messages.frames import ned_to_geodetic
from messages.mavlink_profile import (
    ALTCTL_MODE,
    ARDUPLANE_MODE_AUTO,
    ARDUPLANE_MODE_CIRCLE,
    ARDUPLANE_MODE_FBWA,
    ARDUPLANE_MODE_GUIDED,
    ARDUPLANE_MODE_LOITER,
    ARDUPLANE_MODE_RTL,
    ARDUPLANE_MODE_TAKEOFF,
    ARDUPLANE_MODES,
    AUTOPILOT_ARDUPILOT,
    AUTOPILOT_COMPID,
    AUTOPILOT_PX4,
    HOLD_MODE,
    LAND_MODE,
    MAV_RESULT_CANCELLED,
    MISSION_MODE,
    OFFBOARD_MODE,
    POSCTL_MODE,
    PX4_MAIN_MODE_ALTCTL,
    PX4_MAIN_MODE_AUTO,
    PX4_MAIN_MODE_OFFBOARD,
    PX4_MAIN_MODE_POSCTL,
    PX4_MAIN_MODE_STABILIZED,
    PX4_SUB_MODE_AUTO_LAND,
    PX4_SUB_MODE_AUTO_LOITER,
    PX4_SUB_MODE_AUTO_MISSION,
    PX4_SUB_MODE_AUTO_RTL,
    PX4_SUB_MODE_AUTO_TAKEOFF,
    RTL_MODE,
    STABILIZED_MODE,
    TAKEOFF_MODE,
    Px4Mode,
    accel_refusal,
    encode_px4_custom_mode,
    validate_attitude_target,
    validate_setpoint,
)
from sitl import arming, fence_monitor, mission_exec, pilot, takeoff
from sitl.mission_protocol import MissionProtocol
from sitl.modes import Mode

log = logging.getLogger(__name__)

PX4, ARDUPILOT = "px4", "ardupilot"
FIRMWARES = (PX4, ARDUPILOT)
FORCE_DISARM_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: disarm even in the air

ACCEPTED = mav.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = mav.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mav.MAV_RESULT_DENIED


class VehicleControl:
    """Row ``i`` of ``cmd``; reads ``fleet`` only to capture hold targets.

    ``mode`` is the kernel's (sitl.modes); ``custom_mode`` is what HEARTBEAT says, in the
    firmware's numbering. PX4: OFFBOARD flies Mode.OFFBOARD or Mode.ATTITUDE by the last
    setpoint's kind. ArduPilot: GUIDED with a live attitude flies Mode.ATTITUDE; every
    other case Mode.HOLD."""

    def __init__(self, fleet, cmd, i: int, params, firmware: str = PX4, origin=None,
                 home_ned_m=(0.0, 0.0, 0.0), sysid: int = 1):
        """``origin`` (a sitl.streams.Geo) and ``home_ned_m`` (plant frame) place the
        mission's items and home; without them the origin is 0 N 0 E at the fleet's
        origin altitude."""
        if firmware not in FIRMWARES:
            raise ValueError(f"firmware {firmware!r}: expected one of {', '.join(FIRMWARES)}")
        self.fleet, self.cmd, self.i, self.params = fleet, cmd, i, params
        self.firmware = firmware
        if origin is None:
            from sitl.streams import Geo
            origin = Geo(0.0, 0.0, float(getattr(fleet, "origin_alt_m", 0.0)))
        self.origin, self.home_ned_m = origin, tuple(float(v) for v in home_ned_m)
        self.mission = MissionProtocol(firmware, sysid, AUTOPILOT_COMPID, self.home_geo)
        self.nav = mission_exec.Navigator(firmware, self.mission, getattr(params, "nav", {}),
                                          origin, self.home_ned_m)
        self.mission.status = self.nav.mission_status
        # The geofence (sitl.fence_monitor), checked a few times a second in ``tick``.
        self.fence = fence_monitor.FenceMonitor(
            firmware, self.mission, getattr(params, "nav", {}), self.nav.item_ne,
            self.home_ned_m[:2], self.nav.home_alt, self.nav.rtl_destination)
        self.px4_mode = HOLD_MODE
        # What the vehicle says by itself (STATUSTEXT lines, MISSION_ITEM_REACHED seqs):
        # the endpoint sends them, the lockstep runner may read them.
        self.texts: list[str] = []
        self.critical: list[str] = []     # the same, at MAV_SEVERITY_CRITICAL (pre-arm)
        self.emergency: list[str] = []    # the same, at MAV_SEVERITY_EMERGENCY (a crash)
        self.crashed = False              # a touchdown broke the gear (sitl.landing)
        self.reached: list[int] = []
        # Arming and the ground (sitl.arming); the GNSS fix type the pre-arm check
        # reads (the endpoint's receiver, else a 3D fix: the plant's own state).
        self.arming = arming.Arming(firmware, getattr(params, "nav", {}))
        self.fix_type = lambda: arming.GPS_FIX_3D
        self._stick: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self._stick_s: float | None = None
        self._stick_wall_s: float | None = None
        self._fs_stage = 0            # ArduPlane RC failsafe: 0 none, 1 short, 2 long
        self._alt_hold_m: float | None = None
        # Position mode's held line (a, b), north-east.
        self._course_line: tuple[tuple[float, float], tuple[float, float]] | None = None
        self.last_setpoint_s: float | None = None
        # A sped-up SITL that fell behind catches up by stepping back to back: simulated
        # time then races ahead of the companions, whose setpoints are still on their way
        # (or being written). The loss watchdog therefore also needs the stream silent on
        # the wall clock, scaled by the speedup, before it acts (watch_wall_clock); the
        # lockstep runner has no wall clock and judges on simulated time alone.
        self._wall_clock = None
        self._speedup = 1.0
        self.last_setpoint_wall_s: float | None = None
        self.ap_mode = ARDUPLANE_MODE_LOITER                             # ArduPilot
        self._kind = Mode.OFFBOARD       # PX4: the kind of the last setpoint taken
        self.takeoff: takeoff.Takeoff | None = None    # a takeoff being flown (sitl.takeoff)

    # -- state ------------------------------------------------------------------------
    @property
    def mode(self) -> int:
        return int(self.cmd.mode[self.i])

    @property
    def offboard(self) -> bool:
        """PX4: in OFFBOARD (the kernel flies either setpoint kind)."""
        return self.firmware == PX4 and self.px4_mode == OFFBOARD_MODE

    def home_geo(self) -> tuple[float, float, float]:
        """Home as (lat deg, lon deg, alt AMSL m)."""
        o = self.origin
        return ned_to_geodetic(self.home_ned_m, o.lat_deg, o.lon_deg, o.alt_amsl_m)

    def _state(self):
        """Position (N, E, D), velocity (N, E, D), airspeed, altitude AMSL, as floats."""
        f, i = self.fleet, self.i
        return (tuple(float(v) for v in f.pos_ned_m[i]), tuple(float(v) for v in f.vel_ned_mps[i]),
                float(f.airspeed_mps[i]), float(f.altitude_m[i]))

    @property
    def autopilot(self) -> int:
        """HEARTBEAT.autopilot."""
        return AUTOPILOT_ARDUPILOT if self.firmware == ARDUPILOT else AUTOPILOT_PX4

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode, in the firmware's numbering."""
        if self.firmware == ARDUPILOT:
            return self.ap_mode
        return encode_px4_custom_mode(self.px4_mode)

    @property
    def in_companion_mode(self) -> bool:
        """OFFBOARD (PX4) or GUIDED (ArduPilot): the mode a companion asks for."""
        return self.ap_mode == ARDUPLANE_MODE_GUIDED if self.firmware == ARDUPILOT \
            else self.offboard

    def enter_companion_mode(self, now_s: float) -> tuple[int, str | None]:
        """What a companion's DO_SET_MODE does (lockstep calls this directly)."""
        if self.firmware == ARDUPILOT:
            return self.set_mode(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUPLANE_MODE_GUIDED, 0,
                                 now_s)
        return self.set_mode(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN_MODE_OFFBOARD, 0,
                             now_s)

    @property
    def armed(self) -> bool:
        return bool(self.cmd.armed[self.i])

    @property
    def in_air(self) -> bool:
        """Not in contact with the ground (sitl.ground): every step of an airborne start."""
        on_ground = getattr(self.fleet, "on_ground", None)
        return on_ground is None or not bool(on_ground[self.i])

    @property
    def _grounded(self) -> bool:
        """There is ground under this vehicle: it started on it, or a landing put it
        there (an airborne start flies the plant alone until it lands)."""
        ground = getattr(self.fleet, "ground_d_m", None)
        return ground is not None and math.isfinite(float(ground[self.i]))

    @property
    def landed_state(self) -> int:
        """EXTENDED_SYS_STATE.landed_state: PX4 says TAKEOFF while its setpoint is a
        takeoff's (ArduPlane only ever ON_GROUND or IN_AIR); LANDING in the air while a
        landing is flown (PX4: a land setpoint; ArduPlane: the LAND flight stage)."""
        if self.firmware == PX4 and self.takeoff is not None:
            return mav.MAV_LANDED_STATE_TAKEOFF
        ld = self.nav.landing
        if ld is not None and ld.in_progress and self.in_air:
            return mav.MAV_LANDED_STATE_LANDING
        return int(arming.landed_state(self.in_air))

    @property
    def _mode_needs_position(self) -> bool:
        """PX4: the mode is one that needs a global position (not Stabilized, Altitude)."""
        return self.px4_mode not in (STABILIZED_MODE, ALTCTL_MODE)

    def setpoint_live(self, now_s: float) -> bool:
        return (self.last_setpoint_s is not None
                and now_s - self.last_setpoint_s <= self.params.setpoint_timeout_s)

    def watch_wall_clock(self, clock, speedup: float) -> None:
        """Judge setpoint loss on ``clock`` (seconds, e.g. time.monotonic) as well."""
        self._wall_clock, self._speedup = clock, float(speedup)

    def _stream_lost(self, now_s: float) -> bool:
        if self.last_setpoint_s is None:
            return True
        return self._lost(self.last_setpoint_s, self.last_setpoint_wall_s, now_s,
                          self.params.setpoint_timeout_s)

    def _lost(self, last_s: float, last_wall_s: float | None, now_s: float,
              timeout_s: float) -> bool:
        """A stream silent for longer than ``timeout_s`` in simulated time and, when the
        wall clock is watched, on the wall clock times the speedup too."""
        if now_s - last_s <= timeout_s:
            return False
        if self._wall_clock is None or last_wall_s is None:
            return True
        return (self._wall_clock() - last_wall_s) * self._speedup > timeout_s

    def _setpoint_taken(self, now_s: float) -> None:
        self.last_setpoint_s = now_s
        if self._wall_clock is not None:
            self.last_setpoint_wall_s = self._wall_clock()

    def enter_hold(self) -> None:
        """The wings-level hold (altitude and airspeed held): the offboard-loss fallback
        and every mode without navigation. PX4 says Hold."""
        if self.firmware == PX4:
            self.px4_mode = HOLD_MODE
        self.nav.stop()
        i = self.i
        if self.mode != Mode.HOLD:
            alt = float(self.fleet.altitude_m[i])
            speed = float(self.fleet.airspeed_mps[i])
            # Keep the old targets if the plant reports nonsense; never hold a NaN.
            if math.isfinite(alt):
                self.cmd.hold_alt_m[i] = alt
            if math.isfinite(speed) and speed > 0.0:
                self.cmd.hold_speed_mps[i] = speed
        self.cmd.mode[i] = Mode.HOLD

    # -- inputs -----------------------------------------------------------------------
    def on_setpoint(self, msg, now_s: float) -> str | None:
        """SET_POSITION_TARGET_LOCAL_NED already addressed to us: None if taken."""
        check = validate_setpoint(msg)
        if check.reason is not None:
            return check.reason
        return self.take_accel(check.accel_ned_mps2, now_s)

    def take_accel(self, accel_ned_mps2, now_s: float) -> str | None:
        """An acceleration setpoint (NED, m/s^2) from any transport: None if taken.

        The lockstep runner calls this directly, the endpoint through ``on_setpoint``,
        so both feed the watchdog and refuse the same values."""
        if self.firmware == ARDUPILOT:
            return "not flown by ArduPlane"
        reason = accel_refusal(accel_ned_mps2)
        if reason is not None:
            return reason
        self.cmd.accel_ned_mps2[self.i] = accel_ned_mps2
        self._setpoint_taken(now_s)
        self._kind = Mode.OFFBOARD
        if self.offboard:
            self.cmd.mode[self.i] = Mode.OFFBOARD
        return None

    def on_attitude_target(self, msg, now_s: float) -> str | None:
        """SET_ATTITUDE_TARGET already addressed to us: None if taken."""
        check = validate_attitude_target(msg)
        if check.reason is not None:
            return check.reason
        return self.take_attitude(check.roll_rad, check.pitch_rad, check.throttle, now_s)

    def take_attitude(self, roll_rad: float, pitch_rad: float, throttle: float | None,
                      now_s: float) -> str | None:
        """An attitude setpoint (roll, pitch rad; throttle 0..1, None: keep the last) from
        any transport: None if taken. The lockstep runner calls this directly, the
        endpoint through ``on_attitude_target``."""
        values = (roll_rad, pitch_rad) + (() if throttle is None else (throttle,))
        if not all(math.isfinite(v) for v in values):
            return "attitude not finite"
        if self.firmware == ARDUPILOT and self.ap_mode != ARDUPLANE_MODE_GUIDED:
            return "outside GUIDED: not flown"
        row = self.cmd.attitude[self.i]
        row[0], row[1] = roll_rad, pitch_rad
        if throttle is not None:
            row[2] = min(max(throttle, 0.0), 1.0)
        self._setpoint_taken(now_s)
        self._kind = Mode.ATTITUDE
        if self.firmware == ARDUPILOT or self.offboard:
            self.cmd.mode[self.i] = Mode.ATTITUDE
        return None

    def set_mode(self, base_mode: float, main_mode: float, sub_mode: float,
                 now_s: float) -> tuple[int, str | None]:
        """MAV_CMD_DO_SET_MODE (or SET_MODE): a custom mode, PX4's main/sub or ArduPlane's
        number (in main_mode)."""
        if not all(math.isfinite(v) for v in (base_mode, main_mode, sub_mode)):
            return DENIED, "set mode: parameters not finite"
        if not int(base_mode) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return DENIED, "set mode: only custom modes"
        if self.firmware == ARDUPILOT:
            return self._set_ardupilot_mode(main_mode, now_s)
        main, sub = int(main_mode), int(sub_mode)
        if main == PX4_MAIN_MODE_AUTO and sub == PX4_SUB_MODE_AUTO_LOITER:
            self.px4_loiter_here()
            return ACCEPTED, None
        if main == PX4_MAIN_MODE_AUTO and sub == PX4_SUB_MODE_AUTO_MISSION:
            return self.start_mission(now_s)
        if main == PX4_MAIN_MODE_AUTO and sub == PX4_SUB_MODE_AUTO_RTL:
            self.start_rtl()
            return ACCEPTED, None
        if main == PX4_MAIN_MODE_AUTO and sub == PX4_SUB_MODE_AUTO_LAND:
            return self.land_here(now_s)
        if main == PX4_MAIN_MODE_AUTO and sub == PX4_SUB_MODE_AUTO_TAKEOFF:
            return self.start_takeoff_mode(now_s)
        if main in (PX4_MAIN_MODE_STABILIZED, PX4_MAIN_MODE_ALTCTL, PX4_MAIN_MODE_POSCTL):
            if self._stick_lost(now_s, self.nav.p("COM_RC_LOSS_T")):
                return TEMPORARILY_REJECTED, "Manual control lost: mode not available"
            self.nav.stop()
            self.px4_mode = {PX4_MAIN_MODE_STABILIZED: STABILIZED_MODE,
                             PX4_MAIN_MODE_ALTCTL: ALTCTL_MODE}.get(main, POSCTL_MODE)
            self._alt_hold_m = None
            self._course_line = None
            self._pilot_step(now_s)
            return ACCEPTED, None
        if main == PX4_MAIN_MODE_OFFBOARD:
            if not self.setpoint_live(now_s):
                return TEMPORARILY_REJECTED, "Offboard refused: no setpoint stream"
            self.nav.stop()
            self.px4_mode = OFFBOARD_MODE
            self.cmd.mode[self.i] = self._kind
            return ACCEPTED, None
        return DENIED, f"mode {main}/{sub} not available (hold, mission, return, offboard)"

    # -- navigation modes ---------------------------------------------------------------
    def _nav_on(self, px4_mode: Px4Mode | None = None, ap_mode: int | None = None) -> None:
        if self.firmware == PX4 and px4_mode is not None:
            self.px4_mode = px4_mode
        if self.firmware == ARDUPILOT and ap_mode is not None:
            self.ap_mode = ap_mode
        self.cmd.mode[self.i] = Mode.NAV
        self._nav_step(self.fleet.time_s if hasattr(self.fleet, "time_s") else 0.0, force=True)

    def px4_loiter_here(self) -> None:
        pos, _, _, alt = self._state()
        self.nav.start_loiter((pos[0], pos[1]), alt)
        self._nav_on(px4_mode=HOLD_MODE)

    def start_mission(self, now_s: float) -> tuple[int, str | None]:
        """AUTO (ArduPlane) / Mission (PX4) from the current item: what a mode change or
        MAV_CMD_MISSION_START does. The lockstep runner calls this after
        ``mission.load(items)``."""
        pos, _, _, alt = self._state()
        if not self.nav.start_auto(pos, alt):
            if self.firmware == PX4:
                return TEMPORARILY_REJECTED, "Mission mode: no valid mission"
            # ArduPlane takes AUTO with nothing to fly and ends the mission at once.
            self.nav.mode, self.nav.started = mission_exec.AUTO, True
            self.nav._end_of_mission(pos, alt)
            self.texts.extend(self.nav.take_events().text)
            self._nav_on(ap_mode=ARDUPLANE_MODE_RTL)
            return ACCEPTED, None
        if self._grounded and not self.in_air and self._start_mission_takeoff(now_s):
            return ACCEPTED, None
        self._nav_on(px4_mode=MISSION_MODE, ap_mode=ARDUPLANE_MODE_AUTO)
        return ACCEPTED, None

    def start_mission_from(self, first: float, now_s: float) -> tuple[int, str | None]:
        """MAV_CMD_MISSION_START: param1 the first item (0: the current one)."""
        if math.isfinite(first) and first >= 1 and float(first).is_integer():
            if not self.mission.set_current(int(first)):
                return DENIED, f"Mission start: item {first:g} not in the mission"
        if not self.mission.mission:
            return DENIED, "Mission start: no mission"
        return self.start_mission(now_s)

    def manual_control(self, msg, now_s: float) -> None:
        """MANUAL_CONTROL (a ground station's virtual joystick): the sticks, flown in
        FBWA (ArduPlane) and Stabilized / Altitude (PX4)."""
        self.take_sticks(msg.x, msg.y, msg.z, msg.r, now_s)

    def take_sticks(self, x: float, y: float, z: float, r: float, now_s: float) -> None:
        """The sticks from any transport (the lockstep runner may call this directly)."""
        self._stick = (float(x), float(y), float(z), float(r))
        self._stick_s = now_s
        self._stick_wall_s = self._wall_clock() if self._wall_clock is not None else None

    @property
    def stick_mode(self) -> str | None:
        """The mode that flies the sticks now, if any."""
        if self.firmware == ARDUPILOT:
            return "fbwa" if self.ap_mode == ARDUPLANE_MODE_FBWA else None
        if self.px4_mode == STABILIZED_MODE:
            return "stabilized"
        if self.px4_mode == POSCTL_MODE:
            return "position"
        return "altitude" if self.px4_mode == ALTCTL_MODE else None

    def _stick_lost(self, now_s: float, timeout_s: float) -> bool:
        return self._stick_s is None or self._lost(self._stick_s, self._stick_wall_s, now_s,
                                                   timeout_s)

    def _pilot_step(self, now_s: float) -> str | None:
        """Fly the sticks in a stick mode; the RC failsafe when they stop."""
        p = self.nav.p
        if self._stick_s is None:
            return None
        if self.firmware == ARDUPILOT:
            if p("THR_FAILSAFE") == 0 or (self.stick_mode is None and self._fs_stage == 0):
                pass
            elif self._stick_lost(now_s, p("FS_LONG_TIMEOUT")) and self._fs_stage < 2:
                self._fs_stage = 2
                self.start_rtl()
                return "Failsafe. Long event on: type=2/reason=3"
            elif self._stick_lost(now_s, p("FS_SHORT_TIMEOUT")) and self._fs_stage == 0:
                self._fs_stage = 1
                pos, _, _, alt = self._state()
                self.nav.start_loiter((pos[0], pos[1]), alt)
                self._nav_on(ap_mode=ARDUPLANE_MODE_CIRCLE)
                return "Failsafe. Short event on: type=1/reason=3"
            elif self._fs_stage == 2 and not self._stick_lost(now_s, p("FS_SHORT_TIMEOUT")):
                self._fs_stage = 0        # the RC is back; RTL stays until the pilot changes
            elif self._fs_stage == 1 and not self._stick_lost(now_s, p("FS_SHORT_TIMEOUT")):
                self._fs_stage = 0
                self.nav.stop()
                self.ap_mode = ARDUPLANE_MODE_FBWA
                return "Failsafe. Short event off: reason=3"
        elif self.stick_mode is not None and self._stick_lost(now_s, p("COM_RC_LOSS_T")):
            if int(p("NAV_RCL_ACT")) == 2:
                self.start_rtl()
                return "Failsafe activated: manual control lost, Return"
            self.px4_loiter_here()
            return "Failsafe activated: manual control lost, Hold"
        mode = self.stick_mode
        if mode is None or self._stick_lost(now_s, 0.5 if self.firmware == PX4 else 1.0):
            return None
        x, y, z, r = self._stick
        i = self.i
        if mode in ("altitude", "position"):
            self._altitude_mode(now_s, x, y, z, r if mode == "position" else None)
            return None
        if self.firmware == ARDUPILOT:
            att = pilot.attitude_from_sticks(x, y, z, p("ROLL_LIMIT_DEG"),
                                             p("PTCH_LIM_MAX_DEG"), p("PTCH_LIM_MIN_DEG"))
        else:
            att = pilot.attitude_from_sticks(x, y, z, p("FW_R_LIM"), p("FW_P_LIM_MAX"),
                                             p("FW_P_LIM_MIN"))
        row = self.cmd.attitude[i]
        row[0], row[1], row[2] = att
        self.cmd.mode[i] = Mode.ATTITUDE
        return None

    def _altitude_mode(self, now_s: float, x: float, y: float, z: float,
                       r: float | None = None) -> None:
        """PX4 Altitude; with the yaw stick ``r``, Position (the course held, sitl.pilot)."""
        from sitl import navigation
        p = self.nav.p
        pos, vel, airspeed, alt = self._state()
        climb_dem, speed_dem = pilot.altitude_mode_targets(
            x, z, p("FW_T_CLMB_MAX"), p("FW_T_SINK_MAX"), p("FW_AIRSPD_MIN"),
            p("FW_AIRSPD_TRIM"), p("FW_AIRSPD_MAX"))
        sh = self.nav.speed_height()
        if abs(climb_dem) < 1e-6:
            if self._alt_hold_m is None:
                self._alt_hold_m = alt
            up = navigation.vertical_accel(alt, -vel[2], self._alt_hold_m, sh)
        else:
            self._alt_hold_m = None
            up = min(max((climb_dem + vel[2]) / (0.2 * sh.time_const_s), -sh.accel_max_mps2),
                     sh.accel_max_mps2)
        if r is not None and pilot.heading_hold_wanted(y, r):
            if self._course_line is None and \
                    abs(float(self.fleet.rates_body_rps[self.i, 2])) < pilot.HDG_HOLD_YAWRATE_THRESH_RPS:
                course = math.atan2(vel[1], vel[0])
                ahead = pilot.HDG_HOLD_DIST_NEXT_M
                self._course_line = ((pos[0], pos[1]), (pos[0] + ahead * math.cos(course),
                                                        pos[1] + ahead * math.sin(course)))
        else:
            self._course_line = None
        if self._course_line is not None:
            a_ne, b_ne = self._course_line
            lateral = navigation.npfg_line(pos, vel, a_ne, b_ne, p("NPFG_PERIOD"),
                                           p("NPFG_DAMPING"))
        else:
            roll = pilot.attitude_from_sticks(x, y, z, p("FW_R_LIM"), 0.0, 0.0)[0]
            lateral = navigation.G * math.tan(roll)
        a = navigation.accel_command(vel, lateral, up, navigation.along_accel(airspeed, speed_dem, sh),
                                     self.nav.bank_limit_rad())
        row = self.cmd.accel_ned_mps2[self.i]
        row[0], row[1], row[2] = a
        self.cmd.mode[self.i] = Mode.NAV

    def start_rtl(self) -> None:
        pos, _, _, alt = self._state()
        if self.firmware == ARDUPILOT and int(self.nav.p("RTL_AUTOLAND")) == 2 \
                and self.nav.landing_sequence_start(pos) is not None:
            self.land_start(float(getattr(self.fleet, "time_s", 0.0)))   # at once
            return
        self.nav.start_rtl(pos, alt)
        self._nav_on(px4_mode=RTL_MODE, ap_mode=ARDUPLANE_MODE_RTL)

    # -- landing (sitl.landing) ----------------------------------------------------------
    def land_here(self, now_s: float) -> tuple[int, str | None]:
        """MAV_CMD_NAV_LAND / PX4's AUTO:LAND: PX4's Land mode, circling down where it is
        (ArduPlane has no such command for a plane: the endpoint answers UNSUPPORTED)."""
        if self.firmware != PX4:
            return mav.MAV_RESULT_UNSUPPORTED, None
        if not self.in_air:
            return DENIED, "Land: already landed"
        pos, _, _, alt = self._state()
        self.nav.start_land_here(pos, alt)
        self._nav_on(px4_mode=LAND_MODE)
        return ACCEPTED, None

    def land_start(self, now_s: float) -> tuple[int, str | None]:
        """MAV_CMD_DO_LAND_START: AUTO (Mission) from the mission's landing sequence, the
        DO_LAND_START nearest the vehicle (ArduPlane's jump_to_landing_sequence; PX4's
        navigator starts the mission there too)."""
        pos, _, _, _ = self._state()
        seq = self.nav.landing_sequence_start(pos)
        if seq is None or not self.mission.set_current(seq):
            if self.firmware == ARDUPILOT:
                return mav.MAV_RESULT_FAILED, "Unable to start landing sequence"
            # PX4's navigator: CANCELLED, and the words it warns with.
            return MAV_RESULT_CANCELLED, "planned mission landing not available"
        self.nav.complete = False
        if self.firmware == ARDUPILOT:
            self.texts.append("Landing sequence start")
        return self.start_mission(now_s)

    def _landing_step(self, now_s: float) -> None:
        """Every physics step while a landing is flown: the ground under it, the
        touchdown, what the landing says; ArduPlane's RTL_AUTOLAND 1 at RTL's end."""
        ld = self.nav.landing
        if ld is None:
            if (self.firmware == ARDUPILOT and self.nav.rtl_arrived
                    and self.ap_mode == ARDUPLANE_MODE_RTL
                    and int(self.nav.p("RTL_AUTOLAND")) == 1):
                self.nav.rtl_arrived = False          # checked once, as checked_for_autoland
                g = self.nav.goal
                _, _, _, alt = self._state()
                if g is not None and abs(alt - g.alt) < 10.0 and \
                        self.nav.landing_sequence_start(self._state()[0]) is not None:
                    self.land_start(now_s)
            return
        ground = getattr(self.fleet, "ground_d_m", None)
        if ground is not None and not math.isfinite(float(ground[self.i])):
            ground[self.i] = self.home_ned_m[2]      # the ground is at home's altitude
        f = self.fleet
        ld.watch(not self.in_air, f.pos_ned_m[self.i], float(f.vel_ned_mps[self.i, 2]),
                 self.armed)
        if ld.crashed and not self.crashed:
            self.crashed = True
        self.texts.extend(ld.texts)
        self.critical.extend(ld.critical)
        self.emergency.extend(ld.emergency)
        ld.texts.clear()
        ld.critical.clear()
        ld.emergency.clear()

    def reposition(self, lat_deg: float, lon_deg: float, alt_amsl_m: float | None,
                   change_mode: bool) -> tuple[int, str | None]:
        """MAV_CMD_DO_REPOSITION: ArduPlane moves its GUIDED circle (entering GUIDED if
        asked); PX4 loiters there in Hold. NaN latitude/longitude keeps the position."""
        in_guided = self.firmware == ARDUPILOT and self.ap_mode == ARDUPLANE_MODE_GUIDED
        in_hold = self.firmware == PX4 and self.px4_mode == HOLD_MODE
        if not (change_mode or in_guided or in_hold):
            return mav.MAV_RESULT_FAILED if self.firmware == ARDUPILOT else DENIED, \
                "Reposition: not in GUIDED/Hold and no mode change asked"
        center, target_alt = self._target_or_here(lat_deg, lon_deg, alt_amsl_m)
        self.nav.start_loiter(center, target_alt,
                              mode=mission_exec.GUIDED if self.firmware == ARDUPILOT
                              else mission_exec.LOITER)
        self._nav_on(px4_mode=HOLD_MODE, ap_mode=ARDUPLANE_MODE_GUIDED)
        return ACCEPTED, None

    def orbit(self, lat_deg: float, lon_deg: float, alt_amsl_m: float,
              radius_m: float) -> tuple[int, str | None]:
        """MAV_CMD_DO_ORBIT on a fixed-wing PX4: Hold (AUTO_LOITER, Commander) circling
        the point, or where the vehicle is for NaN latitude/longitude, at the altitude or
        its own, on |param1| (NaN: NAV_LOITER_RAD), counter-clockwise for param1 < 0
        (Navigator). ArduPlane has no such command (the endpoint answers UNSUPPORTED)."""
        center, target_alt = self._target_or_here(lat_deg, lon_deg, alt_amsl_m)
        self.nav.start_loiter(center, target_alt,
                              item_radius=radius_m if math.isfinite(radius_m) else 0.0)
        self._nav_on(px4_mode=HOLD_MODE)
        return ACCEPTED, None

    def _target_or_here(self, lat_deg: float, lon_deg: float,
                        alt_amsl_m: float | None) -> tuple[tuple[float, float], float]:
        """A command's point in the plant's north-east and its altitude AMSL; where the
        vehicle is, and its altitude, for what the command leaves NaN (or None)."""
        from messages.frames import geodetic_to_ned_xyz
        pos, _, _, alt = self._state()
        o = self.origin
        if math.isfinite(lat_deg) and math.isfinite(lon_deg):
            n, e, _ = geodetic_to_ned_xyz(lat_deg, lon_deg, o.alt_amsl_m, o.lat_deg, o.lon_deg,
                                          o.alt_amsl_m)
        else:
            n, e = pos[0], pos[1]
        return (n, e), (alt_amsl_m if alt_amsl_m is not None and math.isfinite(alt_amsl_m)
                        else alt)

    def guided_position(self, item) -> bool:
        """ArduPlane's GUIDED position target: a MISSION_ITEM(_INT) with current = 2, in
        GUIDED: the circle moves there. False if not in GUIDED (ArduPlane then ignores it)."""
        if self.firmware != ARDUPILOT or self.ap_mode != ARDUPLANE_MODE_GUIDED:
            return False
        _, _, _, alt = self._state()
        self.nav.start_loiter(self.nav.item_ne(item), self.nav.item_alt(item, alt),
                              mode=mission_exec.GUIDED)
        self._nav_on()
        return True

    def set_mission_current(self, seq: float) -> tuple[int, str | None]:
        """MAV_CMD_DO_SET_MISSION_CURRENT / MISSION_SET_CURRENT."""
        if not (math.isfinite(seq) and float(seq).is_integer() and self.mission.set_current(int(seq))):
            return (mav.MAV_RESULT_FAILED if self.firmware == ARDUPILOT else DENIED,
                    f"Set mission current {seq:g}: not in the mission")
        self.nav.complete = False
        return ACCEPTED, None

    def _nav_step(self, now_s: float, force: bool = False) -> None:
        if self.nav.mode is None or self.mode not in (Mode.NAV,):
            return
        if force:
            self.nav._next_s = -1e9
        elif now_s < self.nav._next_s:
            return                        # between guidance updates the command holds
        pos, vel, airspeed, alt = self._state()
        try:
            # The pitch only a landing reads (its pitch limits, sitl.landing).
            pitch = float(self.fleet.euler_rad[self.i, 1]) if self.nav.landing is not None else 0.0
            a = self.nav.update(now_s, pos, vel, airspeed, alt, pitch)
        except (ArithmeticError, ValueError, IndexError):
            # A mission the checks let through and the navigator can't fly: never stop
            # the host for it; the vehicle flies the wings-level hold and says so.
            log.exception("vehicle %d: navigation failed", self.i)
            self.enter_hold()
            self.texts.append("Navigation error: holding")
            return
        if a is not None and not all(math.isfinite(v) for v in a):
            self.enter_hold()
            self.texts.append("Navigation error: holding")
            return
        ev = self.nav.take_events()
        self.texts.extend(ev.text)
        self.reached.extend(ev.reached)
        if ev.mode == mission_exec.RTL:
            if self.firmware == PX4:
                self.px4_mode = RTL_MODE
            else:
                self.ap_mode = ARDUPLANE_MODE_RTL
        if a is not None:
            row = self.cmd.accel_ned_mps2[self.i]
            row[0], row[1], row[2] = a

    def set_standard_mode(self, standard_mode: float, now_s: float) -> tuple[int, str | None]:
        """MAV_CMD_DO_SET_STANDARD_MODE (MAVLink 2's firmware-neutral modes): the ones
        this vehicle has, mapped as ArduPlane and PX4 map them; others DENIED."""
        if not math.isfinite(standard_mode) or not float(standard_mode).is_integer():
            return DENIED, "standard mode: not an integer"
        sm = int(standard_mode)
        hold = (mav.MAV_STANDARD_MODE_POSITION_HOLD, mav.MAV_STANDARD_MODE_ORBIT,
                mav.MAV_STANDARD_MODE_SAFE_RECOVERY)
        if sm not in hold:
            return DENIED, f"standard mode {sm} not available (position hold, orbit, recovery)"
        if self.firmware == ARDUPILOT:
            number = ARDUPLANE_MODE_RTL if sm == mav.MAV_STANDARD_MODE_SAFE_RECOVERY \
                else ARDUPLANE_MODE_LOITER
            return self._set_ardupilot_mode(number, now_s)
        if sm == mav.MAV_STANDARD_MODE_SAFE_RECOVERY:
            self.start_rtl()
        else:
            self.px4_loiter_here()
        return ACCEPTED, None

    def _set_ardupilot_mode(self, number: float, now_s: float) -> tuple[int, str | None]:
        if not float(number).is_integer() or int(number) not in ARDUPLANE_MODES:
            return DENIED, f"mode {number:g} not available"
        number = int(number)
        if number == ARDUPLANE_MODE_AUTO:
            return self.start_mission(now_s)
        if number == ARDUPLANE_MODE_RTL:
            self.start_rtl()
            return ACCEPTED, None
        if number == ARDUPLANE_MODE_TAKEOFF:
            return self.start_takeoff_mode(now_s)
        if number in (ARDUPLANE_MODE_LOITER, ARDUPLANE_MODE_GUIDED, ARDUPLANE_MODE_CIRCLE):
            # All circle where they were entered (ModeLoiter, ModeGuided::_enter; CIRCLE
            # banks gently without a position, a loiter here); GUIDED flies a live
            # attitude target over that.
            pos, _, _, alt = self._state()
            self.nav.start_loiter((pos[0], pos[1]), alt,
                                  mode=mission_exec.GUIDED if number == ARDUPLANE_MODE_GUIDED
                                  else mission_exec.LOITER)
            self._nav_on(ap_mode=number)
            if number == ARDUPLANE_MODE_GUIDED and self.setpoint_live(now_s):
                self.cmd.mode[self.i] = Mode.ATTITUDE
            return ACCEPTED, None
        self.enter_hold()
        self.ap_mode = number
        return ACCEPTED, None

    def arm_disarm(self, arm: float, force: float, now_s: float | None = None
                   ) -> tuple[int, str | None]:
        """MAV_CMD_COMPONENT_ARM_DISARM: param1 1 arm / 0 disarm, param2 21196 force.
        Arming runs the firmware's pre-arm checks (sitl.arming); their lines go out as
        critical STATUSTEXTs (``critical``)."""
        if arm == 1.0:
            now = float(getattr(self.fleet, "time_s", 0.0)) if now_s is None else now_s
            result, lines = self.arming.arm(now, self.armed, force, self.fix_type(),
                                            self._mode_needs_position, self.in_air)
            if result == ACCEPTED:
                self.cmd.armed[self.i] = True
                self.texts.extend(lines)
            else:
                self.critical.extend(lines)
            return result, None
        if arm == 0.0:
            if not self.armed:
                return ACCEPTED, None
            if self.in_air and force != FORCE_DISARM_MAGIC:
                return DENIED, "Disarming denied: vehicle in air"
            self.cmd.armed[self.i] = False
            return ACCEPTED, "Disarmed by force in air" if self.in_air else None
        return DENIED, "arm/disarm: param1 must be 0 or 1"

    def _fence_step(self, now_s: float) -> None:
        """The geofence check, and the action a new breach calls for."""
        if self.fence.idle(now_s):
            return
        pos, _, _, alt = self._state()
        act = self.fence.step(now_s, pos, alt, self.armed, self.custom_mode)
        if act is None:
            return
        if act.kind == fence_monitor.ACTION_RTL:
            self.start_rtl()
        elif act.kind == fence_monitor.ACTION_HOLD:
            self.px4_loiter_here()
        else:                          # ArduPlane's GUIDED to the fence's return point
            self.nav.start_loiter(act.point_ne, act.alt_amsl_m, mode=mission_exec.GUIDED)
            self._nav_on(ap_mode=ARDUPLANE_MODE_GUIDED)
        self.fence.recovering(self.custom_mode)

    def tick(self, now_s: float) -> str | None:
        """Once per physics step, before it: the geofence (a few times a second), the
        offboard loss watchdog (PX4), the GUIDED attitude timeout (ArduPilot)."""
        if now_s >= self.fence.next_s:
            self._fence_step(now_s)
        if self.nav.landing is not None or self.nav.rtl_arrived:
            self._landing_step(now_s)
        if self._grounded:            # a vehicle with no ground under it never lands
            disarm = self.arming.auto_disarm(now_s, self.armed, self.in_air,
                                             self.firmware == ARDUPILOT
                                             and self.ap_mode == ARDUPLANE_MODE_AUTO)
            if disarm is not None:
                self.cmd.armed[self.i] = False
                self.texts.append(disarm)
        text = self._pilot_step(now_s)
        if text is not None:
            return text
        if self.takeoff is not None and self._takeoff_step(now_s):
            return None
        if self.firmware == ARDUPILOT:
            if (self.mode == Mode.ATTITUDE and self.ap_mode == ARDUPLANE_MODE_GUIDED
                    and self._stream_lost(now_s)):
                # Back to navigating: the GUIDED circle about the point GUIDED was
                # entered at (ModeGuided::update falls back to calc_nav_roll).
                if self.nav.mode is None:
                    pos, _, _, alt = self._state()
                    self.nav.start_loiter((pos[0], pos[1]), alt, mode=mission_exec.GUIDED)
                self._nav_on()
                return (f"GUIDED attitude older than {self.params.setpoint_timeout_s:g} s: "
                        "loitering")
            self._nav_step(now_s)
            return None
        if self.offboard and self._stream_lost(now_s):
            self.enter_hold()
            return (f"Offboard setpoints lost for {self.params.setpoint_timeout_s:g} s: "
                    "holding")
        self._nav_step(now_s)
        return None

    # -- takeoff (sitl.takeoff) -----------------------------------------------------------
    def _takeoff_params(self, *names: str) -> list[float]:
        tables = takeoff.ARDUPLANE_TAKEOFF_PARAMS | takeoff.PX4_TAKEOFF_PARAMS
        return [float(self.nav.params.get(n, tables[n][0])) for n in names]

    def _begin_takeoff(self, target_alt_m: float, pitch_floor_deg: float, mode_takeoff: bool,
                       toward_ne=None, seq: int | None = None) -> None:
        pos, _, _, alt = self._state()
        yaw = float(self.fleet.euler_rad[self.i][2])
        self.takeoff = takeoff.Takeoff(self.firmware, self.nav.params, self.nav.p, pos[:2], yaw,
                                       alt, target_alt_m, pitch_floor_deg, mode_takeoff,
                                       toward_ne, seq)
        self._takeoff_step(float(getattr(self.fleet, "time_s", 0.0)))

    def start_takeoff_mode(self, now_s: float, alt_amsl_m: float = math.nan,
                           toward_ne=None) -> tuple[int, str | None]:
        """ArduPlane's TAKEOFF mode (TKOFF_ALT above here) or PX4's Takeoff (``alt_amsl_m``,
        NaN: MIS_TAKEOFF_ALT above home, never below it), from the ground; in the air
        both loiter at that altitude (ArduPlane climbing to it first)."""
        pos, _, _, alt = self._state()
        if self.firmware == ARDUPILOT:
            tk_alt, lvl_pitch = self._takeoff_params("TKOFF_ALT", "TKOFF_LVL_PITCH")
            self.ap_mode = ARDUPLANE_MODE_TAKEOFF
            if self.in_air:
                home_rel = alt - self.nav.home_alt
                self.texts.append("Above TKOFF alt - loitering" if home_rel >= tk_alt else
                                  "Climbing to TKOFF alt then loitering")
                self.nav.start_loiter((pos[0], pos[1]), max(alt, self.nav.home_alt + tk_alt))
                self._nav_on()
                return ACCEPTED, None
            self.nav.stop()
            self._begin_takeoff(alt + tk_alt, lvl_pitch, True)
            return ACCEPTED, None
        min_m = self._takeoff_params("MIS_TAKEOFF_ALT")[0]
        floor_alt = self.nav.home_alt + min_m
        line = f"Using minimum takeoff altitude: {min_m:.2f} m"
        if not math.isfinite(alt_amsl_m):
            self.texts.append(line)               # navigator's Takeoff: info only
            alt_amsl_m = floor_alt
        elif alt_amsl_m < floor_alt:
            if alt_amsl_m < floor_alt - 0.1:      # it does not complain within 10 cm
                self.critical.append(line)
            alt_amsl_m = floor_alt
        self.px4_mode = TAKEOFF_MODE
        if self.in_air:
            if alt_amsl_m < alt:
                self.critical.append("Already higher than takeoff altitude")
            self.nav.start_loiter((pos[0], pos[1]), max(alt, alt_amsl_m))
            self._nav_on(px4_mode=HOLD_MODE)
            return ACCEPTED, None
        self.nav.stop()
        self._begin_takeoff(alt_amsl_m, self._takeoff_params("FW_TKO_PITCH_MIN")[0], True,
                            toward_ne)
        return ACCEPTED, None

    def nav_takeoff_command(self, lat_deg: float, lon_deg: float, alt_amsl_m: float,
                            now_s: float) -> tuple[int, str | None]:
        """MAV_CMD_NAV_TAKEOFF (COMMAND_LONG): PX4's commander switches to Takeoff (armed
        or not: arming then starts it); a fixed-wing ArduPlane refuses it FAILED (only
        its quadplane takes a user takeoff: TAKEOFF mode is the plane's way)."""
        if self.firmware == ARDUPILOT:
            return mav.MAV_RESULT_FAILED, None
        toward = None
        if math.isfinite(lat_deg) and math.isfinite(lon_deg) and (lat_deg or lon_deg):
            from messages.frames import geodetic_to_ned_xyz
            o = self.origin
            n, e, _ = geodetic_to_ned_xyz(lat_deg, lon_deg, o.alt_amsl_m, o.lat_deg, o.lon_deg,
                                          o.alt_amsl_m)
            toward = (n, e)
        return self.start_takeoff_mode(now_s, alt_amsl_m, toward)

    def _start_mission_takeoff(self, now_s: float) -> bool:
        """AUTO / Mission on the ground at a NAV_TAKEOFF: fly it as a takeoff."""
        seq = self.mission.current_seq
        items = self.mission.items
        if not 0 <= seq < len(items) or items[seq].command != mi.NAV_TAKEOFF:
            return False
        it = items[seq]
        _, _, _, alt = self._state()
        if self.firmware == ARDUPILOT:
            self.ap_mode = ARDUPLANE_MODE_AUTO
            floor = takeoff.arduplane_pitch_floor_deg(it.param1)
            toward = None
        else:
            self.px4_mode = MISSION_MODE
            floor = self._takeoff_params("FW_TKO_PITCH_MIN")[0]
            toward = self.nav.item_ne(it) if self.nav.has_position(it) else None
        self._begin_takeoff(self.nav.item_alt(it, alt), floor, False, toward, seq)
        return True

    def _takeoff_wanted(self) -> bool:
        t = self.takeoff
        if t is None:
            return False
        if t.seq is None:
            return self.ap_mode == ARDUPLANE_MODE_TAKEOFF if self.firmware == ARDUPILOT \
                else self.px4_mode == TAKEOFF_MODE
        in_mission = self.ap_mode == ARDUPLANE_MODE_AUTO if self.firmware == ARDUPILOT \
            else self.px4_mode == MISSION_MODE
        return in_mission and self.nav.mode == mission_exec.AUTO \
            and self.mission.current_seq == t.seq

    def _takeoff_step(self, now_s: float) -> bool:
        """Fly the takeoff this tick; False (and dropped) once its mode has been left."""
        t = self.takeoff
        if t is None or not self._takeoff_wanted():
            self.takeoff = None
            return False
        f, i = self.fleet, self.i
        pos, vel, airspeed, alt = self._state()
        roll, pitch, _ = (float(v) for v in f.euler_rad[i])
        att = t.update(now_s, pos, vel, airspeed, alt, roll, pitch, self.armed, not self.in_air)
        if t.reset_integrators and getattr(f, "integrators", None) is not None:
            f.integrators[i] = 0.0            # what the ground wound up (docs/sitl.md)
        t.reset_integrators = False
        self.texts.extend(t.texts)
        t.texts.clear()
        if t.done:
            self.takeoff = None
            if t.seq is not None:
                self.nav.item_done(t.seq, pos)
                self._nav_on()
            else:
                self.nav.start_loiter(t.loiter_point(), t.target_alt_m)
                self._nav_on(px4_mode=HOLD_MODE)
            return True
        row = self.cmd.attitude[i]
        row[0], row[1], row[2] = att
        self.cmd.mode[i] = Mode.ATTITUDE
        return True
