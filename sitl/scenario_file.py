"""What formation-sitl needs from a scenario: the origin and each vehicle's start.

The scenario TOML format is being designed elsewhere; this is the interim reader, kept to
one function (``load_scenario``) so it is easy to align later. Accepted for now:

    [origin]
    lat_deg = 47.397742
    lon_deg = 8.545594
    alt_m = 0.0                       # AMSL of the NED origin; homes are at this altitude

    [[vehicles]]
    sysid = 1
    pos_ned_m = [0.0, 0.0, -100.0]
    vel_body_mps = [15.0, 0.0, 0.0]   # wings level, along the body x axis
    heading_deg = 0.0                 # optional
    companion_port = 14540            # optional, default 14540 + sysid - 1
    gcs_port = 14550                  # optional
    firmware = "px4"                  # optional: "px4" or "ardupilot", the personality
                                      # (default: formation-sitl --firmware, else px4)
    params = { WP_LOITER_RAD = 150, ROLL_LIMIT_DEG = 20 }   # optional: PARAMs set at start,
                                      # firmware names, checked against the personality's
                                      # table (sitl.params) as a PARAM_SET would be

    gps = "standard"                  # optional: this vehicle's GNSS class (sitl.field)
    start = "ground"                  # optional: "air" (default: pos_ned_m, vel_body_mps)
                                      # or "ground": at rest at its home (below
                                      # pos_ned_m), disarmed, heading_deg along its runway
    runway_ne_m = [[0, 0], [0, 400]]  # optional with start = "ground": the runway's ends
                                      # (N, E m), starting at the first facing the second
                                      # (pos_ned_m and vel_body_mps may then be left out)

    [navigation], [environment]       # field conditions: sitl.field

Other tables and keys are the companion's and are not checked here.

Frames and clocks (as real aircraft have them, unless ``shared_frame``): each vehicle's
LOCAL_POSITION_NED is about its own start point on the ground (``local_origin_ned_m``,
its home: where an EKF sets its origin), and its ``time_boot_ms`` counts from its own
boot, ``boot_age_s`` before the run starts: 20-60 s, different for each sysid and the
same every run (reproducible logs). ``shared_frame`` (``formation-sitl --shared-frame``)
gives the old test-bench view instead: every LOCAL_POSITION_NED about the scenario
origin and every ``time_boot_ms`` from the run's start.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from messages.config import ConfigError, Section, load_toml, parse_sysids
from messages.mavlink_profile import GCS_PORT, SYSID_MAX, SYSID_MIN, companion_port
from sitl.field import FieldSpec, load_field
from sitl.params import PARAM_ID_MAX_LEN
from sitl.streams import Geo
from sitl.vehicle_logic import FIRMWARES

STARTS = ("air", "ground")
# PX4 SITL's default home (Zurich), at sea level: the airframe data assume sea level.
DEFAULT_ORIGIN = Geo(47.397742, 8.545594, 0.0)


@dataclass
class VehicleSpec:
    sysid: int
    pos_ned_m: np.ndarray
    speed_mps: float = 15.0
    heading_rad: float = 0.0
    companion_port: int | None = None     # None: 14540 + sysid - 1
    gcs_port: int | None = None           # None: 14550
    armed: bool = True
    on_ground: bool = False               # start = "ground": at rest at home, disarmed
    firmware: str | None = None           # None: the --firmware default
    params: dict[str, float] = field(default_factory=dict)   # PARAMs set at start
    where: str = ""                       # "<file>: vehicles[k]", for errors

    @property
    def home_ned_m(self) -> tuple[float, float, float]:
        # Home is on the ground below the start point, at the origin's altitude.
        return (float(self.pos_ned_m[0]), float(self.pos_ned_m[1]), 0.0)

    def put_on_ground(self, runway_ne_m=None) -> None:
        """Start at rest on the ground at home, disarmed (as a real aircraft boots); on a
        runway (its two ends, N E m), at its first end facing the second, which is then
        home."""
        if runway_ne_m is not None:
            (n0, e0), (n1, e1) = runway_ne_m
            self.pos_ned_m = np.array([n0, e0, 0.0])
            self.heading_rad = math.atan2(e1 - e0, n1 - n0)
        self.on_ground, self.armed = True, False
        self.pos_ned_m = np.array(self.home_ned_m)
        self.speed_mps = 0.0

    def local_origin_ned_m(self, shared_frame: bool) -> tuple[float, float, float]:
        return (0.0, 0.0, 0.0) if shared_frame else self.home_ned_m

    def boot_age_s(self, shared_frame: bool) -> float:
        """How long before the run's start this vehicle booted. The golden-ratio
        sequence spreads consecutive sysids over 20-60 s, milliseconds apart included,
        so no two vehicles of a swarm share a boot clock."""
        return 0.0 if shared_frame else round(20.0 + 40.0 * ((self.sysid * 0.6180339887) % 1.0), 3)

    def ports(self) -> tuple[int, int]:
        return (self.companion_port if self.companion_port is not None
                else companion_port(self.sysid),
                self.gcs_port if self.gcs_port is not None else GCS_PORT)


@dataclass
class ScenarioSpec:
    origin: Geo
    vehicles: list[VehicleSpec]
    shared_frame: bool = False     # the old bench view (module docstring)
    field: FieldSpec = dataclasses.field(default_factory=FieldSpec)   # GNSS, wind, seed


def load_scenario(path) -> ScenarioSpec:
    doc = Section(load_toml(path), str(path))
    o = doc.sub("origin")
    origin = Geo(o.number("lat_deg", lo=-90.0, hi=90.0), o.number("lon_deg", lo=-180.0, hi=180.0),
                 o.number("alt_m", lo=-500.0, hi=9000.0))
    tables = doc.table.get("vehicles")
    if not isinstance(tables, list) or not tables:
        raise ConfigError(f"{path}: vehicles = {tables!r}: expected one or more [[vehicles]] tables")
    vehicles, seen = [], set()
    for k, table in enumerate(tables):
        v = Section(table, f"{path}: vehicles[{k}]")
        sysid = v.integer("sysid", lo=SYSID_MIN, hi=SYSID_MAX)
        if sysid in seen:
            raise ConfigError(f"{v.where}.sysid = {sysid}: used by another vehicle")
        seen.add(sysid)
        on_runway = v.table.get("start") == "ground" and "runway_ne_m" in v.table
        # On a runway the start is its first end: no airborne start to give.
        pos = v.vector("pos_ned_m", 3) if not on_runway or "pos_ned_m" in v.table \
            else [0.0, 0.0, -1.0]
        if pos[2] >= 0.0:
            raise ConfigError(f"{v.where}.pos_ned_m = {pos!r}: expected down < 0 (airborne)")
        u, vv, w = v.vector("vel_body_mps", 3) if not on_runway or "vel_body_mps" in v.table \
            else (15.0, 0.0, 0.0)
        if vv != 0.0 or w != 0.0 or not 5.0 <= u <= 40.0:
            raise ConfigError(f"{v.where}.vel_body_mps = {[u, vv, w]!r}: expected [u, 0, 0] "
                              "with 5 <= u <= 40 m/s (wings-level trim)")
        heading = math.radians(v.number("heading_deg", 0.0, lo=-360.0, hi=360.0))
        cport = v.integer("companion_port", -1, lo=-1, hi=65535)
        gport = v.integer("gcs_port", -1, lo=-1, hi=65535)
        firmware = (v.string("firmware", choices=FIRMWARES) if "firmware" in v.table else None)
        vehicle = VehicleSpec(sysid, np.array(pos), u, heading,
                              None if cport <= 0 else cport, None if gport <= 0 else gport,
                              firmware=firmware, params=_params(v), where=v.where)
        if v.string("start", "air", choices=STARTS) == "ground":
            vehicle.put_on_ground(_runway(v))
        elif "runway_ne_m" in v.table:
            raise ConfigError(f"{v.where}.runway_ne_m: applies to start = \"ground\" only")
        vehicles.append(vehicle)
    return ScenarioSpec(origin, vehicles, field=load_field(doc.table, path, tables))


RUNWAY_MIN_M = 10.0     # shorter is no runway (a typo, or both ends the same point)


def _runway(v: Section):
    """[[vehicles]] runway_ne_m = [[N, E], [N, E]]: the runway's ends, the take-off end
    first; None if absent."""
    if "runway_ne_m" not in v.table:
        return None
    ends = v.table["runway_ne_m"]
    ok = (isinstance(ends, list) and len(ends) == 2
          and all(isinstance(p, list) and len(p) == 2 for p in ends)
          and all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c)
                  for p in ends for c in p))
    if not ok or math.dist(ends[0], ends[1]) < RUNWAY_MIN_M:
        raise ConfigError(f"{v.where}.runway_ne_m = {ends!r}: expected [[N, E], [N, E]] in m, "
                          f"the take-off end first, at least {RUNWAY_MIN_M:g} m apart")
    return [[float(c) for c in p] for p in ends]


def _params(v: Section) -> dict[str, float]:
    """[[vehicles]] params: PARAM names (16 characters at most, as PARAM_SET carries
    them) to finite numbers. Whether the personality has them is apply_params's to say."""
    if "params" not in v.table:
        return {}
    table = v.table["params"]
    if not isinstance(table, dict):
        raise ConfigError(f"{v.where}.params = {table!r}: expected a table of PARAM = number, "
                          "e.g. params = { WP_LOITER_RAD = 150 }")
    out = {}
    sec = Section(table, f"{v.where}.params")
    for name in table:
        if not (0 < len(name) <= PARAM_ID_MAX_LEN):
            raise ConfigError(f"{sec.where}.{name}: expected a PARAM name of 1-"
                              f"{PARAM_ID_MAX_LEN} characters")
        out[name] = sec.number(name)
    return out


