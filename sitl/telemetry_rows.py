"""Every telemetry stream's fields, for many vehicles (and ticks) at once: one source for
the MAVLink host (sitl.telemetry) and the lockstep tlogs (swarm.run.lockstep).

``Rows`` holds what one message of each vehicle reads, one row a vehicle (or a vehicle
at one tick), every float already finite (``finite_rows``); ``FIELDS[msgid](rows,
origin)`` returns that message's fields by name as arrays, as its pymavlink constructor
takes them, for ``sitl.mavlink_pack`` to pack. Field values are worked out by the same
floating-point operations as a per-vehicle build with Python's math would be (math's
own sin, cos, atan2 and hypot, element by element, where numpy's could differ in the
last bit; the geodesy compiled in sitl.fix_kernels, bit for bit messages.frames'), so a
frame is the one a per-vehicle build would make: tests/test_telemetry_rows.py packs
the same fields with pymavlink and compares the bytes.

Frames and clocks, as a real autopilot has them: ``pos``/``vel`` are what the EKF
reports (the plant's state, or sitl.nav_errors' estimate), in the NED frame tangent at
the scenario origin; ``true_pos``/``true_vel`` what the plant flies (SIM_STATE). The
vehicle's own local frame (LOCAL_POSITION_NED, GPS_GLOBAL_ORIGIN, HOME_POSITION's x, y,
z) is about ``local_origin``, a shift in the plant's frame. ``boot_ms`` counts from the
vehicle's own boot; ``unix_us`` is simulated UTC.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as apm
from pymavlink.dialects.v20 import common as mav

from messages.mavlink_profile import (
    ATTITUDE_TYPE_MASK,
    AUTOPILOT_ARDUPILOT,
    AUTOPILOT_PX4,
    SETPOINT_FRAME,
    SETPOINT_TYPE_MASK,
)
from sitl.arming import landed_state
from sitl.modes import Mode

# Beyond any physical state, and far inside float32 (3.4e38, beyond which a float
# field cannot be packed), so products of the field makers stay finite too.
VALUE_LIMIT = 1e9

# In hold the vehicle tracks an altitude and a speed along its heading with no lateral
# demand; echoed as a z position plus horizontal velocity target.
HOLD_TARGET_MASK = (mav.POSITION_TARGET_TYPEMASK_X_IGNORE | mav.POSITION_TARGET_TYPEMASK_Y_IGNORE
                    | mav.POSITION_TARGET_TYPEMASK_AX_IGNORE | mav.POSITION_TARGET_TYPEMASK_AY_IGNORE
                    | mav.POSITION_TARGET_TYPEMASK_AZ_IGNORE | mav.POSITION_TARGET_TYPEMASK_YAW_IGNORE
                    | mav.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
# Modes whose setpoint in force is an acceleration (the companion's, or the navigator's
# on a mission or RTL); every other mode echoes the hold targets.
ACCEL_TARGET_MODES = (Mode.OFFBOARD, Mode.NAV)

# What SYS_STATUS claims to have: PX4's usual set for a fixed wing, all healthy.
SENSORS = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mav.MAV_SYS_STATUS_SENSOR_3D_MAG | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | mav.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE | mav.MAV_SYS_STATUS_SENSOR_GPS
           | mav.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
           | mav.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | mav.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
           | mav.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
           | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mav.MAV_SYS_STATUS_AHRS
           | mav.MAV_SYS_STATUS_PREARM_CHECK)
# No fence here: not present, not enabled, and not failed. ArduPilot sets the health bit
# of a fence that has not failed (GCS_Common update_sensor_status_flags), and MAVProxy's
# fence module reads a clear health bit as "fence breach".
HEALTH = SENSORS | mav.MAV_SYS_STATUS_GEOFENCE
# PX4 sets these for AUTO_LOITER and OFFBOARD alike (commander's get_mavlink_mode_state).
BASE_MODE_FLAGS = (mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_AUTO_ENABLED
                   | mav.MAV_MODE_FLAG_GUIDED_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED)

# A receiver's latest fix as a row (sitl.nav_errors.NavErrors.gnss_rows): NaN in column
# 0 when the vehicle reports the plant's own state (no receiver model).
GNSS_COLUMNS = ("fix_type", "age_s", "n", "e", "d", "vn", "ve", "vd", "satellites", "hdop",
                "h_acc_m", "v_acc_m", "vel_acc_mps")


def finite_rows(a) -> np.ndarray:
    """An array with NaN, +-Inf -> 0, then clipped to +-VALUE_LIMIT."""
    a = np.asarray(a, dtype=float)
    return np.clip(np.where(np.isfinite(a), a, 0.0), -VALUE_LIMIT, VALUE_LIMIT)


def unit_quaternions(q: np.ndarray) -> np.ndarray:
    """Rows of (finite) quaternions made unit, summed in order as sum() sums them; one
    that cannot be (norm <= 1e-6) becomes identity: consumers normalise nothing."""
    qn = np.sqrt(q[:, 0] * q[:, 0] + q[:, 1] * q[:, 1] + q[:, 2] * q[:, 2] + q[:, 3] * q[:, 3])
    ok = qn > 1e-6
    out = np.where(ok[:, None], q / np.where(ok, qn, 1.0)[:, None], 0.0)
    out[~ok, 0] = 1.0
    return out


@dataclass
class Rows:
    """One row a vehicle (at one instant): what the streams read, every float finite."""
    sysid: np.ndarray
    boot_ms: np.ndarray        # time_boot_ms, already wrapped to u32
    unix_us: np.ndarray        # simulated UTC, us
    pos: np.ndarray            # (m, 3) reported, plant frame
    vel: np.ndarray
    euler: np.ndarray
    quat: np.ndarray           # unit (``unit_quaternions``)
    rates: np.ndarray
    airspeed: np.ndarray
    throttle: np.ndarray
    mode: np.ndarray
    armed: np.ndarray
    on_ground: np.ndarray      # in contact with the ground (sitl.ground)
    accel_sp: np.ndarray
    hold_alt: np.ndarray
    hold_speed: np.ndarray
    attitude_sp: np.ndarray    # (roll, pitch, throttle) in the attitude mode
    home: np.ndarray           # plant frame
    local_origin: np.ndarray   # plant frame
    autopilot: np.ndarray      # HEARTBEAT.autopilot of the vehicle's personality
    custom_mode: np.ndarray
    true_pos: np.ndarray
    true_vel: np.ndarray
    accel_body: np.ndarray
    wind: np.ndarray
    gnss: np.ndarray           # (m, len(GNSS_COLUMNS)); NaN row: no receiver model
    rx_errors: np.ndarray
    rx_total: np.ndarray

    def take(self, idx) -> Rows:
        return taken(self, idx)


class Taken:
    """Rows ``idx`` of a ``Rows`` (or anything with its attributes), each array indexed
    when first read: a stream reads a few of them."""

    def __init__(self, source, idx):
        self._source, self._idx = source, idx

    def __getattr__(self, name: str):
        if name.startswith("_") or name == "pos_geodetic":
            raise AttributeError(name)      # the source's caches are its own rows'
        v = getattr(self._source, name)[self._idx]
        setattr(self, name, v)
        return v

    def take(self, idx) -> Rows:
        return taken(self, idx)


def taken(source, idx) -> Rows:
    return cast(Rows, Taken(source, idx))


def _rowwise(fn, nargs: int):
    """A math function element by element: numpy's own sin, cos, atan2, hypot may differ
    from math's in the last bit."""
    ufunc = np.frompyfunc(fn, nargs, 1)
    return lambda *a: ufunc(*a).astype(float)


