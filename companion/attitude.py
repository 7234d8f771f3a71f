"""Attitude output: the behaviours' acceleration (21) as roll, pitch and throttle.

ArduPlane (GUIDED) and PX4 fixed-wing (OFFBOARD) fly SET_ATTITUDE_TARGET, not an
acceleration. This module does the part of the paper's inner loop (section 3) that must
then happen on the companion, with the airframe's own numbers (its airframe TOML):

    a (NED) --(24)--> a_comp = a - g --> velocity frame V (x along the velocity, y right
    and level, z down; the [T]^{vL L} of (8) for our own velocity)

- Bank, (27) in the velocity frame, where the bank is zero: phi = atan2(a_y, -a_z) of
  a_comp (a pull, a_z < 0; a push rolls the other way, as (27)-(28) with sgn(a_z)),
  clipped to the bank limit.
- Lift per unit mass, (28): the vertical part of the demand is kept when the bank is
  limited, L/m = -a_z / cos(phi_c).
- Pitch: theta_c = gamma_c + alpha_trim cos(phi_c), where
    gamma_c = gamma + T_lead * gamma_dot_c       the flight-path demand, with
    gamma_dot_c = (L/m cos(phi_c) - g cos(gamma)) / V  (the demand's vertical part),
    alpha_trim                                   the angle of attack of a level turn at
                                                 this bank, n = cos(gamma) / cos(phi_c):
                                                 lift m n g = q S C_L with the pitching
                                                 moment trimmed by the elevator.
  T_lead makes the pitch-holding autopilot deliver gamma_dot_c: pitch follows theta_c
  with the autopilot's pitch time constant tau, and the flight path follows the pitch
  with the lift's own 1 / Z_a, Z_a = q S C_La / (m V); in quasi-steady flight
  gamma_dot = T_lead gamma_dot_c / (tau + 1 / Z_a), so T_lead = tau + 1 / Z_a.
- Throttle from the axial demand through the thrust/drag model: thrust along the
  velocity T = m a_x + D, D = q S (C_Dp + C_L^2 / (pi e AR) + C_Dde |de|) at the
  demanded lift coefficient and its trim elevator; throttle = T / T_max in 0..1 (both
  autopilots take throttle 0..1: PX4's thrust, ArduPlane's thrust x 100 percent).

Pure: no sockets, no clocks, no sitl import (the companion runs on a small onboard
computer without the numba kernel); the airframe file is read for the few numbers used.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from companion.guidance import velocity_frame_dcm
from companion.law import course_and_flight_path
from messages.config import ConfigError, Section, load_toml
from messages.frames import G_MPS2, GRAVITY_NED_MPS2
from messages.mavlink_profile import AUTOPILOT_ARDUPILOT

OUTPUTS = ("auto", "acceleration", "attitude")
ACCELERATION, ATTITUDE = "acceleration", "attitude"
SEA_LEVEL_RHO_KGM3 = 1.225      # ISA sea level
MIN_SPEED_MPS = 1.0             # below this the velocity frame is undefined: fly level
# Airspeed and ground speed closer than this (still air: they agree to rounding; a
# float32 VFR_HUD sampled at 10 Hz is a few cm/s off) and the ground speed is used.
AIRSPEED_AGREE_MPS = 0.1


def isa_density_kgm3(alt_amsl_m: float) -> float:
    """ISA troposphere density (T0 288.15 K, lapse 6.5 K/km, exponent g/(R L) - 1 =
    4.2558797), held at the limits outside -500..11000 m. A 100 m difference is 1 % of the
    lift, 0.03 deg of trim pitch: enough to matter at the paper's 2 deg criteria."""
    if not math.isfinite(alt_amsl_m):
        return SEA_LEVEL_RHO_KGM3
    h = min(max(alt_amsl_m, -500.0), 11000.0)
    return SEA_LEVEL_RHO_KGM3 * (1.0 - 0.0065 * h / 288.15) ** 4.2558797


