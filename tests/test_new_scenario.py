"""formation-swarm new: a scenario for any formation, and defaults that fly it.

The slots are checked against geometry worked by hand; the acceptance runs fly the files
`new` writes, with no gain key in them, and judge them from the tlogs here: distance to
the leader within 0.5 m of d_e and azimuth within 2 deg of Az_c, from 30 s (B1 flies
north, so Az is atan2(east, north) of s_LF).
"""
from __future__ import annotations

import math
import re

import numpy as np
import pytest

from messages.config import ConfigError
from swarm.cli import main
from swarm.report.logs import read_run
from swarm.run.lockstep import run_lockstep
from swarm.scenario import file as scenario_mod
from swarm.scenario.new import closest_slots_m, scenario_text, slots

C20, S20 = math.cos(math.radians(20.0)), math.sin(math.radians(20.0))


def test_v_slots_are_ranks_along_two_arms():
    got = {s.sysid: s for s in slots("v", 5, 10.0, 20.0, "front")}
    # B2 left of B1 (the paper's Az_c > 0), 10 m back along 20 deg: north -9.397, east -3.420.
    assert (got[2].leader, got[2].az_deg) == (1, 20.0)
    assert got[2].forward_m == pytest.approx(-10 * C20) and got[2].right_m == pytest.approx(-10 * S20)
    assert got[3].right_m == pytest.approx(10 * S20) and got[3].az_deg == -20.0
    # B4, rank 2 of the left arm: 20 m from B1, 10 m from B2 (front mode).
    assert got[4].leader == 2 and got[4].d_e_m == 10.0
    assert got[4].forward_m == pytest.approx(-20 * C20) and got[4].right_m == pytest.approx(-20 * S20)
    lead = {s.sysid: s for s in slots("v", 5, 10.0, 20.0, "leader")}
    assert lead[4].leader == 1 and lead[4].d_e_m == 20.0 and lead[5].d_e_m == 20.0
    # The closest two slots: B2 and B3, 2 x 10 sin 20 = 6.84 m apart.
    assert closest_slots_m(list(got.values())) == pytest.approx(20 * S20)


def test_echelon_and_line_slots():
    ech = slots("echelon", 4, 8.0, 30.0, "front")
    assert [s.leader for s in ech] == [1, 2, 3]
    assert all(s.az_deg == -30.0 for s in ech)       # on the right: east of the one ahead
    assert ech[2].right_m == pytest.approx(3 * 8 * 0.5)
    left = slots("echelon", 3, 8.0, 30.0, "front", side="left")
    assert all(s.az_deg == 30.0 and s.right_m < 0 for s in left)
    line = slots("line", 5, 12.0, 20.0, "front")     # abreast: Az +-90 whatever --az-deg
    assert [s.az_deg for s in line] == [90.0, -90.0, 90.0, -90.0]
    assert line[2].right_m == pytest.approx(-24.0) and abs(line[2].forward_m) < 1e-9
    assert closest_slots_m(line) == pytest.approx(12.0)


def test_the_file_loads_and_comments_every_gain(tmp_path):
    path = tmp_path / "v7.toml"
    path.write_text(scenario_text("v7", "v", 7, 10.0))
    sc = scenario_mod.load(path)
    assert sc.sysids == list(range(1, 8))
    assert sc.companion.graph.main_leader == 1
    text = path.read_text()
    guidance = text.split("[guidance]", 1)[1].split("\n[", 1)[0]
    keys = [ln for ln in guidance.splitlines()[1:] if ln.strip() and not ln.lstrip().startswith("#")]
    assert keys == [], keys                          # slots only: every gain left to the defaults
    for key in ("f1_per_s2", "f3_mps2_per_rad", "structure_ref_m", "leader_weight", "d_n_m"):
        assert re.search(rf"^# {key} = ", guidance, re.M), key
    # B3 starts 3 m behind and 2 m outside (east of) its slot at (-9.397, 3.420).
    b3 = next(v for v in sc.sitl.vehicles if v.sysid == 3)
    assert b3.pos_ned_m[0] == pytest.approx(-10 * C20 - 3.0, abs=1e-3)
    assert b3.pos_ned_m[1] == pytest.approx(10 * S20 + 2.0, abs=1e-3)


def test_a_tight_formation_gets_a_collision_radius_below_its_closest_slots(tmp_path):
    # 5 m spacing at 20 deg: B2-B3 are 2 x 5 sin 20 = 3.42 m apart; the default 5 m
    # radius would push them apart for ever, so the file sets 0.75 x 3.42 -> 2.5 m.
    text = scenario_text("tight", "v", 5, 5.0)
    assert re.search(r"^d_n_m = 2\.5 ", text, re.M)
    (tmp_path / "t.toml").write_text(text)
    assert scenario_mod.load(tmp_path / "t.toml").companion.params.d_n_m == 2.5


