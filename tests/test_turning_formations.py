"""Formations that turn, and big formations, flown in lockstep and judged from the tlogs.

The judging here is independent of swarm.report.metrics: distances between logged positions,
each follower against the vehicle ahead of it in its arm (its leader in the graph), and
the closest pair, computed from the tracks read back from the .tlog files."""
from __future__ import annotations

import math

import numpy as np
import pytest
from judge_support import judged
from repo_support import REPO

from swarm.report.logs import read_run
from swarm.run.lockstep import run_lockstep
from swarm.scenario import file as scenario_mod

CONFIGS = REPO / "configs"


def fly(name: str, tmp_path, duration_s: float | None = None):
    sc = scenario_mod.load(CONFIGS / name)
    run_lockstep(sc, tmp_path, duration_s)
    return sc, read_run(tmp_path, sc.sysids, sc.companion.origin)


@pytest.mark.parametrize("name", ["v9_turn.toml", "paper_v5_orbit.toml", "v9_s_turn.toml"])
def test_a_turning_v_keeps_each_follower_within_2_m_of_10_m_and_3_m_apart(name, tmp_path):
    sc, tracks = fly(name, tmp_path)
    # The main leader really turned as the scenario says (20 deg bank: its heading
    # swept at least 180 deg, or 360 for the orbit; the S-turn's two 90 deg turns
    # sweep 180 in all), so the figures below are through the turns.
    v = tracks[sc.companion.graph.main_leader].vel_ned_mps
    heading = np.unwrap(np.arctan2(v[:, 1], v[:, 0]))
    swept = float(np.sum(np.abs(np.diff(heading))))
    assert math.degrees(swept) > (340.0 if "orbit" in name else 170.0)
    worst, closest = judged(sc, tracks, 15.0)
    assert max(worst.values()) <= 2.0, worst
    assert closest >= 3.0


def test_31_vehicle_v_in_leader_mode_is_in_its_slots_from_30_s(tmp_path):
    sc, tracks = fly("v31_leader.toml", tmp_path, duration_s=35.0)
    assert len(sc.sysids) == 31
    t = np.arange(30.0, 35.0, 0.1)
    lead = tracks[1]
    p_l, v_l = lead.at(t)
    for node in sc.companion.graph.nodes:
        if node.leader is None:
            continue
        assert node.leader == 1                       # leader mode: everyone follows B1
        p, _ = tracks[node.sysid].at(t)
        s = p_l - p
        dist = np.linalg.norm(s, axis=1)
        # B1 flies north: Az = atan2(east, north) of s_LF, straight and level.
        az = np.degrees(np.arctan2(s[:, 1], s[:, 0]))
        assert np.max(np.abs(dist - node.slot.d_e_m)) <= 0.5, node.name
        assert np.max(np.abs(az - math.degrees(node.slot.az_cmd_rad))) <= 2.0, node.name
        assert abs(v_l[-1, 0] - 15.0) < 0.5


def test_15_vehicle_v_in_front_mode_with_leader_information_holds_from_40_s(tmp_path):
    sc, tracks = fly("v15_front.toml", tmp_path, duration_s=45.0)
    assert sc.companion.params.leader_weight > 0.0
    worst, closest = judged(sc, tracks, 40.0)
    assert max(worst.values()) <= 0.5, worst
    assert closest >= 2.0
    t = np.arange(40.0, 45.0, 0.1)
    for node in sc.companion.graph.nodes:
        if node.leader is not None:     # straight north: Az = atan2(east, north) of s_LF
            s = tracks[node.leader].at(t)[0] - tracks[node.sysid].at(t)[0]
            az = np.degrees(np.arctan2(s[:, 1], s[:, 0]))
            assert np.max(np.abs(az - math.degrees(node.slot.az_cmd_rad))) <= 2.0, node.name
