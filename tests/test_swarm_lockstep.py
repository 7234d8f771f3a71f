"""formation-swarm run --lockstep: the paper's V and the other scenarios, judged from the
written logs with an independent reader (pymavlink's mavutil) and hand geometry."""
from __future__ import annotations

import json
import math
import re
import subprocess
import sys

import numpy as np
import pytest
from pymavlink import mavutil
from repo_support import REPO
from tlog_support import read_placed

from messages.run_folder import FIGURES
from swarm.cli import main

CONFIGS = REPO / "configs"


def _last_positions(run_dir, sysids):
    """Each vehicle's last GLOBAL_POSITION_INT placed in the scenario's NED frame
    (tlog_support: mavutil and pymap3d, neither swarm.report.logs nor messages.frames), timed in
    UTC by its SYSTEM_TIME: (utc_s, boot_ms, pos_ned_m, vel_ned_mps)."""
    out = {}
    for s in sysids:
        p = read_placed(run_dir / f"vehicle_{s}.tlog")
        out[s] = (p.utc_ms[-1] / 1000, int(p.boot_ms[-1]), p.pos_ned_m[-1], p.vel_ned_mps[-1])
    return out


def _az_el_deg(p_leader, v_leader, p_follower):
    # s_LF = leader - follower, in the leader's velocity frame: x along its horizontal
    # velocity, y to its right, then Az = atan2(y, x), El = atan2(-z, hypot(x, y)).
    # (The leader flies level here, so its velocity frame is its heading frame.)
    dn, de, dd = p_leader - p_follower
    psi = math.atan2(v_leader[1], v_leader[0])
    x = math.cos(psi) * dn + math.sin(psi) * de
    y = -math.sin(psi) * dn + math.cos(psi) * de
    return math.degrees(math.atan2(y, x)), math.degrees(math.atan2(-dd, math.hypot(x, y)))


def test_paper_v5_lockstep_forms_the_v(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(CONFIGS / "paper_v5.toml"), "--lockstep", "--out", str(out),
                 "--quiet"]) == 0
    assert "acceptance: PASS" in capsys.readouterr().out
    last = _last_positions(out, [1, 2, 3, 4, 5])
    # One UTC clock, 60 s after 2026-01-01 (the lockstep epoch); five boot clocks.
    assert {t for t, _, _, _ in last.values()} == {1_767_225_660.0}
    assert len({b for _, b, _, _ in last.values()}) == 5
    # The paper's section 4: d_e 10 m; B2, B4 at Az +20 deg, B3, B5 at -20 deg; El 0.
    for follower, leader, az_c in ((2, 1, 20.0), (3, 1, -20.0), (4, 2, 20.0), (5, 3, -20.0)):
        _, _, p_l, v_l = last[leader]
        _, _, p_f, v_f = last[follower]
        assert abs(np.linalg.norm(p_l - p_f) - 10.0) < 0.5
        az, el = _az_el_deg(p_l, v_l, p_f)
        assert abs(az - az_c) < 2.0 and abs(el) < 2.0
        assert np.linalg.norm(v_l - v_f) < 0.5
    # B1 flies (34): north at 15 m/s from (0, 100, -100): 900 m north after 60 s.
    _, _, p1, v1 = last[1]
    assert abs(p1[0] - 900.0) < 2.0 and abs(p1[1] - 100.0) < 0.5 and abs(p1[2] + 100.0) < 0.5
    m = json.loads((out / "metrics.json").read_text())
    assert m["passed"] and m["mode"] == "lockstep" and m["min_separation_m"] > 2.0
    for name in ("B2", "B3", "B4", "B5"):
        assert m["followers"][name]["settling_time_s"] < 30.0
    assert sorted(m["figures"]) == sorted(FIGURES)
    for png in m["figures"]:
        assert (out / png).stat().st_size > 10_000


def test_two_lockstep_runs_write_identical_logs(tmp_path):
    for k in (1, 2):
        # 8 s ends before the acceptance window (from 40 s): the run says so and exits 1.
        assert main(["run", str(CONFIGS / "paper_v5.toml"), "--lockstep", "--duration", "8",
                     "--out", str(tmp_path / f"r{k}"), "--quiet", "--no-figures"]) == 1
    for s in range(1, 6):
        a = (tmp_path / "r1" / f"vehicle_{s}.tlog").read_bytes()
        b = (tmp_path / "r2" / f"vehicle_{s}.tlog").read_bytes()
        assert len(a) > 10_000 and a == b


