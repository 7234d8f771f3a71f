"""Arming, disarming and the landed state, as ArduPlane and PX4 decide and report them
(docs/references.md, "Arming and the ground").

Pure: ``Arming`` holds one vehicle's arming timers and answers with a MAV_RESULT and the
STATUSTEXT lines the firmware sends; sitl.vehicle_logic writes the armed flag and
passes the vehicle's state (in the air or not, its GNSS fix, its mode).

Kept from the firmware:
- Arming runs the pre-arm checks unless forced; a failure is refused with the firmware's
  code and words. ArduPlane (GCS_Common.cpp, AP_Arming): MAV_RESULT_FAILED and one
  "PreArm: ..." line per failing check, e.g. "PreArm: GPS 1: Bad fix" without a 3D fix;
  ARMING_CHECK 0 skips them; param2 2989 (and 21196 since 4.5) forces. PX4 (Commander,
  health_and_arming_checks): TEMPORARILY_REJECTED, "Preflight Fail: ..." per failing
  check and "Arming denied: Resolve system health failures first"; the modes that need a
  global position (Hold, Mission, Return, Offboard) refuse without one; param2 21196
  forces. Arming an armed vehicle is ACCEPTED on both.
- Auto-disarm on the ground, PX4: armed and landed for COM_DISARM_PRFLT (10 s) when it
  has not taken off since arming, COM_DISARM_LAND (2 s) once it has; <= 0 turns either
  off. ArduPlane has no pre-flight auto-disarm: it disarms LAND_DISARMDELAY (20 s)
  after the touchdown of a landing it flew in AUTO (disarm_if_autoland_complete).
- EXTENDED_SYS_STATE.landed_state from the contact: ON_GROUND or IN_AIR (the takeoff and
  landing states come with the takeoff and landing modes).
"""
from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mav

PX4, ARDUPILOT = "px4", "ardupilot"
PX4_FORCE_MAGIC = 21196             # Commander: param2 21196 skips the checks
ARDUPILOT_FORCE_ARM_MAGIC = 2989    # GCS.h magic_force_arm_value
ARDUPILOT_FORCE_MAGIC = 21196       # magic_force_arm_disarm_value (4.5+)
GPS_FIX_3D = mav.GPS_FIX_TYPE_3D_FIX
# ArduPlane's ARMING_CHECK bits that include the GNSS check (AP_Arming: ALL 1, GPS 8).
ARMING_CHECK_ALL, ARMING_CHECK_GPS = 1, 8

# The firmware's parameters, names and defaults: (default, min, max).
PX4_ARMING_PARAMS: dict[str, tuple[float, float, float]] = {
    "COM_DISARM_PRFLT": (10.0, -1.0, 300.0),     # s after arming without a takeoff
    "COM_DISARM_LAND": (2.0, -1.0, 20.0),        # s after a touchdown
}
ARDUPLANE_ARMING_PARAMS: dict[str, tuple[float, float, float]] = {
    "ARMING_CHECK": (1.0, 0.0, 2.0 ** 24),       # bitmask, 1 all, 0 none
    "LAND_DISARMDELAY": (20.0, 0.0, 127.0),      # s after an AUTO landing's touchdown
}


class Arming:
    """One vehicle's arming decisions; ``params``: its parameter values by name (the
    ParamTable's ``nav``, which PARAM_SET changes in place), the defaults where absent."""

    def __init__(self, firmware: str, params: dict[str, float]):
        self.firmware, self.params = firmware, params
        self._defaults = ARDUPLANE_ARMING_PARAMS if firmware == ARDUPILOT else PX4_ARMING_PARAMS
        self.took_off = False              # since the last arming
        self._landed_since_s: float | None = None

    def p(self, name: str) -> float:
        return float(self.params.get(name, self._defaults[name][0]))

    def forced(self, param2: float) -> bool:
        """param2 the firmware's force value (MAVSDK sends NaN for unused params)."""
        if not math.isfinite(param2):
            return False
        if self.firmware == ARDUPILOT:
            return param2 in (ARDUPILOT_FORCE_ARM_MAGIC, ARDUPILOT_FORCE_MAGIC)
        return round(param2) == PX4_FORCE_MAGIC

    def prearm_failures(self, fix_type: int, needs_position: bool) -> list[str]:
        """The failing checks, in the firmware's words (none: may arm)."""
        if self.firmware == ARDUPILOT:
            mask = int(self.p("ARMING_CHECK"))
            if mask & (ARMING_CHECK_ALL | ARMING_CHECK_GPS) and fix_type < GPS_FIX_3D:
                return ["PreArm: GPS 1: Bad fix"]
            return []
        if needs_position and fix_type < GPS_FIX_3D:
            return ["Preflight Fail: No valid global position estimate"]
        return []

    def arm(self, now_s: float, armed: bool, param2: float, fix_type: int,
            needs_position: bool, in_air: bool) -> tuple[int, list[str]]:
        """MAV_CMD_COMPONENT_ARM_DISARM param1 = 1: the result and the texts."""
        if armed:
            return mav.MAV_RESULT_ACCEPTED, []
        if not self.forced(param2):
            failures = self.prearm_failures(fix_type, needs_position)
            if failures:
                if self.firmware == ARDUPILOT:
                    return mav.MAV_RESULT_FAILED, failures
                return (mav.MAV_RESULT_TEMPORARILY_REJECTED,
                        failures + ["Arming denied: Resolve system health failures first"])
        self.took_off = in_air
        self._landed_since_s = None if in_air else now_s
        return mav.MAV_RESULT_ACCEPTED, [] if self.firmware == ARDUPILOT else \
            ["Armed by external command"]

    def auto_disarm(self, now_s: float, armed: bool, in_air: bool, auto_mode: bool) -> str | None:
        """Once a tick: the text of an auto-disarm due now, else None. ``auto_mode``:
        ArduPlane in AUTO (its landing disarm is an AUTO landing's)."""
        if not armed:
            self._landed_since_s = None
            return None
        if in_air:
            self.took_off = True
            self._landed_since_s = None
            return None
        if self._landed_since_s is None:
            self._landed_since_s = now_s
        on_ground_s = now_s - self._landed_since_s
        if self.firmware == ARDUPILOT:
            delay = self.p("LAND_DISARMDELAY")
            if self.took_off and auto_mode and delay > 0 and on_ground_s >= delay:
                return "Auto disarmed"
            return None
        if self.took_off:
            delay, why = self.p("COM_DISARM_LAND"), "landing"
        else:
            delay, why = self.p("COM_DISARM_PRFLT"), "auto preflight disarming"
        if delay > 0 and on_ground_s >= delay:
            return f"Disarmed by {why}"
        return None


def landed_state(in_air):
    """EXTENDED_SYS_STATE.landed_state of vehicles neither taking off nor landing (a bool
    or an array of them)."""
    return np.where(in_air, mav.MAV_LANDED_STATE_IN_AIR, mav.MAV_LANDED_STATE_ON_GROUND)
