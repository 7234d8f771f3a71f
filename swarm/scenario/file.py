"""A whole scenario file: what every reader takes from it, checked once before a run.

Readers: sitl.scenario_file (origin, vehicles' starts and ports), companion.scenario
(swarm id, graph, guidance, trajectory, companion settings), and this module:

    [run]
    duration_s = 60.0            # default run length (formation-swarm --duration wins)
    rate_hz = 50.0               # lockstep guidance rate (= [companion] rate_hz)
    [acceptance]                 # every key optional; a criterion is checked when given
    from_s = 40.0                # steady-state window start, s (to the end of the run)
    distance_tol_m = 0.5         # | |s_LF| - d_e | per follower
    azimuth_tol_deg = 2.0        # |Az - Az_c|
    elevation_tol_deg = 2.0      # |El - El_c|
    diff_speed_max_mps = 0.5     # |v_L - v_F|
    until_s = 90.0               # the window's end (default: the run's end): a sortie's
                                 # formation holds from from_s to until_s only
    min_separation_m = 2.0       # any two vehicles, the whole run
    settle_max_s = 40.0          # every follower settled (all its tolerances met for good)
    distance_rms_max_m = 1.0     # RMS of | |s_LF| - d_e | over the window, per follower
    azimuth_rms_max_deg = 2.0    # RMS azimuth error over the window
    elevation_rms_max_deg = 2.0  # RMS elevation error over the window
    recover_max_s = 15.0         # after each fault event (swarm.scenario.faults), every follower
                                 # settled again within this long
    campaign_runs = 200          # formation-swarm campaign (swarm.campaign.rows): runs when
    pass_rate = 0.99             # no --runs, and the pass rate the lower bound of its
                                 # 95 % interval must clear; single runs ignore both
    [[faults]]                   # swarm.scenario.faults: parsed and checked here, before a run

A vehicle may start on the ground and fly a sortie (swarm.scenario.sortie: ``start``,
``runway_ne_m``, ``mission_file``, ``takeoff_at_s``, ``land_at_s``).

Also checked here, before a run: each vehicle's ``params`` against its personality's
PARAM table (sitl.scenario_file.apply_params), and ``[trajectory] mission_file``
(swarm.scenario.mission_file) for the main leader's firmware.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from companion.graph import vehicle_sections
from companion.scenario import CompanionScenario, load_companion_scenario
from messages.config import ConfigError, Section, load_toml, overlaid
from sitl.scenario_file import ScenarioSpec, apply_params, load_scenario
from sitl.vehicle_logic import PX4
from swarm.scenario.faults import FaultPlan, LeaderRtl, load_faults
from swarm.scenario.mission_file import Mission, load_mission
from swarm.scenario.overrides import Overrides, format_value
from swarm.scenario.sortie import VEHICLE_KEYS as SORTIE_KEYS
from swarm.scenario.sortie import Sortie, load_sortie

# A day: longer is a typo, and 1e307 s would take the leader's trajectory to Inf.
MAX_DURATION_S = 86400.0

_TOP_LEVEL = {"swarm", "origin", "run", "formation", "trajectory", "guidance", "companion",
              "acceptance", "vehicles", "faults", "security", "navigation", "environment",
              "radio"}
_VEHICLE_KEYS = {"sysid", "name", "leader", "d_e_m", "az_cmd_deg", "el_cmd_deg", "pos_ned_m",
                 "vel_body_mps", "heading_deg", "companion_port", "gcs_port", "firmware",
                 "output", "gps", "params"} | SORTIE_KEYS


@dataclass(frozen=True)
class Acceptance:
    from_s: float | None = None
    until_s: float | None = None        # the window's end (None: the run's)
    distance_tol_m: float | None = None
    azimuth_tol_deg: float | None = None
    elevation_tol_deg: float | None = None
    diff_speed_max_mps: float | None = None
    min_separation_m: float | None = None
    settle_max_s: float | None = None
    distance_rms_max_m: float | None = None
    azimuth_rms_max_deg: float | None = None
    elevation_rms_max_deg: float | None = None
    recover_max_s: float | None = None
    slot_tol_m: float | None = None     # distance to the slot in the scenario's slot frame

    @classmethod
    def from_section(cls, sec: Section) -> "Acceptance":
        values = {}
        for key in cls.__dataclass_fields__:
            if key in sec.table:
                values[key] = sec.number(key, lo=0.0)
        sec.check_no_unknown()
        if values.get("until_s") is not None and values["until_s"] <= values.get("from_s", 0.0):
            raise ConfigError(f"{sec.where}.until_s = {values['until_s']:g}: expected after "
                              f"from_s ({values.get('from_s', 0.0):g} s)")
        return cls(**values)


@dataclass(frozen=True)
class CampaignAcceptance:
    """[acceptance]'s statistical keys, read by formation-swarm campaign only."""
    campaign_runs: int | None = None
    pass_rate: float | None = None

    @classmethod
    def from_section(cls, sec: Section) -> "CampaignAcceptance":
        runs = sec.integer("campaign_runs", lo=1, hi=1_000_000) \
            if "campaign_runs" in sec.table else None
        rate = sec.number("pass_rate", lo=0.0, hi=1.0) if "pass_rate" in sec.table else None
        if rate is not None and not rate < 1.0:
            raise ConfigError(f"{sec.where}.pass_rate = {rate!r}: expected a fraction below 1 "
                              "(no finite campaign bounds a pass rate of 1 from below)")
        return cls(runs, rate)


