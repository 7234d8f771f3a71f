"""The plain reference the telemetry's fast path is checked against: each stream built
for one vehicle at one instant with Python's math, as the SITL built them before
sitl.telemetry packed every vehicle at once (tests/test_telemetry_rows.py,
tests/test_streams.py, tests/test_fix_kernels.py).

Pure functions over a ``VehicleView`` (one vehicle at one instant, plain Python numbers),
no sockets or clocks, so a test can call them with hand-made numbers. ``view_of`` is the
one place that reads the Fleet's arrays, and it replaces anything non-finite before a
builder sees it: whatever the plant does, no NaN or Inf leaves the vehicle. The builders
also clamp every integer field to its wire type, because pymavlink's struct packing
raises on an out-of-range integer and a raise here would stop the whole host.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as apm
from pymavlink.dialects.v20 import common as mav

from messages.frames import ned_to_geodetic, ned_vector_between, quat_from_euler
from messages.mavlink_profile import (
    ATTITUDE_TYPE_MASK,
    AUTOPILOT_ARDUPILOT,
    AUTOPILOT_PX4,
    HOLD_MODE,
    OFFBOARD_MODE,
    SETPOINT_FRAME,
    SETPOINT_TYPE_MASK,
    encode_px4_custom_mode,
)
from sitl.modes import Mode
from sitl.streams import Geo
from sitl.telemetry_rows import SENSORS

# In hold the vehicle tracks an altitude and a speed along its heading with no lateral
# demand; echoed as a z position plus horizontal velocity target.
HOLD_TARGET_MASK = (mav.POSITION_TARGET_TYPEMASK_X_IGNORE | mav.POSITION_TARGET_TYPEMASK_Y_IGNORE
                    | mav.POSITION_TARGET_TYPEMASK_AX_IGNORE | mav.POSITION_TARGET_TYPEMASK_AY_IGNORE
                    | mav.POSITION_TARGET_TYPEMASK_AZ_IGNORE | mav.POSITION_TARGET_TYPEMASK_YAW_IGNORE
                    | mav.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)

# What SYS_STATUS claims to have: a contract of the SITL's, not logic under test.
_SENSORS = SENSORS

# PX4 sets these for AUTO_LOITER and OFFBOARD alike (commander's get_mavlink_mode_state).
_BASE_MODE_FLAGS = (mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_AUTO_ENABLED
                    | mav.MAV_MODE_FLAG_GUIDED_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED)


@dataclass
class GnssReport:
    """What GPS_RAW_INT carries of a receiver's latest fix (sitl.nav_errors)."""
    fix_type: int
    age_s: float                           # now less the fix's epoch, s
    pos_ned_m: tuple[float, float, float]
    vel_ned_mps: tuple[float, float, float]
    satellites: int
    hdop: float
    h_acc_m: float
    v_acc_m: float
    vel_acc_mps: float


