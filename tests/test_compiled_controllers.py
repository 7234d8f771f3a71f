"""swarm.kernels.compiled_controllers: every controller decided at once, compiled, equals each
FormationController, bit for bit.

The per-vehicle objects are the reference (tests/test_controller.py and
tests/test_guidance.py check them against the paper's equations by hand); the batch
runs the same law and decision rules compiled (companion.law), so it must give their
accelerations exactly, on hand-made and random flights, and a lockstep run must log the
same bytes whichever path it takes."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import replace

import numpy as np
import pytest
from controllers_support import DOC, LEADER_DOC, random_flight
from controllers_support import controllers as make_controllers
from numpy.testing import assert_allclose, assert_array_equal
from repo_support import REPO

from companion.guidance import PAPER, GuidanceParams
from messages.bus import VehicleState
from swarm.kernels.compiled_controllers import HANDLED, REFUSED, CompiledControllers, unsupported

CASES = [(replace(PAPER, structure_ref_m=10.0), DOC), (PAPER, DOC), (GuidanceParams(), DOC),
         (GuidanceParams(), LEADER_DOC),
         (GuidanceParams(a_min_mps2=(0.05, 0.0, 0.05, 0.0), d_n_m=8.0), DOC),
         # States 20-60 ms old (missed fixes) grow (19)'s radius by 0.1-0.9 m here:
         # 500 * 0.06^2 / 2 = 0.9, 15 * 0.01 = 0.15 (law.collision_radius).
         (GuidanceParams(collision_accel_max_mps2=500.0, collision_clock_error_s=0.01), DOC)]
IDS = ["front mode, scaled gains", "front mode, the paper",
       "front mode, the defaults (the leader-weight blend)", "leader mode, the defaults",
       "dead bands and a wider d_N", "radii grown by the states' ages"]


@pytest.mark.parametrize("params, doc", CASES, ids=IDS)
def test_the_batch_decides_as_every_per_vehicle_controller_bit_for_bit(params, doc):
    """Random flights with missing fixes, a late vehicle, a leader whose fixes stop (its
    followers walk up the chain, then hold), and vehicles close enough to push apart."""
    ones, batch = make_controllers(params, doc), CompiledControllers(make_controllers(params, doc))
    n = len(ones)
    pushed = holds = blended = 0
    for k, (has, times, pos, vel) in enumerate(random_flight(300, seed=7)):
        states = [VehicleState(c.sysid, k + 1, times[i], tuple(pos[i]), tuple(vel[i]), 0, 0, 0)
                  for i, c in enumerate(ones)]
        for i, c in enumerate(ones):
            for j in range(n):
                if has[j] and j != i:
                    c.on_state(states[j])
        want = np.zeros((n, 3))
        for i, c in enumerate(ones):
            if has[i]:
                d = c.update(times[i], pos[i], vel[i])
                want[i] = d.accel_ned_mps2
                pushed += bool(np.any(d.guidance.behaviours_mps2[3]))
                holds += d.mode == "hold"
                blended += (params.leader_weight > 0 and d.leader_sysid not in (None, 1)
                            and c.live_state(1, times[i]) is not None)
        got = batch.decide(has, times, pos, vel)
        assert_array_equal(got.view(np.int64), want.view(np.int64), err_msg=f"tick {k}")
        assert_array_equal(batch.holding, [c._hold is not None for c in ones])
    assert pushed > 50 and holds > 20           # the flight went down every path
    if params.leader_weight > 0 and doc is DOC:
        assert blended > 100


def test_a_follower_three_metres_behind_its_slot_gets_f1_times_three_along_the_slot():
    # B1 north at 15 m/s at the origin; B2's slot 10 m behind at Az_c = 20 deg: B2 on
    # that bearing 13 m back, at B1's velocity. (1): f1 (13 - 10) = 0.16 * 3 = 0.48
    # m/s^2 along s_LF = (cos 20, sin 20, 0); (3) and (13)-(18): no error; (19): no
    # neighbour within d_N = 5 m.
    batch = CompiledControllers(make_controllers(PAPER))
    n = len(DOC["vehicles"])
    has = np.zeros(n, bool)
    has[:2] = True
    az = math.radians(20.0)
    pos = np.zeros((n, 3))
    pos[:, 2] = -100.0
    pos[1, :2] = -13.0 * math.cos(az), -13.0 * math.sin(az)
    vel = np.tile([15.0, 0.0, 0.0], (n, 1))
    a = batch.decide(has, np.full(n, 100.0), pos, vel)
    assert_allclose(a[1], [0.48 * math.cos(az), 0.48 * math.sin(az), 0.0], atol=1e-12)
    assert_array_equal(a[2:], 0.0)                    # no fix: no decision


def test_every_guidance_parameter_is_handled_or_refused_with_a_reason():
    fields = {f.name for f in dataclasses.fields(GuidanceParams)}
    assert set(HANDLED) | set(REFUSED) == fields and not set(HANDLED) & set(REFUSED)
    assert unsupported(make_controllers(PAPER)) is None
    assert unsupported(make_controllers(GuidanceParams())) is None      # the blend is flown
    assert "slot_frame" in unsupported(make_controllers(replace(PAPER, slot_frame="leader_path")))
    assert "feedforward" in unsupported(make_controllers(replace(PAPER, leader_feedforward=True)))
    assert "d_n_sigmas" in unsupported(make_controllers(replace(PAPER, d_n_sigmas=2.0)))


@pytest.mark.parametrize("config", ["paper_v5_leader_mode.toml", "paper_v5_field.toml"])
def test_lockstep_paths_log_the_same_bytes(tmp_path, config):
    """A straight V batched and one by one: the same tlogs, byte for byte (the field run
    too: its navigation errors and gusts are the same seeded draws on both paths)."""
    from swarm.run.lockstep import _Lockstep, run_lockstep
    from swarm.scenario import file as scenario_mod

    sc = scenario_mod.load(REPO / "configs" / config)
    for compiled in (None, False):
        run_lockstep(sc, tmp_path / str(compiled), 10.0, compiled=compiled)
    for s in sc.sysids:
        a, b = ((tmp_path / str(compiled) / f"vehicle_{s}.tlog").read_bytes()
                for compiled in (None, False))
        assert len(a) > 10000 and a == b, f"vehicle {s}"
    run = _Lockstep(sc, tmp_path / "probe", None)
    run.close()
    assert run.compiled is not None     # the straight V is decided compiled
