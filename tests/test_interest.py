"""companion.interest, the bus interest rule, on hand-worked numbers.

The paper's d_N = 5 m, v_max = 37 m/s, states at 10 Hz, BUS_LATENCY_S = 0.05 s:
R = 5 + 2 * 37 * (0.1 + 2 * 0.05) = 19.8 m; L = ceil(19.8 / 0.8) = 25 m; h = 2.5 m;
every peer nearer than L - 2h = 20 m is in view.
"""
from __future__ import annotations

import math
import random

import pytest

from companion.interest import (
    BUS_LATENCY_S,
    CellGeometry,
    CellTracker,
    Interest,
    StateGate,
    block,
    chain_interest,
    interest_radius_m,
)
from companion.scenario import CompanionSettings
from messages.config import ConfigError, Section

GEOM = CellGeometry(25.0, 2.5)


def test_radius_and_cell_size_from_the_parameters():
    assert BUS_LATENCY_S == 0.05                       # the numbers below assume it
    assert interest_radius_m(5.0, 37.0, 10.0) == pytest.approx(19.8)
    assert interest_radius_m(5.0, 37.0, 50.0) == pytest.approx(5.0 + 74.0 * 0.12)   # 13.88
    g = CellGeometry.for_radius(19.8)
    assert (g.cell_m, g.hysteresis_m, g.in_view_m) == (25.0, 2.5, 20.0)
    assert interest_radius_m(5.0, 37.0, 25.0) == pytest.approx(15.36)   # the default rate
    g = CellGeometry.for_radius(15.36)                   # ceil(19.2) = 20
    assert (g.cell_m, g.hysteresis_m, g.in_view_m) == (20.0, 2.0, 16.0)
    g = CellGeometry.for_radius(13.88)                   # ceil(17.35) = 18
    assert (g.cell_m, g.hysteresis_m) == (18.0, pytest.approx(1.8))
    assert g.in_view_m >= 13.88


def test_cells_are_floor_of_the_shared_frame():
    assert GEOM.cell_of((0.0, 0.0, -100.0)) == (0, 0)
    assert GEOM.cell_of((24.99, 24.99, 0.0)) == (0, 0)
    assert GEOM.cell_of((25.0, -0.01, 0.0)) == (1, -1)
    assert GEOM.cell_of((-0.1, 50.0, 0.0)) == (-1, 2)
    assert block((0, 0)) == {(n, e) for n in (-1, 0, 1) for e in (-1, 0, 1)}
    assert len(block((5, -7))) == 9 and (6, -8) in block((5, -7)) and (7, -7) not in block((5, -7))


def test_tracker_hysteresis_on_a_border():
    t = CellTracker(GEOM)
    assert t.update((24.0, 1.0)) and t.cell == (0, 0)
    for n in (26.0, 27.4, 24.0, 27.4):               # within 2.5 m past the border: kept
        assert not t.update((n, 1.0)) and t.cell == (0, 0)
    assert t.update((27.6, 1.0)) and t.cell == (1, 0)
    for n in (24.0, 22.6):                           # back within 2.5 m below: kept
        assert not t.update((n, 1.0)) and t.cell == (1, 0)
    assert t.update((22.4, 1.0)) and t.cell == (0, 0)
    assert t.changes == 3


def test_near_a_corner_a_peer_just_inside_the_radius_is_in_view_and_a_far_one_is_not():
    us = Interest(GEOM, chain=())
    us.update((24.9, 24.9, -100.0), None)             # near the corner of cell (0, 0)
    assert us.cell == (0, 0)
    # 19.9 m to the north-east (diagonal): (24.9 + 14.07, 24.9 + 14.07) is in cell (1, 1).
    d = 19.9 / math.sqrt(2.0)
    assert us.wants(7, GEOM.cell_of((24.9 + d, 24.9 + d)))
    # Straight south by 19.9 m: (5.0, 24.9), cell (0, 0).
    assert us.wants(7, GEOM.cell_of((5.0, 24.9)))
    # 50.2 m north: cell (3, 0), two cells beyond the block.
    assert not us.wants(7, GEOM.cell_of((75.1, 24.9)))
    # The worst case the hysteresis allows: we hold (0, 0) at 27.4 m north, the peer
    # holds (2, 0) at 47.6 m: 20.2 m apart, beyond the 20 m promised, and not in view.
    us.update((27.4, 24.9, -100.0), None)
    assert us.cell == (0, 0) and not us.wants(7, (2, 0))


def test_every_peer_within_l_minus_2h_is_in_view_on_random_walks():
    rng = random.Random(12)
    for _ in range(200):
        a, b = CellTracker(GEOM), CellTracker(GEOM)
        pa = [rng.uniform(-100, 100), rng.uniform(-100, 100)]
        pb = [pa[0] + rng.uniform(-60, 60), pa[1] + rng.uniform(-60, 60)]
        for _ in range(200):
            for p in (pa, pb):
                p[0] += rng.uniform(-3.0, 3.0)
                p[1] += rng.uniform(-3.0, 3.0)
            a.update(pa)
            b.update(pb)
            assert GEOM.holds(a.cell, pa) and GEOM.holds(b.cell, pb)
            if math.dist(pa, pb) < GEOM.in_view_m:
                assert b.cell in block(a.cell), (pa, pb, a.cell, b.cell)


