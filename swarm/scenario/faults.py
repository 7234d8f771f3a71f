"""Fault injection as scenario data: the [[faults]] tables, parsed and checked in one place.

Every table has a ``kind``; times are simulated seconds from the scenario's start. A
bad table names the key, the value and what was expected (messages.config.Section).

    [[faults]]
    kind = "kill_companion"      # SIGKILL vehicle sysid's companion at at_s
    sysid = 2
    at_s = 30.0

    [[faults]]
    kind = "lose_vehicle"        # the vehicle drops off the network at at_s: its states
    sysid = 2                    # stop, its liveliness token lapses one lease later, its
    at_s = 30.0                  # companion stops commanding it (it falls back to hold)

    [[faults]]
    kind = "link_cut"            # vehicle sysid <-> its companion: nothing passes, both
    sysid = 3                    # ways, from at_s for duration_s
    at_s = 30.0
    duration_s = 3.0

    [[faults]]
    kind = "bus_drop"            # drop this fraction of bus states
    fraction = 0.2               # 0..1
    sysid = 3                    # optional: only states from/to this vehicle (default: all)
    direction = "both"           # with sysid: "from", "to" or "both" (default)
    from_s = 0.0                 # optional window, default the whole run
    until_s = 1e9
    seed = 1                     # optional, default 0

    [[faults]]
    kind = "bus_latency"         # each state arrives mean_ms +- jitter_ms late (uniform),
    mean_ms = 100.0              # so later states can overtake earlier ones
    jitter_ms = 50.0             # <= mean_ms (no negative latency)
    # sysid, direction, from_s, until_s, seed as for bus_drop

    [[faults]]
    kind = "position_noise"      # Gaussian noise on the position each vehicle shares
    sigma_m = 0.5                # per axis, NED
    # sysid (only that sender), from_s, until_s, seed as for bus_drop

    [[faults]]
    kind = "gps_glitch"          # vehicle sysid's GNSS fixes offset by offset_m (NED) from
    sysid = 4                    # at_s for duration_s: SIM_GPS1_GLTCH_* on the SITL (by
    at_s = 30.0                  # PARAM_SET over its ground-station link in a distributed
    duration_s = 0.8             # run), so its EKF and its companion see what they would
    offset_m = [30.0, 0.0, 0.0]

    [[faults]]
    kind = "leader_rtl"          # the main leader's autopilot is put in RTL at at_s, as a
    at_s = 120.0                 # ground station would (DO_SET_MODE): only for a leader
                                 # its autopilot flies ([trajectory] kind = "autopilot")

Wind is not a fault: it is the scenario's ``[environment]`` (sitl.field), flown the same
way in both run modes. A ``kind = "wind"`` table is refused with that pointer.

Where each fault applies (a fault a mode cannot apply is refused before the run starts,
never silently ignored):

    kind             lockstep                         distributed
    kill_companion   controller stops, token DELETE   SIGKILL of the companion process
    lose_vehicle     controller stops, token lapses   SIGSTOP of the companion process
    link_cut         no setpoints, no own fix         UDP relay drops both ways
    bus_drop         bus model                        - ([radio] drop: companion.radio)
    bus_latency      bus model                        - ([radio] latency_ms)
    position_noise   bus model                        -
    gps_glitch       sitl.field's glitch              PARAM_SET SIM_GPS1_GLTCH_* (GCS link)
    leader_rtl       DO_SET_MODE in process           DO_SET_MODE over the GCS link

The lost or killed vehicle leaves the formation: its followers re-attach up the chain
(companion.controller), and swarm.report.metrics judges them against companion.graph's
``after_loss`` leader and composed slot from the fault's time on. The main leader can be
neither lost nor killed: no promotion is modelled.
"""
from __future__ import annotations

from dataclasses import dataclass

from messages import run_folder
from messages.config import ConfigError, Section

KINDS = ("kill_companion", "lose_vehicle", "link_cut", "bus_drop", "bus_latency",
         "position_noise", "gps_glitch", "leader_rtl")
DIRECTIONS = ("both", "from", "to")
LOCKSTEP_ONLY = ("bus_drop", "bus_latency", "position_noise")
FOREVER_S = float("inf")
JOURNAL = run_folder.FAULTS      # a run folder's record of what the faults did


@dataclass(frozen=True)
class Window:
    from_s: float = 0.0
    until_s: float = FOREVER_S

    def holds(self, t_s: float) -> bool:
        return self.from_s <= t_s < self.until_s


