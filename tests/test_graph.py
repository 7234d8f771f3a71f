"""companion.graph: the formation graph from config, refusals, chains and composition."""
from __future__ import annotations

import math
import tomllib

import pytest
from numpy.testing import assert_allclose

from companion.graph import (
    FormationGraph,
    VehicleNode,
    check_separation,
    load_graph,
    parse_vehicle,
    vehicle_sections,
)
from companion.guidance import Slot, slot_vector
from messages.config import ConfigError

DEG = math.pi / 180

PAPER_FRONT = """
[swarm]
id = "paper"

[formation]
d_e_m = 10.0

[[vehicles]]
sysid = 1
name = "B1"
pos_ned_m = [0.0, 100.0, -100.0]
vel_body_mps = [15.0, 0.0, 0.0]

[[vehicles]]
sysid = 2
name = "B2"
leader = 1
az_cmd_deg = 20.0
pos_ned_m = [-20.0, 95.0, -90.0]
vel_body_mps = [16.0, 0.0, 0.0]

[[vehicles]]
sysid = 3
name = "B3"
leader = 1
az_cmd_deg = -20.0
el_cmd_deg = 0.0
pos_ned_m = [-20.0, 105.0, -85.0]
vel_body_mps = [16.0, 0.0, 0.0]

[[vehicles]]
sysid = 4
name = "B4"
leader = 2
az_cmd_deg = 20.0
pos_ned_m = [-35.0, 70.0, -85.0]
vel_body_mps = [15.5, 0.0, 0.0]

[[vehicles]]
sysid = 5
name = "B5"
leader = 3
d_e_m = 10.0
az_cmd_deg = -20.0
pos_ned_m = [-40.0, 130.0, -90.0]
vel_body_mps = [15.5, 0.0, 0.0]
"""


def graph_of(text: str) -> FormationGraph:
    return load_graph(tomllib.loads(text), "test.toml")


def vehicles(*entries: str) -> str:
    return "".join(f"[[vehicles]]\n{e}\n" for e in entries)


def test_paper_front_mode():
    g = graph_of(PAPER_FRONT)
    assert g.main_leader == 1 and g.sysids == (1, 2, 3, 4, 5)
    assert [g.leader_of(k) for k in g.sysids] == [None, 1, 1, 2, 3]
    assert g.followers_of(1) == (2, 3) and g.followers_of(4) == ()
    assert g.node(2).slot == Slot(10.0, 20 * DEG, 0.0)
    assert g.node(5).slot == Slot(10.0, -20 * DEG, 0.0)
    assert g.chain(5) == (5, 3, 1) and g.chain(4) == (4, 2, 1) and g.chain(1) == (1,)


def test_composed_slot_to_the_leaders_leader():
    # B4 -> B2 -> B1, both at (10 m, +20 deg, 0): s_{B2,B4} = s_{B1,B2} = 10 (cos 20, sin 20, 0)
    # = (9.396926, 3.420201, 0); sum (18.793852, 6.840403, 0): d_e = 20, Az = 20 deg, El = 0.
    g = graph_of(PAPER_FRONT)
    s = g.slot_to(4, 1)
    assert s.d_e_m == pytest.approx(20.0) and s.az_cmd_rad == pytest.approx(20 * DEG)
    assert s.el_cmd_rad == pytest.approx(0.0, abs=1e-12)


def test_composition_of_unequal_slots_by_hand():
    # F -> L at (10 m, Az 90 deg, El 0): s_LF = (0, 10, 0); L -> LL at (10 m, Az 0, El 30 deg):
    # s_{LL,L} = (10 cos 30, 0, -10 sin 30) = (8.660254, 0, -5). Sum (8.660254, 10, -5):
    # |.| = sqrt(75 + 100 + 25) = 14.142136, Az = atan2(10, 8.660254) = 49.1066 deg,
    # El = atan2(5, sqrt(175) = 13.228757) = 20.7048 deg.
    g = FormationGraph((VehicleNode(1, "LL", None, None),
                        VehicleNode(2, "L", 1, Slot(10.0, 0.0, 30 * DEG)),
                        VehicleNode(3, "F", 2, Slot(10.0, 90 * DEG, 0.0))))
    s = g.slot_to(3, 1)
    assert s.d_e_m == pytest.approx(14.142136, abs=1e-6)
    assert s.az_cmd_rad / DEG == pytest.approx(49.1066, abs=1e-4)
    assert s.el_cmd_rad / DEG == pytest.approx(20.7048, abs=1e-4)
    with pytest.raises(ValueError):
        g.slot_to(1, 3)


def test_after_loss_reattaches_children_to_the_lost_vehicles_leader():
    g = graph_of(PAPER_FRONT).after_loss(2)
    assert g.sysids == (1, 3, 4, 5) and g.leader_of(4) == 1
    assert g.node(4).slot.d_e_m == pytest.approx(20.0)
    assert g.node(4).slot.az_cmd_rad == pytest.approx(20 * DEG)
    assert g.node(5).slot == Slot(10.0, -20 * DEG, 0.0)  # untouched
    with pytest.raises(ValueError, match="main leader"):
        graph_of(PAPER_FRONT).after_loss(1)


