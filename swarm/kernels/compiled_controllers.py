"""Every vehicle's formation controller of a lockstep run decided at once, compiled.

The lockstep runner flies one FormationController per vehicle; with many vehicles the
Python per-vehicle calls (every controller keeping every peer's state, searching every
peer for neighbours, (1)-(23) on 3-vectors) are nearly all of a run's time. When every
controller holds the same peer states (one in-process bus that drops, delays and
reorders nothing, no faults), they can be decided together: ``CompiledControllers`` keeps the
one peer table they would all hold and decides every vehicle as its own
FormationController would, in one numba kernel that calls companion.law's functions
compiled (swarm.kernels.compiled_law): the law and the decision rules (freshness, dead
reckoning, the neighbour test, hold, the leader-weight blend) are the controller's own,
so the accelerations are the per-vehicle controllers' bit for bit
(tests/test_compiled_controllers.py).

What it handles is a list, ``HANDLED``: every GuidanceParams field either is one of
them or has the reason it is refused in ``REFUSED`` (tests/test_compiled_controllers.py checks
that every field is in one or the other, so a new field is never ignored silently).
"""
from __future__ import annotations

import dataclasses

import numpy as np
from numba import njit

from companion.controller import FormationController
from companion.guidance import GuidanceParams, gains_of
from swarm.kernels.compiled_law import law

# The GuidanceParams fields the kernel flies as the controller does, whatever their value.
HANDLED = ("f1_per_s2", "f2_per_s", "f3_mps2_per_rad", "f4_mps2_per_rad", "fs_per_s2", "d_n_m",
           "a_max_mps2", "a_min_mps2", "a_total_max_mps2", "v_leader_min_mps", "az_taper_m",
           "structure_ref_m", "leader_weight", "collision_accel_max_mps2",
           "collision_clock_error_s", "avoid_horizon_s",
           "path_preview_s")       # only read on the leader's path, which REFUSED refuses
# The fields whose non-default values it does not fly, and why (the controllers are then
# decided one by one): each keeps per-peer memory the one peer table has no place for.
REFUSED = {
    "slot_frame": lambda p: p.slot_frame != "leader_velocity" and
    f"slot_frame {p.slot_frame!r} (each follower's own tracks of its leaders)",
    "leader_feedforward": lambda p: p.leader_feedforward and
    "leader_feedforward (each follower's own filtered leader accelerations)",
    "d_n_sigmas": lambda p: p.d_n_sigmas > 0.0 and
    "d_n_sigmas > 0 (each pair's own collision radius)",
}
assert set(HANDLED) | set(REFUSED) == {f.name for f in dataclasses.fields(GuidanceParams)}


def unsupported(controllers: list[FormationController]) -> str | None:
    """Why these controllers cannot be decided together, compiled (None: they can)."""
    if not controllers:
        return "no vehicles"
    first = controllers[0]
    p = first.params
    if any(c.params != p for c in controllers):
        return "the vehicles' guidance parameters differ"
    if any(c.max_state_age_s != first.max_state_age_s for c in controllers):
        return "the vehicles' max_state_age_s differ"
    for why in REFUSED.values():
        if reason := why(p):
            return reason
    if sum(c.is_main_leader for c in controllers) != 1:
        return "not exactly one main leader"
    if any(c.is_main_leader and not hasattr(c.trajectory, "at") for c in controllers):
        return "the main leader is flown by its autopilot"
    return None


