"""The lockstep runner's models of swarm.scenario.faults: the bus and the companions.

Pure and seeded: every random draw comes from a numpy Generator seeded by the fault's
``seed`` and its index in the plan, drawn in the runner's fixed order, so a scenario
gives the same run every time.

- ``InterestModel``: what the distributed bus does before any fault: a companion
  publishes its state at ``state_rate_hz`` (companion.interest.StateGate on its fixes'
  UTC), in the cell it is in, and receives a state only if its interest (its leader
  chain, the 3 x 3 cells around it: companion.interest) names the sender or the
  sender's cell, as Zenoh filters at the source; the same rule, on the same fixes, as
  companion.node, so lockstep and distributed runs see the same peers. Lockstep
  follows each vehicle's interest with the leader its controller chose last tick.
- ``BusModel.deliver(j, i, state, t)``: the hook swarm.run.lockstep calls for every ordered
  pair (sender j, receiver i) each tick, with the state j published now (None if it
  published nothing). ``t`` is the run's simulated time; the states it carries are
  stamped with simulated UTC, LOCKSTEP_EPOCH + the time of the fix they were made from,
  so a state delayed here arrives as old, by the receiver's UTC clock, as it was held.
  Drops first (each bus_drop fault on the link draws once), then the
  latency of every bus_latency fault on the link (mean + jitter * U(-1, 1)) puts the
  state in that link's queue, ordered by arrival time; what has arrived by t comes out,
  oldest arrival first. A state is thus delivered on the first tick at or after its
  arrival (20 ms resolution at 50 Hz), and two states can swap order; the controller
  refuses the older one by its sequence number (counted as states_stale).
- ``CompanionModel``: which companions run at t. kill_companion: from at_s the
  controller neither publishes nor commands, and every other controller sees its
  liveliness DELETE at at_s (a killed process's token goes within ms, docs/references.md).
  lose_vehicle: the same, but the token lapses one liveliness lease later (a node that
  went silent is noticed at its lease). link_cut: for the cut, the companion gets no own
  fix, so it neither runs guidance nor publishes, and no setpoint reaches the vehicle;
  it still hears the bus. When the link returns it asks for OFFBOARD once
  OFFBOARD_MIN_SETPOINTS setpoints have gone out, then every OFFBOARD_RETRY_S while the
  vehicle is not in OFFBOARD (companion.node's rule).
- The vehicle side is sitl.vehicle_logic.VehicleControl itself, as in the real SITL: no
  setpoint for longer than the setpoint timeout (0.5 s) and it falls back to HOLD
  (wings level, altitude and airspeed captured); OFFBOARD is granted only with a live
  setpoint stream.

The wind is not here: it is the scenario's ``[environment]``, the SITL's own model
(sitl.field), stepped by the runner as formation-sitl steps it.
"""
from __future__ import annotations

import heapq
import math
from collections import Counter
from dataclasses import replace

import numpy as np

from companion.interest import StateGate
from messages.bus import VehicleState
from swarm.scenario.faults import (
    BusDrop,
    BusLatency,
    FaultPlan,
    KillCompanion,
    LinkCut,
    LoseVehicle,
    PositionNoise,
    on_link,
)

OFFBOARD_MIN_SETPOINTS = 5    # companion.node: setpoints out before asking for OFFBOARD
OFFBOARD_RETRY_S = 1.0        # companion.node: ask again this often while refused


def _rng(fault_index: int, seed: int) -> np.random.Generator:
    return np.random.default_rng([seed, fault_index])


class InterestModel:
    def __init__(self, companion, sysids: list[int], controllers, tick_s: float):
        """companion: the scenario's companion.scenario.CompanionScenario; tick_s: the
        guidance period (the fixes' interval)."""
        self.interests = [companion.interest(s) for s in sysids]
        self.gates = [StateGate(companion.settings.state_rate_hz, tick_s) for _ in sysids]
        self.controllers = controllers
        self.counters: Counter[str] = Counter()

    def publishes(self, i: int, fix) -> bool:
        """Companion i's own fix: its interest follows it; True if a state goes out."""
        self.interests[i].update(fix.pos_ned_m, self.controllers[i].leader_sysid)
        return self.state_due(i, fix)

    def state_due(self, i: int, fix) -> bool:
        """The state rate alone (companion.interest.StateGate): True if a state goes out."""
        return self.gates[i].due(fix.time_utc_s)

    def wants(self, i: int, j: int) -> bool:
        """Receiver i is subscribed to what sender j publishes now."""
        if self.interests[i].wants(self.controllers[j].sysid, self.interests[j].cell):
            self.counters["delivered"] += 1
            return True
        self.counters["filtered"] += 1
        return False


