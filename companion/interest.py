"""Which states a companion takes from the bus, and in which cell it publishes its own.

Pure: positions and parameters in, cells and sysids out. The companion's bus node
declares the Zenoh subscribers and keys this module names (messages.bus: cells, state
keys), and the lockstep runner applies the same rule to its in-process bus, so both
modes see the same peers.

A companion needs two kinds of peer state:

1. Its leader chain, by sysid in whatever cell they are: the leader it follows and the
   next LINK_SPARES vehicles up the chain, the ones it re-links to at once when its
   leader is lost (companion.controller walks the chain to the first live one), plus
   the main leader when ``leader_weight`` blends its reference in. Vehicles before the
   current leader in the chain (lost ones) stay in the set, so a leader that comes back
   is seen and re-taken; a dead one costs nothing, it publishes nothing. Holding (no
   live leader) takes the whole chain. None of this grows with the swarm while the
   chain is whole: at most 1 + LINK_SPARES (+ 1) streams.
2. The vehicles that can come near it, for collision avoidance (19): it acts on
   neighbours closer than d_N (companion.guidance), so a peer must have been seen
   before it can get within d_N. Two aircraft at ``speed_max_mps`` close at twice that.
   Between a peer coming into view and its first state being used pass at most one
   state period T = 1 / state_rate_hz (the peer publishes), one bus crossing (the state
   travels) and, when it is we who moved, one more crossing (our new subscription
   reaches the peer's session before Zenoh routes its states to us), each bounded by
   BUS_LATENCY_S. So every peer nearer than

       R = d_N + 2 v_max (T + 2 BUS_LATENCY_S)

   must be in view. With the paper's d_N = 5 m, v_max = 37 m/s (below) and the
   default 25 Hz states: R = 5 + 74 * (0.04 + 0.1) = 15.36 m.

Cells. The shared NED frame (messages.frames) is cut into horizontal squares of side
L; a vehicle publishes in its cell and listens to the 3 x 3 block around its own.
Heights are ignored, which only errs on the safe side (a horizontal distance is never
more than the distance). Both cells change with hysteresis h: a vehicle keeps its
cell until it is more than h outside it, so one flying along a border does not flap
between keys. Then a vehicle is always within h of its cell, and a peer whose cell is
outside our block is, along at least one axis, at least (2L - h) - (L + h) = L - 2h away
from us. So the block shows every peer within L - 2h, and choosing

    L = ceil(R / (1 - 2 HYSTERESIS_FRACTION)),   h = HYSTERESIS_FRACTION * L

(whole metres) makes L - 2h >= R. For the numbers above: L = ceil(15.36 / 0.8) = 20 m,
h = 2 m, in view at least to 16 m. A block is 3L = 60 m across, so in a V of 10 m
spacing a vehicle hears about a dozen peers however long the arms are.

speed_max_mps, the fastest any vehicle of the swarm flies ([companion] speed_max_mps):
its default, 37 m/s, is the paper MAV's level speed at full thrust, where thrust equals
the zero-lift drag, T_max = 1/2 rho V^2 S C_D_p with the airframe file's 3.2 N, 0.089 m^2
and C_D_p 0.043 at sea level: V = sqrt(2 * 3.2 / (1.225 * 0.089 * 0.043)) = 36.9 m/s.

BUS_LATENCY_S bounds one crossing of the bus as the companion sees it: the network
(about a millisecond on loopback and Ethernet, tens on a radio mesh), then the wait in
the ring until the loop next drains it (one guidance tick, 20 ms at 50 Hz).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from companion.graph import FormationGraph
from messages.bus import Cell

BUS_LATENCY_S = 0.05
HYSTERESIS_FRACTION = 0.1
LINK_SPARES = 2


def interest_radius_m(d_n_m: float, speed_max_mps: float, state_rate_hz: float,
                      latency_s: float = BUS_LATENCY_S) -> float:
    """R: every peer nearer than this must be in view (module docstring)."""
    return d_n_m + 2.0 * speed_max_mps * (1.0 / state_rate_hz + 2.0 * latency_s)


@dataclass(frozen=True)
class CellGeometry:
    cell_m: float
    hysteresis_m: float

    @classmethod
    def for_radius(cls, radius_m: float) -> "CellGeometry":
        cell = float(math.ceil(radius_m / (1.0 - 2.0 * HYSTERESIS_FRACTION)))
        return cls(cell, HYSTERESIS_FRACTION * cell)

    @property
    def in_view_m(self) -> float:
        """Every peer nearer than this is published in a cell of our block."""
        return self.cell_m - 2.0 * self.hysteresis_m

    def cell_of(self, pos_ned_m) -> Cell:
        return (math.floor(pos_ned_m[0] / self.cell_m), math.floor(pos_ned_m[1] / self.cell_m))

    def holds(self, cell: Cell, pos_ned_m) -> bool:
        """pos is within the hysteresis band around cell."""
        lo_n, lo_e = cell[0] * self.cell_m - self.hysteresis_m, cell[1] * self.cell_m - self.hysteresis_m
        span = self.cell_m + 2.0 * self.hysteresis_m
        return 0.0 <= pos_ned_m[0] - lo_n < span and 0.0 <= pos_ned_m[1] - lo_e < span


def block(cell: Cell) -> frozenset[Cell]:
    """The 3 x 3 cells around and including cell."""
    n, e = cell
    return frozenset((n + dn, e + de) for dn in (-1, 0, 1) for de in (-1, 0, 1))


class CellTracker:
    """A vehicle's cell, with hysteresis: kept until the vehicle is more than h outside."""

    def __init__(self, geometry: CellGeometry):
        self.geometry = geometry
        self.cell: Cell | None = None
        self.changes = 0

    def update(self, pos_ned_m) -> bool:
        """Move with the vehicle; True if the cell changed (the first placement too)."""
        if self.cell is not None and self.geometry.holds(self.cell, pos_ned_m):
            return False
        self.cell = self.geometry.cell_of(pos_ned_m)
        self.changes += 1
        return True