_cos, _sin, _atan2, _hypot = (_rowwise(math.cos, 1), _rowwise(math.sin, 1),
                              _rowwise(math.atan2, 2), _rowwise(math.hypot, 2))
_clamp01 = _rowwise(lambda x: min(max(x, 0.0), 1.0), 1)   # min(max()): signed zeros kept


def ints(x, lo: int, hi: int) -> np.ndarray:
    """A scaled value as an integer field: non-finite -> 0, rounded half to even as
    round() does, clamped to the field's range."""
    x = np.asarray(x, float)
    return np.clip(np.rint(np.where(np.isfinite(x), x, 0.0)), lo, hi).astype(np.int64)


_I32, _I16, _U16, _U32 = (-2**31, 2**31 - 1), (-2**15, 2**15 - 1), (0, 2**16 - 1), (0, 2**32 - 1)


def _geodetic(ned: np.ndarray, vel: np.ndarray, origin):
    from sitl.fix_kernels import geodetic_rows  # compiled: loaded with the first frame
    return geodetic_rows(ned, vel, origin)


def _pos_geodetic(r: Rows, origin):
    """_geodetic of the reported position and velocity (a tick's rows work it out once
    for every stream that reads it: ``pos_geodetic``)."""
    cached = getattr(r, "pos_geodetic", None)
    return cached(origin) if cached is not None else _geodetic(r.pos, r.vel, origin)