@dataclass
class VehicleView:
    """One vehicle at one instant; every float finite (``view_of`` guarantees it).

    Frames and clocks, as a real autopilot has them: ``pos_ned_m``/``vel_ned_mps`` are
    the plant's, in the NED frame tangent at the scenario ``origin``; the geodetic
    position (GLOBAL_POSITION_INT, GPS_RAW_INT) is that point on WGS-84, exactly. The
    vehicle's own local frame (LOCAL_POSITION_NED, GPS_GLOBAL_ORIGIN, HOME_POSITION's
    x, y, z) is about ``local_origin_ned_m``, by default its start point on the ground
    (like an EKF origin set at the first fix), a shift in the plant's frame.
    ``time_boot_ms`` counts from the vehicle's own boot; ``time_unix_usec`` is simulated
    UTC (the run's epoch + simulated time), so a sped-up run's UTC runs sped up too."""
    time_boot_ms: int
    time_unix_usec: int
    pos_ned_m: tuple[float, float, float]
    vel_ned_mps: tuple[float, float, float]
    euler_rad: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]
    rates_body_rps: tuple[float, float, float]
    airspeed_mps: float
    throttle: float
    origin: Geo
    home_ned_m: tuple[float, float, float]
    mode: int
    armed: bool
    accel_sp_ned_mps2: tuple[float, float, float]
    hold_alt_m: float
    hold_speed_mps: float
    rx_errors: int = 0
    rx_total: int = 0
    # The firmware personality (VehicleControl fills these; None: PX4 from ``mode``).
    autopilot: int = AUTOPILOT_PX4
    custom_mode: int | None = None
    attitude_sp: tuple[float, float, float] = (0.0, 0.0, 0.0)   # roll, pitch, throttle
    local_origin_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # Field conditions (sitl.field): what the plant flies, beside the estimate above;
    # the GNSS receiver's latest fix (None: the plant's position, today's GPS_RAW_INT).
    true_pos_ned_m: tuple[float, float, float] | None = None
    true_vel_ned_mps: tuple[float, float, float] | None = None
    accel_body_mps2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    wind_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gnss: "GnssReport | None" = None
    on_ground: bool = False            # in contact with the ground (sitl.ground)
    _geo_cache: tuple[float, float, float] | None = None

    def geo(self) -> tuple[float, float, float]:
        """(lat, lon, alt AMSL) of the vehicle, computed once per view."""
        if self._geo_cache is None:
            self._geo_cache = _geo(self, self.pos_ned_m)
        return self._geo_cache


def finite(x: float, default: float = 0.0) -> float:
    x = float(x)
    return x if math.isfinite(x) else default


def _clampi(x: float, lo: int, hi: int) -> int:
    x = finite(x)
    return int(min(max(round(x), lo), hi))


def _i32(x: float) -> int:
    return _clampi(x, -2**31, 2**31 - 1)


def _i16(x: float) -> int:
    return _clampi(x, -2**15, 2**15 - 1)


def _u16(x: float) -> int:
    return _clampi(x, 0, 2**16 - 1)


def _u32(x: int) -> int:
    return int(x) & 0xFFFFFFFF


# Beyond any physical state, and far inside float32 (3.4e38, pymavlink's "f" raises
# above it), so products in the builders stay finite too.
VALUE_LIMIT = 1e9


def finite_rows(a) -> np.ndarray:
    """A Fleet array with NaN, +-Inf -> 0, then clipped to +-VALUE_LIMIT."""
    a = np.asarray(a, dtype=float)
    return np.clip(np.where(np.isfinite(a), a, 0.0), -VALUE_LIMIT, VALUE_LIMIT)


def _clean(a) -> list:
    """A Fleet array as nested lists of finite floats (``finite_rows``)."""
    return finite_rows(a).tolist()


class FleetSnapshot:
    """Every array the builders need, read from the Fleet once per tick and cleaned.

    Reading numpy rows one vehicle at a time costs ~1 us an element; one ``tolist`` per
    array per tick keeps the per-vehicle cost to list indexing."""

    def __init__(self, fleet, cmd, epoch_us: int, field=None):
        self.sim_us = int(round(finite(fleet.time_s) * 1e6))
        self.epoch_us = epoch_us
        self.pos = _clean(fleet.pos_ned_m)
        self.vel = _clean(fleet.vel_ned_mps)
        # sitl.field's estimate in place of the plant's position where it is modelled,
        # the truth and the air beside it.
        self.field = field
        if field is not None:
            self.true_pos, self.true_vel = self.pos, self.vel
            if field.modelled:
                self.pos, self.vel = _clean(field.nav.est_pos), _clean(field.nav.est_vel)
            self.accel = _clean(fleet.accel_body_mps2)
            self.wind = _clean(fleet.wind_ned_mps)
        self.euler = _clean(fleet.euler_rad)
        self.quat = _clean(fleet.quat_wxyz)
        self.rates = _clean(fleet.rates_body_rps)
        self.airspeed = _clean(fleet.airspeed_mps)
        self.throttle = _clean(fleet.throttle)
        self.mode = [int(m) for m in cmd.mode]
        self.armed = [bool(a) for a in cmd.armed]
        self.on_ground = [bool(g) for g in getattr(fleet, "on_ground", [False] * len(self.armed))]
        self.accel_sp = _clean(cmd.accel_ned_mps2)
        self.hold_alt = _clean(cmd.hold_alt_m)
        self.hold_speed = _clean(cmd.hold_speed_mps)
        att = getattr(cmd, "attitude", None)
        self.attitude_sp: list = (_clean(att) if att is not None and len(att) == len(self.mode)
                                  else [[0.0, 0.0, 0.0]] * len(self.mode))