@dataclass(frozen=True)
class AirframeModel:
    """What the attitude law needs of an airframe (its TOML's units)."""
    mass_kg: float
    area_m2: float
    span_m: float
    thrust_max_n: float
    c_l_0: float
    c_l_alpha: float
    c_d_p: float
    oswald_e: float
    c_l_delta_e: float = 0.0
    c_d_delta_e: float = 0.0
    c_m_0: float = 0.0
    c_m_alpha: float = -1.0
    c_m_delta_e: float = -1.0

    def trim_alpha_elevator(self, c_l: float) -> tuple[float, float]:
        """alpha and elevator (rad) that give lift coefficient c_l with no pitching
        moment: C_L0 + C_La a + C_Lde de = c_l, C_m0 + C_ma a + C_mde de = 0 (the tail's
        lift counts: the elevator that trims the moment also changes the lift)."""
        alpha = ((c_l - self.c_l_0 + self.c_l_delta_e * self.c_m_0 / self.c_m_delta_e)
                 / (self.c_l_alpha - self.c_l_delta_e * self.c_m_alpha / self.c_m_delta_e))
        return alpha, -(self.c_m_0 + self.c_m_alpha * alpha) / self.c_m_delta_e

    @property
    def k_induced(self) -> float:
        """C_Di = k C_L^2, k = 1 / (pi e AR), AR = b^2 / S."""
        return 1.0 / (math.pi * self.oswald_e * self.span_m ** 2 / self.area_m2)


_AIRFRAME_KEYS = {"mass": ("mass_kg",), "geometry": ("area_m2", "span_m"),
                  "performance": ("thrust_max_n",),
                  "aero": ("c_l_0", "c_l_alpha", "c_d_p", "oswald_e", "c_l_delta_e",
                           "c_d_delta_e", "c_m_0", "c_m_alpha", "c_m_delta_e")}
_POSITIVE = {"mass_kg", "area_m2", "span_m", "thrust_max_n", "c_l_alpha", "oswald_e"}
_NONZERO = {"c_m_delta_e"}


def load_airframe_model(path: str | Path) -> AirframeModel:
    """The numbers above from an airframe TOML (the SITL's loader checks the whole file;
    this one reads only its keys)."""
    doc = Section(load_toml(path), str(path))
    values = {}
    for table, keys in _AIRFRAME_KEYS.items():
        sec = doc.sub(table)
        for k in keys:
            values[k] = sec.number(k, positive=k in _POSITIVE)
            if k in _NONZERO and values[k] == 0.0:
                raise ConfigError(f"{sec.where}.{k} = 0: expected a non-zero number")
    return AirframeModel(**values)


@dataclass(frozen=True)
class AttitudeLimits:
    bank_max_rad: float = math.radians(45.0)
    pitch_max_rad: float = math.radians(30.0)
    pitch_tau_s: float = 0.5        # the autopilot's pitch time constant


@dataclass(frozen=True)
class AttitudeCommand:
    roll_rad: float
    pitch_rad: float
    throttle: float                 # 0..1
    gamma_cmd_rad: float            # for the record: the flight-path demand
    alpha_trim_rad: float
    thrust_n: float