def chain_interest(chain: tuple[int, ...], leader: int | None, spares: int = LINK_SPARES,
                   also: tuple[int, ...] = ()) -> frozenset[int]:
    """The vehicles of the leader chain to take states from (module docstring, 1).

    chain: the vehicles up the chain in order (graph.chain(sysid)[1:]); leader: the one
    followed now, None when holding (then the whole chain)."""
    if leader is None or leader not in chain:
        return frozenset(chain) | frozenset(also)
    end = chain.index(leader) + 1 + spares
    return frozenset(chain[:end]) | frozenset(also)


class StateGate:
    """Whether a fix's state goes out: the first fix in each 1/rate_hz slot of UTC, the
    slots' edges half a fix interval (tick_s) early, so a fix stamped a little early
    (jitter, ms stamps) still opens its slot. At rate_hz = 1/tick_s every fix goes, at a
    fifth of it every fifth, at 10 Hz from 25 Hz fixes every second or third: 10 a
    second on average, whatever the ratio."""

    def __init__(self, rate_hz: float, tick_s: float):
        self.rate_hz = rate_hz
        self._lead_s = 0.5 * tick_s
        self._slot: int | None = None

    def due(self, time_utc_s: float) -> bool:
        slot = math.floor((time_utc_s + self._lead_s) * self.rate_hz)
        if slot == self._slot:
            return False
        self._slot = slot
        return True


@dataclass
class Interest:
    """One vehicle's interest, followed as it flies: ``update`` on every own fix; then
    ``cell`` is where its state goes, ``sysids`` and ``cells`` what it listens to."""
    geometry: CellGeometry
    chain: tuple[int, ...]
    also: tuple[int, ...] = ()
    sysids: frozenset[int] = frozenset()
    cells: frozenset[Cell] = frozenset()
    tracker: CellTracker = field(init=False)
    _leader: int | None = field(init=False, repr=False)

    def __post_init__(self):
        self.tracker = CellTracker(self.geometry)
        self._leader = self.chain[0] if self.chain else None
        self.sysids = chain_interest(self.chain, self._leader, also=self.also)

    @classmethod
    def for_vehicle(cls, graph: FormationGraph, sysid: int, d_n_m: float, speed_max_mps: float,
                    state_rate_hz: float, leader_weight: float = 0.0) -> "Interest":
        chain = graph.chain(sysid)[1:]
        main = graph.main_leader
        also = (main,) if leader_weight > 0.0 and chain and main != sysid else ()
        radius = interest_radius_m(d_n_m, speed_max_mps, state_rate_hz)
        return cls(CellGeometry.for_radius(radius), chain, also)

    @property
    def cell(self) -> Cell | None:
        return self.tracker.cell

    def update(self, pos_ned_m, leader: int | None) -> None:
        if self.tracker.update(pos_ned_m):
            assert self.tracker.cell is not None
            self.cells = block(self.tracker.cell)
        if leader != self._leader:     # on every fix: a new set only when it changes
            self._leader = leader
            self.sysids = chain_interest(self.chain, leader, also=self.also)

    def wants(self, sysid: int, cell: Cell | None) -> bool:
        """A state of sysid published in cell reaches us."""
        return sysid in self.sysids or cell in self.cells