@dataclass(frozen=True)
class Scenario:
    path: Path
    name: str
    sitl: ScenarioSpec
    companion: CompanionScenario
    duration_s: float
    rate_hz: float
    acceptance: Acceptance
    faults: list = field(default_factory=list)        # the raw [[faults]] tables
    fault_plan: FaultPlan = field(default_factory=FaultPlan)
    mission: Mission | None = None    # [trajectory] mission_file, read for the main leader
    campaign: CampaignAcceptance = field(default_factory=CampaignAcceptance)
    overrides: Overrides = field(default_factory=Overrides)   # what the file was read with
    sortie: Sortie = field(default_factory=Sortie)   # ground starts (swarm.scenario.sortie)

    def leader_firmware(self) -> str:
        """The main leader's personality, as the launcher's SITL runs it (px4 unless
        its [[vehicles]] entry names one)."""
        main = self.companion.graph.main_leader
        return next(v.firmware or PX4 for v in self.sitl.vehicles if v.sysid == main)

    @property
    def sysids(self) -> list[int]:
        return [v.sysid for v in self.sitl.vehicles]


def load(path: str | Path, read_mission: bool = True,
         overrides: Overrides | None = None) -> Scenario:
    """``read_mission`` False: [trajectory] mission_file is not read (a run folder's
    report needs the scenario, not the mission its leader was sent). ``overrides``
    (swarm.scenario.overrides: --set, --seed, --scatter-m): the file's document changed before
    every reader reads it, each checking it as it checks the file; a bad key or value
    names the ``--set`` that brought it."""
    path = Path(path)
    if not overrides:
        return _load(path, read_mission)
    doc = load_toml(path)
    try:
        with overlaid(path, overrides.apply(doc)):
            return replace(_load(path, read_mission), overrides=overrides)
    except ConfigError:
        _blame(path, doc, overrides, read_mission)
        raise


def _blame(path: Path, doc: dict, overrides: Overrides, read_mission: bool) -> None:
    """Raise ``error`` as the first ``--set`` after which the scenario no longer loads
    (a file that fails by itself keeps its own error)."""
    for n in range(len(overrides.sets) + 1):
        partial = Overrides(overrides.sets[:n], overrides.seed, overrides.scatter_m)
        try:
            with overlaid(path, partial.apply(doc)):
                _load(path, read_mission)
        except ConfigError as first:
            if n == 0:
                return
            key, value = overrides.sets[n - 1]
            raise ConfigError(f"--set {key}={format_value(value)}: {first}") from None