def test_chain_interest_leader_and_two_spares_then_the_rest_when_needed():
    chain = (4, 3, 2, 1)                  # B5 of a long arm: its leader B4, then up to B1
    assert chain_interest(chain, 4) == {4, 3, 2}
    assert chain_interest(chain, 3) == {4, 3, 2, 1}          # B4 lost: still listened to
    assert chain_interest(chain, 2) == {4, 3, 2, 1}
    assert chain_interest(chain, None) == {4, 3, 2, 1}       # holding: the whole chain
    assert chain_interest(chain, 4, also=(1,)) == {4, 3, 2, 1}
    assert chain_interest((), None) == set()                  # the main leader
    long = tuple(range(30, 0, -1))
    assert len(chain_interest(long, 30)) == 3                 # not the chain's length


def test_interest_for_a_vehicle_of_a_graph():
    from companion.graph import FormationGraph, VehicleNode
    from companion.guidance import Slot
    nodes = [VehicleNode(1, "B1", None, None)]
    nodes += [VehicleNode(k, f"B{k}", k - 1, Slot(10.0, 0.35, 0.0)) for k in range(2, 8)]
    graph = FormationGraph(tuple(nodes))
    i = Interest.for_vehicle(graph, 7, 5.0, 37.0, 10.0)
    assert i.geometry == CellGeometry(25.0, 2.5)
    assert i.sysids == {6, 5, 4} and i.cells == set()        # no fix yet: no cells
    i.update((30.0, -30.0, -100.0), 5)                       # re-linked to B5
    assert i.sysids == {6, 5, 4, 3} and i.cells == block((1, -2)) and i.cell == (1, -2)
    assert Interest.for_vehicle(graph, 7, 5.0, 37.0, 10.0, leader_weight=0.3).sysids == {6, 5, 4, 1}
    assert Interest.for_vehicle(graph, 1, 5.0, 37.0, 10.0).sysids == set()


@pytest.mark.parametrize("rate_hz, jitter_s, expected", [(10.0, 0.0, 10), (10.0, 0.004, 10),
                                                         (50.0, 0.004, 50), (25.0, 0.0, 25)])
def test_state_gate_keeps_its_rate_under_jitter(rate_hz, jitter_s, expected):
    gate = StateGate(rate_hz, 0.02)
    rng = random.Random(3)
    t0 = 1_767_225_600.0
    sent = sum(gate.due(t0 + 0.02 * k + rng.uniform(-jitter_s, jitter_s)) for k in range(500))
    assert sent == 10 * expected                              # 500 fixes at 50 Hz: 10 s


def test_state_gate_keeps_a_rate_that_does_not_divide_the_fixes():
    # 10 Hz out of 25 Hz states (the summary): every 2nd or 3rd, 100 in 10 s; 20 Hz out
    # of 50 Hz fixes: alternately every 2nd and 3rd, 200 in 10 s.
    t0 = 1_767_225_600.0
    summary = StateGate(10.0, 0.0)
    assert sum(summary.due(t0 + 0.04 * k) for k in range(250)) == 100
    gate = StateGate(20.0, 0.02)
    sent = [k for k in range(500) if gate.due(t0 + 0.02 * k)]
    assert len(sent) == 200 and set(b - a for a, b in zip(sent, sent[1:])) == {2, 3}


def test_state_rate_settings_refused_with_the_key_and_the_bound():
    ok = CompanionSettings.from_section(Section({"state_rate_hz": 25.0}, "s.toml: companion"))
    assert ok.state_rate_hz == 25.0 and ok.speed_max_mps == 37.0
    with pytest.raises(ConfigError, match=r"companion.state_rate_hz = 60: expected at most rate_hz = 50"):
        CompanionSettings.from_section(Section({"state_rate_hz": 60.0}, "s.toml: companion"))
    with pytest.raises(ConfigError, match=r"state_rate_hz = 3: expected at least 2 / max_state_age_s = 4 Hz"):
        CompanionSettings.from_section(Section({"state_rate_hz": 3.0}, "s.toml: companion"))
    with pytest.raises(ConfigError, match=r"speed_max_mps"):
        CompanionSettings.from_section(Section({"speed_max_mps": 0.0}, "s.toml: companion"))


def test_slots_on_the_leader_path_publish_at_the_guidance_rate_by_default():
    # Path slots differentiate the leader's states (companion/path_slot.py): 50 Hz unless
    # the scenario says otherwise, and never above its own rate_hz.
    from repo_support import REPO

    from companion.scenario import load_companion_scenario

    def rate(table, path_slots):
        return CompanionSettings.from_section(Section(table, "s.toml: companion"),
                                              path_slots=path_slots).state_rate_hz

    assert rate({}, False) == 25.0 and rate({}, True) == 50.0
    assert rate({"state_rate_hz": 10.0}, True) == 10.0
    assert rate({"rate_hz": 40.0}, True) == 40.0
    assert rate({"rate_hz": 10.0}, False) == 10.0     # either default is capped at rate_hz
    assert load_companion_scenario(REPO / "configs" / "v9_turn.toml").settings.state_rate_hz == 50.0
    assert load_companion_scenario(REPO / "configs" / "paper_v5.toml").settings.state_rate_hz == 25.0