def apply_params(table, vehicle: VehicleSpec) -> None:
    """Set ``vehicle.params`` in its personality's ParamTable (sitl.params) as PARAM_SETs
    would, in the scenario's order; ConfigError naming the vehicle, the PARAM and why
    the table refused it (unknown to the firmware, out of its range)."""
    for name, value in vehicle.params.items():
        why = table.set(name, value)
        if why is not None:
            known = ", ".join(table.ids)
            raise ConfigError(f"{vehicle.where}.params.{name} = {value:g}: {why}"
                              + (f" (this personality's PARAMs: {known})"
                                 if name not in table.ids else ""))


def only_vehicles(spec: ScenarioSpec, text: str) -> list[VehicleSpec]:
    """``--only 1,2``: those vehicles of the scenario, in its order. Each keeps its own
    start, home and boot clock, so a swarm split over hosts is the same swarm."""
    picked = parse_sysids(text, [v.sysid for v in spec.vehicles], "--only")
    return [v for v in spec.vehicles if v.sysid in picked]


def single_vehicle(sysid: int, lat_deg: float, lon_deg: float, home_alt_m: float,
                   rel_alt_m: float, heading_deg: float, speed_mps: float) -> ScenarioSpec:
    """``--sysid`` mode: one vehicle ``rel_alt_m`` above its home, which is the origin."""
    if not SYSID_MIN <= sysid <= SYSID_MAX:
        raise ConfigError(f"--sysid {sysid}: expected {SYSID_MIN}..{SYSID_MAX}")
    if not rel_alt_m > 0:
        raise ConfigError(f"--alt {rel_alt_m}: expected > 0 m above home (airborne start)")
    if not 5.0 <= speed_mps <= 40.0:
        raise ConfigError(f"--speed {speed_mps}: expected 5..40 m/s")
    if not (-90 <= lat_deg <= 90 and -180 <= lon_deg <= 180):
        raise ConfigError(f"--lat {lat_deg} --lon {lon_deg}: expected a latitude and longitude")
    return ScenarioSpec(Geo(lat_deg, lon_deg, home_alt_m),
                        [VehicleSpec(sysid, np.array([0.0, 0.0, -rel_alt_m]), speed_mps,
                                     math.radians(heading_deg))])
