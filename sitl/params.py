"""The vehicle's MAVLink parameters: the autopilot's gains and limits plus the offboard
setpoint timeout, as PARAM_VALUE-sized names (16 characters at most) over REAL32 values.

Pure: a ``ParamTable`` maps ids to values and validates a set; the endpoint does the
wire side and hands accepted autopilot values to ``Fleet.set_params``.
"""
from __future__ import annotations

import dataclasses
import math
import zlib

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


class ParamTable:
    """One vehicle's parameters, in a fixed order (param_index is stable)."""

    def __init__(self, autopilot, setpoint_timeout_s: float = SETPOINT_TIMEOUT_DEFAULT_S,
                 validate=None, timeout_param: str = SETPOINT_TIMEOUT_PARAM):
        """``validate(params)`` raises (ValueError or ConfigError) for a set the autopilot
        can't use; sitl.autopilot.validate_autopilot by default. ``timeout_param`` names
        the setpoint timeout as the firmware does: PX4's COM_OF_LOSS_T, ArduPlane's
        GUIDED_TIMEOUT."""
        self.autopilot = autopilot
        self.setpoint_timeout_s = float(setpoint_timeout_s)
        self._validate = validate
        self._fields = [f.name for f in dataclasses.fields(autopilot)]
        self.timeout_param = timeout_param
        self.ids = [param_id_for(n) for n in self._fields] + [timeout_param]
        if len(set(self.ids)) != len(self.ids):
            raise ValueError(f"param ids collide: {self.ids}")
        self._field_of = dict(zip(self.ids, self._fields))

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
        return float(getattr(self.autopilot, self._field_of[param_id]))

    def set(self, param_id: str, value: float) -> str | None:
        """Apply a PARAM_SET; None if accepted, else why not (the value is unchanged).
        On success for an autopilot field, ``self.autopilot`` is the new dataclass."""
        if param_id not in self.ids:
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
    from sitl.vehicle_logic import ARDUPILOT
    if firmware == ARDUPILOT:
        return ParamTable(autopilot, GUIDED_TIMEOUT_DEFAULT_S, default_validator,
                          GUIDED_TIMEOUT_PARAM)
    timeout = SETPOINT_TIMEOUT_DEFAULT_S if setpoint_timeout_s is None else setpoint_timeout_s
    return ParamTable(autopilot, timeout, default_validator)
