"""What a companion reads from a scenario file.

Tables (the rest of the file belongs to the SITL and the swarm launcher):

    [swarm]
    id = "paper"                 # bus key chunk (messages.bus)
    [origin]                     # the swarm's NED frame: every vehicle is placed in it
    lat_deg, lon_deg, alt_m      #   from its GLOBAL_POSITION_INT (companion.fix); AMSL
    [formation] / [[vehicles]]   # companion.graph
    [guidance]                   # companion.guidance.GuidanceParams
    [trajectory]                 # companion.trajectory (the main leader's path)
    [companion]                  # this process's own settings, every key optional:
    rate_hz = 50.0               #   own-state stream asked of the autopilot; guidance runs
                                 #   on every own-state update
    state_rate_hz = 25.0         #   own state published on the bus (<= rate_hz; at least
                                 #   2 per max_state_age_s); peers are dead-reckoned between.
                                 #   Default STATE_RATE_HZ (25), or PATH_SLOT_STATE_RATE_HZ
                                 #   (50) with [guidance] slot_frame = "leader_path"
                                 #   (docs/companion.md, "The bus: who hears whom", has
                                 #   the measurements)
    speed_max_mps = 37.0         #   the fastest any vehicle of the swarm flies: sets the
                                 #   bus interest radius (companion.interest)
    max_state_age_s = 0.5        #   a leader state older than this (vehicle clock) is dead
    liveliness_lease_s = 1.0     #   Zenoh lease: a silent companion is noticed in ~1 lease
    link_timeout_s = 2.0         #   no HEARTBEAT for this long: the autopilot link is lost
    output = "auto"              #   "acceleration" | "attitude" | "auto" (companion.attitude);
                                 #   a [[vehicles]] entry's own output = ... wins
    airframe = "airframes/paper_mav.toml"  # attitude output's airframe, relative to this
                                 #   file (default: the repo's paper MAV)
    bank_max_deg = 45.0          #   attitude output: bank limit (the autopilot's own too)
    pitch_max_deg = 30.0         #   attitude output: pitch limit
    pitch_tau_s = 0.5            #   the autopilot's pitch time constant (ArduPlane
                                 #   PTCH2SRV_TCONST, PX4 FW_P_TC)
    engage_height_m = 10.0       #   a vehicle started on the ground: guidance holds until
                                 #   it is airborne, its takeoff done and this high above
                                 #   home (companion.sortie)
    [radio]                      # optional: the bus as a radio (companion.radio)
    [security]                   # optional: signed links and bus states
    key_file = "swarm.key"       #   32-byte swarm key, relative to this file; read when
                                 #   the process starts (signing_key())
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from companion.attitude import (
    OUTPUTS,
    AttitudeLimits,
    OutputConfig,
    load_airframe_model,
)
from companion.controller import FormationController
from companion.fix import Origin
from companion.graph import FormationGraph, load_graph
from companion.guidance import GuidanceParams
from companion.interest import Interest
from companion.radio import Radio, load_radio
from companion.sortie import SortieGate
from companion.trajectory import AutopilotFlown, load_trajectory
from messages.bus import MAX_SPEED_MPS, check_swarm_id
from messages.config import ConfigError, Section, is_finite_number, load_toml
from messages.distribution import DEFAULT_AIRFRAME
from messages.signing import read_key_file

# The bus state rate by default. The paper's straight formations keep their criteria
# down to 5 Hz (lockstep), so 25 Hz has a margin of five in rate. Slots on the leader's
# path differentiate the leader's states: the nine-vehicle turn fails from 20 Hz down in
# lockstep, so 25 Hz has no margin for them, and they publish at the guidance rate.
STATE_RATE_HZ = 25.0
PATH_SLOT_STATE_RATE_HZ = 50.0


@dataclass(frozen=True)
class CompanionSettings:
    rate_hz: float = 50.0
    state_rate_hz: float = STATE_RATE_HZ
    speed_max_mps: float = 37.0
    max_state_age_s: float = 0.5
    liveliness_lease_s: float = 1.0
    link_timeout_s: float = 2.0
    output: str = "auto"
    airframe: str = ""              # as written; "" = DEFAULT_AIRFRAME
    bank_max_deg: float = 45.0
    pitch_max_deg: float = 30.0
    pitch_tau_s: float = 0.5
    engage_height_m: float = 10.0

    @classmethod
    def from_section(cls, sec: Section, path_slots: bool = False) -> "CompanionSettings":
        """``path_slots``: the formation flies slots on the leader's path, whose default
        state rate is PATH_SLOT_STATE_RATE_HZ. Either default is capped at rate_hz."""
        d = cls()
        rate_hz = sec.number("rate_hz", d.rate_hz, lo=1.0, hi=200.0)
        state_default = min(PATH_SLOT_STATE_RATE_HZ if path_slots else STATE_RATE_HZ, rate_hz)
        s = cls(rate_hz=rate_hz,
                max_state_age_s=sec.number("max_state_age_s", d.max_state_age_s, positive=True),
                liveliness_lease_s=sec.number("liveliness_lease_s", d.liveliness_lease_s,
                                              lo=0.1, hi=60.0),
                link_timeout_s=sec.number("link_timeout_s", d.link_timeout_s, positive=True),
                output=sec.string("output", d.output, choices=OUTPUTS),
                airframe=sec.string("airframe", "") if "airframe" in sec.table else "",
                bank_max_deg=sec.number("bank_max_deg", d.bank_max_deg, lo=1.0, hi=80.0),
                pitch_max_deg=sec.number("pitch_max_deg", d.pitch_max_deg, lo=1.0, hi=80.0),
                pitch_tau_s=sec.number("pitch_tau_s", d.pitch_tau_s, lo=0.01, hi=10.0),
                engage_height_m=sec.number("engage_height_m", d.engage_height_m, lo=0.0,
                                           hi=1000.0),
                state_rate_hz=sec.number("state_rate_hz", state_default, lo=1.0, hi=200.0),
                speed_max_mps=sec.number("speed_max_mps", d.speed_max_mps, lo=1.0,
                                         hi=MAX_SPEED_MPS))
        sec.check_no_unknown()
        if s.state_rate_hz > s.rate_hz:
            raise ConfigError(f"{sec.where}.state_rate_hz = {s.state_rate_hz:g}: expected at most "
                              f"rate_hz = {s.rate_hz:g} (a state is published on a guidance tick)")
        if s.state_rate_hz * s.max_state_age_s < 2.0:
            raise ConfigError(f"{sec.where}.state_rate_hz = {s.state_rate_hz:g}: expected at least "
                              f"2 / max_state_age_s = {2.0 / s.max_state_age_s:g} Hz (one lost "
                              "state must not make a leader stale)")
        return s


@dataclass(frozen=True)
class CompanionScenario:
    swarm_id: str
    graph: FormationGraph
    params: GuidanceParams
    trajectory: object
    settings: CompanionSettings
    origin: Origin = Origin(47.397742, 8.545594, 0.0)
    key_file: Path | None = None   # [security] key_file, resolved against the scenario's folder
    key_where: str = ""            # "<file>: security.key_file = '...'" for errors
    outputs: tuple = ()            # ((sysid, "auto" | "acceleration" | "attitude"), ...)
    airframe_file: Path = DEFAULT_AIRFRAME   # [companion] airframe, resolved
    mission_file: Path | None = None         # [trajectory] mission_file, resolved
    radio: Radio | None = None               # [radio]; None: the bus untouched
    # [[vehicles]] start = "ground": (sysid, land_at_s or None) each (swarm.scenario.sortie)
    ground_starts: tuple = ()

    def sortie_gate(self, sysid: int) -> SortieGate | None:
        """Vehicle ``sysid``'s guidance gate if it starts on the ground and its companion
        steers it (companion.sortie); None otherwise. Home is at the origin's altitude."""
        land_at = dict(self.ground_starts)
        if sysid not in land_at or self.flown_by_autopilot(sysid):
            return None
        after = land_at[sysid]
        return SortieGate(self.settings.engage_height_m, self.origin.alt_m,
                          math.inf if after is None else float(after))

    def output_for(self, sysid: int) -> OutputConfig:
        """Vehicle ``sysid``'s output, with the airframe model the attitude law needs
        (read here, like the key, not at load: a run folder's copy of the scenario
        need not find a file named relative to the original). ConfigError naming the
        file if it can't be read."""
        setting = dict(self.outputs).get(sysid, self.settings.output)
        limits = AttitudeLimits(math.radians(self.settings.bank_max_deg),
                                math.radians(self.settings.pitch_max_deg),
                                self.settings.pitch_tau_s)
        airframe = None if setting == "acceleration" else load_airframe_model(self.airframe_file)
        return OutputConfig(setting, airframe, limits)

    def signing_key(self) -> bytes | None:
        """The swarm key, or None without [security]; ConfigError naming the scenario key,
        the file and what was expected if it is missing, unreadable or not 32 bytes."""
        return None if self.key_file is None else read_key_file(self.key_file, self.key_where)

    def interest(self, sysid: int) -> Interest:
        """What vehicle sysid takes from the bus, and where its state goes (companion.interest)."""
        return Interest.for_vehicle(self.graph, sysid, self.params.d_n_m,
                                    self.settings.speed_max_mps, self.settings.state_rate_hz,
                                    self.params.leader_weight)

    def flown_by_autopilot(self, sysid: int) -> bool:
        """Vehicle ``sysid`` is the main leader of a kind = "autopilot" scenario: its own
        autopilot flies it and its companion steers nothing."""
        return sysid == self.graph.main_leader and isinstance(self.trajectory, AutopilotFlown)

    def controller(self, sysid: int) -> FormationController:
        if sysid not in self.graph.sysids:
            raise ConfigError(f"--sysid {sysid}: not a vehicle of this scenario "
                              f"(vehicles: {', '.join(map(str, self.graph.sysids))})")
        return FormationController(sysid, self.graph, self.params,
                                   self.trajectory if sysid == self.graph.main_leader else None,
                                   self.settings.max_state_age_s)