def test_leader_mode_from_config_alone():
    g = graph_of(PAPER_FRONT.replace("d_e_m = 10.0\n\n[[vehicles]]",
                                     'd_e_m = 10.0\nmode = "leader"\n\n[[vehicles]]', 1))
    assert [g.leader_of(k) for k in g.sysids] == [None, 1, 1, 1, 1]
    assert g.node(4).slot.d_e_m == pytest.approx(20.0)
    assert g.node(5).slot.az_cmd_rad == pytest.approx(-20 * DEG)
    # the same places in the formation as front mode
    front = graph_of(PAPER_FRONT)
    for k in (2, 3, 4, 5):
        assert_allclose(slot_vector(g.slot_to(k, 1)), slot_vector(front.slot_to(k, 1)), atol=1e-12)


def test_leader_mode_written_out_explicitly():
    g = graph_of(vehicles("sysid = 1", "sysid = 2\nleader = 1\nd_e_m = 10.0\naz_cmd_deg = 20.0",
                          "sysid = 3\nleader = 1\nd_e_m = 20.0\naz_cmd_deg = 20.0"))
    assert g.followers_of(1) == (2, 3) and g.node(3).name == "B3"


@pytest.mark.parametrize("text, match", [
    (vehicles("sysid = 1", "sysid = 2\nleader = 2\nd_e_m = 10"), r"B2: leader = 2 is itself"),
    (vehicles("sysid = 1", "sysid = 2\nleader = 7\nd_e_m = 10"), r"B2: leader = 7 is not a vehicle"),
    (vehicles("sysid = 1", "sysid = 2"), r"B1, B2: several main leaders"),
    (vehicles("sysid = 1\nleader = 2\nd_e_m = 10", "sysid = 2\nleader = 1\nd_e_m = 10"),
     r"B1: no main leader.*cycle B1 -> B2 -> B1"),
    (vehicles("sysid = 1", "sysid = 2\nleader = 3\nd_e_m = 10", "sysid = 3\nleader = 4\nd_e_m = 10",
              "sysid = 4\nleader = 2\nd_e_m = 10"), r"B2: leader cycle B2 -> B3 -> B4 -> B2"),
    (vehicles("sysid = 1", "sysid = 1\nname = 'X'\nleader = 1\nd_e_m = 10"), r"X: sysid 1 used twice"),
    (vehicles("sysid = 1\nname = 'A'", "sysid = 2\nname = 'A'\nleader = 1\nd_e_m = 10"),
     r"A: name used twice"),
    (vehicles("sysid = 1", "sysid = 2\nleader = 1"), r"vehicles\[1\] \(B2\)\.d_e_m: missing"),
    (vehicles("sysid = 1\nd_e_m = 10", "sysid = 2\nleader = 1\nd_e_m = 10"),
     r"vehicles\[0\] \(B1\): d_e_m given"),
    (vehicles("sysid = 1", "sysid = 2\nleader = 1\nd_e_m = 10\naz_cmd_deg = 200"), r"az_cmd_deg = 200"),
    (vehicles("sysid = 1", "sysid = 2\nleader = 1\nd_e_m = -1"), r"d_e_m = -1"),
    (vehicles("sysid = 0"), r"sysid = 0"),
    (vehicles("sysid = 255"), r"sysid = 255"),
    ("[formation]\nmode = 'wedge'\n" + vehicles("sysid = 1"), r"mode = 'wedge'"),
    ("[formation]\nmod = 'leader'\n" + vehicles("sysid = 1"), r"unknown key\(s\) mod"),
    ("[swarm]\nid = 'x'\n", r"at least one \[\[vehicles\]\]"),
])
def test_bad_graphs_are_refused_naming_the_vehicle(text, match):
    with pytest.raises(ConfigError, match=match):
        graph_of(text)


def test_vehicle_sections_leave_other_keys_to_the_scenario_loader():
    doc = tomllib.loads(PAPER_FRONT)
    secs = vehicle_sections(doc, "test.toml")
    parse_vehicle(secs[1], 10.0)
    secs[1].vector("pos_ned_m", 3), secs[1].vector("vel_body_mps", 3)
    secs[1].check_no_unknown()  # all read: no complaint
    doc["vehicles"][1]["velocity"] = 3
    secs = vehicle_sections(doc, "test.toml")
    parse_vehicle(secs[1], 10.0)
    secs[1].vector("pos_ned_m", 3), secs[1].vector("vel_body_mps", 3)
    with pytest.raises(ConfigError, match=r"vehicles\[1\]: unknown key\(s\) velocity"):
        secs[1].check_no_unknown()


def test_check_separation():
    # The paper's V: B2 and B3 at +-20 deg, 10 m: 2 * 10 * sin 20 deg = 6.840 m apart.
    g = graph_of(PAPER_FRONT)
    check_separation(g, 5.0)
    with pytest.raises(ConfigError, match=r"B2 and B3 are 6.84 m apart"):
        check_separation(g, 7.0)
