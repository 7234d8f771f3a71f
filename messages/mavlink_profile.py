"""The MAVLink profile the companion and the sitl share (docs/design.md, "Contracts").

Producer/consumer: the companion encodes setpoints with ``encode_setpoint`` and reads the
vehicle's mode with ``decode_px4_custom_mode``; the sitl validates setpoints with
``validate_setpoint`` and announces its mode with ``encode_px4_custom_mode``. Neither side
retypes a number from this file.

What must hold:
- Setpoint = SET_POSITION_TARGET_LOCAL_NED, frame MAV_FRAME_LOCAL_NED (1), type mask
  0x0C3F (ignore x y z vx vy vz yaw yaw_rate; FORCE clear), afx/afy/afz in m/s^2 in the
  scenario's shared NED frame. That is exactly what MAVSDK's
  ``Offboard.set_acceleration_ned`` sends (docs/references.md).
- A vehicle with sysid k streams to its companion on 127.0.0.1:(14540 + k - 1) and to a
  ground station on 14550 (PX4 SITL's ports); autopilot compid 1, companion compid 191.
- ``custom_mode`` in PX4's layout: main mode in bits 16-23, sub mode in bits 24-31, so
  MAVSDK, QGroundControl and mavproxy decode our modes without being told about us.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from messages.frames import euler_from_quat, quat_from_euler
from messages.mavlink_datagram import pack_frame

# --- Setpoint ---------------------------------------------------------------------------
SETPOINT_FRAME = mavlink2.MAV_FRAME_LOCAL_NED  # 1
# Bits 0-5 ignore position and velocity, 10-11 yaw and yaw rate; 6-8 (accel) and
# 9 (FORCE: "afx..afz are a force") stay clear.
SETPOINT_TYPE_MASK = 0x0C3F  # 3135
# Far beyond what a 0.445 kg MAV can fly (the autopilot saturates well below), but a
# number this large is a bug or an attack, not a command; refused rather than clipped.
SETPOINT_ACCEL_ABSURD_MPS2 = 100.0

# --- Ports and ids ----------------------------------------------------------------------
COMPANION_PORT_BASE = 14540   # sysid k -> 14540 + k - 1
GCS_PORT = 14550
AUTOPILOT_COMPID = mavlink2.MAV_COMP_ID_AUTOPILOT1           # 1
COMPANION_COMPID = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER     # 191
SYSID_MIN, SYSID_MAX = 1, 254  # 0 is broadcast, 255 is by custom a ground station


def companion_port(sysid: int) -> int:
    """UDP port on which the companion of vehicle ``sysid`` listens."""
    if not SYSID_MIN <= sysid <= SYSID_MAX:
        raise ValueError(f"sysid {sysid}: expected {SYSID_MIN}..{SYSID_MAX}")
    return COMPANION_PORT_BASE + sysid - 1


# --- PX4 custom_mode --------------------------------------------------------------------
# PX4's commander (px4_custom_mode.h): main modes and AUTO's sub modes.
PX4_MAIN_MODE_MANUAL = 1
PX4_MAIN_MODE_ALTCTL = 2
PX4_MAIN_MODE_POSCTL = 3
PX4_MAIN_MODE_AUTO = 4
PX4_MAIN_MODE_OFFBOARD = 6
PX4_MAIN_MODE_STABILIZED = 7
PX4_SUB_MODE_AUTO_TAKEOFF = 2
PX4_SUB_MODE_AUTO_LOITER = 3
PX4_SUB_MODE_AUTO_MISSION = 4
PX4_SUB_MODE_AUTO_RTL = 5
PX4_SUB_MODE_AUTO_LAND = 6


@dataclass(frozen=True)
class Px4Mode:
    main_mode: int
    sub_mode: int = 0


HOLD_MODE = Px4Mode(PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_LOITER)   # "Hold" in MAVSDK/QGC
OFFBOARD_MODE = Px4Mode(PX4_MAIN_MODE_OFFBOARD, 0)
MISSION_MODE = Px4Mode(PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_MISSION)   # "Mission"
RTL_MODE = Px4Mode(PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_RTL)           # "Return"
LAND_MODE = Px4Mode(PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_LAND)         # "Land"
TAKEOFF_MODE = Px4Mode(PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_TAKEOFF)   # "Takeoff"
STABILIZED_MODE = Px4Mode(PX4_MAIN_MODE_STABILIZED, 0)
ALTCTL_MODE = Px4Mode(PX4_MAIN_MODE_ALTCTL, 0)                         # "Altitude"
POSCTL_MODE = Px4Mode(PX4_MAIN_MODE_POSCTL, 0)                         # "Position"


def encode_px4_custom_mode(mode: Px4Mode) -> int:
    """HEARTBEAT.custom_mode for a PX4 main/sub mode (bits 16-23 and 24-31)."""
    return ((mode.main_mode & 0xFF) << 16) | ((mode.sub_mode & 0xFF) << 24)


def decode_px4_custom_mode(custom_mode: int) -> Px4Mode:
    return Px4Mode((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)


def is_hold(mode: Px4Mode) -> bool:
    return mode == HOLD_MODE


def is_offboard(mode: Px4Mode) -> bool:
    # PX4 ignores the sub mode of OFFBOARD; so do we.
    return mode.main_mode == PX4_MAIN_MODE_OFFBOARD


# --- Setpoint encode / validate ---------------------------------------------------------
def encode_setpoint(accel_ned_mps2, time_boot_ms: int, target_system: int,
                    target_component: int = AUTOPILOT_COMPID
                    ) -> mavlink2.MAVLink_set_position_target_local_ned_message:
    """SET_POSITION_TARGET_LOCAL_NED carrying an acceleration-only setpoint.

    ``time_boot_ms`` is the sender's clock (the companion's); the vehicle does not use it.
    Raises ValueError for a setpoint the vehicle would refuse, so the bug shows at the
    sender.
    """
    a = setpoint_accel(accel_ned_mps2)
    return mavlink2.MAVLink_set_position_target_local_ned_message(
        int(time_boot_ms) & 0xFFFFFFFF, target_system, target_component, SETPOINT_FRAME,
        SETPOINT_TYPE_MASK, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, a[0], a[1], a[2], 0.0, 0.0)


def setpoint_accel(accel_ned_mps2) -> list[float]:
    """The acceleration a setpoint carries, as floats; ValueError if the vehicle would
    refuse it (accel_refusal)."""
    # asarray and the method, not np.reshape's Python wrapper: this runs every turn at
    # 50 Hz, mostly cold (docs/references.md, "Costs measured").
    a = np.asarray(accel_ned_mps2, float).reshape(3).tolist()
    reason = accel_refusal(a)
    if reason is not None:
        raise ValueError(f"setpoint {a}: {reason}")
    return a


_SPT = mavlink2.MAVLink_set_position_target_local_ned_message
assert _SPT.ordered_fieldnames == [
    "time_boot_ms", "x", "y", "z", "vx", "vy", "vz", "afx", "afy", "afz", "yaw", "yaw_rate",
    "type_mask", "target_system", "target_component", "coordinate_frame"]


def setpoint_frame(accel_ned_mps2, time_boot_ms: int, target_system: int, target_component: int,
                   seq: int, src_system: int, src_component: int) -> bytes:
    """encode_setpoint's message packed, unsigned, by a sender whose next sequence number
    is ``seq``: the same bytes as pymavlink's pack (messages.mavlink_datagram.pack_frame),
    a fifth of the cost on a 50 Hz loop. Raises ValueError as encode_setpoint does."""
    return checked_setpoint_frame(setpoint_accel(accel_ned_mps2), time_boot_ms, target_system,
                                  target_component, seq, src_system, src_component)


def checked_setpoint_frame(a: list[float], time_boot_ms: int, target_system: int,
                           target_component: int, seq: int, src_system: int,
                           src_component: int) -> bytes:
    """setpoint_frame of an acceleration setpoint_accel gave (a sender that keeps the
    floats it sent checks them once)."""
    return pack_frame(_SPT, (int(time_boot_ms) & 0xFFFFFFFF, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                             a[0], a[1], a[2], 0.0, 0.0, SETPOINT_TYPE_MASK, target_system,
                             target_component, SETPOINT_FRAME), seq, src_system, src_component)


def accel_refusal(a) -> str | None:
    """Why an acceleration vector can't be a setpoint, or None if it can."""
    ax, ay, az = a
    ax, ay, az = float(ax), float(ay), float(az)
    if not (math.isfinite(ax) and math.isfinite(ay) and math.isfinite(az)):
        return "acceleration not finite"
    if math.sqrt(ax * ax + ay * ay + az * az) > SETPOINT_ACCEL_ABSURD_MPS2:
        return f"acceleration magnitude above {SETPOINT_ACCEL_ABSURD_MPS2:g} m/s^2"
    return None