def test_report_redraws_from_the_logs(tmp_path):
    out = tmp_path / "run"
    main(["run", str(CONFIGS / "echelon5.toml"), "--lockstep", "--duration", "20", "--out",
          str(out), "--quiet", "--no-figures"])
    before = json.loads((out / "metrics.json").read_text())
    assert before["figures"] == [] and not list(out.glob("*.png"))
    (out / "metrics.json").unlink()
    main(["report", str(out)])
    after = json.loads((out / "metrics.json").read_text())
    assert after["followers"] == before["followers"]
    assert sorted(after["figures"]) == sorted(FIGURES)
    assert sorted(p.name for p in out.glob("*.png")) == sorted(FIGURES)


def test_mavutil_reads_every_lockstep_record(tmp_path):
    from swarm.report.logs import frames
    out = tmp_path / "run"
    main(["run", str(CONFIGS / "paper_v5.toml"), "--lockstep", "--duration", "4", "--out",
          str(out), "--quiet", "--no-figures"])
    path = out / "vehicle_2.tlog"
    log = mavutil.mavlink_connection(str(path))
    n = 0
    while log.recv_match(blocking=False) is not None:
        n += 1
    log.close()
    assert n == sum(1 for _ in frames(path.read_bytes())) > 100


@pytest.mark.parametrize("name", ["paper_v5_leader_mode", "echelon5", "v9_turn"])
def test_other_scenarios_meet_their_own_criteria(tmp_path, name):
    assert main(["run", str(CONFIGS / f"{name}.toml"), "--lockstep", "--out",
                 str(tmp_path / name), "--quiet", "--no-figures"]) == 0


def test_a_bad_config_names_key_value_and_expectation(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text((CONFIGS / "paper_v5.toml").read_text().replace(
        "f1_per_s2 = 0.16", 'f1_per_s2 = "fast"'))
    r = subprocess.run([sys.executable, "-m", "swarm.cli", "run", str(bad), "--lockstep",
                        "--out", str(tmp_path / "x")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "f1_per_s2" in r.stderr and "'fast'" in r.stderr and "expected" in r.stderr
    assert "Traceback" not in r.stderr


def _without_acceptance(tmp_path, name, edit=lambda text: text):
    text = (CONFIGS / "paper_v5.toml").read_text()
    text = edit(text[:text.index("[acceptance]")])          # the table is the file's last
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def test_a_scenario_without_acceptance_that_collides_fails_and_says_so(tmp_path, capsys):
    # B3 starts 0.5 m east of B2, at its height and speed: closer than the default floor
    # of two wingspans (2 x 0.61 m) at t = 0, whatever they do afterwards.
    path = _without_acceptance(tmp_path, "collide", lambda t: t.replace(
        "pos_ned_m = [-20.0, 105.0, -85.0]", "pos_ned_m = [-20.0, 95.5, -90.0]"))
    assert main(["run", str(path), "--lockstep", "--duration", "3", "--quiet", "--no-figures",
                 "--out", str(tmp_path / "c")]) == 1
    out = capsys.readouterr().out
    assert "acceptance: FAIL" in out
    assert re.search(r"minimum separation 0\.5\d m at 0\.\d s < 1\.22 m \(default: 2 wingspans", out), out
    m = json.loads((tmp_path / "c" / "metrics.json").read_text())
    assert m["passed"] is False and m["separation_floor_m"] == pytest.approx(1.22)


def test_a_clean_scenario_without_acceptance_says_what_it_did_not_judge(tmp_path, capsys):
    path = _without_acceptance(tmp_path, "clean")
    assert main(["run", str(path), "--lockstep", "--duration", "3", "--quiet", "--no-figures",
                 "--out", str(tmp_path / "c")]) == 0
    out = capsys.readouterr().out
    assert "acceptance: PASS" in out
    assert "separation judged against 1.22 m (default: 2 wingspans of paper_mav.toml)" in out
    assert "not judged (no limit in [acceptance]): distance_tol_m, azimuth_tol_deg" in out