def view_of(snap: FleetSnapshot, i: int, origin: Geo, home_ned_m, local_origin_ned_m=(0.0, 0.0, 0.0),
            boot_offset_us: int = 0) -> VehicleView:
    """Vehicle i of a snapshot; its local frame about ``local_origin_ned_m`` (plant
    frame), its boot ``boot_offset_us`` before the run began. A quaternion that isn't
    unit is normalised, and one that can't be becomes identity (consumers normalise
    nothing)."""
    q = snap.quat[i]
    qn = math.sqrt(sum(v * v for v in q))
    q = tuple(v / qn for v in q) if qn > 1e-6 else (1.0, 0.0, 0.0, 0.0)
    view = VehicleView(
        time_boot_ms=(snap.sim_us + boot_offset_us) // 1000,
        time_unix_usec=snap.epoch_us + snap.sim_us,
        pos_ned_m=tuple(snap.pos[i]), vel_ned_mps=tuple(snap.vel[i]),
        euler_rad=tuple(snap.euler[i]), quat_wxyz=q, rates_body_rps=tuple(snap.rates[i]),
        airspeed_mps=snap.airspeed[i], throttle=snap.throttle[i], origin=origin,
        home_ned_m=tuple(home_ned_m), mode=snap.mode[i], armed=snap.armed[i],
        accel_sp_ned_mps2=tuple(snap.accel_sp[i]), hold_alt_m=snap.hold_alt[i],
        hold_speed_mps=snap.hold_speed[i], attitude_sp=tuple(snap.attitude_sp[i]),
        local_origin_ned_m=tuple(local_origin_ned_m), on_ground=snap.on_ground[i])
    if snap.field is not None:
        _add_field(view, snap, i)
    return view


def _add_field(view: VehicleView, snap: FleetSnapshot, i: int) -> None:
    view.true_pos_ned_m, view.true_vel_ned_mps = tuple(snap.true_pos[i]), tuple(snap.true_vel[i])
    view.accel_body_mps2, view.wind_ned_mps = tuple(snap.accel[i]), tuple(snap.wind[i])
    nav = snap.field.nav
    if not snap.field.modelled or nav.passthrough[i]:
        return                    # today's GPS_RAW_INT: the plant's position, now
    c, raw = nav.classes[i], nav.raw[i]
    if raw is None or not nav.enabled[i]:
        view.gnss = GnssReport(0, 0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0, 99.99, 0.0, 0.0, 0.0)
        return
    view.gnss = GnssReport(nav.fix_type(i), snap.sim_us * 1e-6 - raw.time_s,
                           tuple(finite_rows(raw.pos_ned_m).tolist()),
                           tuple(finite_rows(raw.vel_ned_mps).tolist()), c.satellites, c.hdop,
                           c.h_acc_m, c.v_acc_m, c.vel_acc_mps)


def _geo(v: VehicleView, ned) -> tuple[float, float, float]:
    return ned_to_geodetic(ned, v.origin.lat_deg, v.origin.lon_deg, v.origin.alt_amsl_m)


def _heading_cdeg(yaw_rad: float) -> int:
    return _clampi(math.degrees(yaw_rad) % 360.0 * 100.0, 0, 35999)


def custom_mode(mode: int) -> int:
    """PX4's custom_mode for a kernel mode: both setpoint kinds are OFFBOARD."""
    return encode_px4_custom_mode(HOLD_MODE if mode == Mode.HOLD else OFFBOARD_MODE)


