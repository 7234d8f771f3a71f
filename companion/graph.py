"""The formation graph (paper section 2.1): who follows whom, at which slot.

Each vehicle names its leader, or none for the main leader (input degree zero), and
followers give their slot: d_e, Az_c, El_c of s_LF = s_leader - s_self in the leader's
velocity frame (conventions in companion.guidance: az_cmd_deg > 0 puts the follower on
its leader's LEFT, el_cmd_deg > 0 below it).

TOML this module reads (the scenario file; other tables belong to other readers)
-------------------------------------------------------------------------------
    [swarm]
    id = "paper"                # bus key chunk, messages.bus

    [formation]
    mode = "front"              # "front" (default): fly the leaders named below;
                                # "leader": every follower follows the main leader,
                                #   at the slot composed along its named chain
    d_e_m = 10.0                # default equilibrium distance for followers

    [guidance]                  # gains and bounds: companion.guidance.GuidanceParams
    f1_per_s2 = 0.16

    [[vehicles]]
    sysid = 1                   # MAVLink sysid, 1..254, unique
    name = "B1"                 # unique, defaults to "B<sysid>"
    # leader omitted (or 0): the main leader
    pos_ned_m = [0.0, 100.0, -100.0]    # initial conditions, read by the scenario runner
    vel_body_mps = [15.0, 0.0, 0.0]

    [[vehicles]]
    sysid = 2
    name = "B2"
    leader = 1                  # sysid of its leader
    d_e_m = 10.0                # optional: [formation].d_e_m otherwise
    az_cmd_deg = 20.0           # [-180, 180]
    el_cmd_deg = 0.0            # [-90, 90], default 0
    pos_ned_m = [-20.0, 95.0, -90.0]
    vel_body_mps = [16.0, 0.0, 0.0]

Refused with a ConfigError naming the vehicle: duplicate sysid or name, unknown leader,
self-leader, zero or several main leaders, cycles, slot keys on the main leader, a
follower without d_e. ``load_graph`` reads only its own keys of each [[vehicles]] entry
(it cannot know the runner's), so the scenario loader calls ``check_no_unknown`` on the
same Sections (``vehicle_sections``) after reading the rest.

Failover helpers: ``chain`` (self up to the main leader), ``slot_to`` (the composed slot
relative to any vehicle up the chain) and ``after_loss`` (children of a lost vehicle
re-attach to its leader). Composition adds the slot vectors in the leader-velocity frame:
    s_{LL,F} = s_{L,F} + s_{LL,L}     (offset to new = self-to-lost + lost-to-its-leader)
which is exact when the leaders share one velocity frame (steady straight flight) and an
approximation in a turn.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from companion.guidance import Slot, slot_from_vector, slot_vector
from messages.config import ConfigError, Section

MODES = ("front", "leader")
_SLOT_KEYS = ("d_e_m", "az_cmd_deg", "el_cmd_deg")


@dataclass(frozen=True)
class VehicleNode:
    sysid: int
    name: str
    leader: int | None          # None: the main leader
    slot: Slot | None           # None for the main leader


@dataclass(frozen=True)
class FormationGraph:
    nodes: tuple[VehicleNode, ...]   # in config order

    def __post_init__(self):
        _validate(self.nodes)

    # ------------------------------------------------------------------ queries
    def node(self, sysid: int) -> VehicleNode:
        for n in self.nodes:
            if n.sysid == sysid:
                return n
        raise KeyError(f"no vehicle with sysid {sysid}")

    @property
    def main_leader(self) -> int:
        return next(n.sysid for n in self.nodes if n.leader is None)

    @property
    def sysids(self) -> tuple[int, ...]:
        return tuple(n.sysid for n in self.nodes)

    def leader_of(self, sysid: int) -> int | None:
        return self.node(sysid).leader

    def followers_of(self, sysid: int) -> tuple[int, ...]:
        return tuple(n.sysid for n in self.nodes if n.leader == sysid)

    def chain(self, sysid: int) -> tuple[int, ...]:
        """sysid, its leader, its leader's leader, ... up to the main leader."""
        out = [sysid]
        while (lead := self.node(out[-1]).leader) is not None:
            out.append(lead)
        return tuple(out)

    def slot_to(self, sysid: int, ancestor: int) -> Slot:
        """sysid's slot relative to a vehicle up its chain, composing slot vectors."""
        chain = self.chain(sysid)
        if ancestor not in chain[1:]:
            raise ValueError(f"{ancestor} is not up the leader chain of {sysid} {chain}")
        total = np.zeros(3)
        for k in chain[:chain.index(ancestor)]:
            slot = self.node(k).slot
            assert slot is not None          # every vehicle below an ancestor is a follower
            total = total + slot_vector(slot)
        return slot_from_vector(total)

    def after_loss(self, lost: int) -> "FormationGraph":
        """The graph without `lost`: its followers re-attach to its leader at the composed
        slot. Losing the main leader is a promotion decision this module does not take."""
        lost_node = self.node(lost)
        if lost_node.leader is None:
            raise ValueError(f"{lost_node.name} is the main leader: no leader to re-attach to")
        nodes = []
        for n in self.nodes:
            if n.sysid == lost:
                continue
            if n.leader == lost:
                n = replace(n, leader=lost_node.leader, slot=self.slot_to(n.sysid, lost_node.leader))
            nodes.append(n)
        return FormationGraph(tuple(nodes))

    def in_leader_mode(self) -> "FormationGraph":
        """Every follower follows the main leader directly, at its composed slot."""
        main = self.main_leader
        return FormationGraph(tuple(
            n if n.leader in (None, main) else replace(n, leader=main, slot=self.slot_to(n.sysid, main))
            for n in self.nodes))


