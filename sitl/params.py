"""The vehicle's MAVLink parameters: the autopilot's gains and limits plus the offboard
setpoint timeout, as PARAM_VALUE-sized names (16 characters at most) over REAL32 values.

Pure: a ``ParamTable`` maps ids to values and validates a set; the endpoint does the
wire side and hands accepted autopilot values to ``Fleet.set_params``.
"""
from __future__ import annotations

import dataclasses
import math
import struct
import zlib

from pymavlink.dialects.v20 import common as mav

from messages.mavlink_profile import SETPOINT_TIMEOUT_DEFAULT_S, SETPOINT_TIMEOUT_PARAM

PARAM_ID_MAX_LEN = 16  # PARAM_VALUE.param_id is char[16]
# Word abbreviations for field names too long for a param id (units stay, STYLE.md 3).
_ABBREV = {"ACCEL": "ACC", "AIRSPEED": "ASPD", "DESIGN": "DSGN", "INT_MAX": "IMAX"}
SETPOINT_TIMEOUT_RANGE_S = (0.05, 60.0)


def param_id_for(field_name: str) -> str:
    """A stable <= 16-character param id for an AutopilotParams field name."""
    pid = field_name.upper()
    if len(pid) <= PARAM_ID_MAX_LEN:
        return pid
    for long, short in _ABBREV.items():
        pid = pid.replace(long, short)
    # Still too long: drop underscores from the left (HOLD_ACC_MAX_MPS2 -> HOLDACC_MAX_MPS2).
    while len(pid) > PARAM_ID_MAX_LEN and "_" in pid[:-1]:
        pid = pid.replace("_", "", 1)
    if len(pid) > PARAM_ID_MAX_LEN:
        pid = pid[:11] + "_" + f"{zlib.crc32(field_name.encode()) & 0xFFFF:04X}"
    return pid


# Navigation parameters by firmware, with the firmware's names, defaults and ranges
# (docs/references.md, "Navigation parameters"): (default, min, max). The cruise airspeed
# is the paper MAV's trim speed, not the firmware's default for a larger airframe.
# ArduPlane's are the names of 4.5 and later, which renamed the centidegree and
# centimetre ones (ARDUPLANE_RENAMED_4_5); a PARAM_SET of an old name is refused, as
# 4.5 refuses it (the conversion runs once, on the stored values, at the upgrade).
ARDUPLANE_NAV_PARAMS: dict[str, tuple[float, float, float]] = {
    "WP_RADIUS": (90.0, 1.0, 32767.0),          # m, turn anticipation bound
    "WP_LOITER_RAD": (60.0, -32767.0, 32767.0),  # m, sign = direction (+ clockwise)
    "RTL_RADIUS": (0.0, -32767.0, 32767.0),      # m, 0: WP_LOITER_RAD
    "NAVL1_PERIOD": (17.0, 1.0, 60.0),           # s
    "NAVL1_DAMPING": (0.75, 0.6, 1.0),
    "ROLL_LIMIT_DEG": (45.0, 0.0, 90.0),         # deg
    "PTCH_LIM_MAX_DEG": (20.0, 0.0, 90.0),       # deg
    "PTCH_LIM_MIN_DEG": (-25.0, -90.0, 0.0),     # deg
    "RTL_ALTITUDE": (100.0, -1.0, 1000.0),       # m above home, -1: the current altitude
    "AIRSPEED_CRUISE": (15.0, 5.0, 100.0),       # m/s
    "AIRSPEED_MIN": (9.0, 5.0, 100.0),           # m/s
    "AIRSPEED_MAX": (22.0, 5.0, 100.0),          # m/s
    "TECS_CLMB_MAX": (5.0, 0.1, 20.0),           # m/s
    "TECS_SINK_MAX": (5.0, 0.0, 20.0),           # m/s
    "TECS_TIME_CONST": (5.0, 3.0, 10.0),         # s
    "THR_FAILSAFE": (1.0, 0.0, 2.0),             # RC failsafe on
    "FS_SHORT_TIMEOUT": (1.5, 1.0, 100.0),       # s: CIRCLE
    "FS_LONG_TIMEOUT": (5.0, 1.0, 300.0),        # s: RTL
}
ARDUPLANE_RENAMED_4_5 = {"LIM_ROLL_CD": "ROLL_LIMIT_DEG", "LIM_PITCH_MAX": "PTCH_LIM_MAX_DEG",
                         "LIM_PITCH_MIN": "PTCH_LIM_MIN_DEG", "ALT_HOLD_RTL": "RTL_ALTITUDE",
                         "TRIM_ARSPD_CM": "AIRSPEED_CRUISE", "ARSPD_FBW_MIN": "AIRSPEED_MIN",
                         "ARSPD_FBW_MAX": "AIRSPEED_MAX"}