def heartbeat(v: VehicleView):
    base = _BASE_MODE_FLAGS | (mav.MAV_MODE_FLAG_SAFETY_ARMED if v.armed else 0)
    # PX4: ACTIVE while armed; ArduPlane: while flying, armed or not (Plane::send_heartbeat).
    active = not v.on_ground if v.autopilot == AUTOPILOT_ARDUPILOT else v.armed
    state = mav.MAV_STATE_ACTIVE if active else mav.MAV_STATE_STANDBY
    mode = custom_mode(v.mode) if v.custom_mode is None else v.custom_mode
    return mav.MAVLink_heartbeat_message(mav.MAV_TYPE_FIXED_WING, v.autopilot, base, mode,
                                         state, 3)


# No fence here: not present, not enabled, and not failed. ArduPilot sets the health bit
# of a fence that has not failed (GCS_Common update_sensor_status_flags), and MAVProxy's
# fence module reads a clear health bit as "fence breach".
_HEALTH = _SENSORS | mav.MAV_SYS_STATUS_GEOFENCE


def sys_status(v: VehicleView):
    drop = 0 if v.rx_total == 0 else 10000.0 * v.rx_errors / v.rx_total
    return mav.MAVLink_sys_status_message(_SENSORS, _SENSORS, _HEALTH, 100, 12600, -1, -1,
                                          _u16(drop), _u16(v.rx_errors), 0, 0, 0, 0)


def attitude(v: VehicleView):
    return mav.MAVLink_attitude_message(_u32(v.time_boot_ms), *v.euler_rad, *v.rates_body_rps)


def attitude_quaternion(v: VehicleView):
    return mav.MAVLink_attitude_quaternion_message(_u32(v.time_boot_ms), *v.quat_wxyz,
                                                   *v.rates_body_rps, [0.0, 0.0, 0.0, 0.0])


def _local(v: VehicleView, ned) -> tuple[float, float, float]:
    o = v.local_origin_ned_m
    return ned[0] - o[0], ned[1] - o[1], ned[2] - o[2]


def local_position_ned(v: VehicleView):
    return mav.MAVLink_local_position_ned_message(_u32(v.time_boot_ms), *_local(v, v.pos_ned_m),
                                                  *v.vel_ned_mps)


def global_position_int(v: VehicleView):
    lat, lon, alt = v.geo()
    rel = v.home_ned_m[2] - v.pos_ned_m[2]
    # The velocity in the NED axes where the aircraft is, as a GNSS receiver gives it.
    vn, ve, vd = ned_vector_between(v.vel_ned_mps, v.origin.lat_deg, v.origin.lon_deg, lat, lon)
    return mav.MAVLink_global_position_int_message(
        _u32(v.time_boot_ms), _i32(lat * 1e7), _i32(lon * 1e7), _i32(alt * 1000),
        _i32(rel * 1000), _i16(vn * 100), _i16(ve * 100), _i16(vd * 100),
        _heading_cdeg(v.euler_rad[2]))