@dataclass(frozen=True)
class SetpointCheck:
    """Outcome of ``validate_setpoint``: exactly one of accel_ned_mps2 and reason is set."""
    accel_ned_mps2: np.ndarray | None
    reason: str | None


def validate_setpoint(msg) -> SetpointCheck:
    """Decode SET_POSITION_TARGET_LOCAL_NED into an acceleration (3,), or say why not.

    Refusal reasons, in the order checked: wrong frame, wrong type mask, non-finite
    values, absurd magnitude. Target ids are the receiver's business, not checked here.
    """
    if msg.coordinate_frame != SETPOINT_FRAME:
        return SetpointCheck(None, f"frame {msg.coordinate_frame} refused: only "
                                   f"MAV_FRAME_LOCAL_NED ({SETPOINT_FRAME})")
    if msg.type_mask != SETPOINT_TYPE_MASK:
        return SetpointCheck(None, f"type_mask 0x{msg.type_mask:04X} refused: only "
                                   f"acceleration 0x{SETPOINT_TYPE_MASK:04X}")
    a = (msg.afx, msg.afy, msg.afz)
    reason = accel_refusal(a)
    if reason is not None:
        return SetpointCheck(None, reason)
    return SetpointCheck(np.array(a, dtype=float), None)


# --- Stream rates (Hz, simulated time) --------------------------------------------------
# PX4's onboard-link defaults (mavlink_main.cpp, MAVLINK_MODE_ONBOARD) for what we send.
COMPANION_STREAM_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 5.0,
    "ATTITUDE": 100.0,
    "ATTITUDE_QUATERNION": 50.0,
    "GLOBAL_POSITION_INT": 50.0,
    "LOCAL_POSITION_NED": 30.0,
    "GPS_RAW_INT": 5.0,
    "VFR_HUD": 10.0,
    "EXTENDED_SYS_STATE": 5.0,
    "POSITION_TARGET_LOCAL_NED": 10.0,
    "ATTITUDE_TARGET": 10.0,
    "SYSTEM_TIME": 1.0,
    "HOME_POSITION": 0.5,
}
# PX4's normal (GCS) link: enough for a map and an attitude indicator.
GCS_STREAM_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "ATTITUDE": 15.0,
    "ATTITUDE_QUATERNION": 10.0,
    "GLOBAL_POSITION_INT": 5.0,
    "LOCAL_POSITION_NED": 1.0,
    "GPS_RAW_INT": 1.0,
    "VFR_HUD": 4.0,
    "EXTENDED_SYS_STATE": 1.0,
    "POSITION_TARGET_LOCAL_NED": 1.0,
    "ATTITUDE_TARGET": 1.0,
    "SYSTEM_TIME": 1.0,
    "HOME_POSITION": 0.5,
}

