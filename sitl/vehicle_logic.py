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
"""
from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mav

from messages.mavlink_profile import (
    PX4_MAIN_MODE_AUTO,
    PX4_MAIN_MODE_OFFBOARD,
    PX4_SUB_MODE_AUTO_LOITER,
    accel_refusal,
    validate_setpoint,
)
from sitl.modes import Mode

FORCE_DISARM_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: disarm even in the air

ACCEPTED = mav.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = mav.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mav.MAV_RESULT_DENIED


class VehicleControl:
    """Row ``i`` of ``cmd``; reads ``fleet`` only to capture hold targets."""

    def __init__(self, fleet, cmd, i: int, params):
        self.fleet, self.cmd, self.i, self.params = fleet, cmd, i, params
        self.last_setpoint_s: float | None = None

    # -- state ------------------------------------------------------------------------
    @property
    def mode(self) -> int:
        return int(self.cmd.mode[self.i])

    @property
    def armed(self) -> bool:
        return bool(self.cmd.armed[self.i])

    @property
    def in_air(self) -> bool:
        return True  # no ground model: every vehicle flies from start to end

    def setpoint_live(self, now_s: float) -> bool:
        return (self.last_setpoint_s is not None
                and now_s - self.last_setpoint_s <= self.params.setpoint_timeout_s)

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
        reason = accel_refusal(accel_ned_mps2)
        if reason is not None:
            return reason
        self.cmd.accel_ned_mps2[self.i] = accel_ned_mps2
        self.last_setpoint_s = now_s
        return None

    def set_mode(self, base_mode: float, main_mode: float, sub_mode: float,
                 now_s: float) -> tuple[int, str | None]:
        """MAV_CMD_DO_SET_MODE (or SET_MODE): a PX4 custom main/sub mode."""
        if not all(math.isfinite(v) for v in (base_mode, main_mode, sub_mode)):
            return DENIED, "set mode: parameters not finite"
        if not int(base_mode) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return DENIED, "set mode: only PX4 custom modes"
        main, sub = int(main_mode), int(sub_mode)
        if main == PX4_MAIN_MODE_AUTO and sub == PX4_SUB_MODE_AUTO_LOITER:
            self.enter_hold()
            return ACCEPTED, None
        if main == PX4_MAIN_MODE_OFFBOARD:
            if not self.setpoint_live(now_s):
                return TEMPORARILY_REJECTED, "Offboard refused: no setpoint stream"
            self.cmd.mode[self.i] = Mode.OFFBOARD
            return ACCEPTED, None
        return DENIED, f"mode {main}/{sub} not available (hold, offboard)"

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
        """Once per physics step, before it: the offboard loss watchdog."""
        if self.mode == Mode.OFFBOARD and not self.setpoint_live(now_s):
            self.enter_hold()
            return (f"Offboard setpoints lost for {self.params.setpoint_timeout_s:g} s: "
                    "holding")
        return None