PX4_NAV_PARAMS: dict[str, tuple[float, float, float]] = {
    "NAV_ACC_RAD": (10.0, 0.05, 200.0),          # m
    "NAV_LOITER_RAD": (80.0, 25.0, 1000.0),      # m
    "NPFG_PERIOD": (10.0, 1.0, 100.0),           # s
    "NPFG_DAMPING": (0.7, 0.1, 1.0),
    "NPFG_SW_DST_MLT": (0.32, 0.0, 1.0),
    "FW_R_LIM": (50.0, 35.0, 65.0),              # deg
    "FW_P_LIM_MAX": (30.0, 0.0, 60.0),           # deg
    "FW_P_LIM_MIN": (-30.0, -60.0, 0.0),         # deg
    "RTL_RETURN_ALT": (60.0, 0.0, 150.0),        # m above home
    "FW_AIRSPD_TRIM": (15.0, 0.5, 40.0),         # m/s
    "FW_AIRSPD_MIN": (10.0, 0.5, 40.0),          # m/s
    "FW_AIRSPD_MAX": (20.0, 0.5, 40.0),          # m/s
    "FW_T_CLMB_MAX": (5.0, 1.0, 15.0),           # m/s
    "FW_T_SINK_MAX": (5.0, 2.0, 15.0),           # m/s
    "FW_T_ALT_TC": (5.0, 2.0, 10.0),             # s
    "COM_RC_LOSS_T": (0.5, 0.0, 35.0),           # s
    "NAV_RCL_ACT": (2.0, 0.0, 6.0),              # 2: Return
}
# PX4's failure injection switch (docs/references.md, "Failure injection"): MAV_CMD_INJECT_FAILURE
# is refused unless it is 1. An INT32 on PX4, sent bytewise as PX4 sends its integers.
PX4_FAILURE_PARAMS: dict[str, tuple[float, float, float]] = {
    "SYS_FAILURE_EN": (0.0, 0.0, 1.0),
}
# Geofence and rally (docs/references.md, "Geofence and rally"), the firmware's names and
# defaults: ArduPlane's AC_Fence (FENCE_TYPE bits: 1 max altitude, 2 circle about home,
# 4 polygons and circles uploaded, 8 min altitude) and AP_Rally; PX4's navigator geofence.
ARDUPLANE_FENCE_PARAMS: dict[str, tuple[float, float, float]] = {
    "FENCE_ENABLE": (0.0, 0.0, 1.0),
    "FENCE_TYPE": (4.0, 0.0, 15.0),              # Plane's default: the uploaded fence
    "FENCE_ACTION": (1.0, 0.0, 8.0),             # 0 report, 1 RTL, 6 GUIDED, 7 GUIDED thr, 8 autoland/RTL
    "FENCE_ALT_MAX": (100.0, 10.0, 1000.0),      # m above home
    "FENCE_ALT_MIN": (-10.0, -100.0, 100.0),     # m above home
    "FENCE_RADIUS": (300.0, 30.0, 10000.0),      # m about home
    "FENCE_MARGIN": (2.0, 1.0, 10.0),            # m
    "FENCE_RET_RALLY": (0.0, 0.0, 1.0),          # GUIDED to the nearest rally point
    "FENCE_RET_ALT": (0.0, 0.0, 32767.0),        # m above home, 0: between min and max
    "RALLY_LIMIT_KM": (5.0, 0.0, 1000.0),        # km
    "RALLY_INCL_HOME": (0.0, 0.0, 1.0),
}
PX4_FENCE_PARAMS: dict[str, tuple[float, float, float]] = {
    "GF_ACTION": (2.0, 0.0, 3.0),                # 0 none, 1 warning, 2 Hold, 3 Return
    "GF_MAX_HOR_DIST": (0.0, 0.0, 10000.0),      # m from home, 0: off
    "GF_MAX_VER_DIST": (0.0, 0.0, 10000.0),      # m above home, 0: off
}
# ARMING_CHECK and LAND_DISARMDELAY (sitl.arming) are ArduPlane's, which sends REAL32.
INT32_PARAMS = frozenset({"SYS_FAILURE_EN", "GF_ACTION", "FENCE_ENABLE", "FENCE_TYPE",
                          "FENCE_ACTION", "FENCE_RET_RALLY", "RALLY_INCL_HOME",
                          "ARMING_CHECK", "LAND_DISARMDELAY", "RTL_AUTOLAND", "TKOFF_THR_DELAY",
                          "FW_LAUN_DETCN_ON", "RWTO_TKOFF"})