# Offboard setpoint loss: after this long without a valid setpoint the vehicle leaves
# OFFBOARD for hold (the default; PX4's COM_OF_LOSS_T is 1.0 s). Name as PX4's.
SETPOINT_TIMEOUT_PARAM = "COM_OF_LOSS_T"
SETPOINT_TIMEOUT_DEFAULT_S = 0.5

# MAVLink 2 signing: what PX4 accepts unsigned when signing is on.
UNSIGNED_ALLOWED_MSGIDS = frozenset({mavlink2.MAVLINK_MSG_ID_HEARTBEAT,
                                     mavlink2.MAVLINK_MSG_ID_RADIO_STATUS})


# --- Firmware personalities -------------------------------------------------------------
# HEARTBEAT.autopilot says which firmware a vehicle runs, and so how to read custom_mode.
# MAV_RESULT 6 (common.xml: a command cancelled), which PX4 answers for some refusals
# (its VEHICLE_CMD_RESULT_CANCELLED); this pymavlink's dialect does not name it.
MAV_RESULT_CANCELLED = 6

AUTOPILOT_PX4 = mavlink2.MAV_AUTOPILOT_PX4                       # 12
AUTOPILOT_ARDUPILOT = mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA       # 3

# ArduPlane's custom_mode numbers (ArduPlane/mode.h; pymavlink mode_mapping_bynumber).
ARDUPLANE_MODES: dict[int, str] = {
    0: "MANUAL", 1: "CIRCLE", 2: "STABILIZE", 5: "FBWA", 6: "FBWB", 7: "CRUISE",
    10: "AUTO", 11: "RTL", 12: "LOITER", 13: "TAKEOFF", 15: "GUIDED",
}
ARDUPLANE_MODE_MANUAL = 0
ARDUPLANE_MODE_CIRCLE = 1
ARDUPLANE_MODE_FBWA = 5
ARDUPLANE_MODE_AUTO = 10
ARDUPLANE_MODE_RTL = 11
ARDUPLANE_MODE_LOITER = 12
ARDUPLANE_MODE_TAKEOFF = 13
ARDUPLANE_MODE_GUIDED = 15
# ArduPlane's GUIDED attitude timeout (Plane parameter GUIDED_TIMEOUT, s, default 3).
GUIDED_TIMEOUT_PARAM = "GUIDED_TIMEOUT"
GUIDED_TIMEOUT_DEFAULT_S = 3.0


