"""Every vehicle's formation controller decided at once, as numpy arrays over vehicles.

The lockstep runner flies one FormationController per vehicle; with 101 vehicles the
Python per-vehicle calls (every controller keeping every peer's state, every controller
searching every peer for neighbours, (1)-(23) on 3-vectors) are nearly all of a run's
time. When every controller holds the same peer states (one in-process bus that drops,
delays and reorders nothing, no faults), they can be decided together: ``FormationBatch``
keeps the one peer table they would all hold and decides every vehicle as its own
FormationController would; ``guidance_commands`` is ``companion.guidance.guidance_command``
over rows. tests/test_batch.py checks both against the per-vehicle objects to 1e-9.

What it covers, ``unsupported`` says (else None): the paper's slot frame (8) with or
without ``structure_ref_m``, acceleration output; not the leader's-path slots, the
leader feedforward or the leader-weight blend of a front-mode chain, whose per-peer
memory (tracks, filtered accelerations) the per-vehicle controller keeps. The results
equal the per-vehicle ones up to float reassociation (numpy's norms, atan2 and 3x3
products are not math's), a few 1e-16 relative.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.controller import FormationController
from companion.guidance import GuidanceParams

_EPS_M = 1e-9       # as companion.guidance


def unsupported(controllers: list[FormationController]) -> str | None:
    """Why these controllers cannot be decided as one batch (None: they can)."""
    if not controllers:
        return "no vehicles"
    first = controllers[0]
    p = first.params
    if any(c.params != p for c in controllers):
        return "the vehicles' guidance parameters differ"
    if any(c.max_state_age_s != first.max_state_age_s for c in controllers):
        return "the vehicles' max_state_age_s differ"
    if p.slot_frame != "leader_velocity":
        return f"slot_frame {p.slot_frame!r}"
    if p.leader_feedforward:
        return "leader_feedforward"
    if p.d_n_sigmas > 0.0:
        return "d_n_sigmas > 0 (each pair's own collision radius)"
    if sum(c.is_main_leader for c in controllers) != 1:
        return "not exactly one main leader"
    # The blend is the controller's own only where a follower's leader is not the main
    # leader (FormationController.update): in leader mode it never happens.
    main = next(c.sysid for c in controllers if c.is_main_leader)
    if p.leader_weight > 0.0 and any(c.graph.chain(c.sysid)[1:2] not in ((), (main,))
                                     for c in controllers):
        return "leader_weight > 0 in front mode"
    if any(c.is_main_leader and not hasattr(c.trajectory, "at") for c in controllers):
        return "the main leader is flown by its autopilot"
    return None


def _norm(a: np.ndarray) -> np.ndarray:
    """|row| of an (N, 3) array."""
    return np.sqrt(np.einsum("ij,ij->i", a, a))


def _saturate(a: np.ndarray, a_max, a_min=0.0) -> np.ndarray:
    """(22)-(23) over rows, as guidance.saturate: direction kept, |a| clamped to a_max,
    zero at or below the dead band a_min."""
    m = _norm(a)
    scale = np.where(m > a_max, a_max / np.where(m > 0.0, m, 1.0), 1.0)
    return np.where((m <= a_min)[:, None], 0.0, a * scale[:, None])


def velocity_frames(vel: np.ndarray) -> np.ndarray:
    """[T]^{vL L} of (8) for each row's leader velocity: (N, 3, 3)."""
    u, v, w = vel[:, 0], vel[:, 1], vel[:, 2]
    chi, gamma = np.arctan2(v, u), np.arctan2(-w, np.hypot(u, v))          # (6), (7)
    cc, sc, cg, sg = np.cos(chi), np.sin(chi), np.cos(gamma), np.sin(gamma)
    T = np.empty((len(u), 3, 3))
    T[:, 0, 0], T[:, 0, 1], T[:, 0, 2] = cg * cc, cg * sc, -sg
    T[:, 1, 0], T[:, 1, 1], T[:, 1, 2] = -sc, cc, 0.0
    T[:, 2, 0], T[:, 2, 1], T[:, 2, 2] = sg * cc, sg * sc, cg
    return T


def _wrap_pi(a: np.ndarray) -> np.ndarray:
    """Angles in (-pi, pi], as guidance.wrap_pi."""
    r = np.remainder(a + math.pi, 2 * math.pi) - math.pi
    r = np.where(np.abs(a) <= math.pi, a, r)      # exact where no wrap is needed
    return np.where(r <= -math.pi, math.pi, r)


@dataclass(frozen=True)
class BatchGuidance:
    """guidance.GuidanceOutput over rows: the command of (21) (N, 3) and |s_LF|, Az, El."""
    a_ned_mps2: np.ndarray
    dist_m: np.ndarray
    az_rad: np.ndarray
    el_rad: np.ndarray