class ParamTable:
    """One vehicle's parameters, in a fixed order (param_index is stable)."""

    def __init__(self, autopilot, setpoint_timeout_s: float = SETPOINT_TIMEOUT_DEFAULT_S,
                 validate=None, timeout_param: str = SETPOINT_TIMEOUT_PARAM,
                 nav: dict[str, tuple[float, float, float]] | None = None,
                 renamed: dict[str, str] | None = None):
        """``validate(params)`` raises (ValueError or ConfigError) for a set the autopilot
        can't use; sitl.autopilot.validate_autopilot by default. ``timeout_param`` names
        the setpoint timeout as the firmware does: PX4's COM_OF_LOSS_T, ArduPlane's
        GUIDED_TIMEOUT. ``renamed``: old name -> the firmware's current one, said in the
        refusal of an old name."""
        self.autopilot = autopilot
        self.setpoint_timeout_s = float(setpoint_timeout_s)
        self._validate = validate
        self._fields = [f.name for f in dataclasses.fields(autopilot)]
        self.timeout_param = timeout_param
        self._nav_spec = dict(nav or {})
        self._renamed = dict(renamed or {})
        self.nav = {k: v[0] for k, v in self._nav_spec.items()}
        self.ids = [param_id_for(n) for n in self._fields] + [timeout_param] + list(self.nav)
        if len(set(self.ids)) != len(self.ids):
            raise ValueError(f"param ids collide: {self.ids}")
        self._field_of = dict(zip(self.ids, self._fields))
        self._boot: dict[str, float] | None = None   # the values before the first PARAM_SET

    def attach(self, extra) -> None:
        """More parameters after the autopilot's (sitl.field.FieldParams: SIM_*):
        ``extra.ids``, ``extra.value(id)``, ``extra.set(id, value) -> why not | None``."""
        self._extra = extra
        self.ids = self.ids + [p for p in extra.ids if p not in self.ids]

    def __len__(self) -> int:
        return len(self.ids)

    def index(self, param_id: str) -> int | None:
        try:
            return self.ids.index(param_id)
        except ValueError:
            return None

    def value(self, param_id: str) -> float:
        extra = getattr(self, "_extra", None)
        if extra is not None and param_id in extra.ids:
            return extra.value(param_id)
        if param_id == self.timeout_param:
            return self.setpoint_timeout_s
        if param_id in self.nav:
            return self.nav[param_id]
        return float(getattr(self.autopilot, self._field_of[param_id]))

    def default(self, param_id: str) -> float:
        """The value it booted with: this vehicle's default, as ArduPilot's are those
        its defaults file set at boot (param.pck?withdefaults=1 sends them)."""
        return self.value(param_id) if self._boot is None else self._boot[param_id]

    def rows(self) -> list[tuple[str, float, float]]:
        """(id, value, default) in param_index order."""
        return [(p, self.value(p), self.default(p)) for p in self.ids]

    def set(self, param_id: str, value: float) -> str | None:
        """Apply a PARAM_SET; None if accepted, else why not (the value is unchanged).
        On success for an autopilot field, ``self.autopilot`` is the new dataclass."""
        if self._boot is None and param_id in self.ids:
            self._boot = {p: self.value(p) for p in self.ids}
        if param_id not in self.ids:
            if param_id in self._renamed:
                return (f"unknown parameter {param_id!r} (renamed {self._renamed[param_id]} in "
                        "ArduPlane 4.5, in degrees, metres or m/s)")
            return f"unknown parameter {param_id!r}"
        value = float(value)
        if not math.isfinite(value):
            return f"{param_id}: value not finite"
        extra = getattr(self, "_extra", None)
        if extra is not None and param_id in extra.ids:
            return extra.set(param_id, value)
        if param_id == self.timeout_param:
            lo, hi = SETPOINT_TIMEOUT_RANGE_S
            if not lo <= value <= hi:
                return f"{param_id} = {value:g}: expected {lo:g}..{hi:g} s"
            self.setpoint_timeout_s = value
            return None
        if param_id in self.nav:
            _, lo, hi = self._nav_spec[param_id]
            if not lo <= value <= hi:
                return f"{param_id} = {value:g}: expected {lo:g}..{hi:g}"
            if param_id in INT32_PARAMS and not value.is_integer():
                return f"{param_id} = {value:g}: expected a whole number"
            self.nav[param_id] = value
            return None
        name = self._field_of[param_id]
        candidate = dataclasses.replace(self.autopilot, **{name: value})
        try:
            if self._validate is not None:
                self._validate(candidate)
        except ValueError as e:  # ConfigError is a ValueError
            return f"{param_id} = {value:g} refused: {e}"
        self.autopilot = candidate
        return None


