"""companion.batch's decisions compiled: FormationBatch.decide as one numba kernel.

companion.batch decides every vehicle of a lockstep run at once in numpy; on five
vehicles each of its hundred-odd array operations costs more in numpy's per-call
overhead than in arithmetic, and the decisions were half of a paper_v5 run's time. Here
the same operations run in the same order in numba, element by element: the C
library's atan2, sin, cos, hypot and sqrt, which are what numpy's ufuncs call for
float64 on machines without AVX-512 (numpy's einsum over three elements and np.add.at
add in the orders _dot3 and _dot3_strided write out; no fast-math, no fused
multiply-add), so a decision is
bit for bit companion.batch's where numpy's functions are the C library's
(tests/test_decide_rows.py checks both, and says which holds on the machine).

Two things stay in Python: the main leader's virtual leader (its trajectory object),
worked out before the kernel, and the one comparison the kernel cannot make as the
per-vehicle controller makes it, math.dist(a, b) < d_N (CPython's own correctly
rounded norm): the kernel's distance is within a few units in the last place of it,
so a pair whose distance lies within NEAR_D_N_REL of d_N is decided by
companion.batch itself, for that tick (it has never happened in a bundled scenario).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from companion.batch import FormationBatch

_EPS_M = 1e-9                 # as companion.guidance
# Far above the kernel's distance error (a few 1e-16 relative), far below any margin
# that matters (1e-12 of 5 m is 5 pm).
NEAR_D_N_REL = 1e-12
BOUNDARY = 1                  # the kernel's status: a pair at d_N, decide in numpy


@njit(cache=True)
def _dot3(a0, a1, a2, b0, b1, b2):
    """numpy's einsum over three contiguous elements ("ij,ij->i", "nij,nj->ni"): two
    lanes from zero, the first taking products 0 and 2, then the lanes' sum into a zero
    output (so never -0.0)."""
    lane0 = 0.0 + a0 * b0
    lane0 = lane0 + a2 * b2
    lane1 = 0.0 + a1 * b1
    return (lane0 + lane1) + 0.0


@njit(cache=True)
def _dot3_strided(a0, a1, a2, b0, b1, b2):
    """numpy's einsum over three strided elements ("nji,nj->ni"): in index order."""
    acc = 0.0 + a0 * b0
    acc = acc + a1 * b1
    acc = acc + a2 * b2
    return acc + 0.0


@njit(cache=True)
def _wrap_pi(a):
    """companion.batch._wrap_pi (np.remainder is Python's float %)."""
    if abs(a) <= math.pi:
        r = a
    else:
        r = (a + math.pi) % (2 * math.pi) - math.pi
    return math.pi if r <= -math.pi else r


@njit(cache=True)
def _min1(q):
    """np.minimum(1.0, q), NaN kept."""
    return q if (q < 1.0 or q != q) else 1.0


@njit(cache=True)
def _saturate(a, a_max, a_min, out):
    """companion.batch._saturate of one row into ``out``."""
    m = math.sqrt(_dot3(a[0], a[1], a[2], a[0], a[1], a[2]))
    scale = (a_max / (m if m > 0.0 else 1.0)) if m > a_max else 1.0
    for c in range(3):
        out[c] = 0.0 if m <= a_min else a[c] * scale