def _alt(r: Rows, origin) -> np.ndarray:
    return _pos_geodetic(r, origin)[2]


def _cog_cdeg(vn, ve) -> np.ndarray:
    return ints(np.degrees(_atan2(ve, vn)) % 360.0 * 100.0, 0, 35999)


def heartbeat(r: Rows, origin) -> dict:
    """system_status: PX4 says ACTIVE while armed; ArduPlane while flying (Plane::
    send_heartbeat's is_flying(), armed or not), STANDBY on the ground."""
    armed = r.armed.astype(bool)
    active = np.where(r.autopilot == AUTOPILOT_ARDUPILOT, ~r.on_ground.astype(bool), armed)
    status = np.where(active, mav.MAV_STATE_ACTIVE, mav.MAV_STATE_STANDBY)
    crashed = getattr(r, "crashed", None)       # the host's rows: a crash (sitl.landing)
    if crashed is not None:
        status = np.where(crashed, mav.MAV_STATE_EMERGENCY, status)
    return dict(type=mav.MAV_TYPE_FIXED_WING, autopilot=r.autopilot,
                base_mode=np.where(armed, BASE_MODE_FLAGS | mav.MAV_MODE_FLAG_SAFETY_ARMED,
                                   BASE_MODE_FLAGS),
                custom_mode=r.custom_mode,
                system_status=status,
                mavlink_version=3)


def sys_status(r: Rows, origin) -> dict:
    total = np.maximum(r.rx_total, 1)
    drop = np.where(r.rx_total == 0, 0.0, 10000.0 * r.rx_errors / total)
    # The geofence's (present, enabled, health) bits where the host knows them
    # (sitl.fence_monitor); without, the no-fence bits.
    fence = getattr(r, "fence_bits", None)
    if fence is None:
        present, enabled, health = SENSORS, SENSORS, HEALTH
    else:
        present, enabled = SENSORS | fence[:, 0], SENSORS | fence[:, 1]
        health = SENSORS | fence[:, 2]
    return dict(onboard_control_sensors_present=present, onboard_control_sensors_enabled=enabled,
                onboard_control_sensors_health=health, load=100, voltage_battery=12600,
                current_battery=-1, battery_remaining=-1, drop_rate_comm=ints(drop, *_U16),
                errors_comm=ints(r.rx_errors, *_U16))


def attitude(r: Rows, origin) -> dict:
    return dict(time_boot_ms=r.boot_ms, roll=r.euler[:, 0], pitch=r.euler[:, 1],
                yaw=r.euler[:, 2], rollspeed=r.rates[:, 0], pitchspeed=r.rates[:, 1],
                yawspeed=r.rates[:, 2])


def attitude_quaternion(r: Rows, origin) -> dict:
    return dict(time_boot_ms=r.boot_ms, q1=r.quat[:, 0], q2=r.quat[:, 1], q3=r.quat[:, 2],
                q4=r.quat[:, 3], rollspeed=r.rates[:, 0], pitchspeed=r.rates[:, 1],
                yawspeed=r.rates[:, 2], repr_offset_q=0.0)


def local_position_ned(r: Rows, origin) -> dict:
    p = r.pos - r.local_origin
    return dict(time_boot_ms=r.boot_ms, x=p[:, 0], y=p[:, 1], z=p[:, 2],
                vx=r.vel[:, 0], vy=r.vel[:, 1], vz=r.vel[:, 2])