def global_position_int_fields(fleet, origin: Geo,
                               boot_offsets_us) -> list[tuple[int, int, int, int, int, int, int]]:
    """Every vehicle's GLOBAL_POSITION_INT as (time_boot_ms, lat, lon, alt, vx, vy, vz),
    one vehicle at a time as ``global_position_int`` builds them (the cleaned plant
    position on WGS-84, its velocity turned into the axes there, quantised), without a
    view and a message each: what a runner's fix path for a whole fleet must equal."""
    sim_us = int(round(finite(fleet.time_s) * 1e6))
    o = origin
    out = []
    for p, v, b in zip(_clean(np.reshape(fleet.pos_ned_m, (-1, 3))),
                       _clean(np.reshape(fleet.vel_ned_mps, (-1, 3))), boot_offsets_us):
        lat, lon, alt = ned_to_geodetic(p, o.lat_deg, o.lon_deg, o.alt_amsl_m)
        vn, ve, vd = ned_vector_between(v, o.lat_deg, o.lon_deg, lat, lon)
        out.append((_u32((sim_us + int(b)) // 1000), _i32(lat * 1e7), _i32(lon * 1e7),
                    _i32(alt * 1000), _i16(vn * 100), _i16(ve * 100), _i16(vd * 100)))
    return out


def gps_raw_int(v: VehicleView):
    if v.gnss is not None:
        return _gps_raw_int_fix(v, v.gnss)
    lat, lon, alt = v.geo()
    vn, ve, _ = v.vel_ned_mps
    cog = _clampi(math.degrees(math.atan2(ve, vn)) % 360.0 * 100.0, 0, 35999)
    return mav.MAVLink_gps_raw_int_message(
        v.time_unix_usec, mav.GPS_FIX_TYPE_3D_FIX, _i32(lat * 1e7), _i32(lon * 1e7),
        _i32(alt * 1000), 80, 120, _u16(math.hypot(vn, ve) * 100), cog, 12)


def _gps_raw_int_fix(v: VehicleView, g: GnssReport):
    """The receiver's own fix: its epoch's time, its position, its accuracy (sitl.nav_errors)."""
    if g.fix_type == 0:
        return mav.MAVLink_gps_raw_int_message(v.time_unix_usec, 0, 0, 0, 0, 65535, 65535, 65535,
                                               65535, 0, 0, 0, 0, 0, 0, 0)
    lat, lon, alt = _geo(v, g.pos_ned_m)
    vn, ve, _ = g.vel_ned_mps
    cog = _clampi(math.degrees(math.atan2(ve, vn)) % 360.0 * 100.0, 0, 35999)
    stamp = v.time_unix_usec - int(round(g.age_s * 1e6))
    # VDOP taken as 1.5 HDOP, the open-sky ratio (docs/references.md).
    return mav.MAVLink_gps_raw_int_message(
        stamp, g.fix_type, _i32(lat * 1e7), _i32(lon * 1e7), _i32(alt * 1000),
        _u16(g.hdop * 100), _u16(1.5 * g.hdop * 100), _u16(math.hypot(vn, ve) * 100), cog,
        g.satellites, _i32(alt * 1000), _clampi(g.h_acc_m * 1000, 0, 2**32 - 1),
        _clampi(g.v_acc_m * 1000, 0, 2**32 - 1), _clampi(g.vel_acc_mps * 1000, 0, 2**32 - 1), 0, 0)


def sim_state(v: VehicleView):
    """What the plant flies (SIM_STATE, common.xml), for the ground station's link only:
    the truth beside the estimate, in every tlog; lat/lon also as 1e-7 deg integers
    (the float fields are 0.4 m coarse at this latitude)."""
    pos = v.true_pos_ned_m if v.true_pos_ned_m is not None else v.pos_ned_m
    vel = v.true_vel_ned_mps if v.true_vel_ned_mps is not None else v.vel_ned_mps
    lat, lon, alt = _geo(v, pos)
    vn, ve, vd = ned_vector_between(vel, v.origin.lat_deg, v.origin.lon_deg, lat, lon)
    roll, pitch, yaw = v.euler_rad
    return mav.MAVLink_sim_state_message(
        *v.quat_wxyz, roll, pitch, yaw, *v.accel_body_mps2, *v.rates_body_rps, lat, lon, alt,
        0.0, 0.0, vn, ve, vd, _i32(lat * 1e7), _i32(lon * 1e7))


def wind_cov(v: VehicleView):
    """PX4's wind estimate (WIND_COV): the air's velocity at the vehicle, NED."""
    if v.autopilot != AUTOPILOT_PX4:
        return None
    wn, we, wd = v.wind_ned_mps
    _, _, alt = v.geo()
    return mav.MAVLink_wind_cov_message(v.time_unix_usec, wn, we, wd, 0.0, 0.0, alt, 0.0, 0.0)


def wind(v: VehicleView):
    """ArduPilot's WIND (ardupilotmega.xml): speed and the direction it blows FROM, deg."""
    if v.autopilot != AUTOPILOT_ARDUPILOT:
        return None
    wn, we, wd = v.wind_ned_mps
    speed = math.hypot(wn, we)
    frm = math.degrees(math.atan2(-we, -wn)) % 360.0 if speed > 0 else 0.0
    return apm.MAVLink_wind_message(frm, speed, -wd)


def vfr_hud(v: VehicleView):
    vn, ve, vd = v.vel_ned_mps
    _, _, alt = v.geo()
    heading = _clampi(math.degrees(v.euler_rad[2]) % 360.0, 0, 359)
    return mav.MAVLink_vfr_hud_message(v.airspeed_mps, math.hypot(vn, ve), heading,
                                       _u16(min(max(v.throttle, 0.0), 1.0) * 100), alt, -vd)


def extended_sys_state(v: VehicleView):
    landed = mav.MAV_LANDED_STATE_ON_GROUND if v.on_ground else mav.MAV_LANDED_STATE_IN_AIR
    return mav.MAVLink_extended_sys_state_message(mav.MAV_VTOL_STATE_UNDEFINED, landed)


def position_target_local_ned(v: VehicleView):
    """The setpoint in force: the acceleration in OFFBOARD, the hold targets in hold."""
    t = _u32(v.time_boot_ms)
    if v.mode in (Mode.OFFBOARD, Mode.NAV):
        return mav.MAVLink_position_target_local_ned_message(
            t, SETPOINT_FRAME, SETPOINT_TYPE_MASK, 0, 0, 0, 0, 0, 0, *v.accel_sp_ned_mps2, 0, 0)
    yaw = v.euler_rad[2]
    z = v.origin.alt_amsl_m - v.hold_alt_m - v.local_origin_ned_m[2]
    return mav.MAVLink_position_target_local_ned_message(
        t, SETPOINT_FRAME, HOLD_TARGET_MASK, 0, 0, z, v.hold_speed_mps * math.cos(yaw),
        v.hold_speed_mps * math.sin(yaw), 0, 0, 0, 0, 0, 0)


def attitude_target(v: VehicleView):
    """The attitude setpoint in force, as both autopilots echo it: the companion's in
    the attitude mode; in hold, wings level at the pitch and throttle flown; in
    acceleration offboard (whose inner loop has no attitude setpoint) the attitude flown."""
    roll, pitch, _ = v.euler_rad
    throttle = min(max(v.throttle, 0.0), 1.0)
    if v.mode == Mode.ATTITUDE:
        roll, pitch, throttle = v.attitude_sp
    elif v.mode == Mode.HOLD:
        roll = 0.0
    q = [float(c) for c in quat_from_euler(roll, pitch, 0.0)]
    return mav.MAVLink_attitude_target_message(_u32(v.time_boot_ms), ATTITUDE_TYPE_MASK, q,
                                               0.0, 0.0, 0.0, throttle)


def system_time(v: VehicleView):
    return mav.MAVLink_system_time_message(v.time_unix_usec, _u32(v.time_boot_ms))


def home_position(v: VehicleView):
    lat, lon, alt = _geo(v, v.home_ned_m)
    return mav.MAVLink_home_position_message(
        _i32(lat * 1e7), _i32(lon * 1e7), _i32(alt * 1000), *_local(v, v.home_ned_m),
        [1.0, 0.0, 0.0, 0.0], 0, 0, 0, v.time_unix_usec)


def gps_global_origin(v: VehicleView):
    """The geodetic point LOCAL_POSITION_NED is about (the vehicle's own, not the swarm's)."""
    lat, lon, alt = _geo(v, v.local_origin_ned_m)
    return mav.MAVLink_gps_global_origin_message(_i32(lat * 1e7), _i32(lon * 1e7),
                                                 _i32(alt * 1000), v.time_unix_usec)