@njit(cache=True)
def _decide(rows, t, p, v, have, peer_t, peer_pos, peer_vel, peer_w, by_rank, chains, chain_len,
            slot_d_e, slot_az, slot_el, main, vl_pos, vl_vel, vl_acc, holding, hold_vel,
            hold_down, max_age, d_n, accel_max, clock_error, weight, gains, out):
    """Every row's acceleration into ``out`` (n, 3), as FormationController.update: leader
    choice up the chain, hold with no live leader, the main leader on its virtual
    leader, the leader-weight blend, (19)'s neighbours in their order of arrival, each
    with its radius grown by its state's age (law.collision_radius)."""
    m_rows = rows.shape[0]
    n = peer_t.shape[0]
    nbr_pos = np.empty((n, 3))
    nbr_vel = np.empty((n, 3))
    radii = np.empty(n)
    zero = (0.0, 0.0, 0.0)
    for q in range(m_rows):
        i = rows[q]
        tq = t[q]
        pos = (p[q, 0], p[q, 1], p[q, 2])
        vel = (v[q, 0], v[q, 1], v[q, 2])
        # (19)'s neighbours: every live peer whose dead-reckoned position is within its
        # radius, grown by the state's age, now or by the avoidance horizon (gains[17]).
        k = 0
        for j in by_rank:
            if not have[j] or j == i or not law.live(tq, peer_t[j], max_age):
                continue
            pj = (peer_pos[j, 0], peer_pos[j, 1], peer_pos[j, 2])
            vj = (peer_vel[j, 0], peer_vel[j, 1], peer_vel[j, 2])
            dr = law.dead_reckoned(tq, peer_t[j], pj, vj, peer_w[j], max_age)
            r = law.collision_radius(d_n, law.state_age(tq, peer_t[j], max_age), vj,
                                     accel_max, clock_error)
            if law.near_ahead(dr, vj, pos, vel, r, gains[17]):
                nbr_pos[k, 0], nbr_pos[k, 1], nbr_pos[k, 2] = dr
                nbr_vel[k, 0], nbr_vel[k, 1], nbr_vel[k, 2] = vj
                radii[k] = r
                k += 1
        if i == main:
            ref_pos = (vl_pos[0], vl_pos[1], vl_pos[2])
            ref_vel = (vl_vel[0], vl_vel[1], vl_vel[2])
            ff = (vl_acc[0], vl_acc[1], vl_acc[2])
            a = law.command(pos, vel, ref_pos, ref_vel, 0.0, 0.0, 0.0, ff, nbr_pos, nbr_vel,
                            radii, k, gains)[0]
        else:
            lead = -1                      # the first live vehicle up the chain
            depth = 0
            for d in range(chain_len[i]):
                a_id = chains[i, d]
                if have[a_id] and law.live(tq, peer_t[a_id], max_age):
                    lead, depth = a_id, d
                    break
            if lead < 0:
                if not holding[i]:
                    hold_vel[i, 0], hold_vel[i, 1], hold_vel[i, 2] = vel[0], vel[1], 0.0
                    hold_down[i] = pos[2]
                holding[i] = True
                ref_pos, ref_vel = law.hold_reference(
                    pos, (hold_vel[i, 0], hold_vel[i, 1], hold_vel[i, 2]), hold_down[i])
                a = law.command(pos, vel, ref_pos, ref_vel, 0.0, 0.0, 0.0, zero, nbr_pos,
                                nbr_vel, radii, k, gains)[0]
            else:
                holding[i] = False
                a = _follow(tq, pos, vel, lead, slot_d_e[i, depth], slot_az[i, depth],
                            slot_el[i, depth], peer_t, peer_pos, peer_vel, peer_w, max_age, nbr_pos,
                            nbr_vel, radii, k, gains)
                if weight > 0.0 and lead != main and have[main] and \
                        law.live(tq, peer_t[main], max_age):
                    top = chain_len[i] - 1
                    b = _follow(tq, pos, vel, main, slot_d_e[i, top], slot_az[i, top],
                                slot_el[i, top], peer_t, peer_pos, peer_vel, peer_w, max_age, nbr_pos,
                                nbr_vel, radii, k, gains)
                    a = law.blend(a, b, weight)
        a = law.finite_or_zero(a)
        out[i, 0], out[i, 1], out[i, 2] = a


@njit(cache=True)
def _follow(tq, pos, vel, lead, d_e, az_c, el_c, peer_t, peer_pos, peer_vel, peer_w, max_age,
            nbr_pos, nbr_vel, radii, k, gains):
    """The paper's law about a slot in the leader's velocity frame, the leader's state
    dead-reckoned to our time (FormationController._follow_slot)."""
    pl = (peer_pos[lead, 0], peer_pos[lead, 1], peer_pos[lead, 2])
    vl = (peer_vel[lead, 0], peer_vel[lead, 1], peer_vel[lead, 2])
    ref_pos = law.dead_reckoned(tq, peer_t[lead], pl, vl, peer_w[lead], max_age)
    return law.command(pos, vel, ref_pos, vl, d_e, az_c, el_c, (0.0, 0.0, 0.0), nbr_pos,
                       nbr_vel, radii, k, gains)[0]


