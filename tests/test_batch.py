"""companion.batch: every controller decided at once equals each FormationController.

The per-vehicle objects are the reference (tests/test_controller.py and
tests/test_guidance.py check them against the paper's equations by hand); the batch
must give their accelerations to 1e-9 m/s^2 on hand-made and random states, and a
lockstep run must log the same values whichever path it takes.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from batch_support import DOC, LEADER_DOC, random_flight
from batch_support import controllers as _controllers
from numpy.testing import assert_allclose
from repo_support import REPO

from companion.batch import FormationBatch, guidance_commands, unsupported
from companion.guidance import PAPER, GuidanceParams, Slot, guidance_command
from messages.bus import VehicleState

DEG = math.pi / 180
NORTH_15 = np.array([15.0, 0.0, 0.0])


def _rows(cases, params):
    """guidance_commands over the cases, and guidance_command on each."""
    cols = list(zip(*cases))
    pos, vel, rp, rv = (np.array(c, float) for c in cols[:4])
    slots, ff, nbrs = cols[4], np.array(cols[5], float), cols[6]
    nbr_row = [i for i, nb in enumerate(nbrs) for _ in nb]
    batch = guidance_commands(pos, vel, rp, rv, np.array([s.d_e_m for s in slots]),
                              np.array([s.az_cmd_rad for s in slots]),
                              np.array([s.el_cmd_rad for s in slots]), params, ff,
                              np.array(nbr_row, int),
                              np.array([p for nb in nbrs for p, _ in nb], float).reshape(-1, 3),
                              np.array([v for nb in nbrs for _, v in nb], float).reshape(-1, 3))
    one = [guidance_command(np.array(c[0], float), np.array(c[1], float), np.array(c[2], float),
                            np.array(c[3], float), c[4], params,
                            np.array([p for p, _ in c[6]], float).reshape(-1, 3),
                            np.array([v for _, v in c[6]], float).reshape(-1, 3),
                            a_ff_ned_mps2=np.array(c[5], float)) for c in cases]
    return batch, one


def test_a_follower_three_metres_behind_its_slot_is_pulled_forward_by_f1_times_3():
    # Leader north at 15 m/s; slot 10 m straight behind (Az_c = 0): the follower 13 m
    # behind at the leader's velocity. (1): f1 (13 - 10) = 0.16 * 3 = 0.48 m/s^2 along
    # s_LF (north); (3): no velocity error; (13): Az = El = 0 = the commands.
    b, _ = _rows([([-13.0, 0, -100], NORTH_15, [0.0, 0, -100], NORTH_15, Slot(10.0), [0, 0, 0], [])],
                 PAPER)
    assert_allclose(b.a_ned_mps2[0], [0.48, 0.0, 0.0], atol=1e-12)
    assert_allclose([b.dist_m[0], b.az_rad[0], b.el_rad[0]], [13.0, 0.0, 0.0], atol=1e-12)


def test_rows_equal_guidance_command_on_hand_made_and_degenerate_states():
    p = replace(PAPER, structure_ref_m=10.0)
    slot = Slot(10.0, 20 * DEG, 5 * DEG)
    cases = [
        # in the paper's V, off the slot, climbing leader
        ([-20, 95, -90], [16, 0, 0], [0, 100, -100], [15, 0, -1], slot, [0, 0, 0], []),
        # on the leader (|s| = 0 with d_e > 0: no distance push)
        ([0, 0, -100], NORTH_15, [0, 0, -100], NORTH_15, slot, [0, 0, 0], []),
        # leader too slow for its velocity frame: no structure term
        ([-10, 0, -100], [14, 1, 0], [0, 0, -100], [0.5, 0, 0], slot, [0, 0, 0], []),
        # leader straight above: Az faded out
        ([0, 0, -90], NORTH_15, [0, 0, -100], NORTH_15, slot, [0, 0, 0], []),
        # the main leader on its virtual leader, with a feedforward, far off: saturated
        ([-50, 30, -80], [10, 5, 2], [0, 0, -100], NORTH_15, Slot(0.0), [0.2, -0.4, 0], []),
        # two neighbours, one coincident (pushed along the relative velocity)
        ([-10, -3, -100], NORTH_15, [0, 0, -100], NORTH_15, slot, [0, 0, 0],
         [([-11, -4, -100], [15, 0.5, 0]), ([-10, -3, -100], [15, -1, 0])]),
        # azimuth error beyond 180 deg wraps
        ([10, -1, -100], NORTH_15, [0, 0, -100], NORTH_15, Slot(10.0, 170 * DEG), [0, 0, 0], []),
    ]
    batch, one = _rows(cases, p)
    for i, o in enumerate(one):
        assert_allclose(batch.a_ned_mps2[i], o.a_ned_mps2, atol=1e-9, rtol=0)
        assert_allclose([batch.dist_m[i], batch.az_rad[i], batch.el_rad[i]],
                        [o.dist_m, o.az_rad, o.el_rad], atol=1e-9, rtol=0)


def test_rows_equal_guidance_command_on_random_states():
    rng = np.random.default_rng(12)
    for params in (PAPER, replace(PAPER, structure_ref_m=10.0, a_min_mps2=(0.1, 0, 0.1, 0))):
        cases = []
        for _ in range(300):
            nb = [(rng.normal(0, 4, 3).tolist(), rng.normal(15, 3, 3).tolist())
                  for _ in range(rng.integers(0, 3))]
            own = rng.normal(0, 3, 3)
            nb = [((own + np.array(q)).tolist(), v) for q, v in nb]
            slot = Slot(float(rng.choice([0.0, 10.0, 25.0])), float(rng.uniform(-np.pi, np.pi)),
                        float(rng.uniform(-0.5, 0.5)))
            cases.append((own.tolist(), rng.normal(15, 3, 3).tolist(),
                           rng.normal(0, 30, 3).tolist(), rng.normal(12, 6, 3).tolist(), slot,
                           rng.normal(0, 0.5, 3).tolist(), nb))
        batch, one = _rows(cases, params)
        for i, o in enumerate(one):
            assert_allclose(batch.a_ned_mps2[i], o.a_ned_mps2, atol=1e-9, rtol=0)
            assert_allclose([batch.dist_m[i], batch.az_rad[i], batch.el_rad[i]],
                            [o.dist_m, o.az_rad, o.el_rad], atol=1e-9, rtol=0)


@pytest.mark.parametrize("params, doc", [(replace(PAPER, structure_ref_m=10.0), DOC),
                                         (GuidanceParams(), LEADER_DOC)],
                         ids=["front mode, scaled gains", "leader mode, the defaults"])
def test_batch_decides_as_every_per_vehicle_controller_over_many_ticks(params, doc):
    """Random flights with missing fixes, a late vehicle, a leader whose fixes stop (its
    followers walk up the chain, then hold), and vehicles close enough to push apart."""
    ones, batch = _controllers(params, doc), FormationBatch(_controllers(params, doc))
    n = len(ones)
    for k, (has, times, pos, vel) in enumerate(random_flight()):
        states = [VehicleState(c.sysid, k + 1, times[i], tuple(pos[i]), tuple(vel[i]), 0, 0, 0)
                  for i, c in enumerate(ones)]
        for i, c in enumerate(ones):
            for j in range(n):
                if has[j] and j != i:
                    c.on_state(states[j])
        want = [c.update(times[i], pos[i], vel[i]).accel_ned_mps2 if has[i] else np.zeros(3)
                for i, c in enumerate(ones)]
        got = batch.decide(has, times, pos, vel)
        assert_allclose(got, np.array(want), atol=1e-9, rtol=0, err_msg=f"tick {k}")


def test_what_the_batch_does_not_cover_is_said():
    assert unsupported(_controllers(PAPER)) is None
    assert "slot_frame" in unsupported(_controllers(replace(PAPER, slot_frame="leader_path")))
    assert "feedforward" in unsupported(_controllers(replace(PAPER, leader_feedforward=True)))
    assert "leader_weight" in unsupported(_controllers(replace(PAPER, leader_weight=0.5)))
    assert unsupported(_controllers(GuidanceParams(), LEADER_DOC)) is None


def test_lockstep_paths_log_the_same_values(tmp_path):
    """paper_v5 in leader mode, batched and one by one: every logged field equal (floats
    to 1e-9: the batch's numpy norms and atan2 round differently from math's)."""
    from pymavlink.dialects.v20 import common as mav

    from swarm import scenario as scenario_mod
    from swarm.lockstep import _Lockstep, run_lockstep
    from swarm.logs import frames

    sc = scenario_mod.load(REPO / "configs" / "paper_v5_leader_mode.toml")
    for batched in (None, False):
        run_lockstep(sc, tmp_path / str(batched), 10.0, batched=batched)
    for s in sc.sysids:
        logs = []
        for batched in (None, False):
            dec = mav.MAVLink(None)
            data = (tmp_path / str(batched) / f"vehicle_{s}.tlog").read_bytes()
            logs.append([(stamp, dec.decode(bytearray(f))) for stamp, f in frames(data)])
        assert len(logs[0]) == len(logs[1]) > 600       # 67 messages a second
        for (sa, a), (sb, b) in zip(*logs):
            assert sa == sb and a.get_type() == b.get_type()
            for f in a.get_fieldnames():
                va, vb = getattr(a, f), getattr(b, f)
                if isinstance(va, float):
                    assert abs(va - vb) <= 1e-9, (s, a.get_type(), f)
                else:
                    assert va == vb, (s, a.get_type(), f)
    run = _Lockstep(sc, tmp_path / "probe", None)
    run.close()
    assert run.batch is not None        # the straight leader-mode V takes the batch


def test_neighbour_pairs_are_every_live_pair_within_d_n_dead_reckoned():
    # The batch screens pairs by a cheap bound before math.dist; the pairs it returns
    # must be exactly those a brute force over every live pair finds: peer j
    # dead-reckoned to row i's time (age clipped to +-0.5 s), closer than d_N = 5 m.
    params = replace(PAPER, structure_ref_m=10.0)
    batch = FormationBatch(_controllers(params))
    rng = np.random.default_rng(8)
    n = batch.n
    found = 0
    for k in range(300):
        t_peer = 100.0 + rng.uniform(-0.7, 0.1, n)
        pos = rng.normal(0, 4.0, (n, 3)) + [1e4, -3e3, -100]     # far from the origin
        vel = rng.normal([15, 0, 0], [5, 5, 1], (n, 3))
        batch._share(rng.random(n) > 0.2, t_peer, pos, vel)
        rows = np.flatnonzero(rng.random(n) > 0.3)
        if len(rows) == 0:
            continue
        # Odd rounds: the rows' own times differ (the screen's slack); even: one time.
        t = 100.0 + rng.uniform(-0.01, 0.01, len(rows)) * (k % 2)
        p = rng.normal(0, 4.0, (len(rows), 3)) + [1e4, -3e3, -100]
        age = np.clip(t[:, None] - batch.t[None, :], -0.5, 0.5)
        live = batch.have[None, :] & (np.abs(t[:, None] - batch.t[None, :]) <= 0.5)
        live[np.arange(len(rows)), rows] = False
        want = []
        for q in range(len(rows)):
            for j in range(n):
                dr = [float(batch.pos[j, c] + batch.vel[j, c] * age[q, j]) for c in range(3)]
                if live[q, j] and math.dist(dr, p[q].tolist()) < 5.0:
                    want.append((q, dr))
        qs, drs, _ = batch._neighbours(rows, t, p, age, live)
        got = [] if qs is None else list(zip(qs.tolist(), drs.tolist()))
        assert sorted(got) == sorted(want), f"round {k}"
        found += len(want)
    assert found > 500          # the pairs were there to find
