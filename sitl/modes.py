"""The SITL vehicle's flight modes: the one definition every part of the SITL uses.

These are the values of ``Commands.mode`` that the numba kernel switches on, not
MAVLink numbers: how a mode is spelled on the wire (PX4 main/sub modes) lives in
``messages.mavlink_profile`` and in ``sitl.streams``.
"""
from __future__ import annotations

from enum import IntEnum


class Mode(IntEnum):
    HOLD = 0        # wings level, altitude and airspeed held (PX4 AUTO/LOITER)
    OFFBOARD = 1    # fly the companion's acceleration setpoint
    ATTITUDE = 2    # hold the companion's roll, pitch and throttle (PX4 OFFBOARD attitude,
                    # ArduPlane GUIDED with SET_ATTITUDE_TARGET)
    NAV = 3         # fly the navigator's acceleration (AUTO, RTL, LOITER / Hold:
                    # sitl.mission_exec), through the same path as OFFBOARD