class CompiledControllers:
    """The decisions of a fleet's FormationControllers that all hear every state at once.

    ``decide`` takes every vehicle's placed fix this tick (time UTC, position, velocity;
    ``has_fix`` False where its companion placed none) and, as the lockstep runner does,
    first shares the placed fixes as those vehicles' states, then decides every vehicle
    with a fix as its FormationController.update would on the states it then holds.
    Rows without a fix are zero. The controllers' own objects are read for their
    configuration (and the main leader's start_utc_s), never updated."""

    def __init__(self, controllers: list[FormationController]):
        why = unsupported(controllers)
        if why is not None:
            raise ValueError(f"cannot compile these controllers: {why}")
        self.controllers = controllers
        self.params = p = controllers[0].params
        self.max_age_s = controllers[0].max_state_age_s
        self.n = n = len(controllers)
        index = {c.sysid: i for i, c in enumerate(controllers)}
        self.main = next(i for i, c in enumerate(controllers) if c.is_main_leader)
        # Each one's chain up to the main leader and the slot composed to each ancestor,
        # from the graph as FormationController takes them.
        ups = [c.graph.chain(c.sysid)[1:] for c in controllers]
        depth = max([len(u) for u in ups] + [1])
        self._chains = np.zeros((n, depth), np.int64)
        self._chain_len = np.array([len(u) for u in ups], np.int64)
        self._slot_d_e, self._slot_az, self._slot_el = np.zeros((3, n, depth))
        for i, (c, up) in enumerate(zip(controllers, ups)):
            for d, a in enumerate(up):
                s = c.graph.slot_to(c.sysid, a)
                self._chains[i, d] = index[a]
                self._slot_d_e[i, d], self._slot_az[i, d], self._slot_el[i, d] = (
                    s.d_e_m, s.az_cmd_rad, s.el_cmd_rad)
        self._gains = gains_of(p)
        # The one peer table: each vehicle's last shared state (time, position, velocity,
        # turn rate).
        self.have = np.zeros(n, bool)
        self.t = np.zeros(n)
        self.pos = np.zeros((n, 3))
        self.vel = np.zeros((n, 3))
        self.w = np.zeros(n)
        # Order of first arrival: a controller's peers dict lists peers (and so sums
        # (19)'s neighbours) in that order.
        self.rank = np.full(n, n, dtype=np.int64)
        self._arrived = 0
        self._by_rank = np.arange(n)
        self._ranked = -1              # how many had arrived when _by_rank was sorted
        self.holding = np.zeros(n, bool)
        self.hold_vel = np.zeros((n, 3))
        self.hold_down = np.zeros(n)
        self._no_vl = np.zeros(3)

    def decide(self, has_fix: np.ndarray, time_utc_s: np.ndarray, pos: np.ndarray,
               vel: np.ndarray, shares: np.ndarray | None = None,
               turn_rate_rps: np.ndarray | None = None) -> np.ndarray:
        """(N, 3) accelerations, NED; as FormationController.update's, rows with a fix.
        ``shares``: the rows whose fix also goes out as their state this tick (the bus
        state rate, companion.interest.StateGate); by default every row with a fix."""
        self._share(has_fix if shares is None else shares & has_fix, time_utc_s, pos, vel,
                    turn_rate_rps)
        rows = has_fix.nonzero()[0]     # np.flatnonzero's value without its wrapper
        out = np.zeros((self.n, 3))
        if len(rows) == 0:
            return out
        if self._ranked != self._arrived:
            self._by_rank = np.argsort(self.rank, kind="stable")
            self._ranked = self._arrived
        vl_pos = vl_vel = vl_acc = self._no_vl
        if has_fix[self.main]:
            ctrl = self.controllers[self.main]
            t_main = float(time_utc_s[self.main])
            if ctrl.start_utc_s is None:
                ctrl.start_utc_s = t_main
            vl = ctrl.trajectory.at(t_main - ctrl.start_utc_s)
            vl_pos, vl_vel, vl_acc = (np.asarray(x, float) for x in
                                      (vl.pos_ned_m, vl.vel_ned_mps, vl.acc_ned_mps2))
        _decide(rows, time_utc_s[rows], pos[rows], vel[rows], self.have, self.t, self.pos,
                self.vel, self.w, self._by_rank, self._chains, self._chain_len,
                self._slot_d_e, self._slot_az, self._slot_el, self.main, vl_pos, vl_vel,
                vl_acc, self.holding, self.hold_vel, self.hold_down, self.max_age_s,
                self.params.d_n_m, self.params.collision_accel_max_mps2,
                self.params.collision_clock_error_s, self.params.leader_weight, self._gains, out)
        return out

    def _share(self, has_fix, time_utc_s, pos, vel, turn_rate_rps) -> None:
        if self._arrived < self.n:           # not every row has been heard yet
            for j in np.flatnonzero(has_fix & ~self.have):
                self.rank[j] = self._arrived
                self._arrived += 1
            self.have |= has_fix
        self.t[has_fix], self.pos[has_fix], self.vel[has_fix] = (
            time_utc_s[has_fix], pos[has_fix], vel[has_fix])
        if turn_rate_rps is not None:
            self.w[has_fix] = turn_rate_rps[has_fix]