@dataclass(frozen=True)
class KillCompanion:
    sysid: int
    at_s: float
    kind: str = "kill_companion"


@dataclass(frozen=True)
class LoseVehicle:
    sysid: int
    at_s: float
    kind: str = "lose_vehicle"


@dataclass(frozen=True)
class LinkCut:
    sysid: int
    at_s: float
    duration_s: float
    kind: str = "link_cut"

    def holds(self, t_s: float) -> bool:
        return self.at_s <= t_s < self.at_s + self.duration_s


@dataclass(frozen=True)
class BusDrop:
    fraction: float
    sysid: int | None
    direction: str
    window: Window
    seed: int
    kind: str = "bus_drop"


@dataclass(frozen=True)
class BusLatency:
    mean_s: float
    jitter_s: float
    sysid: int | None
    direction: str
    window: Window
    seed: int
    kind: str = "bus_latency"


@dataclass(frozen=True)
class PositionNoise:
    sigma_m: float
    sysid: int | None
    window: Window
    seed: int
    kind: str = "position_noise"


@dataclass(frozen=True)
class GpsGlitch:
    sysid: int
    at_s: float
    duration_s: float
    offset_ned_m: tuple[float, float, float]
    kind: str = "gps_glitch"

    def holds(self, t_s: float) -> bool:
        return self.at_s <= t_s < self.at_s + self.duration_s


def on_link(fault, sender: int, receiver: int) -> bool:
    """Does a bus fault with (sysid, direction) touch the link sender -> receiver?"""
    if fault.sysid is None:
        return True
    if fault.direction == "from":
        return sender == fault.sysid
    if fault.direction == "to":
        return receiver == fault.sysid
    return fault.sysid in (sender, receiver)


@dataclass(frozen=True)
class LeaderRtl:
    at_s: float
    kind: str = "leader_rtl"


Fault = (KillCompanion | LoseVehicle | LinkCut | BusDrop | BusLatency | PositionNoise | GpsGlitch
         | LeaderRtl)


@dataclass(frozen=True)
class FaultPlan:
    faults: tuple = ()

    def __bool__(self) -> bool:
        return bool(self.faults)

    def of(self, *types) -> list:
        return [f for f in self.faults if isinstance(f, types)]

    @property
    def departures(self) -> list:
        """Vehicles that leave the formation for good (lost or companion killed), by time."""
        return sorted(self.of(KillCompanion, LoseVehicle), key=lambda f: f.at_s)

    def events(self) -> list[tuple[float, str]]:
        """(time, what) of each timed fault, for reports."""
        out = []
        for f in self.faults:
            if isinstance(f, (KillCompanion, LoseVehicle)):
                out.append((f.at_s, f"{f.kind} {f.sysid}"))
            elif isinstance(f, (LinkCut, GpsGlitch)):
                out.append((f.at_s, f"{f.kind} {f.sysid} for {f.duration_s:g} s"))
            elif isinstance(f, LeaderRtl):
                out.append((f.at_s, f.kind))
        return sorted(out)

    def check_mode(self, mode: str, where: str) -> None:
        """Refuse a fault the run mode cannot apply."""
        if mode == "distributed":
            bad = [f.kind for f in self.faults if f.kind in LOCKSTEP_ONLY]
            if bad:
                raise ConfigError(f"{where}: faults {', '.join(sorted(set(bad)))} are modelled "
                                  "in lockstep only (the bus and the plant are not "
                                  "interposed in a distributed run): use --lockstep, or "
                                  "for the bus a [radio] table (docs/scenarios.md)")


def _window(sec: Section) -> Window:
    w = Window(sec.number("from_s", 0.0, lo=0.0), sec.number("until_s", FOREVER_S, lo=0.0)
               if "until_s" in sec.table else FOREVER_S)
    if w.until_s <= w.from_s:
        raise ConfigError(f"{sec.where}.until_s = {w.until_s!r}: expected > from_s = {w.from_s!r}")
    return w


def _vehicle(sec: Section, sysids: tuple[int, ...]) -> int:
    s = sec.integer("sysid", lo=1, hi=254)
    if s not in sysids:
        raise ConfigError(f"{sec.where}.sysid = {s}: expected a vehicle of this scenario "
                          f"({', '.join(map(str, sysids))})")
    return s