@njit(cache=True)
def _guidance_row(pos, vel, ref_pos, ref_vel, d_e, az_c, el_c, ff, pair_pos, pair_vel, n_pairs,
                  f1, f2, f3, f4, fs, d_n, a_max, a_min, a_total_max, v_leader_min, az_taper,
                  structure_ref, out):
    """companion.batch.guidance_commands' row: (1)-(23) for one vehicle into ``out``."""
    s = ref_pos - pos                                                           # (2)
    r = math.sqrt(_dot3(s[0], s[1], s[2], s[0], s[1], s[2]))
    a1 = np.empty(3)
    safe_r = 1.0 if r < _EPS_M else r
    for c in range(3):
        a1[c] = f1 * s[c]
        if d_e > 0.0:
            a1[c] = a1[c] - (f1 * d_e) * s[c] / safe_r
            if r < _EPS_M:
                a1[c] = 0.0
    a2 = np.empty(3)
    for c in range(3):
        a2[c] = f2 * (ref_vel[c] - vel[c])                                      # (3)-(4)
    u, v, w = ref_vel[0], ref_vel[1], ref_vel[2]                                # (5)-(8)
    chi, gamma = math.atan2(v, u), math.atan2(-w, math.hypot(u, v))
    cc, sc, cg, sg = math.cos(chi), math.sin(chi), math.cos(gamma), math.sin(gamma)
    T = np.empty((3, 3))
    T[0, 0], T[0, 1], T[0, 2] = cg * cc, cg * sc, -sg
    T[1, 0], T[1, 1], T[1, 2] = -sc, cc, 0.0
    T[2, 0], T[2, 1], T[2, 2] = sg * cc, sg * sc, cg
    x = _dot3(T[0, 0], T[0, 1], T[0, 2], s[0], s[1], s[2])                     # (9)-(10)
    y = _dot3(T[1, 0], T[1, 1], T[1, 2], s[0], s[1], s[2])
    z = _dot3(T[2, 0], T[2, 1], T[2, 2], s[0], s[1], s[2])
    h = math.hypot(x, y)                                                        # (14)
    az, el = math.atan2(y, x), math.atan2(-z, h)                                # (11)-(12)
    k = d_e / structure_ref if structure_ref > 0.0 else 1.0
    safe_h = h if h > _EPS_M else 1.0
    e0, e1, e2 = y / safe_h, -x / safe_h, 0.0 / safe_h                          # (15)
    fade = _min1(h / az_taper)
    g_az = fade * k * f3 * _wrap_pi(az_c - az) if h > _EPS_M else 0.0
    v0, v1, v2 = g_az * e0, g_az * e1, g_az * e2
    fade_el = _min1(math.sqrt(_dot3(x, y, z, x, y, z)) / az_taper)
    v2 += fade_el * k * f4 * (el_c - el)                                        # (16)
    a3 = np.empty(3)
    for c in range(3):                                                          # (17)-(18)
        a3[c] = _dot3_strided(T[0, c], T[1, c], T[2, c], v0, v1, v2)
    speed = math.sqrt(_dot3(u, v, w, u, v, w))
    if d_e <= 0.0 or speed < v_leader_min:
        a3[:] = 0.0
    a4 = np.zeros(3)                                                            # (19)-(20)
    if fs != 0.0:
        for m in range(n_pairs):
            sn = pair_pos[m] - pos
            rn = math.sqrt(_dot3(sn[0], sn[1], sn[2], sn[0], sn[1], sn[2]))
            dv = pair_vel[m] - vel
            nv = math.sqrt(_dot3(dv[0], dv[1], dv[2], dv[0], dv[1], dv[2]))
            apart = rn > _EPS_M
            mag = rn - d_n if apart else -d_n
            for c in range(3):
                if apart:
                    dirn = sn[c] / rn
                elif nv > _EPS_M:
                    dirn = dv[c] / nv
                else:
                    dirn = 0.0
                a4[c] = a4[c] + ((fs * mag) * dirn if rn < d_n else 0.0)
    total = np.empty(3)
    part = np.empty(3)
    _saturate(a1, a_max[0], a_min[0], total)
    _saturate(a2, a_max[1], a_min[1], part)
    total += part
    _saturate(a3, a_max[2], a_min[2], part)
    total += part
    _saturate(a4, a_max[3], a_min[3], part)
    total += part
    total += ff
    _saturate(total, a_total_max, 0.0, out)                                     # (21)
    if not (np.isfinite(out[0]) and np.isfinite(out[1]) and np.isfinite(out[2])):
        out[:] = 0.0                                                            # controller._finite