@pytest.mark.parametrize("args, word", [
    (["new", "bad name", "--shape", "v", "--vehicles", "5", "--spacing", "10"], "NAME"),
    (["new", "x", "--shape", "v", "--vehicles", "1", "--spacing", "10"], "--vehicles 1"),
    (["new", "x", "--shape", "v", "--vehicles", "5", "--spacing", "0"], "--spacing 0"),
    (["new", "x", "--shape", "v", "--vehicles", "5", "--spacing", "nan"], "--spacing nan"),
    (["new", "x", "--shape", "v", "--vehicles", "5", "--spacing", "10", "--az-deg", "95"], "--az-deg"),
    (["new", "x", "--shape", "star", "--vehicles", "5", "--spacing", "10"], "--shape star"),
    (["new", "x", "--shape", "v", "--vehicles", "5", "--spacing", "10", "--mode", "ring"], "--mode ring"),
    (["new", "x", "--shape", "v", "--vehicles", "5", "--spacing", "10", "--gps", "dgps"], "--gps dgps"),
    (["new", "x", "--shape", "v", "--vehicles", "5", "--spacing", "10", "--firmware", "inav"],
     "--firmware inav"),
])
def test_bad_options_are_one_line_errors(args, word, capsys, tmp_path):
    assert main([*args, "--out", str(tmp_path / "x.toml")]) == 2
    err = capsys.readouterr().err
    assert word in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.toml").exists()


def test_new_writes_a_file_and_never_overwrites_one_unasked(tmp_path, capsys):
    out = tmp_path / "mine.toml"
    argv = ["new", "mine", "--shape", "echelon", "--vehicles", "4", "--spacing", "12",
            "--firmware", "ardupilot", "--out", str(out)]
    assert main(argv) == 0
    sc = scenario_mod.load(out)
    assert {v.firmware for v in sc.sitl.vehicles} == {"ardupilot"}
    before = out.read_text()
    assert main(argv) == 2 and "already exists" in capsys.readouterr().err
    assert out.read_text() == before
    assert main([*argv, "--force"]) == 0
    with pytest.raises(ConfigError):
        scenario_text("mine", "v", 4, 12.0, firmware="betaflight")


def _worst_slot_errors(sc, tracks, from_s: float, to_s: float):
    """Worst | |s_LF| - d_e | (m) and |Az - Az_c| (deg) of any follower in [from_s, to_s]."""
    t = np.arange(from_s, to_s, 0.1)
    dist_err = az_err = 0.0
    for node in sc.companion.graph.nodes:
        if node.leader is None:
            continue
        s = tracks[node.leader].at(t)[0] - tracks[node.sysid].at(t)[0]
        dist_err = max(dist_err, float(np.max(np.abs(np.linalg.norm(s, axis=1) - node.slot.d_e_m))))
        az = np.degrees(np.arctan2(s[:, 1], s[:, 0]))
        az_err = max(az_err, float(np.max(np.abs(az - math.degrees(node.slot.az_cmd_rad)))))
    return dist_err, az_err


@pytest.mark.slow
@pytest.mark.parametrize("shape, n, mode", [("v", 31, "leader"), ("v", 15, "front"), ("v", 31, "front"),
                                           ("echelon", 15, "front"), ("line", 15, "leader")])
def test_a_big_v_written_by_new_holds_its_slots_from_30_s(shape, n, mode, tmp_path):
    path = tmp_path / f"{shape}{n}.toml"
    path.write_text(scenario_text(f"{shape}{n}", shape, n, 10.0, mode=mode))
    sc = scenario_mod.load(path)
    run_lockstep(sc, tmp_path, 35.0)
    dist_err, az_err = _worst_slot_errors(sc, read_run(tmp_path, sc.sysids, sc.companion.origin),
                                          30.0, 35.0)
    print(f"\n{shape}{n} {mode}: worst distance error {dist_err:.3f} m, azimuth {az_err:.3f} deg")
    assert dist_err <= 0.5 and az_err <= 2.0


@pytest.mark.slow
def test_the_same_v31_on_the_papers_law_comes_apart_down_its_chains(tmp_path):
    """The control: what the defaults are for. On the paper's law (constant angle gains,
    each follower on the one ahead only) the errors add up down a 15-rank chain: the
    V's tail is metres and degrees off at 30 s."""
    text = scenario_text("v31p", "v", 31, 10.0, mode="front")
    text = text.replace("# structure_ref_m = 10.0", "structure_ref_m = 0.0 #").replace(
        "# leader_weight = 0.5", "leader_weight = 0.0 #")
    path = tmp_path / "v31p.toml"
    path.write_text(text)
    sc = scenario_mod.load(path)
    assert (sc.companion.params.structure_ref_m, sc.companion.params.leader_weight) == (0.0, 0.0)
    run_lockstep(sc, tmp_path, 32.0)
    dist_err, az_err = _worst_slot_errors(sc, read_run(tmp_path, sc.sysids, sc.companion.origin),
                                          30.0, 32.0)
    assert dist_err > 1.0 and az_err > 2.0
