"""What the vehicle's endpoint needs beside its streams (those are sitl.telemetry's): the
scenario origin's type, and AUTOPILOT_VERSION, sent only when asked for."""
from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mav

from messages.mavlink_profile import ACCEL_SETPOINT_MARKER, AUTOPILOT_ARDUPILOT


@dataclass
class Geo:
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float


def autopilot_version(autopilot: int, sysid: int):
    """PX4 personality: flight_custom_version carries ACCEL_SETPOINT_MARKER (it flies
    acceleration-only setpoints; messages.mavlink_profile). ArduPilot personality: no
    marker, flight_sw_version 4.6.0 official, as an ArduPlane of that version reports."""
    # MISSION_INT: QGroundControl sends MISSION_ITEM_INT only when this bit is set.
    caps = (mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | mav.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
            | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET)
    if autopilot == AUTOPILOT_ARDUPILOT:
        # MAVLink FTP (sitl.ftp) is served on this personality only, as ArduPilot sets it.
        return mav.MAVLink_autopilot_version_message(
            caps | mav.MAV_PROTOCOL_CAPABILITY_FTP, 0x040600FF, 0, 0, 0, [0] * 8, [0] * 8,
            [0] * 8, 0, 0, 0x10000 + sysid)
    # PX4 puts an INT32 parameter's bytes in param_value (SYS_FAILURE_EN; sitl.params).
    return mav.MAVLink_autopilot_version_message(
        caps | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, 0x01000000, 0, 0, 0,
        list(ACCEL_SETPOINT_MARKER), [0] * 8, [0] * 8, 0, 0, 0x10000 + sysid)