def global_position_int(r: Rows, origin) -> dict:
    """The WGS-84 point of the reported position, the velocity in the NED axes there (as
    a GNSS receiver gives it), the altitude above home, the heading."""
    lat, lon, alt, vel = _pos_geodetic(r, origin)
    return dict(time_boot_ms=r.boot_ms, lat=ints(lat * 1e7, *_I32), lon=ints(lon * 1e7, *_I32),
                alt=ints(alt * 1000, *_I32),
                relative_alt=ints((r.home[:, 2] - r.pos[:, 2]) * 1000, *_I32),
                vx=ints(vel[:, 0] * 100, *_I16), vy=ints(vel[:, 1] * 100, *_I16),
                vz=ints(vel[:, 2] * 100, *_I16),
                hdg=ints(np.degrees(r.euler[:, 2]) % 360.0 * 100.0, 0, 35999))


def gps_raw_int(r: Rows, origin) -> dict:
    """The receiver's own fix where one is modelled (its epoch's time, its position and
    accuracy; VDOP taken as 1.5 HDOP, the open-sky ratio, docs/references.md); NO_FIX
    with the receiver off or before its first fix; else the reported position now, as
    a 3D fix of 12 satellites, HDOP 0.8."""
    g = r.gnss
    model = ~np.isnan(g[:, 0])
    gg = np.where(model[:, None], g, 0.0)
    none = model & (gg[:, 0] == 0)
    pos = np.where(model[:, None], gg[:, 2:5], r.pos)
    vel = np.where(model[:, None], gg[:, 5:8], r.vel)
    lat, lon, alt, _ = _geodetic(pos, vel, origin)
    vn, ve = vel[:, 0], vel[:, 1]
    hdop = gg[:, 9]
    stamp = r.unix_us - ints(gg[:, 1] * 1e6, -2**62, 2**62)
    lat_i, lon_i, alt_i = ints(lat * 1e7, *_I32), ints(lon * 1e7, *_I32), ints(alt * 1000, *_I32)

    def pick(fix, plant, off=0):
        return np.where(none, off, np.where(model, fix, plant))

    return dict(time_usec=np.where(none, r.unix_us, stamp),
                fix_type=pick(gg[:, 0].astype(np.int64), mav.GPS_FIX_TYPE_3D_FIX),
                lat=pick(lat_i, lat_i), lon=pick(lon_i, lon_i), alt=pick(alt_i, alt_i),
                eph=pick(ints(hdop * 100, *_U16), 80, 65535),
                epv=pick(ints(1.5 * hdop * 100, *_U16), 120, 65535),
                vel=np.where(none, 65535, ints(_hypot(vn, ve) * 100, *_U16)),
                cog=np.where(none, 65535, _cog_cdeg(vn, ve)),
                satellites_visible=pick(gg[:, 8].astype(np.int64), 12),
                alt_ellipsoid=pick(alt_i, 0), h_acc=pick(ints(gg[:, 10] * 1000, *_U32), 0),
                v_acc=pick(ints(gg[:, 11] * 1000, *_U32), 0),
                vel_acc=pick(ints(gg[:, 12] * 1000, *_U32), 0), hdg_acc=0, yaw=0)


def sim_state(r: Rows, origin) -> dict:
    """What the plant flies (SIM_STATE, common.xml), for the ground station's link only:
    the truth beside the estimate; lat/lon also as 1e-7 deg integers (the float fields
    are 0.4 m coarse at this latitude)."""
    lat, lon, alt, vel = _geodetic(r.true_pos, r.true_vel, origin)
    return dict(q1=r.quat[:, 0], q2=r.quat[:, 1], q3=r.quat[:, 2], q4=r.quat[:, 3],
                roll=r.euler[:, 0], pitch=r.euler[:, 1], yaw=r.euler[:, 2],
                xacc=r.accel_body[:, 0], yacc=r.accel_body[:, 1], zacc=r.accel_body[:, 2],
                xgyro=r.rates[:, 0], ygyro=r.rates[:, 1], zgyro=r.rates[:, 2],
                lat=lat, lon=lon, alt=alt, std_dev_horz=0.0, std_dev_vert=0.0,
                vn=vel[:, 0], ve=vel[:, 1], vd=vel[:, 2], lat_int=ints(lat * 1e7, *_I32),
                lon_int=ints(lon * 1e7, *_I32))


