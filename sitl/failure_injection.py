"""MAV_CMD_INJECT_FAILURE as PX4 answers it (docs/references.md, "Failure injection"),
driving this SITL's own models: the GNSS receiver of sitl.nav_errors (off, stuck) and
the vehicle's MAVLink links (off).

Pure: ``decide`` maps a command's parameters to its COMMAND_ACK result and what to do;
the endpoint applies it after the ACK. PX4 refuses every injection (DENIED) unless
SYS_FAILURE_EN is 1, and answers UNSUPPORTED for a unit or type it does not inject.
ArduPilot has no such command (UNSUPPORTED): its SITL's SIM_* parameters do the same
(SIM_GPS1_ENABLE 0 is the receiver off), on both personalities here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mav

GPS, LINK = "gps", "link"
OFF, STUCK, OK = "off", "stuck", "ok"
# What each unit takes: PX4's simulated GPS injects off, stuck (and wrong, not modelled
# here); a MAVLink link goes off and comes back (PX4 itself refuses this unit).
_TYPES = {
    mav.FAILURE_UNIT_SENSOR_GPS: (GPS, {mav.FAILURE_TYPE_OK: OK, mav.FAILURE_TYPE_OFF: OFF,
                                        mav.FAILURE_TYPE_STUCK: STUCK}),
    mav.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL: (LINK, {mav.FAILURE_TYPE_OK: OK,
                                                    mav.FAILURE_TYPE_OFF: OFF}),
}
GPS_INSTANCES = 1      # one receiver: instance 0 (all) or 1
LINKS = ("companion", "gcs")   # instance 1, 2; 0: every link but the one it came on


@dataclass(frozen=True)
class Injection:
    unit: str          # GPS or LINK
    kind: str          # OFF, STUCK or OK
    instance: int      # 0: all (for a link: all but the asker's), else 1-based


def decide(px4: bool, failure_enabled: bool, unit: float, failure_type: float,
           instance: float) -> tuple[int, Injection | None]:
    """(MAV_RESULT, what to inject or None). Parameters are rounded as PX4 rounds them
    (value + 0.5, truncated); a non-finite one is a unit nobody injects."""
    if not px4:
        return mav.MAV_RESULT_UNSUPPORTED, None
    if not failure_enabled:
        return mav.MAV_RESULT_DENIED, None
    if not all(math.isfinite(x) and x >= 0 for x in (unit, failure_type, instance)):
        return mav.MAV_RESULT_UNSUPPORTED, None
    u, t, k = (int(x + 0.5) for x in (unit, failure_type, instance))
    if u not in _TYPES or t not in _TYPES[u][1]:
        return mav.MAV_RESULT_UNSUPPORTED, None
    name, kinds = _TYPES[u]
    if k > (GPS_INSTANCES if name == GPS else len(LINKS)):
        return mav.MAV_RESULT_UNSUPPORTED, None
    return mav.MAV_RESULT_ACCEPTED, Injection(name, kinds[t], k)


def links_hit(injection: Injection, asker: str) -> list[str]:
    """The links an injection on LINK turns off or on: the one its instance names, or
    (instance 0) every link but the asker's, which then stays able to undo it."""
    if injection.instance:
        return [LINKS[injection.instance - 1]]
    return [name for name in LINKS if name != asker]
