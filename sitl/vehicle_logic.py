"""One vehicle's modes, arming and setpoint watchdog, as PX4's commander would run them.

No sockets: the endpoint decodes a message and calls one method here, which writes row i
of the Fleet's ``Commands`` and returns a MAV_RESULT (and, where the user should be told,
a STATUSTEXT line). Times are simulated seconds (``fleet.time_s``), so a sped-up run
times out exactly like a real-time one.

PX4 rules kept:
- OFFBOARD needs a live setpoint stream to be entered (TEMPORARILY_REJECTED otherwise,
  as commander answers a mode switch it refuses) and falls back to hold when the stream
  has been silent for longer than COM_OF_LOSS_T.
- Disarming in the air is DENIED unless forced (param2 = 21196).
- Hold (AUTO/LOITER) captures the current altitude and airspeed on entry.
- OFFBOARD flies the kind of setpoint that came last: an acceleration
  (SET_POSITION_TARGET_LOCAL_NED, our BTT autopilot) or an attitude (SET_ATTITUDE_TARGET,
  as PX4 fixed-wing flies it); either keeps the stream live.

The ``ardupilot`` personality is an ArduPlane as a client sees it (ArduPlane/
GCS_Mavlink.cpp, mode.h):
- its own custom_mode numbers (messages.mavlink_profile.ARDUPLANE_MODES); every one is
  accepted. With no RC, mission or rally points here, every mode but GUIDED flies the
  hold (wings level, altitude and airspeed held), which is what LOITER and RTL look like
  from far enough away.
- GUIDED flies SET_ATTITUDE_TARGET; one that is older than GUIDED_TIMEOUT (default 3 s)
  is dropped and the vehicle flies level, held flight, still in GUIDED. GUIDED needs no
  stream to be entered.
- SET_ATTITUDE_TARGET outside GUIDED, and acceleration-only setpoints in any mode, are
  not flown (ArduPlane ignores them; we count them).
"""
from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mav

from messages.mavlink_profile import (
    ARDUPLANE_MODE_GUIDED,
    ARDUPLANE_MODE_LOITER,
    ARDUPLANE_MODE_RTL,
    ARDUPLANE_MODES,
    AUTOPILOT_ARDUPILOT,
    AUTOPILOT_PX4,
    HOLD_MODE,
    OFFBOARD_MODE,
    PX4_MAIN_MODE_AUTO,
    PX4_MAIN_MODE_OFFBOARD,
    PX4_SUB_MODE_AUTO_LOITER,
    accel_refusal,
    encode_px4_custom_mode,
    validate_attitude_target,
    validate_setpoint,
)
from sitl.modes import Mode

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

    def __init__(self, fleet, cmd, i: int, params, firmware: str = PX4):
        if firmware not in FIRMWARES:
            raise ValueError(f"firmware {firmware!r}: expected one of {', '.join(FIRMWARES)}")
        self.fleet, self.cmd, self.i, self.params = fleet, cmd, i, params
        self.firmware = firmware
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

    # -- state ------------------------------------------------------------------------
    @property
    def mode(self) -> int:
        return int(self.cmd.mode[self.i])

    @property
    def offboard(self) -> bool:
        """PX4: in OFFBOARD (the kernel flies either setpoint kind; HOLD is AUTO/LOITER)."""
        return self.firmware == PX4 and self.mode != Mode.HOLD

    @property
    def autopilot(self) -> int:
        """HEARTBEAT.autopilot."""
        return AUTOPILOT_ARDUPILOT if self.firmware == ARDUPILOT else AUTOPILOT_PX4

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode, in the firmware's numbering."""
        if self.firmware == ARDUPILOT:
            return self.ap_mode
        return encode_px4_custom_mode(OFFBOARD_MODE if self.offboard else HOLD_MODE)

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
        return True  # no ground model: every vehicle flies from start to end

    def setpoint_live(self, now_s: float) -> bool:
        return (self.last_setpoint_s is not None
                and now_s - self.last_setpoint_s <= self.params.setpoint_timeout_s)

    def watch_wall_clock(self, clock, speedup: float) -> None:
        """Judge setpoint loss on ``clock`` (seconds, e.g. time.monotonic) as well."""
        self._wall_clock, self._speedup = clock, float(speedup)

    def _stream_lost(self, now_s: float) -> bool:
        if self.setpoint_live(now_s):
            return False
        if self._wall_clock is None or self.last_setpoint_wall_s is None:
            return True
        wall_age_s = self._wall_clock() - self.last_setpoint_wall_s
        return wall_age_s * self._speedup > self.params.setpoint_timeout_s

    def _setpoint_taken(self, now_s: float) -> None:
        self.last_setpoint_s = now_s
        if self._wall_clock is not None:
            self.last_setpoint_wall_s = self._wall_clock()

    def enter_hold(self) -> None:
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
            self.enter_hold()
            return ACCEPTED, None
        if main == PX4_MAIN_MODE_OFFBOARD:
            if not self.setpoint_live(now_s):
                return TEMPORARILY_REJECTED, "Offboard refused: no setpoint stream"
            self.cmd.mode[self.i] = self._kind
            return ACCEPTED, None
        return DENIED, f"mode {main}/{sub} not available (hold, offboard)"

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
        self.enter_hold()
        return ACCEPTED, None

    def _set_ardupilot_mode(self, number: float, now_s: float) -> tuple[int, str | None]:
        if not float(number).is_integer() or int(number) not in ARDUPLANE_MODES:
            return DENIED, f"mode {number:g} not available"
        self.ap_mode = int(number)
        if self.ap_mode == ARDUPLANE_MODE_GUIDED and self.setpoint_live(now_s):
            self.cmd.mode[self.i] = Mode.ATTITUDE
        else:
            self.enter_hold()
        return ACCEPTED, None

    def arm_disarm(self, arm: float, force: float) -> tuple[int, str | None]:
        """MAV_CMD_COMPONENT_ARM_DISARM: param1 1 arm / 0 disarm, param2 21196 force."""
        if arm == 1.0:
            self.cmd.armed[self.i] = True
            return ACCEPTED, None
        if arm == 0.0:
            if not self.armed:
                return ACCEPTED, None
            if self.in_air and force != FORCE_DISARM_MAGIC:
                return DENIED, "Disarming denied: vehicle in air"
            self.cmd.armed[self.i] = False
            return ACCEPTED, "Disarmed by force in air" if self.in_air else None
        return DENIED, "arm/disarm: param1 must be 0 or 1"

    def tick(self, now_s: float) -> str | None:
        """Once per physics step, before it: the offboard loss watchdog (PX4), the GUIDED
        attitude timeout (ArduPilot)."""
        if self.firmware == ARDUPILOT:
            if self.mode == Mode.ATTITUDE and self._stream_lost(now_s):
                self.enter_hold()
                return (f"GUIDED attitude older than {self.params.setpoint_timeout_s:g} s: "
                        "level hold")
            return None
        if self.offboard and self._stream_lost(now_s):
            self.enter_hold()
            return (f"Offboard setpoints lost for {self.params.setpoint_timeout_s:g} s: "
                    "holding")
        return None
