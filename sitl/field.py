"""Field conditions of a run: each vehicle's GNSS class, the wind, the seed; parsed from a
scenario's ``[navigation]`` and ``[environment]`` tables (and formation-sitl's --gps,
--wind, --turbulence, --seed), and the one object the MAVLink host and the lockstep
runner step: ``Field.before_step`` sets the plant's wind, ``Field.after_step`` steps the
navigation errors from the plant's new state (docs/sitl.md, "Navigation errors", "Wind").

    [navigation]
    gps = "standard"          # "ideal", "rtk" or "standard" (default); [[vehicles]] gps too
    common_fraction = 0.8     # optional: the bias's share common to the swarm (default:
                              # the class's)
    seed = 0                  # every random process of the run (navigation, turbulence)

    [environment]
    wind_speed_mps = 5.0      # steady wind, m/s (default 0)
    wind_from_deg = 90.0      # the direction it blows from, deg from north (default 0)
    turbulence = "light"      # "none" (default), "light", "moderate", "severe"

The seed is written into the run folder (``SEED_FILE``) with every vehicle's class.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from messages import run_folder
from messages.config import ConfigError, Section
from sitl.nav_errors import GNSS_CLASSES, NavErrors, gnss_class
from sitl.wind import TURBULENCE, Wind, steady_ned

DEFAULT_GPS = "standard"      # field conditions by default: a receiver as flown
SEED_FILE = run_folder.FIELD
MAX_WIND_MPS = 30.0           # the MAV cruises at 15 m/s
# Independent streams of the run's seed (NavErrors uses (seed, 0) and (seed, sysid)).
_TURBULENCE_STREAM = 1000


@dataclass
class FieldSpec:
    gps: str | None = None                 # the scenario's class (None: DEFAULT_GPS)
    vehicle_gps: dict[int, str] = field(default_factory=dict)   # sysid -> class
    common_fraction: float | None = None
    seed: int = 0
    wind_speed_mps: float = 0.0
    wind_from_deg: float = 0.0
    turbulence: str = "none"

    def gps_of(self, sysid: int) -> str:
        return self.vehicle_gps.get(sysid, self.gps or DEFAULT_GPS)

    def as_dict(self, sysids) -> dict:
        return {"seed": self.seed, "gps": {str(s): self.gps_of(s) for s in sysids},
                "common_fraction": self.common_fraction,
                "wind_speed_mps": self.wind_speed_mps, "wind_from_deg": self.wind_from_deg,
                "turbulence": self.turbulence}


def load_field(doc: dict, path, vehicle_tables: list) -> FieldSpec:
    """The [navigation] and [environment] tables of a scenario, and [[vehicles]] gps."""
    root = Section(doc, str(path))
    spec = FieldSpec()
    if "navigation" in doc:
        nav = root.sub("navigation")
        spec.gps = nav.string("gps", DEFAULT_GPS, choices=GNSS_CLASSES) if "gps" in nav.table else None
        if "common_fraction" in nav.table:
            spec.common_fraction = nav.number("common_fraction", lo=0.0, hi=1.0)
        spec.seed = nav.integer("seed", 0, lo=0, hi=2 ** 63 - 1)
        nav.check_no_unknown()
    if "environment" in doc:
        env = root.sub("environment")
        spec.wind_speed_mps = env.number("wind_speed_mps", 0.0, lo=0.0, hi=MAX_WIND_MPS)
        spec.wind_from_deg = env.number("wind_from_deg", 0.0, lo=-360.0, hi=360.0)
        spec.turbulence = env.string("turbulence", "none", choices=TURBULENCE)
        env.check_no_unknown()
    for k, table in enumerate(vehicle_tables):
        if isinstance(table, dict) and "gps" in table:
            v = Section(table, f"{path}: vehicles[{k}]")
            spec.vehicle_gps[int(table["sysid"])] = v.string("gps", choices=GNSS_CLASSES)
    return spec


def parse_wind(text: str) -> tuple[float, float]:
    """--wind SPEED@FROM (m/s @ deg): (speed, from)."""
    try:
        speed_s, from_s = text.split("@")
        speed, frm = float(speed_s), float(from_s)
    except ValueError:
        raise ConfigError(f"--wind {text}: expected SPEED@FROM, m/s @ deg (e.g. 5@90)") from None
    if not (0.0 <= speed <= MAX_WIND_MPS and -360.0 <= frm <= 360.0):
        raise ConfigError(f"--wind {text}: expected 0..{MAX_WIND_MPS:g} m/s @ -360..360 deg")
    return speed, frm


class Field:
    """A run's navigation errors and wind, for the vehicles ``sysids`` of ``spec``."""

    def __init__(self, spec: FieldSpec, sysids: list[int]):
        self.spec = spec
        self.sysids = list(sysids)
        classes = [gnss_class(spec.gps_of(s)) for s in sysids]
        self.nav = NavErrors(classes, spec.seed, self.sysids, spec.common_fraction)
        steady = steady_ned(spec.wind_speed_mps, spec.wind_from_deg)
        self.wind = Wind(steady, spec.turbulence, len(sysids),
                         np.random.default_rng([spec.seed, _TURBULENCE_STREAM]))
        self.modelled = False
        self._wind_set = False

    @property
    def ideal(self) -> bool:
        """Nothing to model: the plant's own state reported, still air (today's runs)."""
        return bool(np.all(self.nav.passthrough)) and self.wind.still

    def before_step(self, fleet, dt_s: float) -> None:
        # Once a wind was set, calm is set too (a PARAM_SET back to 0); never before, so
        # still air costs nothing a step.
        if not self.wind.still or self._wind_set:
            self._wind_set = True
            self.wind.update(fleet, dt_s)

    def after_step(self, fleet) -> None:
        """The errors stepped to the fleet's time; ``modelled`` False while every vehicle
        reports the plant's own state (the estimate is then not even computed)."""
        self.modelled = not self.nav.all_passthrough        # every physics step
        if self.modelled:
            self.nav.step(fleet.time_s, fleet.pos_ned_m, fleet.vel_ned_mps)

    def write(self, folder) -> None:
        Path(folder).mkdir(parents=True, exist_ok=True)
        (Path(folder) / SEED_FILE).write_text(json.dumps(self.spec.as_dict(self.sysids), indent=1) + "\n")