def _validate(nodes: tuple[VehicleNode, ...]) -> None:
    if not nodes:
        raise ConfigError("vehicles: at least one vehicle is needed")
    by_id: dict[int, VehicleNode] = {}
    names: set[str] = set()
    for n in nodes:
        if n.sysid in by_id:
            raise ConfigError(f"vehicle {n.name}: sysid {n.sysid} used twice")
        if n.name in names:
            raise ConfigError(f"vehicle {n.name}: name used twice")
        by_id[n.sysid] = n
        names.add(n.name)
    mains = [n.name for n in nodes if n.leader is None]
    if len(mains) > 1:
        raise ConfigError(f"vehicles {', '.join(mains)}: several main leaders (no leader); "
                          "exactly one vehicle may omit leader")
    for n in nodes:
        if n.leader == n.sysid:
            raise ConfigError(f"vehicle {n.name}: leader = {n.leader} is itself")
        if n.leader is not None and n.leader not in by_id:
            raise ConfigError(f"vehicle {n.name}: leader = {n.leader} is not a vehicle of this scenario")
        if (n.leader is None) != (n.slot is None):
            raise ConfigError(f"vehicle {n.name}: a slot is needed exactly when there is a leader")
    for n in nodes:  # walk each chain; a revisit is a cycle
        seen = [n.sysid]
        while (lead := by_id[seen[-1]].leader) is not None:
            if lead in seen:
                cyc = " -> ".join(by_id[k].name for k in seen[seen.index(lead):] + [lead])
                why = "no main leader (every vehicle names a leader): " if not mains else ""
                raise ConfigError(f"vehicle {n.name}: {why}leader cycle {cyc}")
            seen.append(lead)


# ------------------------------------------------------------------------ config

def vehicle_sections(doc: dict[str, Any], where: str = "scenario") -> list[Section]:
    """One Section per [[vehicles]] entry, where names it as vehicles[i]."""
    raw = doc.get("vehicles")
    if not isinstance(raw, list) or not raw:
        raise ConfigError(f"{where}: expected at least one [[vehicles]] table")
    return [Section(v, f"{where}: vehicles[{i}]") for i, v in enumerate(raw)]


def parse_vehicle(sec: Section, default_d_e_m: float | None = None) -> VehicleNode:
    """The graph keys of one [[vehicles]] entry (see the module docstring)."""
    sysid = sec.integer("sysid", lo=1, hi=254)
    name = sec.string("name", f"B{sysid}")
    leader = sec.integer("leader", 0, lo=0, hi=254)
    label = f"{sec.where} ({name})"
    if leader == 0:
        given = [k for k in _SLOT_KEYS if k in sec.table]
        if given:
            raise ConfigError(f"{label}: {', '.join(given)} given but the vehicle has no leader "
                              "(it is the main leader and flies the trajectory)")
        return VehicleNode(sysid, name, None, None)
    if "d_e_m" not in sec.table and default_d_e_m is None:
        raise ConfigError(f"{label}.d_e_m: missing (required for a follower, or set [formation].d_e_m)")
    d_e = sec.number("d_e_m", default_d_e_m, positive=True)
    az = sec.number("az_cmd_deg", 0.0, lo=-180.0, hi=180.0)
    el = sec.number("el_cmd_deg", 0.0, lo=-90.0, hi=90.0)
    return VehicleNode(sysid, name, leader, Slot(d_e, math.radians(az), math.radians(el)))


def load_graph(doc: dict[str, Any], where: str = "scenario") -> FormationGraph:
    """The graph of a scenario document (a dict from messages.config.load_toml)."""
    form = Section(doc.get("formation", {}), f"{where}: formation")
    mode = form.string("mode", "front", choices=MODES)
    d_e_default = form.number("d_e_m", positive=True) if "d_e_m" in form.table else None
    form.check_no_unknown()
    nodes = [parse_vehicle(sec, d_e_default) for sec in vehicle_sections(doc, where)]
    try:
        graph = FormationGraph(tuple(nodes))
    except ConfigError as e:
        raise ConfigError(f"{where}: {e}") from None
    return graph.in_leader_mode() if mode == "leader" else graph


def check_separation(graph: FormationGraph, d_n_m: float, where: str = "scenario") -> None:
    """Refuse a formation whose slots put two vehicles closer than d_N (docs/design.md: then
    collision avoidance (19) fights structure forming). Slots are composed to the main
    leader, i.e. assumed in one velocity frame (steady straight flight)."""
    main = graph.main_leader
    pos = {main: np.zeros(3)}
    for n in graph.nodes:
        if n.sysid != main:
            pos[n.sysid] = -slot_vector(graph.slot_to(n.sysid, main))  # s_F - s_main
    ids = list(pos)
    for i, a in enumerate(ids):
        for b in ids[i + 1:]:
            d = float(np.linalg.norm(pos[a] - pos[b]))
            if d <= d_n_m:
                na, nb = graph.node(a).name, graph.node(b).name
                raise ConfigError(f"{where}: vehicles {na} and {nb} are {d:.2f} m apart in the formation, "
                                  f"not more than guidance.d_n_m = {d_n_m} m")