def wind_cov(r: Rows, origin) -> dict:
    """PX4's wind estimate (WIND_COV): the air's velocity at the vehicle, NED."""
    return dict(time_usec=r.unix_us, wind_x=r.wind[:, 0], wind_y=r.wind[:, 1],
                wind_z=r.wind[:, 2], var_horiz=0.0, var_vert=0.0, wind_alt=_alt(r, origin),
                horiz_accuracy=0.0, vert_accuracy=0.0)


def wind(r: Rows, origin) -> dict:
    """ArduPilot's WIND (ardupilotmega.xml): speed and the direction it blows FROM, deg."""
    speed = _hypot(r.wind[:, 0], r.wind[:, 1])
    frm = np.degrees(_atan2(-r.wind[:, 1], -r.wind[:, 0])) % 360.0
    return dict(direction=np.where(speed > 0, frm, 0.0), speed=speed, speed_z=-r.wind[:, 2])


def vfr_hud(r: Rows, origin) -> dict:
    return dict(airspeed=r.airspeed, groundspeed=_hypot(r.vel[:, 0], r.vel[:, 1]),
                heading=ints(np.degrees(r.euler[:, 2]) % 360.0, 0, 359),
                throttle=ints(_clamp01(r.throttle) * 100, *_U16), alt=_alt(r, origin),
                climb=-r.vel[:, 2])


def extended_sys_state(r: Rows, origin) -> dict:
    """A plane that is no VTOL: vtol_state UNDEFINED, as ArduPlane without a quadplane
    and PX4 send it; landed from the ground contact (sitl.arming.landed_state)."""
    state = getattr(r, "landed_state", None)     # the host's rows: the modes' say
    return dict(vtol_state=mav.MAV_VTOL_STATE_UNDEFINED,
                landed_state=landed_state(~r.on_ground.astype(bool)) if state is None
                else state)


def position_target_local_ned(r: Rows, origin) -> dict:
    """The setpoint in force: the acceleration in ACCEL_TARGET_MODES; in any other mode
    the hold targets (altitude as z in the vehicle's local frame, the hold speed along
    the heading)."""
    acc = np.isin(r.mode, ACCEL_TARGET_MODES)
    yaw = r.euler[:, 2]
    z = origin.alt_amsl_m - r.hold_alt - r.local_origin[:, 2]
    return dict(time_boot_ms=r.boot_ms, coordinate_frame=SETPOINT_FRAME,
                type_mask=np.where(acc, SETPOINT_TYPE_MASK, HOLD_TARGET_MASK),
                x=0.0, y=0.0, z=np.where(acc, 0.0, z),
                vx=np.where(acc, 0.0, r.hold_speed * _cos(yaw)),
                vy=np.where(acc, 0.0, r.hold_speed * _sin(yaw)), vz=0.0,
                afx=np.where(acc, r.accel_sp[:, 0], 0.0), afy=np.where(acc, r.accel_sp[:, 1], 0.0),
                afz=np.where(acc, r.accel_sp[:, 2], 0.0), yaw=0.0, yaw_rate=0.0)


def attitude_target(r: Rows, origin) -> dict:
    """The attitude setpoint in force, as both autopilots echo it: the companion's in the
    attitude mode; in hold, wings level at the pitch and throttle flown; otherwise (the
    acceleration modes' inner loop has no attitude setpoint) the attitude flown.
    Quaternion by messages.frames.quat_from_euler's expressions, yaw 0."""
    att, hold = r.mode == Mode.ATTITUDE, r.mode == Mode.HOLD
    roll = np.where(att, r.attitude_sp[:, 0], np.where(hold, 0.0, r.euler[:, 0]))
    pitch = np.where(att, r.attitude_sp[:, 1], r.euler[:, 1])
    thrust = np.where(att, r.attitude_sp[:, 2], _clamp01(r.throttle))
    cr, sr, cp, sp = _cos(roll / 2), _sin(roll / 2), _cos(pitch / 2), _sin(pitch / 2)
    cy, sy = math.cos(0.0 / 2), math.sin(0.0 / 2)
    q = np.column_stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                         cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])
    return dict(time_boot_ms=r.boot_ms, type_mask=ATTITUDE_TYPE_MASK, q=q, body_roll_rate=0.0,
                body_pitch_rate=0.0, body_yaw_rate=0.0, thrust=thrust)