def attitude_command(a_ned_mps2, vel_ned_mps, airframe: AirframeModel,
                     limits: AttitudeLimits, rho_kgm3: float = SEA_LEVEL_RHO_KGM3,
                     airspeed_mps: float | None = None) -> AttitudeCommand:
    """Roll, pitch and throttle for the acceleration ``a_ned_mps2`` (21), flying at
    ``vel_ned_mps`` (see the module docstring for the law). ``airspeed_mps``, the
    vehicle's own (VFR_HUD), sets the aerodynamic terms (dynamic pressure, lift lag)
    where it differs from the ground speed by more than AIRSPEED_AGREE_MPS: in a wind;
    the kinematics (flight path, its rate) stay on the ground velocity."""
    v = np.asarray(vel_ned_mps, dtype=float)
    speed = float(np.linalg.norm(v))
    if not math.isfinite(speed) or speed < MIN_SPEED_MPS:
        v, speed = np.array([MIN_SPEED_MPS, 0.0, 0.0]), MIN_SPEED_MPS
    air = speed
    if (airspeed_mps is not None and math.isfinite(airspeed_mps) and airspeed_mps >= MIN_SPEED_MPS
            and abs(airspeed_mps - speed) > AIRSPEED_AGREE_MPS):
        air = float(airspeed_mps)
    gamma = float(course_and_flight_path(v)[1])
    a_comp = np.asarray(a_ned_mps2, dtype=float) - GRAVITY_NED_MPS2       # (24)
    ax, ay, az = (float(c) for c in velocity_frame_dcm(v) @ a_comp)   # plain floats: cheaper
    s = 1.0 if az > 0.0 else -1.0                                          # sgn(a_z), 0 -> pull
    phi = math.atan2(-ay * s, az * s)                                      # (27)
    phi_c = min(max(phi, -limits.bank_max_rad), limits.bank_max_rad)
    cos_phi = max(math.cos(phi_c), 0.1)
    lift_mps2 = -az / cos_phi                                              # (28), vertical kept
    qbar_s = 0.5 * rho_kgm3 * air * air * airframe.area_m2
    m = airframe.mass_kg
    n_level = math.cos(gamma) / cos_phi
    c_l = m * lift_mps2 / qbar_s
    alpha, elevator = airframe.trim_alpha_elevator(c_l)
    drag_n = qbar_s * (airframe.c_d_p + airframe.k_induced * c_l * c_l
                       + airframe.c_d_delta_e * abs(elevator))
    thrust_n = m * ax + drag_n
    throttle = min(max(thrust_n / airframe.thrust_max_n, 0.0), 1.0)
    # The thrust, along the body axis, carries T sin(alpha) of the weight: the wing makes
    # the rest (0.5 % for the paper MAV, a third of the pitch model's error without it).
    lift_level = m * n_level * G_MPS2 - max(thrust_n, 0.0) * math.sin(alpha)
    alpha_trim, _ = airframe.trim_alpha_elevator(lift_level / qbar_s)
    z_alpha = qbar_s * airframe.c_l_alpha / (m * air)
    gamma_dot_c = (lift_mps2 * cos_phi - G_MPS2 * math.cos(gamma)) / speed
    gamma_c = gamma + (limits.pitch_tau_s + 1.0 / z_alpha) * gamma_dot_c
    theta_c = gamma_c + alpha_trim * math.cos(phi_c)
    theta_c = min(max(theta_c, -limits.pitch_max_rad), limits.pitch_max_rad)
    return AttitudeCommand(phi_c, theta_c, throttle, gamma_c, alpha_trim, thrust_n)


def resolve_output(setting: str, autopilot: int, advertises_accel: bool) -> str:
    """"acceleration" or "attitude" for a vehicle: ``auto`` flies acceleration only on a
    PX4 (or other non-ArduPilot) vehicle that advertises acceleration setpoints
    (messages.mavlink_profile.ACCEL_SETPOINT_MARKER in AUTOPILOT_VERSION), attitude on
    every other, which is what ArduPlane and stock PX4 fixed-wing fly."""
    if setting == ACCELERATION or setting == ATTITUDE:
        return setting
    if autopilot != AUTOPILOT_ARDUPILOT and advertises_accel:
        return ACCELERATION
    return ATTITUDE


@dataclass(frozen=True)
class OutputConfig:
    """One vehicle's output: the setting, and what the attitude law needs."""
    setting: str = ACCELERATION
    airframe: AirframeModel | None = None
    limits: AttitudeLimits = AttitudeLimits()

    def command(self, a_ned_mps2, vel_ned_mps, alt_amsl_m: float,
                airspeed_mps: float | None = None) -> AttitudeCommand:
        if self.airframe is None:
            raise ConfigError("attitude output needs an airframe ([companion] airframe)")
        return attitude_command(a_ned_mps2, vel_ned_mps, self.airframe, self.limits,
                                isa_density_kgm3(alt_amsl_m), airspeed_mps)