def guidance_commands(pos: np.ndarray, vel: np.ndarray, ref_pos: np.ndarray, ref_vel: np.ndarray,
                      d_e_m: np.ndarray, az_cmd_rad: np.ndarray, el_cmd_rad: np.ndarray,
                      params: GuidanceParams, a_ff: np.ndarray | None = None,
                      nbr_row: np.ndarray | None = None, nbr_pos: np.ndarray | None = None,
                      nbr_vel: np.ndarray | None = None) -> BatchGuidance:
    """companion.guidance.guidance_command for N vehicles at once: row i of the result is
    guidance_command(pos[i], vel[i], ref_pos[i], ref_vel[i], Slot(d_e_m[i], az_cmd_rad[i],
    el_cmd_rad[i]), params, its neighbours, a_ff[i]).

    Neighbours come as M pairs: row nbr_row[m] has a neighbour at nbr_pos[m] moving at
    nbr_vel[m]; each row's pairs in the order its per-vehicle call lists them (the sum
    (19) is taken in that order)."""
    p = params
    n = pos.shape[0]
    s = ref_pos - pos                                                           # (2)
    r = _norm(s)
    # (1): f1 (|s| - d_e) s/|s|, the |s| s/|s| part without the division; none at |s| = 0.
    a1 = p.f1_per_s2 * s
    spring = d_e_m > 0.0
    safe_r = np.where(r < _EPS_M, 1.0, r)
    a1 = np.where(spring[:, None], a1 - (p.f1_per_s2 * d_e_m)[:, None] * s / safe_r[:, None], a1)
    a1 = np.where((spring & (r < _EPS_M))[:, None], 0.0, a1)
    a2 = p.f2_per_s * (ref_vel - vel)                                           # (3)-(4)
    # (13)-(18), signed to reduce the errors (guidance's module docstring).
    T = velocity_frames(ref_vel)                                                # (5)-(8)
    s_vl = np.einsum("nij,nj->ni", T, s)                                        # (9)-(10)
    x, y, z = s_vl[:, 0], s_vl[:, 1], s_vl[:, 2]
    h = np.hypot(x, y)                                                          # (14)
    az, el = np.arctan2(y, x), np.arctan2(-z, h)                                # (11)-(12)
    k = d_e_m / p.structure_ref_m if p.structure_ref_m > 0.0 else np.ones(n)
    safe_h = np.where(h > _EPS_M, h, 1.0)
    e_az = np.empty((n, 3))
    e_az[:, 0], e_az[:, 1], e_az[:, 2] = y, -x, 0.0
    e_az /= safe_h[:, None]                                                     # (15)
    fade = np.minimum(1.0, h / p.az_taper_m)
    g_az = np.where(h > _EPS_M, fade * k * p.f3_mps2_per_rad * _wrap_pi(az_cmd_rad - az), 0.0)
    a_vl = g_az[:, None] * e_az
    fade_el = np.minimum(1.0, _norm(s_vl) / p.az_taper_m)
    a_vl[:, 2] += fade_el * k * p.f4_mps2_per_rad * (el_cmd_rad - el)          # (16)
    a3 = np.einsum("nji,nj->ni", T, a_vl)                                       # (17)-(18)
    a3 = np.where(((d_e_m <= 0.0) | (_norm(ref_vel) < p.v_leader_min_mps))[:, None], 0.0, a3)
    a4 = np.zeros((n, 3))                                                       # (19)-(20)
    if nbr_row is not None and len(nbr_row) and p.fs_per_s2 != 0.0:
        own = pos[nbr_row]
        sn = nbr_pos - own
        rn = _norm(sn)
        near = rn < p.d_n_m
        apart = rn > _EPS_M
        dv = nbr_vel - vel[nbr_row]
        nv = _norm(dv)
        # Coincident: pushed apart along the relative velocity (or not at all).
        dirn = np.where(apart[:, None], sn / np.where(apart, rn, 1.0)[:, None],
                        np.where((nv > _EPS_M)[:, None], dv / np.where(nv > _EPS_M, nv, 1.0)[:, None],
                                 0.0))
        mag = np.where(apart, rn - p.d_n_m, -p.d_n_m)
        terms = np.where(near[:, None], (p.fs_per_s2 * mag)[:, None] * dirn, 0.0)
        np.add.at(a4, nbr_row, terms)      # unbuffered, in pair order: (19)'s sum per row
    lo, hi = p.a_min_mps2, p.a_max_mps2
    total = (_saturate(a1, hi[0], lo[0]) + _saturate(a2, hi[1], lo[1])
             + _saturate(a3, hi[2], lo[2]) + _saturate(a4, hi[3], lo[3]))
    if a_ff is not None:
        total = total + a_ff
    total = _saturate(total, p.a_total_max_mps2)                                # (21)
    return BatchGuidance(total, _norm(s_vl), az, el)