def default_validator(params) -> None:
    from sitl.autopilot import validate_autopilot
    validate_autopilot(params, "PARAM_SET")


def param_table_for(firmware: str, autopilot, setpoint_timeout_s: float | None = None
                    ) -> ParamTable:
    """The parameter table of a personality: PX4's COM_OF_LOSS_T (default 0.5 s here) or
    ArduPlane's GUIDED_TIMEOUT (default 3 s, as ArduPlane)."""
    from messages.mavlink_profile import GUIDED_TIMEOUT_DEFAULT_S, GUIDED_TIMEOUT_PARAM
    from sitl.arming import ARDUPLANE_ARMING_PARAMS, PX4_ARMING_PARAMS
    from sitl.landing import ARDUPLANE_LANDING_PARAMS, PX4_LANDING_PARAMS
    from sitl.takeoff import ARDUPLANE_TAKEOFF_PARAMS, PX4_TAKEOFF_PARAMS
    from sitl.vehicle_logic import ARDUPILOT
    if firmware == ARDUPILOT:
        return ParamTable(autopilot, GUIDED_TIMEOUT_DEFAULT_S, default_validator,
                          GUIDED_TIMEOUT_PARAM,
                          ARDUPLANE_NAV_PARAMS | ARDUPLANE_FENCE_PARAMS | ARDUPLANE_ARMING_PARAMS
                          | ARDUPLANE_LANDING_PARAMS | ARDUPLANE_TAKEOFF_PARAMS, ARDUPLANE_RENAMED_4_5)
    timeout = SETPOINT_TIMEOUT_DEFAULT_S if setpoint_timeout_s is None else setpoint_timeout_s
    return ParamTable(autopilot, timeout, default_validator,
                      nav=PX4_NAV_PARAMS | PX4_FAILURE_PARAMS | PX4_FENCE_PARAMS | PX4_ARMING_PARAMS
                      | PX4_LANDING_PARAMS | PX4_TAKEOFF_PARAMS)


_I32, _F32 = struct.Struct("<i"), struct.Struct("<f")


def to_wire(param_id: str, value: float, bytewise: bool) -> tuple[float, int]:
    """PARAM_VALUE's (param_value, param_type): REAL32, or for an INT32 parameter on a
    bytewise firmware (PX4) the integer's four bytes read as a float."""
    if param_id in INT32_PARAMS and bytewise:
        return _F32.unpack(_I32.pack(int(value)))[0], mav.MAV_PARAM_TYPE_INT32
    return value, mav.MAV_PARAM_TYPE_REAL32


def from_wire(param_id: str, wire: float, param_type: int, bytewise: bool) -> float:
    """A PARAM_SET's value: an INT32 sent bytewise is unpacked; anything else is taken as
    the number it says (pymavlink and MAVProxy send REAL32)."""
    if param_id in INT32_PARAMS and bytewise and param_type == mav.MAV_PARAM_TYPE_INT32:
        return float(_I32.unpack(_F32.pack(wire))[0])
    return float(wire)
