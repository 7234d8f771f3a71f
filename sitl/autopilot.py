"""Bank-to-turn autopilot: flies a NED acceleration command (paper section 3).

The command path, once per physics step:

    a (NED)  --(24)-->  a_comp = a - g  --(25)-->  body axes  --(27)(28)-->  roll error
    d_phi, normal acceleration a_B, axial acceleration a_x

and four channels, one small block each (STYLE.md 4):

    roll_from_aileron       roll to the commanded bank phi + d_phi (PID on aileron)
    normal_from_elevator    normal specific force to -a_B (static-inversion feedforward + PI)
    side_force_from_rudder  lateral specific force to zero, i.e. a coordinated turn
                            (yaw damper about the coordinated yaw rate + PI)
    axial_from_throttle     axial specific force to a_x (model feedforward + PI)

Specific force is what the accelerometer reads; gravity is in the command through (24), so
tracking a_comp in body axes makes the aircraft's acceleration over ground equal to a.
Gains and limits are data (configs/autopilot.toml), designed by successive loop closure
in sitl/design.py.

The attitude mode (an attitude setpoint: roll, pitch, throttle, as PX4 fixed-wing and
ArduPlane fly SET_ATTITUDE_TARGET) uses the same channels: the roll setpoint, within the
bank limit, goes to the roll loop; the pitch error becomes a normal specific force
through ``pitch_to_normal`` and the normal channel; the throttle is thrust directly (as
both autopilots pass a commanded throttle to the motor); the yaw channel coordinates.
The hold mode (wings level, altitude and airspeed held) is an outer loop
that produces the acceleration command for the same path.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
from numba import njit

from messages.config import ConfigError, Section, load_toml
from messages.frames import G_MPS2
from sitl.dynamics import (
    AILERON,
    ELEVATOR,
    PD,
    Q0,
    Q1,
    Q2,
    Q3,
    RUDDER,
    THRUST,
    P,
    Q,
    R,
    U,
    V,
    W,
    air_data,
    dcm_body_to_ned,
    euler_from_quat,
    forces_moments,
)
from sitl.modes import Mode

# Integrator slots of one vehicle's autopilot state.
I_ROLL, I_NORMAL, I_SIDE, I_AXIAL = range(4)
N_INTEGRATORS = 4

# numba compares the kernel's int8 mode with a plain int constant.
_OFFBOARD = int(Mode.OFFBOARD)
_ATTITUDE = int(Mode.ATTITUDE)
_NAV = int(Mode.NAV)


@dataclass(frozen=True)
class AutopilotParams:
    """Tunable gains and limits (PARAM protocol exposes these one by one)."""
    # Limits: what the airframe is allowed to be asked for.
    bank_max_deg: float
    load_factor_max: float
    load_factor_min: float
    accel_cmd_max_mps2: float
    pitch_max_deg: float
    # Gain scheduling on dynamic pressure: surfaces scale with (design / airspeed)^2.
    design_airspeed_mps: float
    # Roll channel: bank error -> roll-rate command (1/tau, limited) -> aileron from a
    # rate feedforward (the roll subsidence's steady gain) plus PI on the rate error.
    roll_tau_s: float
    roll_rate_max_dps: float
    roll_rate_ff: float
    roll_rate_kp: float
    roll_rate_ki: float
    roll_rate_int_max_rad: float
    # Normal channel, elevator rad per m/s^2 of normal specific force error.
    normal_kp: float
    normal_ki: float
    normal_int_max: float
    normal_lag_s: float
    # Pitch attitude (attitude mode): pitch error -> flight-path rate 1/tau -> normal force.
    pitch_tau_s: float
    # Yaw channel: yaw damper (rad per rad/s) and side-force PI (rad per m/s^2).
    yaw_damper_k: float
    side_kp: float
    side_ki: float
    side_int_max: float
    # Axial channel, in m/s^2 of specific force per m/s^2 of error (times mass = N).
    axial_kp: float
    axial_ki: float
    axial_int_max_mps: float
    # Hold mode outer loops.
    hold_alt_kp: float
    hold_alt_kd: float
    hold_speed_kp: float
    hold_accel_max_mps2: float


AUTOPILOT_DTYPE = np.dtype([(f.name, np.float64) for f in fields(AutopilotParams)]
                           + [("bank_max_rad", np.float64), ("pitch_max_rad", np.float64)])

_NON_NEGATIVE = {f.name for f in fields(AutopilotParams)} - {"load_factor_min"}


def load_autopilot(path: str | Path) -> AutopilotParams:
    doc = Section(load_toml(path), str(path))
    values = {}
    for name in ("limits", "roll", "normal", "pitch", "yaw", "axial", "hold"):
        sec = doc.sub(name)
        for f in fields(AutopilotParams):
            if f.name in sec.table:
                values[f.name] = sec.number(f.name, lo=0.0 if f.name in _NON_NEGATIVE else None)
        sec.check_no_unknown()
    doc.check_no_unknown()
    missing = [f.name for f in fields(AutopilotParams) if f.name not in values]
    if missing:
        raise ConfigError(f"{path}: missing key(s) {', '.join(missing)}")
    params = AutopilotParams(**values)
    validate_autopilot(params, str(path))
    return params


def validate_autopilot(p: AutopilotParams, where: str) -> None:
    """The rules a gain/limit set must meet, for the loader and for PARAM_SET alike."""
    for f in fields(AutopilotParams):
        value = getattr(p, f.name)
        if f.name in _NON_NEGATIVE and value < 0.0:
            raise ConfigError(f"{where}: {f.name} = {value}: expected a number >= 0")
    if not 0.0 < p.bank_max_deg < 80.0:
        raise ConfigError(f"{where}: bank_max_deg = {p.bank_max_deg}: expected 0 < value < 80")
    if not p.load_factor_min < 1.0 < p.load_factor_max:
        raise ConfigError(f"{where}: load_factor_min = {p.load_factor_min}, load_factor_max = "
                          f"{p.load_factor_max}: expected min < 1 < max")
    if not 0.0 < p.pitch_max_deg < 80.0:
        raise ConfigError(f"{where}: pitch_max_deg = {p.pitch_max_deg}: expected 0 < value < 80")
    if p.pitch_tau_s <= 0.0:
        raise ConfigError(f"{where}: pitch_tau_s = {p.pitch_tau_s}: expected > 0")
    if p.design_airspeed_mps <= 0.0:
        raise ConfigError(f"{where}: design_airspeed_mps = {p.design_airspeed_mps}: expected > 0")


def autopilot_record(p: AutopilotParams) -> np.ndarray:
    rec = np.zeros(1, dtype=AUTOPILOT_DTYPE)
    for name, value in asdict(p).items():
        rec[0][name] = value
    rec[0]["bank_max_rad"] = math.radians(p.bank_max_deg)
    rec[0]["pitch_max_rad"] = math.radians(p.pitch_max_deg)
    return rec


@njit(cache=True)
def _clip(value, lo, hi):
    return min(max(value, lo), hi)


@njit(cache=True)
def _integrate(integ, slot, error, dt, limit):
    """Clamped integrator (anti-windup by bound)."""
    integ[slot] = _clip(integ[slot] + error * dt, -limit, limit)
    return integ[slot]


@njit(cache=True)
def limit_command(accel_ned, ap):
    """Replace a non-finite command by zero and cap its magnitude (the endpoint refuses
    such commands too; this is the plant's own last line)."""
    ax, ay, az = accel_ned[0], accel_ned[1], accel_ned[2]
    if not (math.isfinite(ax) and math.isfinite(ay) and math.isfinite(az)):
        return 0.0, 0.0, 0.0
    norm = math.sqrt(ax * ax + ay * ay + az * az)
    if norm > ap.accel_cmd_max_mps2:
        k = ap.accel_cmd_max_mps2 / norm
        return ax * k, ay * k, az * k
    return ax, ay, az


@njit(cache=True)
def btt_command(ax_ned, ay_ned, az_ned, rot):
    """(24)-(28): body axial specific force a_x^S, BTT roll error d_phi and a_B.

    (24) a_comp = a - g with g = [0, 0, +g] in NED; (25) body = R^T a_comp.
    (27) is d_phi = atan(-a_y / a_z), range +-90 deg, which with (28)'s sgn(a_z) keeps
    the aircraft upright: a pull (a_z < 0) gives atan2(a_y, -a_z) as docs/design.md writes it,
    a push (a_z > 0) rolls the other way and pushes. sgn(0) is taken as -1 (a pull), so
    a purely lateral demand banks 90 deg (then cut by the bank limit) instead of 0.
    """
    cx, cy, cz = ax_ned, ay_ned, az_ned - G_MPS2
    a_x = rot[0, 0] * cx + rot[1, 0] * cy + rot[2, 0] * cz
    a_y = rot[0, 1] * cx + rot[1, 1] * cy + rot[2, 1] * cz
    a_z = rot[0, 2] * cx + rot[1, 2] * cy + rot[2, 2] * cz
    s = 1.0 if a_z > 0.0 else -1.0
    d_phi = math.atan2(-a_y * s, a_z * s)
    a_b = s * math.hypot(a_y, a_z)
    return a_x, d_phi, a_b


@njit(cache=True)
def hold_command(x, hold_alt_m, hold_speed_mps, va, origin_alt_m, ap):
    """Hold mode: wings level (no lateral demand), altitude and airspeed held by two
    second-order outer loops, as a NED acceleration for the BTT path."""
    alt = origin_alt_m - x[PD]
    rot = dcm_body_to_ned(x[Q0], x[Q1], x[Q2], x[Q3])
    vn = rot[0, 0] * x[U] + rot[0, 1] * x[V] + rot[0, 2] * x[W]
    ve = rot[1, 0] * x[U] + rot[1, 1] * x[V] + rot[1, 2] * x[W]
    vd = rot[2, 0] * x[U] + rot[2, 1] * x[V] + rot[2, 2] * x[W]
    lim = ap.hold_accel_max_mps2
    climb_accel = _clip(ap.hold_alt_kp * (hold_alt_m - alt) + ap.hold_alt_kd * vd, -lim, lim)
    along = _clip(ap.hold_speed_kp * (hold_speed_mps - va), -lim, lim)
    vh = math.hypot(vn, ve)
    if vh > 1e-6:
        return along * vn / vh, along * ve / vh, -climb_accel
    return 0.0, 0.0, -climb_accel


@njit(cache=True)
def roll_from_aileron(roll_err, roll, pitch, p, q, r, integ, dt, scale, ap):
    """Bank angle through a roll-rate loop (as PX4's fixed-wing attitude/rate split):
    the rate loop's integrator stiffens the bank against the steady roll moments of a
    turn (C_l_r r, C_l_beta beta), and the rate limit keeps large bank changes at a rate
    the 50 deg/s ailerons can stop at the bank limit.

    The bank loop asks for an Euler roll rate roll_err / tau; the body rate that gives it
    is p = phi_dot - (q sin(phi) + r cos(phi)) tan(theta) (Euler kinematics), so a steady
    turn flown nose-up, where p is not zero, holds its bank without a standing error."""
    p_max = math.radians(ap.roll_rate_max_dps)
    phi_dot_cmd = _clip(roll_err / ap.roll_tau_s, -p_max, p_max)
    p_cmd = phi_dot_cmd - (q * math.sin(roll) + r * math.cos(roll)) * math.tan(pitch)
    err = p_cmd - p
    i_term = _integrate(integ, I_ROLL, err, dt, ap.roll_rate_int_max_rad)
    return scale * (ap.roll_rate_ff * p_cmd + ap.roll_rate_kp * err + ap.roll_rate_ki * i_term)


@njit(cache=True)
def normal_from_elevator(normal_cmd, normal_meas, qbar_s, integ, dt, scale, af, ap):
    """Elevator for a normal specific force (positive up the lift axis).

    Feedforward: the static trim of lift and pitching moment, solved for the elevator,
        C_L = C_L0 + C_La a + C_Lde de,  C_m0 + C_ma a + C_mde de = 0
    PI on the measured error takes out what the static model misses (pitch rate, stall).
    """
    cl_req = af.mass_kg * normal_cmd / qbar_s
    de_ff = ((cl_req - af.c_l_0 + af.c_l_alpha * af.c_m_0 / af.c_m_alpha)
             / (af.c_l_delta_e - af.c_l_alpha * af.c_m_delta_e / af.c_m_alpha))
    err = normal_cmd - normal_meas
    i_term = _integrate(integ, I_NORMAL, err, dt, ap.normal_int_max)
    # A positive elevator pitches the nose down, so more lift wants less elevator.
    return de_ff - scale * (ap.normal_kp * err + ap.normal_ki * i_term)


@njit(cache=True)
def side_force_from_rudder(side_meas, r, r_coordinated, integ, dt, scale, ap):
    """Centre the ball: lateral specific force to zero; damp yaw about the coordinated
    turn rate. Positive rudder yaws the nose left, which makes sideslip positive and the
    side force negative (C_Y_beta < 0), hence the positive gains."""
    i_term = _integrate(integ, I_SIDE, side_meas, dt, ap.side_int_max)
    return scale * (ap.yaw_damper_k * (r - r_coordinated) + ap.side_kp * side_meas
                    + ap.side_ki * i_term)


@njit(cache=True)
def axial_from_throttle(axial_cmd, axial_meas, aero_axial_n, integ, dt, af, ap):
    """Thrust (N) for an axial specific force: the thrust that cancels the modelled aero
    axial force, plus PI on the measured error (motor lag, model error)."""
    err = axial_cmd - axial_meas
    i_term = _integrate(integ, I_AXIAL, err, dt, ap.axial_int_max_mps)
    thrust = af.mass_kg * (axial_cmd + ap.axial_kp * err + ap.axial_ki * i_term) - aero_axial_n
    return _clip(thrust, 0.0, af.thrust_max_n)


@njit(cache=True)
def pitch_to_normal(pitch_cmd, pitch, roll, va, ap):
    """Normal specific force (up the lift axis) that takes the pitch to ``pitch_cmd`` as a
    first-order lag of ``pitch_tau_s``.

    With the normal channel far faster (6 rad/s), the flight path follows the lift:
    gamma_dot = (n cos(phi) - g cos(gamma)) / V, and at a given airspeed pitch moves with
    the flight path (theta = gamma + alpha). So asking gamma_dot = (theta_c - theta) / tau
    for n gives n = (g cos(theta) + V (theta_c - theta) / tau) / cos(phi): the lift of a
    level turn at this bank plus the correction; cos(theta) stands for cos(gamma), whose
    difference leaves a steady pitch error of about g alpha sin(theta) tau / V (< 0.1 deg
    for the paper MAV)."""
    return ((G_MPS2 * math.cos(pitch) + va * (pitch_cmd - pitch) / ap.pitch_tau_s)
            / max(math.cos(roll), 0.1))


@njit(cache=True)
def autopilot_update(x, surfaces, integ, mode, accel_ned, attitude, armed, hold_alt_m,
                     hold_speed_mps, wind_ned, rho, origin_alt_m, af, ap, dt, surface_cmd,
                     on_ground=False):
    """One autopilot step. Writes surface commands (rad) into ``surface_cmd`` and returns
    the thrust command (N). ``attitude`` is (roll rad, pitch rad, throttle 0..1), flown in
    the attitude mode; ``accel_ned`` in offboard. ``on_ground``: the last step ended on
    the wheels (sitl.ground)."""
    va, _, _ = air_data(x, wind_ned)
    va_safe = max(va, 0.3 * ap.design_airspeed_mps)
    rot = dcm_body_to_ned(x[Q0], x[Q1], x[Q2], x[Q3])
    roll, pitch, _ = euler_from_quat(x[Q0], x[Q1], x[Q2], x[Q3])
    if mode == _ATTITUDE:
        return _attitude_update(x, integ, attitude, armed, roll, pitch, va_safe, wind_ned,
                                surfaces, rho, af, ap, dt, surface_cmd, on_ground)
    if mode == _OFFBOARD or mode == _NAV:
        ax, ay, az = limit_command(accel_ned, ap)
    else:
        ax, ay, az = hold_command(x, hold_alt_m, hold_speed_mps, va, origin_alt_m, ap)

    a_x, d_phi, a_b = btt_command(ax, ay, az, rot)

    # Measured specific force (accelerometer) and the modelled aero axial force.
    fx, fy, fz, _, _, _ = forces_moments(x, surfaces, wind_ned, rho, af)
    inv_m = 1.0 / af.mass_kg
    qbar_s = 0.5 * rho * va_safe * va_safe * af.area_m2
    scale = (ap.design_airspeed_mps / va_safe) ** 2

    # Roll: bank limit on the absolute bank angle (PX4 keeps limit beside setpoint).
    roll_wanted = roll + d_phi
    roll_cmd = _clip(roll_wanted, -ap.bank_max_rad, ap.bank_max_rad)
    surface_cmd[AILERON] = roll_from_aileron(roll_cmd - roll, roll, pitch, x[P], x[Q], x[R],
                                             integ, dt, scale, ap)

    # Normal: (28)'s a_B, positive up the lift axis, within the load-factor limits,
    # scaled by cos(phi_wanted) / cos(phi): the lift keeps the demand's vertical part
    # while the bank is still on its way (and when the bank limit stops it short), and
    # is exactly (28) once phi = phi_wanted. Commanding |a_B| at the old bank would climb
    # during every roll-in, and nothing in an acceleration command takes that back.
    # With the bank limited this is PX4's |a_lat| <= |a_vert| tan(bank_max). The bank
    # is taken one normal-force lag ahead (Euler roll rate times normal_lag_s), since the
    # lift reaches its command that much later than the roll moves.
    roll_rate = x[P] + (x[Q] * math.sin(roll) + x[R] * math.cos(roll)) * math.tan(pitch)
    bank_ahead = roll + roll_rate * ap.normal_lag_s
    normal_cmd = -a_b * math.cos(roll_wanted) / max(math.cos(bank_ahead), 0.1)
    normal_cmd = _clip(normal_cmd, ap.load_factor_min * G_MPS2, ap.load_factor_max * G_MPS2)
    surface_cmd[ELEVATOR] = normal_from_elevator(normal_cmd, -fz * inv_m, qbar_s, integ, dt,
                                                 scale, af, ap)

    # Yaw: coordinated turn rate r = g sin(phi) cos(theta) / V.
    r_coord = G_MPS2 * math.sin(roll) * math.cos(pitch) / va_safe
    surface_cmd[RUDDER] = side_force_from_rudder(fy * inv_m, x[R], r_coord, integ, dt, scale, ap)

    if not armed:
        integ[I_AXIAL] = 0.0
        return 0.0
    return axial_from_throttle(a_x, fx * inv_m, fx - x[THRUST], integ, dt, af, ap)


@njit(cache=True)
def _attitude_update(x, integ, attitude, armed, roll, pitch, va_safe, wind_ned, surfaces, rho,
                     af, ap, dt, surface_cmd, on_ground):
    """Attitude mode: the three channels on a roll, pitch and throttle setpoint, each
    within its limit (bank, pitch, load factor, surfaces by the servo model).

    On the wheels the ground carries the weight the wing does not, so the lift of level
    flight that ``pitch_to_normal`` asks for can't be the aim (the elevator would sit at
    its stop and the nose jump up at the first speed): the wing is asked for the lift it
    makes now plus the pitch correction, which rotates the nose when the pitch setpoint
    rises (a takeoff rotation) and holds the elevator at trim otherwise, and the normal
    integrator rests at zero (PX4's runway takeoff resets it too)."""
    fx, fy, fz, _, _, _ = forces_moments(x, surfaces, wind_ned, rho, af)
    inv_m = 1.0 / af.mass_kg
    qbar_s = 0.5 * rho * va_safe * va_safe * af.area_m2
    scale = (ap.design_airspeed_mps / va_safe) ** 2
    roll_cmd = _clip(attitude[0], -ap.bank_max_rad, ap.bank_max_rad)
    pitch_cmd = _clip(attitude[1], -ap.pitch_max_rad, ap.pitch_max_rad)
    surface_cmd[AILERON] = roll_from_aileron(roll_cmd - roll, roll, pitch, x[P], x[Q], x[R],
                                             integ, dt, scale, ap)
    if on_ground:
        integ[I_NORMAL] = 0.0
        normal_cmd = -fz * inv_m + va_safe * (pitch_cmd - pitch) / ap.pitch_tau_s
    else:
        normal_cmd = pitch_to_normal(pitch_cmd, pitch, roll, va_safe, ap)
    normal_cmd = _clip(normal_cmd, ap.load_factor_min * G_MPS2, ap.load_factor_max * G_MPS2)
    surface_cmd[ELEVATOR] = normal_from_elevator(normal_cmd, -fz * inv_m, qbar_s, integ, dt,
                                                 scale, af, ap)
    r_coord = G_MPS2 * math.sin(roll) * math.cos(pitch) / va_safe
    surface_cmd[RUDDER] = side_force_from_rudder(fy * inv_m, x[R], r_coord, integ, dt, scale, ap)
    # The axial integrator is the acceleration path's; start it afresh when that resumes.
    integ[I_AXIAL] = 0.0
    if not armed:
        return 0.0
    return _clip(attitude[2], 0.0, 1.0) * af.thrust_max_n
