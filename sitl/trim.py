"""Trim: the steady wings-level flight at an airspeed and flight-path angle.

Unknowns alpha, elevator and thrust; residuals the body accelerations u_dot, w_dot and the
pitch acceleration q_dot (everything lateral is zero by symmetry, since the airframe's
lateral zero-coefficients are zero). Solved with scipy.optimize.least_squares to machine
precision. ``python -m sitl.trim`` prints the paper MAV's trim at 15 m/s.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
from dataclasses import dataclass

import numpy as np

from messages.distribution import AIRFRAME, config_file
from messages.frames import quat_from_euler
from sitl import cache_dir
from sitl.airframe import Airframe, airframe_record, load_airframe
from sitl.dynamics import N_STATE, PD, PN, Q0, Q3, THRUST, P, Q, R, U, W, derivatives, isa_density


@dataclass(frozen=True)
class Trim:
    airspeed_mps: float
    gamma_rad: float
    alpha_rad: float
    elevator_rad: float
    thrust_n: float
    throttle: float
    residual: float  # max |x_dot| over the dynamic states (velocities, rates, thrust)

    @property
    def surfaces_rad(self) -> np.ndarray:
        return np.array([0.0, self.elevator_rad, 0.0])

    def state(self, pos_ned_m: np.ndarray, heading_rad: float = 0.0) -> np.ndarray:
        x = np.zeros(N_STATE)
        x[PN:PD + 1] = pos_ned_m
        x[U] = self.airspeed_mps * math.cos(self.alpha_rad)
        x[W] = self.airspeed_mps * math.sin(self.alpha_rad)
        x[Q0:Q3 + 1] = quat_from_euler(0.0, self.alpha_rad + self.gamma_rad, heading_rad)
        x[THRUST] = self.thrust_n
        return x


DYNAMIC_STATES = [U, 4, W, P, Q, R, THRUST]  # 4 is V; quaternion rates are zero with p=q=r=0


def trim_level(af: Airframe, airspeed_mps: float, gamma_rad: float = 0.0,
               alt_amsl_m: float = 0.0) -> Trim:
    # Here, not at the top: scipy.optimize takes 0.3 s to import, and a cached trim
    # (trim_level_cached) needs none of it.
    from scipy.optimize import least_squares

    rec = airframe_record(af)[0]
    rho = isa_density(alt_amsl_m)
    wind = np.zeros(3)
    x0 = np.zeros(N_STATE)

    def build(z):
        alpha, de, thrust = z
        x = Trim(airspeed_mps, gamma_rad, alpha, de, thrust, 0.0, 0.0).state(x0[:3])
        return x, np.array([0.0, de, 0.0]), thrust

    def residual(z):
        x, surfaces, thrust = build(z)
        dx = derivatives(x, surfaces, thrust, wind, rho, rec, True)
        return [dx[U], dx[W], dx[Q]]

    sol = least_squares(residual, x0=[0.05, -0.05, 0.3 * af.thrust_max_n],
                        bounds=([-0.4, -math.radians(af.surface_max_deg), 0.0],
                                [0.4, math.radians(af.surface_max_deg), af.thrust_max_n]),
                        xtol=1e-15, ftol=1e-15, gtol=1e-15)
    x, surfaces, thrust = build(sol.x)
    dx = derivatives(x, surfaces, thrust, wind, rho, rec, True)
    res = float(np.max(np.abs(dx[DYNAMIC_STATES])))
    alpha, de, thrust = (float(v) for v in sol.x)
    return Trim(airspeed_mps, gamma_rad, alpha, de, thrust, thrust / af.thrust_max_n, res)


_TRIM_FIELDS = ("alpha_rad", "elevator_rad", "thrust_n", "throttle", "residual")


def trim_level_cached(af: Airframe, airspeed_mps: float, gamma_rad: float = 0.0,
                      alt_amsl_m: float = 0.0) -> Trim:
    """trim_level's Trim, the same bits, kept on disk (sitl.cache_dir: keyed on this
    package's sources) by the airframe, the condition and the solver's version: a
    lockstep run's five trims and scipy.optimize's import were a quarter of a second
    of a command that takes two. A cache that cannot be read or written is skipped."""
    import scipy
    key = hashlib.sha256(airframe_record(af).tobytes() + repr(
        (float(airspeed_mps), float(gamma_rad), float(alt_amsl_m), scipy.__version__,
         np.__version__)).encode()).hexdigest()[:24]
    path = cache_dir("trim") / f"{key}.json"
    try:
        got = json.loads(path.read_text())
        return Trim(float(airspeed_mps), float(gamma_rad),
                    *(float.fromhex(got[f]) for f in _TRIM_FIELDS))
    except (OSError, ValueError, KeyError, TypeError):
        pass
    trim = trim_level(af, airspeed_mps, gamma_rad, alt_amsl_m)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps({f: float(getattr(trim, f)).hex() for f in _TRIM_FIELDS}))
        os.replace(tmp, path)      # whole or not at all, for a run reading it meanwhile
    except OSError:
        pass
    return trim


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Trim the airframe in steady wings-level flight")
    ap.add_argument("--airframe", default=str(config_file(AIRFRAME)))
    ap.add_argument("--speed", type=float, default=15.0, help="airspeed, m/s")
    ap.add_argument("--gamma-deg", type=float, default=0.0, help="flight-path angle, deg")
    ap.add_argument("--alt", type=float, default=0.0, help="altitude AMSL, m")
    args = ap.parse_args(argv)
    t = trim_level(load_airframe(args.airframe), args.speed, math.radians(args.gamma_deg), args.alt)
    print(f"airspeed {t.airspeed_mps:.2f} m/s  gamma {math.degrees(t.gamma_rad):.2f} deg  "
          f"alpha {math.degrees(t.alpha_rad):.3f} deg  elevator {math.degrees(t.elevator_rad):.3f} deg  "
          f"thrust {t.thrust_n:.4f} N  throttle {t.throttle:.4f}  residual {t.residual:.2e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