class BusModel:
    def __init__(self, plan: FaultPlan, sysids: list[int]):
        self.sysids = list(sysids)
        idx = {id(f): k for k, f in enumerate(plan.faults)}
        self.drops = [(f, _rng(idx[id(f)], f.seed)) for f in plan.of(BusDrop)]
        self.latency = [(f, _rng(idx[id(f)], f.seed)) for f in plan.of(BusLatency)]
        self._queues: dict[tuple[int, int], list] = {}
        self._last_seq: dict[tuple[int, int], int] = {}
        self._n = 0
        self.counters: Counter[str] = Counter()

    def deliver(self, j: int, i: int, state: VehicleState | None, t: float) -> list[VehicleState]:
        sj, si = self.sysids[j], self.sysids[i]
        q = self._queues.setdefault((j, i), [])
        if state is not None:
            self.counters["sent"] += 1
            dropped = False
            for f, rng in self.drops:
                if f.window.holds(t) and on_link(f, sj, si) and rng.random() < f.fraction:
                    dropped = True
            if dropped:
                self.counters["dropped"] += 1
            else:
                delay = 0.0
                for f, rng in self.latency:
                    if f.window.holds(t) and on_link(f, sj, si):
                        delay += f.mean_s + f.jitter_s * (2.0 * rng.random() - 1.0)
                self._n += 1
                heapq.heappush(q, (t + delay, self._n, state))
        out = []
        while q and q[0][0] <= t + 1e-9:
            st = heapq.heappop(q)[2]
            last = self._last_seq.get((j, i), 0)
            if st.seq < last:
                self.counters["reordered"] += 1
            self._last_seq[(j, i)] = max(last, st.seq)
            self.counters["delivered"] += 1
            out.append(st)
        return out


class CompanionModel:
    def __init__(self, plan: FaultPlan, sysids: list[int], lease_s: float):
        self.sysids = list(sysids)
        self.gone_at = {f.sysid: f.at_s for f in plan.of(KillCompanion, LoseVehicle)}
        self.cuts = plan.of(LinkCut)
        self.token_events = sorted(
            (f.at_s + (lease_s if isinstance(f, LoseVehicle) else 0.0), f.sysid)
            for f in plan.of(KillCompanion, LoseVehicle))
        self._next_event = 0
        idx = {id(f): k for k, f in enumerate(plan.faults)}
        self.noise = [(f, _rng(idx[id(f)], f.seed)) for f in plan.of(PositionNoise)]
        self.since_up = [OFFBOARD_MIN_SETPOINTS] * len(sysids)
        self.last_ask_s = [-math.inf] * len(sysids)
        self.counters: Counter[str] = Counter()

    def alive(self, i: int, t: float) -> bool:
        """The companion process runs (hears the bus)."""
        at = self.gone_at.get(self.sysids[i])
        return at is None or t < at

    def link_up(self, i: int, t: float) -> bool:
        return not any(c.sysid == self.sysids[i] and c.holds(t) for c in self.cuts)

    def running(self, i: int, t: float) -> bool:
        """It has its own fix: it runs guidance, publishes and commands."""
        return self.alive(i, t) and self.link_up(i, t)

    def tokens_lost(self, t: float) -> list[int]:
        """sysids whose liveliness token the others see vanish by t (once each)."""
        out = []
        while (self._next_event < len(self.token_events)
               and self.token_events[self._next_event][0] <= t + 1e-9):
            out.append(self.token_events[self._next_event][1])
            self._next_event += 1
        return out

    def publish(self, i: int, state: VehicleState, t: float) -> VehicleState:
        """The state as shared: position noise added by each noise fault on this sender."""
        noisy = None
        for f, rng in self.noise:
            if f.window.holds(t) and (f.sysid is None or f.sysid == state.sysid):
                d = rng.normal(0.0, f.sigma_m, 3)
                noisy = (state.pos_ned_m if noisy is None else noisy) + d
        if noisy is None:
            return state
        self.counters["noisy_states"] += 1
        return replace(state, pos_ned_m=noisy)

    def setpoint_sent(self, i: int, vc, t: float) -> None:
        """After a setpoint reached vehicle i: ask for OFFBOARD (GUIDED) as the companion
        would."""
        self.since_up[i] += 1
        if (not vc.in_companion_mode and self.since_up[i] >= OFFBOARD_MIN_SETPOINTS
                and t - self.last_ask_s[i] >= OFFBOARD_RETRY_S - 1e-9):
            self.last_ask_s[i] = t
            self.counters["offboard_requests"] += 1
            vc.enter_companion_mode(t)

    def link_lost(self, i: int) -> None:
        self.since_up[i] = 0
        self.last_ask_s[i] = -math.inf