class FormationBatch:
    """The decisions of a fleet's FormationControllers that all hear every state at once.

    ``decide`` takes every vehicle's placed fix this tick (time UTC, position, velocity;
    ``has_fix`` False where its companion placed none) and, as the lockstep runner does,
    first shares every placed fix as that vehicle's state, then decides every vehicle
    with a fix as its FormationController.update would on the states it then holds:
    leader choice up the chain (``live``: fresher than max_state_age_s), hold with no
    live leader, the main leader on its virtual leader, neighbours dead-reckoned to each
    follower's own time. Rows without a fix are zero. The controllers' own objects are
    read for their configuration (and the main leader's start_utc_s), never updated."""

    def __init__(self, controllers: list[FormationController]):
        why = unsupported(controllers)
        if why is not None:
            raise ValueError(f"cannot batch these controllers: {why}")
        self.controllers = controllers
        self.params = controllers[0].params
        self.max_age_s = controllers[0].max_state_age_s
        self.n = n = len(controllers)
        index = {c.sysid: i for i, c in enumerate(controllers)}
        self.main = next(i for i, c in enumerate(controllers) if c.is_main_leader)
        # Each one's chain up to the main leader and the slot composed to each ancestor,
        # from the graph as FormationController takes them.
        ups = [c.graph.chain(c.sysid)[1:] for c in controllers]
        self.chains = [[index[a] for a in up] for up in ups]
        self.slots = [[c.graph.slot_to(c.sysid, a) for a in up] for c, up in zip(controllers, ups)]
        self.leader = np.array([ch[0] if ch else i for i, ch in enumerate(self.chains)])
        first = [s[0] if s else None for s in self.slots]
        self.d_e = np.array([0.0 if s is None else s.d_e_m for s in first])
        self.az_c = np.array([0.0 if s is None else s.az_cmd_rad for s in first])
        self.el_c = np.array([0.0 if s is None else s.el_cmd_rad for s in first])
        # The one peer table: each vehicle's last shared state (time, position, velocity).
        self.have = np.zeros(n, bool)
        self.t = np.zeros(n)
        self.pos = np.zeros((n, 3))
        self.vel = np.zeros((n, 3))
        # Order of first arrival: a controller's peers dict lists peers (and so sums
        # (19)'s neighbours) in that order.
        self.rank = np.full(n, n, dtype=int)
        self._arrived = 0
        self.holding = np.zeros(n, bool)
        self.hold_vel = np.zeros((n, 3))
        self.hold_down = np.zeros(n)

    def decide(self, has_fix: np.ndarray, time_utc_s: np.ndarray, pos: np.ndarray,
               vel: np.ndarray, shares: np.ndarray | None = None) -> np.ndarray:
        """(N, 3) accelerations, NED; as FormationController.update's, rows with a fix.
        ``shares``: the rows whose fix also goes out as their state this tick (the bus
        state rate, companion.interest.StateGate); by default every row with a fix."""
        self._share(has_fix if shares is None else shares & has_fix, time_utc_s, pos, vel)
        rows = np.flatnonzero(has_fix)
        out = np.zeros((self.n, 3))
        if len(rows) == 0:
            return out
        t, p, v = time_utc_s[rows], pos[rows], vel[rows]
        # Dead-reckoned both ways, as controller._extrapolated: a state newer than our fix
        # is taken back to our time.
        # np.clip's value without its Python wrapper, which cost ten times the two ufuncs
        # on arrays this small.
        age = np.minimum(np.maximum(t[:, None] - self.t[None, :], -self.max_age_s),
                         self.max_age_s)                                          # (rows, n)
        live = self.have[None, :] & (np.abs(t[:, None] - self.t[None, :]) <= self.max_age_s)
        live[np.arange(len(rows)), rows] = False          # a controller ignores its own state
        ref_pos, ref_vel, d_e, az_c, el_c, ff = self._references(rows, t, p, v, age, live)
        nbr = self._neighbours(rows, t, p, age, live)
        g = guidance_commands(p, v, ref_pos, ref_vel, d_e, az_c, el_c, self.params, ff, *nbr)
        a = g.a_ned_mps2
        a[~np.all(np.isfinite(a), axis=1)] = 0.0          # controller._finite
        out[rows] = a
        return out

    def _share(self, has_fix, time_utc_s, pos, vel) -> None:
        if self._arrived < self.n:           # not every row has been heard yet
            for j in np.flatnonzero(has_fix & ~self.have):
                self.rank[j] = self._arrived
                self._arrived += 1
            self.have |= has_fix
        self.t[has_fix], self.pos[has_fix], self.vel[has_fix] = (
            time_utc_s[has_fix], pos[has_fix], vel[has_fix])

    def _references(self, rows, t, p, v, age, live):
        """Each row's reference: its live leader at the composed slot (dead-reckoned to
        its own time), its hold point, or the main leader's virtual leader."""
        m = len(rows)
        k = np.arange(m)
        leader = self.leader[rows].copy()
        d_e, az_c, el_c = self.d_e[rows].copy(), self.az_c[rows].copy(), self.el_c[rows].copy()
        found = live[k, leader]
        is_main = rows == self.main
        hold = np.zeros(m, bool)
        for q in np.flatnonzero(~found & ~is_main):      # the direct leader is not live: walk up
            i = rows[q]
            for depth, a in enumerate(self.chains[i][1:], 1):
                if live[q, a]:
                    leader[q], found[q] = a, True
                    s = self.slots[i][depth]
                    d_e[q], az_c[q], el_c[q] = s.d_e_m, s.az_cmd_rad, s.el_cmd_rad
                    break
            else:
                hold[q] = True
        ref_pos = self.pos[leader] + self.vel[leader] * age[k, leader][:, None]
        ref_vel = self.vel[leader].copy()
        ff = np.zeros((m, 3))
        # Hold: a virtual leader at our own horizontal position and the altitude we had,
        # with the horizontal velocity we had (controller._hold_decision).
        if hold.any():
            start = hold & ~self.holding[rows]
            self.hold_vel[rows[start]] = np.column_stack([v[start][:, :2], np.zeros(start.sum())])
            self.hold_down[rows[start]] = p[start][:, 2]
        self.holding[rows] = hold
        if hold.any():
            hr = rows[hold]
            ref_pos[hold] = np.column_stack([p[hold][:, :2], self.hold_down[hr]])
            ref_vel[hold] = self.hold_vel[hr]
            d_e[hold] = az_c[hold] = el_c[hold] = 0.0
        if is_main.any():
            m0 = int(np.flatnonzero(is_main)[0])
            ctrl = self.controllers[self.main]
            if ctrl.start_utc_s is None:
                ctrl.start_utc_s = float(t[m0])
            vl = ctrl.trajectory.at(float(t[m0]) - ctrl.start_utc_s)
            ref_pos[m0], ref_vel[m0], ff[m0] = vl.pos_ned_m, vl.vel_ned_mps, vl.acc_ned_mps2
            d_e[m0] = az_c[m0] = el_c[m0] = 0.0
        return ref_pos, ref_vel, d_e, az_c, el_c, ff

    def _neighbours(self, rows, t, p, age, live):
        """(19)'s pairs: every live peer whose dead-reckoned position is closer than d_N,
        each row's in its peers' order of arrival. The distance test is math.dist's, as
        the per-vehicle controller's, on the pairs a cheap screen cannot rule out."""
        d_n = self.params.d_n_m
        # The screen: every peer dead-reckoned to the first row's time (age[0]), each
        # other row's time differing by at most dt (the ages clip 1-Lipschitz, so a peer
        # moves at most |v| dt more); squared distances by |a|^2 + |b|^2 - 2 a.b about
        # the rows' centroid (an (n, n) product, not (n, n, 3) differences: a fifth of
        # the cost), and a slack far above their rounding (1e-12 of the squares, 1 mm).
        q = self.pos + self.vel * age[0][:, None]
        centre = p.mean(axis=0)
        pa, pb = p - centre, q - centre
        na, nb = np.einsum("ij,ij->i", pa, pa), np.einsum("ij,ij->i", pb, pb)
        d2 = na[:, None] + nb[None, :] - 2.0 * (pa @ pb.T)
        slack = float(np.abs(self.vel).sum(axis=1).max() * np.abs(t - t[0]).max())
        reach = d_n + 1e-3 + slack
        near = live & (d2 < reach * reach + 1e-12 * (na[:, None] + nb[None, :]))
        qs, js = np.nonzero(near)
        if len(qs) == 0:
            return None, None, None
        dr = self.pos[js] + self.vel[js] * age[qs, js][:, None]                 # _extrapolated
        keep = [m for m, (a, b) in enumerate(zip(dr.tolist(), p[qs].tolist()))
                if math.dist(a, b) < d_n]
        if not keep:
            return None, None, None
        qs, js, dr = qs[keep], js[keep], dr[keep]
        order = np.lexsort((self.rank[js], qs))
        return qs[order], dr[order], self.vel[js[order]]