def _load(path: Path, read_mission: bool) -> Scenario:
    doc = load_toml(path)
    unknown = sorted(set(doc) - _TOP_LEVEL)
    if unknown:
        raise ConfigError(f"{path}: unknown table(s) {', '.join(unknown)} "
                          f"(expected some of {', '.join(sorted(_TOP_LEVEL))})")
    for sec in vehicle_sections(doc, str(path)):
        extra = sorted(set(sec.table) - _VEHICLE_KEYS)
        if extra:
            raise ConfigError(f"{sec.where}: unknown key(s) {', '.join(extra)}")
    comp = load_companion_scenario(path)
    sitl = load_scenario(path)
    if sorted(v.sysid for v in sitl.vehicles) != sorted(comp.graph.sysids):
        raise ConfigError(f"{path}: vehicles and graph disagree")  # both read [[vehicles]]
    root = Section(doc, str(path))
    run = root.sub("run", required=False)
    duration = run.number("duration_s", 60.0, positive=True, hi=MAX_DURATION_S)
    rate = run.number("rate_hz", comp.settings.rate_hz, lo=1.0, hi=200.0)
    if abs(200.0 / rate - round(200.0 / rate)) > 1e-9:
        raise ConfigError(f"{path}: run.rate_hz = {rate}: expected a divisor of the 200 Hz "
                          "physics rate (e.g. 20, 25, 40, 50, 100)")
    run.check_no_unknown()
    acc_sec = root.sub("acceptance", required=False)
    campaign = CampaignAcceptance.from_section(acc_sec)
    acceptance = Acceptance.from_section(acc_sec)
    faults = doc.get("faults", [])
    if not isinstance(faults, list) or not all(isinstance(f, dict) for f in faults):
        raise ConfigError(f"{path}: faults = {faults!r}: expected [[faults]] tables")
    plan = load_faults(faults, str(path), comp.graph.sysids, comp.graph.main_leader)
    check_params(sitl)
    if plan.of(LeaderRtl) and not comp.flown_by_autopilot(comp.graph.main_leader):
        raise ConfigError(f"{path}: faults: kind = \"leader_rtl\" needs a main leader its "
                          "autopilot flies ([trajectory] kind = \"autopilot\"): a companion "
                          "that steers its leader would be released by the mode change")
    scenario = Scenario(path, comp.swarm_id, sitl, comp, duration, rate, acceptance, faults, plan,
                        campaign=campaign)
    if comp.mission_file is not None and read_mission:
        # Read and checked now: a bad mission is refused before anything flies.
        scenario = replace(scenario, mission=load_mission(comp.mission_file,
                                                          scenario.leader_firmware()))
    if any(v.on_ground for v in sitl.vehicles):
        firmware_of = {v.sysid: v.firmware or PX4 for v in sitl.vehicles}
        scenario = replace(scenario, sortie=load_sortie(
            doc, path, firmware_of, comp.graph.main_leader, scenario.mission,
            vehicle_sections(doc, str(path)), read_mission))
    else:
        load_sortie(doc, path, {}, comp.graph.main_leader, None, vehicle_sections(doc, str(path)))
    return scenario


def check_params(spec: ScenarioSpec) -> None:
    """Every vehicle's [[vehicles]] params against its personality's table, as the SITL
    will set them (formation-swarm's SITL runs px4 unless a vehicle names its firmware)."""
    if not any(v.params for v in spec.vehicles):
        return
    from messages.distribution import DEFAULT_AUTOPILOT
    from sitl.autopilot import load_autopilot  # numba: only for a scenario that sets PARAMs
    from sitl.params import param_table_for
    autopilot = load_autopilot(DEFAULT_AUTOPILOT)
    for v in spec.vehicles:
        if v.params:
            apply_params(param_table_for(v.firmware or PX4, autopilot), v)
