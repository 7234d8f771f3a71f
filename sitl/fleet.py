"""N vehicles stepped together: the deterministic core of every run mode.

``Fleet.step(commands, dt_s)`` advances every vehicle by dt_s with no clock, socket or
thread: the same inputs give bit-identical outputs. The MAVLink host, the lockstep swarm
runner and the tests all drive this one object.

Physics rate: 200 Hz RK4. The fastest modes of the paper's MAV at 15 m/s are the roll
subsidence (about -27 /s) and the short period (|s| about 27 rad/s); with the autopilot
closed the fastest pole is the 50 rad/s servo. |lambda dt| = 0.25 at 5 ms is well inside
RK4's stability region (2.8) and its local error (|lambda dt|^5/120 ~ 1e-5) is far below
what the tests resolve; the surface rate limit moves 0.25 deg a step. 200 Hz is also
what small autopilots run their rate loops at, and divides into the 50 Hz guidance rate.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from sitl.airframe import Airframe, airframe_record
from sitl.autopilot import (
    N_INTEGRATORS,
    AutopilotParams,
    autopilot_record,
    autopilot_update,
)
from sitl.dynamics import (
    N_STATE,
    PD,
    Q0,
    Q1,
    Q2,
    Q3,
    THRUST,
    P,
    R,
    U,
    V,
    W,
    air_data,
    dcm_body_to_ned,
    euler_from_quat,
    isa_density,
    rk4_step,
    specific_force_body,
)
from sitl.ground import ROLLING_MU, contact
from sitl.modes import Mode

PHYSICS_RATE_HZ = 200
PHYSICS_DT_S = 1.0 / PHYSICS_RATE_HZ


@dataclass(frozen=True)
class InitialCondition:
    """Wings level at ``speed_mps`` along the body x axis, heading ``heading_rad``; or,
    ``on_ground``, at rest on the ground at ``pos_ned_m`` (its down is the ground's),
    motor off, surfaces neutral (sitl.ground holds it there)."""
    pos_ned_m: np.ndarray
    speed_mps: float = 15.0
    heading_rad: float = 0.0
    on_ground: bool = False


@dataclass
class Commands:
    """What the vehicles are told to do, one row per vehicle (held over a step)."""
    mode: np.ndarray            # (N,) int8, Mode
    accel_ned_mps2: np.ndarray  # (N, 3) acceleration setpoint flown in OFFBOARD
    armed: np.ndarray           # (N,) bool; disarmed means no thrust
    hold_alt_m: np.ndarray      # (N,) altitude AMSL held in HOLD
    hold_speed_mps: np.ndarray  # (N,) airspeed held in HOLD
    # (N, 3) roll rad, pitch rad, throttle 0..1 flown in ATTITUDE; starts at the trim.
    attitude: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @classmethod
    def for_fleet(cls, fleet: "Fleet") -> "Commands":
        trim = np.column_stack([np.zeros(fleet.n), fleet.euler_rad[:, 1], fleet.throttle])
        return cls(mode=np.full(fleet.n, Mode.HOLD, dtype=np.int8),
                   accel_ned_mps2=np.zeros((fleet.n, 3)),
                   armed=np.ones(fleet.n, dtype=np.bool_),
                   hold_alt_m=fleet.altitude_m.copy(),
                   hold_speed_mps=fleet.airspeed_mps.copy(),
                   attitude=trim)


@njit(cache=True)
def servo_update(surfaces, cmd, af, dt):
    """Each surface follows its command through a first-order servo, then the rate and
    position limits: no surface ever moves faster or further than the airframe allows."""
    alpha = 1.0 - math.exp(-dt / af.servo_tau_s)
    max_step = af.surface_rate_max_rps * dt
    lim = af.surface_max_rad
    for j in range(3):
        target = min(max(cmd[j], -lim), lim)
        delta = min(max(alpha * (target - surfaces[j]), -max_step), max_step)
        surfaces[j] = min(max(surfaces[j] + delta, -lim), lim)


@njit(cache=True)
def step_fleet(x, surfaces, integ, thrust_cmd, mode, accel_ned, attitude, armed, hold_alt,
               hold_speed, wind_ned, origin_alt_m, af, ap, dt, n_steps, ground_d, on_ground):
    """Advance all vehicles n_steps physics steps in place. Returns how many vehicles had
    a non-finite acceleration command (flown as zero: straight on) or a non-finite
    attitude command (flown as wings level, pitch level, the thrust it had).
    ``ground_d``: each vehicle's ground (down, m; +inf: none under it); ``on_ground``
    is set to whether the last step ended in contact (sitl.ground)."""
    surface_cmd = np.zeros(3)
    rejected = 0
    for i in range(x.shape[0]):
        if not (np.isfinite(accel_ned[i, 0]) and np.isfinite(accel_ned[i, 1])
                and np.isfinite(accel_ned[i, 2])):
            accel_ned[i, :] = 0.0
            rejected += 1
        if not (np.isfinite(attitude[i, 0]) and np.isfinite(attitude[i, 1])
                and np.isfinite(attitude[i, 2])):
            attitude[i, 0] = 0.0
            attitude[i, 1] = 0.0
            attitude[i, 2] = x[i, THRUST] / af[i].thrust_max_n
            rejected += 1
    for _ in range(n_steps):
        for i in range(x.shape[0]):
            rho = isa_density(origin_alt_m - x[i, PD])
            thrust_cmd[i] = autopilot_update(x[i], surfaces[i], integ[i], mode[i], accel_ned[i],
                                             attitude[i], armed[i], hold_alt[i], hold_speed[i],
                                             wind_ned[i], rho, origin_alt_m, af[i], ap[i], dt,
                                             surface_cmd, on_ground[i])
            servo_update(surfaces[i], surface_cmd, af[i], dt)
            x[i] = rk4_step(x[i], surfaces[i], thrust_cmd[i], wind_ned[i], rho, af[i], dt, True)
            # One comparison for an airborne vehicle; the contact only at the ground.
            if x[i, PD] >= ground_d[i]:
                contact(x[i], ground_d[i], ROLLING_MU)
                on_ground[i] = True
            else:
                on_ground[i] = False
    return rejected


@njit(cache=True)
def observe(x, surfaces, wind_ned, origin_alt_m, af, out):
    """Derived outputs per vehicle: vn ve vd, roll pitch yaw, airspeed alpha beta, fx fy fz."""
    for i in range(x.shape[0]):
        rot = dcm_body_to_ned(x[i, Q0], x[i, Q1], x[i, Q2], x[i, Q3])
        for k in range(3):
            out[i, k] = rot[k, 0] * x[i, U] + rot[k, 1] * x[i, V] + rot[k, 2] * x[i, W]
        out[i, 3], out[i, 4], out[i, 5] = euler_from_quat(x[i, Q0], x[i, Q1], x[i, Q2], x[i, Q3])
        out[i, 6], out[i, 7], out[i, 8] = air_data(x[i], wind_ned[i])
        rho = isa_density(origin_alt_m - x[i, PD])
        out[i, 9], out[i, 10], out[i, 11] = specific_force_body(x[i], surfaces[i], wind_ned[i],
                                                               rho, af[i])


def _as(a: np.ndarray, dtype) -> np.ndarray:
    """The array itself when it already suits the kernel (the common, cheap case)."""
    if isinstance(a, np.ndarray) and a.dtype == dtype and a.flags.c_contiguous:
        return a
    return np.ascontiguousarray(a, dtype=dtype)


class Fleet:
    """N MAVs with their BTT autopilots; state arrays are shaped (N, ...)."""

    dt_s = PHYSICS_DT_S

    def __init__(self, airframe: Airframe, autopilot: AutopilotParams,
                 initial: list[InitialCondition], origin_alt_m: float = 0.0):
        from sitl.trim import trim_level_cached  # trim imports dynamics only; avoids a cycle

        self.n = len(initial)
        self.airframe = airframe
        self.origin_alt_m = float(origin_alt_m)
        self.time_s = 0.0
        self._steps = 0
        self._af = np.concatenate([airframe_record(airframe)] * self.n)
        self._ap = np.concatenate([autopilot_record(autopilot)] * self.n)
        self.autopilot = [autopilot] * self.n
        self.x = np.zeros((self.n, N_STATE))
        self.surfaces_rad = np.zeros((self.n, 3))
        self.integrators = np.zeros((self.n, N_INTEGRATORS))
        self.thrust_cmd_n = np.zeros(self.n)
        self.wind_ned_mps = np.zeros((self.n, 3))
        self.rejected_commands = 0
        # The ground under each vehicle (down, m): only where one started on it; +inf,
        # none, under an airborne start (their flight is the plant's alone).
        self.ground_d_m = np.full(self.n, np.inf)
        self.on_ground = np.zeros(self.n, dtype=np.bool_)
        trims: dict = {}               # (speed, altitude) -> Trim: a V starts most vehicles alike
        for i, ic in enumerate(initial):
            if ic.on_ground:
                self._place_on_ground(i, ic)
                continue
            alt = self.origin_alt_m - float(ic.pos_ned_m[2])
            key = (float(ic.speed_mps), alt)
            if key not in trims:
                trims[key] = trim_level_cached(airframe, ic.speed_mps, alt_amsl_m=alt)
            trim = trims[key]
            self.x[i] = trim.state(np.asarray(ic.pos_ned_m, dtype=float), ic.heading_rad)
            self.surfaces_rad[i] = trim.surfaces_rad
            self.thrust_cmd_n[i] = trim.thrust_n
        self._accel = np.zeros((self.n, 3))
        self._attitude = np.zeros((self.n, 3))
        self._obs = np.zeros((self.n, 12))
        self._obs_fresh = False

    def _place_on_ground(self, i: int, ic: InitialCondition) -> None:
        from messages.frames import quat_from_euler
        pos = np.asarray(ic.pos_ned_m, dtype=float)
        self.ground_d_m[i] = pos[2]
        self.on_ground[i] = True
        self.x[i, 0:3] = pos
        self.x[i, Q0:Q3 + 1] = quat_from_euler(0.0, 0.0, ic.heading_rad)

    # -- stepping -----------------------------------------------------------------------
    def step(self, commands: Commands, dt_s: float) -> None:
        """Advance every vehicle by dt_s, a whole number of physics steps. A non-finite
        acceleration command is counted in ``rejected_commands`` and flown as zero; the
        caller's arrays are not modified."""
        n_steps = int(round(dt_s / self.dt_s))
        if n_steps < 1 or abs(n_steps * self.dt_s - dt_s) > 1e-9:
            raise ValueError(f"dt_s = {dt_s} is not a whole number of {self.dt_s} s steps")
        self._accel[:] = commands.accel_ned_mps2
        if len(commands.attitude) == self.n:   # Commands built without attitude: none flown
            self._attitude[:] = commands.attitude
        self.rejected_commands += step_fleet(
            self.x, self.surfaces_rad, self.integrators, self.thrust_cmd_n,
            _as(commands.mode, np.int8), self._accel, self._attitude,
            _as(commands.armed, np.bool_),
            _as(commands.hold_alt_m, np.float64), _as(commands.hold_speed_mps, np.float64),
            self.wind_ned_mps, self.origin_alt_m, self._af, self._ap, self.dt_s, n_steps,
            self.ground_d_m, self.on_ground)
        self._steps += n_steps
        self.time_s = self._steps * self.dt_s
        self._obs_fresh = False

    def set_params(self, i: int, autopilot: AutopilotParams) -> None:
        self._ap[i] = autopilot_record(autopilot)[0]
        self.autopilot[i] = autopilot

    @property
    def _o(self) -> np.ndarray:
        """Derived outputs, computed once per step and only when someone reads them."""
        if not self._obs_fresh:
            observe(self.x, self.surfaces_rad, self.wind_ned_mps, self.origin_alt_m, self._af,
                    self._obs)
            self._obs_fresh = True
        return self._obs

    # -- read-only views ----------------------------------------------------------------
    @property
    def pos_ned_m(self) -> np.ndarray:
        return self.x[:, 0:3]

    @property
    def vel_ned_mps(self) -> np.ndarray:
        return self._o[:, 0:3]

    @property
    def euler_rad(self) -> np.ndarray:
        return self._o[:, 3:6]

    @property
    def airspeed_mps(self) -> np.ndarray:
        return self._o[:, 6]

    @property
    def alpha_rad(self) -> np.ndarray:
        return self._o[:, 7]

    @property
    def beta_rad(self) -> np.ndarray:
        return self._o[:, 8]

    @property
    def accel_body_mps2(self) -> np.ndarray:
        """Specific force at the CG (accelerometer), body axes."""
        return self._o[:, 9:12]

    @property
    def quat_wxyz(self) -> np.ndarray:
        return self.x[:, Q0:Q3 + 1]

    @property
    def rates_body_rps(self) -> np.ndarray:
        return self.x[:, P:R + 1]

    @property
    def altitude_m(self) -> np.ndarray:
        return self.origin_alt_m - self.x[:, PD]

    @property
    def throttle(self) -> np.ndarray:
        return self.thrust_cmd_n / self.airframe.thrust_max_n