def in_companion_mode(autopilot: int, custom_mode: int) -> bool:
    """The vehicle is in the mode that flies the companion's setpoints: GUIDED on
    ArduPilot, OFFBOARD on PX4 (and on anything else, decoded as PX4, as MAVSDK does)."""
    if autopilot == AUTOPILOT_ARDUPILOT:
        return custom_mode == ARDUPLANE_MODE_GUIDED
    return is_offboard(decode_px4_custom_mode(custom_mode))


def companion_mode_request(autopilot: int, armed: bool) -> tuple[float, float, float]:
    """MAV_CMD_DO_SET_MODE params 1-3 asking for that mode (GUIDED 15 / PX4 OFFBOARD 6)."""
    base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
        mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    if autopilot == AUTOPILOT_ARDUPILOT:
        return (base, ARDUPLANE_MODE_GUIDED, 0)
    return (base, PX4_MAIN_MODE_OFFBOARD, 0)


def companion_mode_name(autopilot: int) -> str:
    return "GUIDED" if autopilot == AUTOPILOT_ARDUPILOT else "OFFBOARD"


# How our SITL says it flies acceleration-only setpoints: AUTOPILOT_VERSION's
# flight_custom_version (uint8[8]) carries these eight bytes. Real PX4 puts the first
# eight bytes of its git hash there and also sets
# MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED (it flies position setpoints), so
# that bit says nothing about acceleration; ArduPilot puts its git hash there too.
ACCEL_SETPOINT_MARKER = b"FFACCEL1"


def advertises_accel_setpoints(flight_custom_version) -> bool:
    return bytes(bytearray(int(b) & 0xFF for b in flight_custom_version)) == ACCEL_SETPOINT_MARKER