def load_companion_scenario(path: str | Path) -> CompanionScenario:
    doc = load_toml(path)
    where = str(path)
    root = Section(doc, where)
    swarm = root.sub("swarm")
    swarm_id = swarm.string("id")
    try:
        check_swarm_id(swarm_id)
    except ValueError:
        raise ConfigError(f"{swarm.where}.id = {swarm_id!r}: expected 1-32 characters of "
                          "[A-Za-z0-9_-] (one Zenoh key chunk)") from None
    graph = load_graph(doc, where)
    params = GuidanceParams.from_section(root.sub("guidance", required=False))
    main = next(t for t in doc["vehicles"] if t.get("sysid") == graph.main_leader)
    start = main.get("pos_ned_m")
    if not (isinstance(start, list) and len(start) == 3
            and all(is_finite_number(x) for x in start)):
        raise ConfigError(f"{where}: vehicles (sysid {graph.main_leader}).pos_ned_m = {start!r}: "
                          "expected [n, e, d] (the main leader's start is the trajectory's)")
    trajectory = load_trajectory(root.sub("trajectory", required=False), np.array(start, float))
    settings = CompanionSettings.from_section(root.sub("companion", required=False),
                                              path_slots=params.slot_frame == "leader_path")
    outputs = _outputs(doc, where, settings)
    airframe = (Path(path).parent / settings.airframe) if settings.airframe else DEFAULT_AIRFRAME
    o = root.sub("origin")
    origin = Origin(o.number("lat_deg", lo=-89.0, hi=89.0), o.number("lon_deg", lo=-180.0, hi=180.0),
                    o.number("alt_m", lo=-500.0, hi=9000.0))
    key_file, key_where = None, ""
    if "security" in doc:
        sec = root.sub("security")
        name = sec.string("key_file")
        sec.check_no_unknown()
        if not name:
            raise ConfigError(f"{where}: security.key_file = '': expected the path of a "
                              "32-byte key file (relative to the scenario)")
        key_file = Path(path).parent / name          # an absolute name stays absolute
        key_where = f"{where}: security.key_file = {name!r}"
    mission = (Path(path).parent / trajectory.mission_file
               if isinstance(trajectory, AutopilotFlown) and trajectory.mission_file else None)
    radio = load_radio(root.sub("radio", required=False), len(graph.sysids))
    ground = tuple((int(t["sysid"]), t.get("land_at_s")) for t in doc["vehicles"]
                   if t.get("start") == "ground")
    return CompanionScenario(swarm_id, graph, params, trajectory, settings, origin, key_file,
                             key_where, outputs, airframe, mission, radio, ground)


def _outputs(doc, where: str, settings: CompanionSettings) -> tuple:
    """Each vehicle's output setting (its [[vehicles]] output, else [companion] output)."""
    chosen = []
    for k, table in enumerate(doc["vehicles"]):
        out = table.get("output", settings.output)
        if out not in OUTPUTS:
            raise ConfigError(f"{where}: vehicles[{k}].output = {out!r}: expected one of "
                              f"{', '.join(OUTPUTS)}")
        chosen.append((table.get("sysid"), out))
    return tuple(chosen)