@njit(cache=True)
def _decide(rows, t, p, v, have, peer_t, peer_pos, peer_vel, by_rank, leader0, chains, chain_len,
            slot_d_e, slot_az, slot_el, main, vl_pos, vl_vel, vl_acc, holding, hold_vel,
            hold_down, max_age, f1, f2, f3, f4, fs, d_n, a_max, a_min, a_total_max,
            v_leader_min, az_taper, structure_ref, out):
    """FormationBatch.decide after its _share: every row's acceleration into ``out``
    (n, 3). Returns BOUNDARY, having changed nothing, where a pair lies at d_N."""
    m_rows = rows.shape[0]
    n = peer_t.shape[0]
    age = np.empty((m_rows, n))
    live = np.zeros((m_rows, n), np.bool_)
    for q in range(m_rows):
        for j in range(n):
            dt = t[q] - peer_t[j]
            # np.clip's order, NaN kept
            age[q, j] = -max_age if dt < -max_age else (max_age if dt > max_age else dt)
            live[q, j] = have[j] and abs(dt) <= max_age and j != rows[q]
    # (19)'s pairs first (nothing is changed before the BOUNDARY return): each row's
    # live peers closer than d_N, dead-reckoned to its time, in order of arrival.
    pair_pos = np.empty((m_rows * n, 3))
    pair_vel = np.empty((m_rows * n, 3))
    first = np.zeros(m_rows + 1, np.int64)
    n_pairs = 0
    lo, hi = d_n * (1.0 - NEAR_D_N_REL), d_n * (1.0 + NEAR_D_N_REL)
    for q in range(m_rows):
        first[q] = n_pairs
        for j in by_rank:
            if not live[q, j]:
                continue
            dr = peer_pos[j] + peer_vel[j] * age[q, j]
            d = math.sqrt((dr[0] - p[q, 0]) ** 2 + (dr[1] - p[q, 1]) ** 2 + (dr[2] - p[q, 2]) ** 2)
            if d >= hi:
                continue
            if d > lo:
                return BOUNDARY
            pair_pos[n_pairs] = dr
            pair_vel[n_pairs] = peer_vel[j]
            n_pairs += 1
    first[m_rows] = n_pairs
    ref_pos, ref_vel, ff = np.empty(3), np.empty(3), np.zeros(3)
    for q in range(m_rows):
        i = rows[q]
        d_e, az_c, el_c = slot_d_e[i, 0], slot_az[i, 0], slot_el[i, 0]
        lead = leader0[i]
        hold = False
        ff[:] = 0.0
        if i != main and not live[q, lead]:          # the direct leader is not live: walk up
            hold = True
            for depth in range(1, chain_len[i]):
                a = chains[i, depth]
                if live[q, a]:
                    lead, hold = a, False
                    d_e, az_c, el_c = slot_d_e[i, depth], slot_az[i, depth], slot_el[i, depth]
                    break
        for c in range(3):
            ref_pos[c] = peer_pos[lead, c] + peer_vel[lead, c] * age[q, lead]
            ref_vel[c] = peer_vel[lead, c]
        # Hold: a virtual leader at our own horizontal position and the altitude we had,
        # with the horizontal velocity we had (controller._hold_decision).
        if hold and not holding[i]:
            hold_vel[i, 0], hold_vel[i, 1], hold_vel[i, 2] = v[q, 0], v[q, 1], 0.0
            hold_down[i] = p[q, 2]
        holding[i] = hold
        if hold:
            ref_pos[0], ref_pos[1], ref_pos[2] = p[q, 0], p[q, 1], hold_down[i]
            ref_vel[:] = hold_vel[i]
            d_e = az_c = el_c = 0.0
        if i == main:
            ref_pos[:], ref_vel[:], ff[:] = vl_pos, vl_vel, vl_acc
            d_e = az_c = el_c = 0.0
        _guidance_row(p[q], v[q], ref_pos, ref_vel, d_e, az_c, el_c, ff,
                      pair_pos[first[q]:first[q + 1]], pair_vel[first[q]:first[q + 1]],
                      first[q + 1] - first[q], f1, f2, f3, f4, fs, d_n, a_max, a_min,
                      a_total_max, v_leader_min, az_taper, structure_ref, out[i])
    return 0


class CompiledBatch(FormationBatch):
    """FormationBatch whose decide runs _decide (companion.batch's decide otherwise: a
    pair at d_N)."""

    def __init__(self, controllers):
        super().__init__(controllers)
        n = self.n
        depth = max([len(c) for c in self.chains] + [1])
        self._chains = np.zeros((n, depth), np.int64)
        self._chain_len = np.array([len(c) for c in self.chains], np.int64)
        # Each one's slot to each ancestor up its chain (FormationBatch.slots), as arrays.
        self._slot_d_e, self._slot_az, self._slot_el = np.zeros((3, n, depth))
        for i, (chain, slots) in enumerate(zip(self.chains, self.slots)):
            self._chains[i, :len(chain)] = chain
            for d, s in enumerate(slots):
                self._slot_d_e[i, d], self._slot_az[i, d], self._slot_el[i, d] = (
                    s.d_e_m, s.az_cmd_rad, s.el_cmd_rad)
        p = self.params
        self._gains = (p.f1_per_s2, p.f2_per_s, p.f3_mps2_per_rad, p.f4_mps2_per_rad, p.fs_per_s2,
                       p.d_n_m, np.array(p.a_max_mps2, float), np.array(p.a_min_mps2, float),
                       p.a_total_max_mps2, p.v_leader_min_mps, p.az_taper_m, p.structure_ref_m)
        self._by_rank = np.arange(n)
        self._ranked = -1              # how many had arrived when _by_rank was sorted
        self._no_vl = np.zeros(3)
        self.fallbacks = 0             # ticks decided by companion.batch (a pair at d_N)

    def decide(self, has_fix, time_utc_s, pos, vel, shares=None):
        self._share(has_fix if shares is None else shares & has_fix, time_utc_s, pos, vel)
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
        status = _decide(rows, time_utc_s[rows], pos[rows], vel[rows], self.have, self.t,
                         self.pos, self.vel, self._by_rank, self.leader, self._chains,
                         self._chain_len, self._slot_d_e, self._slot_az, self._slot_el,
                         self.main, vl_pos, vl_vel, vl_acc,
                         self.holding, self.hold_vel, self.hold_down, self.max_age_s,
                         *self._gains, out)
        if status == BOUNDARY:
            self.fallbacks += 1
            return super().decide(has_fix, time_utc_s, pos, vel, shares)
        return out
