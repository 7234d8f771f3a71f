"""The airframe as data: mass, inertia, geometry, thrust, actuators and aerodynamics.

Loaded from an airframe TOML (configs/airframes/) into a frozen dataclass for people and
into a numpy record for the compiled kernel, which reads fields by name
(``af.mass_kg``), so no coefficient is ever an anonymous index.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from messages.config import ConfigError, Section, load_toml

_SECTIONS = {
    "mass": ("mass_kg", "ixx_kgm2", "iyy_kgm2", "izz_kgm2", "ixz_kgm2"),
    "geometry": ("span_m", "area_m2", "chord_m"),
    "performance": ("cruise_mps", "thrust_max_n", "motor_tau_s"),
    "actuators": ("surface_max_deg", "surface_rate_max_dps", "servo_tau_s"),
    "aero": (
        "c_l_0", "c_l_alpha", "c_l_q", "c_l_delta_e", "c_d_p", "c_d_q", "c_d_delta_e",
        "oswald_e", "c_m_0", "c_m_alpha", "c_m_q", "c_m_delta_e", "stall_blend_m",
        "stall_alpha0_rad",
        "c_y_0", "c_y_beta", "c_y_p", "c_y_r", "c_y_delta_a", "c_y_delta_r",
        "c_ell_0", "c_ell_beta", "c_ell_p", "c_ell_r", "c_ell_delta_a", "c_ell_delta_r",
        "c_n_0", "c_n_beta", "c_n_p", "c_n_r", "c_n_delta_a", "c_n_delta_r",
    ),
}
_POSITIVE = {"mass_kg", "ixx_kgm2", "iyy_kgm2", "izz_kgm2", "span_m", "area_m2", "chord_m",
             "cruise_mps", "thrust_max_n", "motor_tau_s", "surface_max_deg",
             "surface_rate_max_dps", "servo_tau_s", "oswald_e", "stall_blend_m",
             "stall_alpha0_rad"}


@dataclass(frozen=True)
class Airframe:
    mass_kg: float
    ixx_kgm2: float
    iyy_kgm2: float
    izz_kgm2: float
    ixz_kgm2: float
    span_m: float
    area_m2: float
    chord_m: float
    cruise_mps: float
    thrust_max_n: float
    motor_tau_s: float
    surface_max_deg: float
    surface_rate_max_dps: float
    servo_tau_s: float
    c_l_0: float
    c_l_alpha: float
    c_l_q: float
    c_l_delta_e: float
    c_d_p: float
    c_d_q: float
    c_d_delta_e: float
    oswald_e: float
    c_m_0: float
    c_m_alpha: float
    c_m_q: float
    c_m_delta_e: float
    stall_blend_m: float
    stall_alpha0_rad: float
    c_y_0: float
    c_y_beta: float
    c_y_p: float
    c_y_r: float
    c_y_delta_a: float
    c_y_delta_r: float
    c_ell_0: float
    c_ell_beta: float
    c_ell_p: float
    c_ell_r: float
    c_ell_delta_a: float
    c_ell_delta_r: float
    c_n_0: float
    c_n_beta: float
    c_n_p: float
    c_n_r: float
    c_n_delta_a: float
    c_n_delta_r: float

    @property
    def aspect_ratio(self) -> float:
        return self.span_m ** 2 / self.area_m2


def load_airframe(path: str | Path) -> Airframe:
    doc = Section(load_toml(path), str(path))
    values = {}
    for section, keys in _SECTIONS.items():
        sec = doc.sub(section)
        for key in keys:
            values[key] = sec.number(key, positive=key in _POSITIVE)
        sec.check_no_unknown()
    doc.check_no_unknown()
    af = Airframe(**values)
    if af.ixx_kgm2 * af.izz_kgm2 <= af.ixz_kgm2 ** 2:
        raise ConfigError(f"{path}: mass.ixz_kgm2 = {af.ixz_kgm2}: inertia tensor not positive definite")
    return af


# Derived constants the kernel needs every step: Beard & McLain's Gamma terms (eq. 3.13),
# the induced-drag factor and the limits in radians.
_DERIVED = ("gamma1", "gamma2", "gamma3", "gamma4", "gamma5", "gamma6", "gamma7", "gamma8",
            "k_induced", "surface_max_rad", "surface_rate_max_rps")

AIRFRAME_DTYPE = np.dtype([(f.name, np.float64) for f in fields(Airframe)]
                          + [(name, np.float64) for name in _DERIVED])


def airframe_record(af: Airframe) -> np.ndarray:
    """A one-element structured array holding ``af`` plus its derived constants."""
    jx, jy, jz, jxz = af.ixx_kgm2, af.iyy_kgm2, af.izz_kgm2, af.ixz_kgm2
    g = jx * jz - jxz ** 2
    derived = {
        "gamma1": jxz * (jx - jy + jz) / g,
        "gamma2": (jz * (jz - jy) + jxz ** 2) / g,
        "gamma3": jz / g,
        "gamma4": jxz / g,
        "gamma5": (jz - jx) / jy,
        "gamma6": jxz / jy,
        "gamma7": ((jx - jy) * jx + jxz ** 2) / g,
        "gamma8": jx / g,
        "k_induced": 1.0 / (math.pi * af.oswald_e * af.aspect_ratio),
        "surface_max_rad": math.radians(af.surface_max_deg),
        "surface_rate_max_rps": math.radians(af.surface_rate_max_dps),
    }
    rec = np.zeros(1, dtype=AIRFRAME_DTYPE)
    for name, value in {**asdict(af), **derived}.items():
        rec[0][name] = value
    return rec