def _optional_vehicle(sec: Section, sysids: tuple[int, ...]) -> int | None:
    """None when the fault names no vehicle (then it is on every one)."""
    return _vehicle(sec, sysids) if "sysid" in sec.table else None


def _seed(sec: Section) -> int:
    return sec.integer("seed", 0, lo=0, hi=2 ** 63 - 1)


def parse_fault(sec: Section, sysids: tuple[int, ...], main_leader: int) -> Fault:
    f: Fault
    if sec.table.get("kind") == "wind":
        raise ConfigError(f"{sec.where}.kind = 'wind': wind is the scenario's [environment] "
                          "(wind_speed_mps, wind_from_deg, turbulence; its seed [navigation] "
                          "seed), flown in both run modes: expected a fault kind, one of "
                          + ", ".join(KINDS))
    kind = sec.string("kind", choices=KINDS)
    if kind in ("kill_companion", "lose_vehicle"):
        s = _vehicle(sec, sysids)
        if s == main_leader:
            raise ConfigError(f"{sec.where}.sysid = {s}: the main leader; losing it needs a "
                              "promotion this system does not model (expected a follower)")
        f = (KillCompanion if kind == "kill_companion" else LoseVehicle)(s, sec.number("at_s", lo=0.0))
    elif kind == "leader_rtl":
        f = LeaderRtl(sec.number("at_s", lo=0.0))
    elif kind == "link_cut":
        f = LinkCut(_vehicle(sec, sysids), sec.number("at_s", lo=0.0),
                    sec.number("duration_s", positive=True))
    elif kind in ("bus_drop", "bus_latency"):
        on = _optional_vehicle(sec, sysids)
        direction = sec.string("direction", "both", choices=DIRECTIONS)
        if on is None and "direction" in sec.table:
            raise ConfigError(f"{sec.where}.direction = {direction!r}: needs a sysid "
                              "(without one the fault is on every link)")
        if kind == "bus_drop":
            f = BusDrop(sec.number("fraction", lo=0.0, hi=1.0), on, direction, _window(sec), _seed(sec))
        else:
            mean = sec.number("mean_ms", lo=0.0, hi=10_000.0)
            jitter = sec.number("jitter_ms", 0.0, lo=0.0)
            if jitter > mean:
                raise ConfigError(f"{sec.where}.jitter_ms = {jitter!r}: expected <= mean_ms = "
                                  f"{mean!r} (a state cannot arrive before it is sent)")
            f = BusLatency(mean / 1000.0, jitter / 1000.0, on, direction, _window(sec), _seed(sec))
    elif kind == "gps_glitch":
        offset = sec.vector("offset_m", 3)
        if max(abs(v) for v in offset) > 10_000.0:
            raise ConfigError(f"{sec.where}.offset_m = {offset!r}: expected components within "
                              "+-10 km")
        f = GpsGlitch(_vehicle(sec, sysids), sec.number("at_s", lo=0.0),
                      sec.number("duration_s", positive=True), (offset[0], offset[1], offset[2]))
    else:
        f = PositionNoise(sec.number("sigma_m", lo=0.0, hi=1000.0),
                          _optional_vehicle(sec, sysids), _window(sec), _seed(sec))
    sec.check_no_unknown()
    return f


def load_faults(raw, where: str, sysids, main_leader: int) -> FaultPlan:
    """The plan of a scenario's ``faults`` value (a list of tables, or absent)."""
    if raw is None:
        return FaultPlan()
    if not isinstance(raw, list):
        raise ConfigError(f"{where}: faults = {raw!r}: expected [[faults]] tables")
    sysids = tuple(sysids)
    faults = tuple(parse_fault(Section(t, f"{where}: faults[{i}]"), sysids, main_leader)
                   for i, t in enumerate(raw))
    gone: dict[int, str] = {}
    for f in faults:
        if isinstance(f, (KillCompanion, LoseVehicle)):
            if f.sysid in gone:
                raise ConfigError(f"{where}: faults: sysid {f.sysid} leaves twice "
                                  f"({gone[f.sysid]}, {f.kind}); expected once")
            gone[f.sysid] = f.kind
    if len([f for f in faults if isinstance(f, LeaderRtl)]) > 1:
        raise ConfigError(f"{where}: faults: more than one kind = \"leader_rtl\" table "
                          "(expected at most one: RTL is entered once)")
    return FaultPlan(faults)

