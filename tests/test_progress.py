"""What a run tells its user while it flies and when it ends: progress lines and the
real-time factor a distributed run achieved."""
from __future__ import annotations

import math

import numpy as np
import pytest
from repo_support import REPO

from swarm.run.pace import PACE_MAX_LAG_S, PACE_MIN_FRACTION, Pace
from swarm.run.progress import progress_line
from swarm.scenario import file as scenario_mod


def test_a_big_swarms_progress_line_fits_120_columns_and_names_the_worst():
    sc = scenario_mod.load(REPO / "configs" / "v31_leader.toml")
    north = np.array([15.0, 0.0, 0.0])
    pos, vel = {}, {}
    for v in sc.sitl.vehicles:           # every follower in its slot (B1 flies north) ...
        node = sc.companion.graph.node(v.sysid)
        off = (np.zeros(3) if node.slot is None else
               -node.slot.d_e_m * np.array([math.cos(node.slot.az_cmd_rad),
                                            math.sin(node.slot.az_cmd_rad), 0.0]))
        pos[v.sysid], vel[v.sysid] = np.array([0.0, 0.0, -100.0]) + off, north
    pos[17] = pos[17] + np.array([-1.5, 0.0, 0.0])   # ... but B17, 1.5 m further back
    line = progress_line(12.0, sc, pos, vel)
    assert len(line) <= 120, line
    assert "worst B17 d+1." in line and "29/30 within tolerance" in line
    assert "median |d| 0.00m" in line


def test_the_paper_v_keeps_every_follower_on_its_line():

    sc = scenario_mod.load(REPO / "configs" / "paper_v5.toml")
    pos = {v.sysid: np.array(v.pos_ned_m) for v in sc.sitl.vehicles}
    vel = {v.sysid: np.array([15.0, 0.0, 0.0]) for v in sc.sitl.vehicles}
    line = progress_line(0.0, sc, pos, vel)
    assert all(f"B{k} d" in line for k in (2, 3, 4, 5))


def test_pace_from_bus_times_and_its_verdict():
    # 60 s simulated in 16 s of wall at x4 asked: x3.75, 94 % of it: fine. In 20 s:
    # x3.0, 75 %: below the 90 % bound, a failure that says so.
    ok, slow = Pace(4.0, 60.0, 16.0), Pace(4.0, 60.0, 20.0)
    assert ok.achieved == pytest.approx(3.75) and not ok.fell_behind and ok.failure() is None
    assert slow.achieved == pytest.approx(3.0) and slow.fell_behind
    assert "x3.00" in slow.failure() and "x4" in slow.failure()
    assert PACE_MIN_FRACTION == 0.9
    assert "94 %" in ok.line()
    # A run too short to judge (or with no state seen) is not failed on its pace.
    assert not Pace(4.0, 0.5, 0.5).fell_behind and not Pace(1.0, 0.0, 0.0).fell_behind


def _sitl(sim_s: float, wall_s: float, missed: int = 0, lag_mean_s: float = 0.0) -> dict:
    ticks = int(sim_s * 200)
    return {"ticks": ticks, "sim_s": sim_s, "wall_s": wall_s, "missed": missed,
            "miss_rate": missed / ticks, "lag_mean_s": lag_mean_s, "lag_max_s": 2 * lag_mean_s,
            "resets": 0, "load": 0.5}


def test_pace_also_judged_by_the_sitls_own_clock():
    # The bus saw x1.0, but the SITL simulated 40 s in 50 s of its own wall: x0.80, below
    # 90 % of x1: a failure. 40 s in 41 s (x0.976) passes, and the line carries its
    # figures: 160 of 8000 ticks missed is 2.0 %, a 3.5 ms mean lag.
    slow = Pace(1.0, 40.0, 40.0, _sitl(40.0, 50.0))
    assert slow.sitl_achieved == pytest.approx(0.8) and slow.fell_behind
    assert "x0.80" in slow.failure()
    ok = Pace(1.0, 40.0, 40.0, _sitl(40.0, 41.0, missed=160, lag_mean_s=0.0035))
    assert not ok.fell_behind and ok.failure() is None
    assert "missed deadlines 2.0 %" in ok.line() and "mean lag 3.5 ms" in ok.line()
    assert ok.as_dict()["sitl"]["missed"] == 160


def test_pace_fails_a_sitl_that_ran_late_though_it_kept_the_rate():
    # 2026-12-16's 31-vehicle run: 40 s simulated in 40.007 s of the SITL's wall (x1.00)
    # and on the bus, but its ticks ran a mean 662 ms behind their schedule, 7536 of
    # its 8000 late. x1.00 passes the rate; 662 ms is above the 100 ms bound, and the
    # failure names the bound and the lag.
    late = Pace(1.0, 40.0, 40.0, _sitl(40.0, 40.007, missed=7536, lag_mean_s=0.662))
    assert late.sitl_achieved == pytest.approx(1.0, abs=1e-3) and not late.too_slow
    assert late.too_late and late.fell_behind
    assert "662 ms behind" in late.failure() and "100 ms bound" in late.failure()
    assert PACE_MAX_LAG_S == 0.1
    # 18 ms (the worst mean lag of the firmware fleets at x4) is within it.
    assert not Pace(4.0, 40.0, 10.0, _sitl(40.0, 10.0, lag_mean_s=0.018)).fell_behind
    # Both wrong: the rate is what the failure names first.
    both = Pace(1.0, 40.0, 50.0, _sitl(40.0, 50.0, lag_mean_s=0.5))
    assert both.too_slow and both.too_late and "x0.80" in both.failure()
    # A SITL too short to judge is judged on neither.
    assert not Pace(1.0, 0.5, 0.5, _sitl(0.5, 0.5, lag_mean_s=0.3)).fell_behind


def test_a_run_that_fell_behind_says_what_to_do():
    # performance.md's README run on a busy machine: x4 asked, x3.51 kept. A fifth
    # under it is x2.81; the largest step below that is x2.
    busy = Pace(4.0, 60.0, 60.0 / 3.51, _sitl(60.0, 60.0 / 3.51, lag_mean_s=0.127))
    assert "--speedup 2," in busy.advice() and "x3.51" in busy.advice()
    # Late only (the rate kept by running 127 ms behind): half the rate asked.
    late = Pace(4.0, 60.0, 15.0, _sitl(60.0, 15.0, lag_mean_s=0.127))
    assert not late.too_slow and "--speedup 2," in late.advice()
    # x2 asked, x1.7 kept: 0.8 x 1.7 = 1.36, so x1 (1.5 is above it).
    assert "--speedup 1," in Pace(2.0, 60.0, 60.0 / 1.7).advice()
    # x1 asked and not kept: no lower pace to offer, the swarm is too big for here.
    slow = Pace(1.0, 40.0, 50.0)
    assert "--speedup" not in slow.advice() and "fewer vehicles" in slow.advice()
    assert Pace(4.0, 60.0, 16.0).advice() is None        # kept: nothing to say