def system_time(r: Rows, origin) -> dict:
    return dict(time_unix_usec=r.unix_us, time_boot_ms=r.boot_ms)


def home_position(r: Rows, origin) -> dict:
    lat, lon, alt, _ = _geodetic(r.home, r.home, origin)
    p = r.home - r.local_origin
    return dict(latitude=ints(lat * 1e7, *_I32), longitude=ints(lon * 1e7, *_I32),
                altitude=ints(alt * 1000, *_I32), x=p[:, 0], y=p[:, 1], z=p[:, 2],
                q=np.array([1.0, 0.0, 0.0, 0.0]), approach_x=0.0, approach_y=0.0,
                approach_z=0.0, time_usec=r.unix_us)


def gps_global_origin(r: Rows, origin) -> dict:
    """The geodetic point LOCAL_POSITION_NED is about (the vehicle's own, not the swarm's)."""
    lat, lon, alt, _ = _geodetic(r.local_origin, r.local_origin, origin)
    return dict(latitude=ints(lat * 1e7, *_I32), longitude=ints(lon * 1e7, *_I32),
                altitude=ints(alt * 1000, *_I32), time_usec=r.unix_us)


# Every stream, by message id: (pymavlink message class, field maker). The order is the
# order a tick's frames go out in (SYSTEM_TIME first: a log's first record marks the
# run's start, swarm.report.logs).
FIELDS = {
    mav.MAVLINK_MSG_ID_SYSTEM_TIME: (mav.MAVLink_system_time_message, system_time),
    mav.MAVLINK_MSG_ID_HEARTBEAT: (mav.MAVLink_heartbeat_message, heartbeat),
    mav.MAVLINK_MSG_ID_SYS_STATUS: (mav.MAVLink_sys_status_message, sys_status),
    mav.MAVLINK_MSG_ID_ATTITUDE: (mav.MAVLink_attitude_message, attitude),
    mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: (mav.MAVLink_attitude_quaternion_message,
                                             attitude_quaternion),
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: (mav.MAVLink_global_position_int_message,
                                             global_position_int),
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: (mav.MAVLink_local_position_ned_message,
                                            local_position_ned),
    mav.MAVLINK_MSG_ID_GPS_RAW_INT: (mav.MAVLink_gps_raw_int_message, gps_raw_int),
    mav.MAVLINK_MSG_ID_VFR_HUD: (mav.MAVLink_vfr_hud_message, vfr_hud),
    mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: (mav.MAVLink_extended_sys_state_message,
                                            extended_sys_state),
    mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: (mav.MAVLink_position_target_local_ned_message,
                                                   position_target_local_ned),
    mav.MAVLINK_MSG_ID_ATTITUDE_TARGET: (mav.MAVLink_attitude_target_message, attitude_target),
    mav.MAVLINK_MSG_ID_HOME_POSITION: (mav.MAVLink_home_position_message, home_position),
    mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: (mav.MAVLink_gps_global_origin_message,
                                           gps_global_origin),
    mav.MAVLINK_MSG_ID_SIM_STATE: (mav.MAVLink_sim_state_message, sim_state),
    mav.MAVLINK_MSG_ID_WIND_COV: (mav.MAVLink_wind_cov_message, wind_cov),
    apm.MAVLINK_MSG_ID_WIND: (apm.MAVLink_wind_message, wind),
}
# A personality's own messages: the other one's vehicles do not send them.
ONLY_FOR = {mav.MAVLINK_MSG_ID_WIND_COV: AUTOPILOT_PX4, apm.MAVLINK_MSG_ID_WIND: AUTOPILOT_ARDUPILOT}
# Only on the ground station's link: the truth no companion may see.
GCS_ONLY = {mav.MAVLINK_MSG_ID_SIM_STATE}
# On the ground station's link by default (the personality's wind message, the truth).
GCS_FIELD_RATES_HZ = {"SIM_STATE": 5.0, "WIND_COV": 1.0, "WIND": 1.0}


def msgid_of(name: str) -> int:
    return getattr(mav, f"MAVLINK_MSG_ID_{name}", None) or getattr(apm, f"MAVLINK_MSG_ID_{name}")