class FieldParams:
    """The SIM_* parameters of vehicle ``index`` of a Field, as ArduPilot's SITL names
    them, on both personalities: ``ids``, ``value(id)``, ``set(id, value)`` for
    sitl.params.ParamTable. SIM_GPS1_GLTCH_X/Y are latitude/longitude offsets in degrees
    and _Z an altitude offset in m, as ArduPilot's; SIM_WIND_TURB is this SITL's Dryden
    level 0..3 (none, light, moderate, severe). SIM_GPS_DISABLE is the receiver switch
    under its name before ArduPilot's per-receiver SIM_GPS1_* groups (1: off), the
    same switch as SIM_GPS1_ENABLE read the other way."""

    ids = ["SIM_GPS1_ENABLE", "SIM_GPS_DISABLE", "SIM_GPS1_GLTCH_X", "SIM_GPS1_GLTCH_Y", "SIM_GPS1_GLTCH_Z",
           "SIM_GPS1_NOISE", "SIM_GPS1_LAG_MS", "SIM_GPS1_HZ", "SIM_GPS1_NUMSATS",
           "SIM_WIND_SPD", "SIM_WIND_DIR", "SIM_WIND_TURB"]
    _RANGES = {"SIM_GPS1_ENABLE": (0, 1), "SIM_GPS_DISABLE": (0, 1), "SIM_GPS1_GLTCH_X": (-1.0, 1.0),
               "SIM_GPS1_GLTCH_Y": (-1.0, 1.0), "SIM_GPS1_GLTCH_Z": (-1000.0, 1000.0),
               "SIM_GPS1_NOISE": (0.0, 100.0), "SIM_GPS1_LAG_MS": (0, 1000),
               "SIM_GPS1_HZ": (1, 20), "SIM_GPS1_NUMSATS": (0, 64),
               "SIM_WIND_SPD": (0.0, MAX_WIND_MPS), "SIM_WIND_DIR": (-360.0, 360.0),
               "SIM_WIND_TURB": (0, len(TURBULENCE) - 1)}
    _INTEGER = {"SIM_GPS1_ENABLE", "SIM_GPS_DISABLE", "SIM_GPS1_LAG_MS", "SIM_GPS1_HZ", "SIM_GPS1_NUMSATS",
                "SIM_WIND_TURB"}

    def __init__(self, field_: Field, index: int, origin):
        self.field, self.i, self.origin = field_, index, origin
        self.glitch_deg = [0.0, 0.0, 0.0]
        speed, frm = field_.spec.wind_speed_mps, field_.spec.wind_from_deg
        self.wind = [speed, frm]

    def value(self, pid: str) -> float:
        nav, i = self.field.nav, self.i
        c = nav.classes[i]
        return float({"SIM_GPS1_ENABLE": float(nav.enabled[i]),
                      "SIM_GPS_DISABLE": float(not nav.enabled[i]),
                      "SIM_GPS1_GLTCH_X": self.glitch_deg[0], "SIM_GPS1_GLTCH_Y": self.glitch_deg[1],
                      "SIM_GPS1_GLTCH_Z": self.glitch_deg[2], "SIM_GPS1_NOISE": c.noise_h_m,
                      "SIM_GPS1_LAG_MS": round(c.lag_s * 1000), "SIM_GPS1_HZ": c.rate_hz,
                      "SIM_GPS1_NUMSATS": c.satellites, "SIM_WIND_SPD": self.wind[0],
                      "SIM_WIND_DIR": self.wind[1],
                      "SIM_WIND_TURB": TURBULENCE.index(self.field.wind.levels[i])}[pid])

    def set(self, pid: str, value: float) -> str | None:
        lo, hi = self._RANGES[pid]
        if not lo <= value <= hi:
            return f"{pid} = {value:g}: expected {lo:g}..{hi:g}"
        if pid in self._INTEGER and value != int(value):
            return f"{pid} = {value:g}: expected a whole number"
        nav, i = self.field.nav, self.i
        if pid == "SIM_GPS1_ENABLE":
            nav.set_enabled(i, bool(value))
        elif pid == "SIM_GPS_DISABLE":
            nav.set_enabled(i, not value)
        elif pid.startswith("SIM_GPS1_GLTCH_"):
            self.glitch_deg["XYZ".index(pid[-1])] = value
            nav.set_glitch(i, self._glitch_ned())
        elif pid == "SIM_GPS1_NOISE":
            nav.set_class_value(i, noise_h_m=value)
        elif pid == "SIM_GPS1_LAG_MS":
            nav.set_class_value(i, lag_s=value / 1000.0)
        elif pid == "SIM_GPS1_HZ":
            nav.set_class_value(i, rate_hz=value)
        elif pid == "SIM_GPS1_NUMSATS":
            nav.set_class_value(i, satellites=int(value))
        elif pid in ("SIM_WIND_SPD", "SIM_WIND_DIR"):
            self.wind[0 if pid == "SIM_WIND_SPD" else 1] = value
            self.field.wind.set_steady(i, *self.wind)
        else:
            self.field.wind.set_level(i, TURBULENCE[int(value)])
        return None

    def _glitch_ned(self) -> tuple[float, float, float]:
        """The lat/lon/alt offsets as NED metres at the scenario origin."""
        from messages.frames import geodetic_to_ned_xyz
        o = self.origin
        return geodetic_to_ned_xyz(o.lat_deg + self.glitch_deg[0], o.lon_deg + self.glitch_deg[1],
                                   o.alt_amsl_m + self.glitch_deg[2], o.lat_deg, o.lon_deg,
                                   o.alt_amsl_m)