# --- Attitude setpoint (SET_ATTITUDE_TARGET) --------------------------------------------
# Body rates ignored (bits 0-2); attitude (bit 7) and throttle (bit 6) used. ArduPlane
# takes roll and pitch from q and thrust x 100 as throttle percent; PX4 fixed-wing takes q
# and thrust as throttle 0..1, yaw not controlled. Both read this mask that way.
ATTITUDE_TYPE_MASK = (mavlink2.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                      | mavlink2.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                      | mavlink2.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)   # 0x07


def encode_attitude_target(roll_rad: float, pitch_rad: float, throttle: float,
                           time_boot_ms: int, target_system: int,
                           target_component: int = AUTOPILOT_COMPID
                           ) -> mavlink2.MAVLink_set_attitude_target_message:
    """SET_ATTITUDE_TARGET for a roll, pitch (yaw 0: neither autopilot controls it) and a
    throttle 0..1. Raises ValueError for a non-finite value (never on the wire)."""
    q, thrust = _attitude_values(roll_rad, pitch_rad, throttle)
    return mavlink2.MAVLink_set_attitude_target_message(
        int(time_boot_ms) & 0xFFFFFFFF, target_system, target_component, ATTITUDE_TYPE_MASK,
        q, 0.0, 0.0, 0.0, thrust)


def _attitude_values(roll_rad: float, pitch_rad: float, throttle: float) -> tuple[list[float], float]:
    if not all(math.isfinite(v) for v in (roll_rad, pitch_rad, throttle)):
        raise ValueError(f"attitude {roll_rad}, {pitch_rad}, {throttle}: not finite")
    q = [float(v) for v in quat_from_euler(roll_rad, pitch_rad, 0.0)]
    return q, float(min(max(throttle, 0.0), 1.0))


_SAT = mavlink2.MAVLink_set_attitude_target_message
assert _SAT.ordered_fieldnames == [
    "time_boot_ms", "q", "body_roll_rate", "body_pitch_rate", "body_yaw_rate", "thrust",
    "target_system", "target_component", "type_mask"]


def attitude_target_frame(roll_rad: float, pitch_rad: float, throttle: float, time_boot_ms: int,
                          target_system: int, target_component: int, seq: int, src_system: int,
                          src_component: int) -> bytes:
    """encode_attitude_target's message packed, unsigned, as setpoint_frame is."""
    q, thrust = _attitude_values(roll_rad, pitch_rad, throttle)
    return pack_frame(_SAT, (int(time_boot_ms) & 0xFFFFFFFF, *q, 0.0, 0.0, 0.0, thrust,
                             target_system, target_component, ATTITUDE_TYPE_MASK),
                      seq, src_system, src_component)


@dataclass(frozen=True)
class AttitudeCheck:
    """Outcome of ``validate_attitude_target``: roll and pitch (rad), throttle 0..1 or
    None where the mask ignores it; or the reason it is refused."""
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    throttle: float | None = None
    reason: str | None = None


def validate_attitude_target(msg) -> AttitudeCheck:
    """Decode SET_ATTITUDE_TARGET as both autopilots fly it (roll, pitch from q; thrust as
    throttle), or say why not: attitude ignored by the mask, q not finite or not a
    rotation (|q| far from 1), thrust not finite."""
    if msg.type_mask & mavlink2.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
        return AttitudeCheck(reason="attitude ignored by type_mask: nothing to fly")
    q = [float(v) for v in msg.q]
    if not all(math.isfinite(v) for v in q):
        return AttitudeCheck(reason="quaternion not finite")
    n = math.sqrt(sum(v * v for v in q))
    if not 0.9 < n < 1.1:
        return AttitudeCheck(reason=f"quaternion norm {n:.3g}: expected 1")
    roll, pitch, _ = euler_from_quat(np.array(q) / n)
    throttle = None
    if not msg.type_mask & mavlink2.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE:
        if not math.isfinite(msg.thrust):
            return AttitudeCheck(reason="thrust not finite")
        throttle = min(max(float(msg.thrust), 0.0), 1.0)
    return AttitudeCheck(roll, pitch, throttle)
