"""swarm.report.metrics on hand-built series: settling time, each criterion, and their edges.

Every expected number is worked out here from the series the test builds, not read from
a run: the functions under test decide every run's exit code."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from repo_support import REPO

from swarm.report.metrics import FollowerSeries, RunSeries, check, metrics, settling_time
from swarm.scenario import file as scenario_mod
from swarm.scenario.file import Acceptance

T = np.arange(0.0, 10.5, 1.0)          # 0, 1, ..., 10 s


def follower(dist_m, az_deg=None, el_deg=None, dv_mps=None, leader_t=None, sysid=2,
             d_e_m=10.0, az_cmd_deg=20.0, el_cmd_deg=0.0, slot_err_m=None) -> FollowerSeries:
    n = len(dist_m)
    az = np.full(n, az_cmd_deg) if az_deg is None else np.asarray(az_deg, float)
    el = np.full(n, el_cmd_deg) if el_deg is None else np.asarray(el_deg, float)
    dv = np.zeros(n) if dv_mps is None else np.asarray(dv_mps, float)
    lt = np.full(n, 1) if leader_t is None else np.asarray(leader_t)
    valid = lt >= 0
    slot_err = np.zeros(n) if slot_err_m is None else np.asarray(slot_err_m, float)
    return FollowerSeries(sysid, 1, d_e_m, az_cmd_deg, el_cmd_deg, np.asarray(dist_m, float),
                          dv, az, el, lt, np.where(valid, d_e_m, np.nan),
                          np.where(valid, az_cmd_deg, np.nan), np.where(valid, el_cmd_deg, np.nan),
                          np.full((n, 3), np.nan), slot_err)


def run(followers, min_sep_m=None, events=()) -> RunSeries:
    sep = np.full(len(T), 8.0) if min_sep_m is None else np.asarray(min_sep_m, float)
    names = {1: "B1", 2: "B2", 3: "B3"}
    return RunSeries(T, {}, list(followers), sep, names, list(events))


@pytest.fixture(scope="module")
def paper():
    return scenario_mod.load(REPO / "configs" / "paper_v5.toml")


def with_acceptance(sc, **limits):
    return dataclasses.replace(sc, acceptance=Acceptance(**limits))


# ------------------------------------------------------------------ settling time

def test_settling_time_is_the_sample_after_the_last_violation():
    # |d - 10| = 3, 2, 1, .6, .4, .3, .6, .2, .1, 0, 0: the last sample above 0.5 m is at
    # 6 s, so every tolerance holds from 7 s to the end.
    err = [3, 2, 1, 0.6, 0.4, 0.3, 0.6, 0.2, 0.1, 0, 0]
    f = follower(10.0 + np.array(err))
    assert settling_time(T, f, Acceptance(distance_tol_m=0.5)) == 7.0


def test_settling_time_none_when_the_last_sample_is_out_and_start_when_never_out():
    assert settling_time(T, follower(np.r_[np.full(10, 10.0), 11.0]),
                         Acceptance(distance_tol_m=0.5)) is None
    assert settling_time(T, follower(np.full(11, 10.2)), Acceptance(distance_tol_m=0.5)) == 0.0


def test_a_tolerance_on_the_limit_holds():
    f = follower(np.full(11, 10.5))                     # exactly 0.5 m off
    assert settling_time(T, f, Acceptance(distance_tol_m=0.5)) == 0.0


def test_settling_time_uses_every_tolerance_given_and_only_those():
    # distance settles at 3 s, azimuth (2 deg tolerance) only after its 4 deg at 5 s.
    dist = 10.0 + np.array([2, 2, 2, 0, 0, 0, 0, 0, 0, 0, 0])
    az = 20.0 + np.array([0, 0, 0, 0, 0, 4, 0, 0, 0, 0, 0])
    f = follower(dist, az_deg=az)
    assert settling_time(T, f, Acceptance(distance_tol_m=0.5)) == 3.0
    assert settling_time(T, f, Acceptance(distance_tol_m=0.5, azimuth_tol_deg=2.0)) == 6.0
    assert settling_time(T, f, Acceptance()) == 0.0      # nothing to hold


def test_azimuth_error_wraps_through_180_deg():
    # Az 179 deg against a command of -179 deg is 2 deg off, not 358.
    f = follower(np.full(11, 10.0), az_deg=np.full(11, 179.0), az_cmd_deg=-179.0)
    assert settling_time(T, f, Acceptance(azimuth_tol_deg=2.0 + 1e-9)) == 0.0
    assert settling_time(T, f, Acceptance(azimuth_tol_deg=1.9)) is None


def test_settling_from_a_later_time_and_over_the_followers_life_only():
    dist = 10.0 + np.array([0, 0, 3, 0, 0, 0, 0, 0, 0, 0, 0])
    f = follower(dist)
    acc = Acceptance(distance_tol_m=0.5)
    assert settling_time(T, f, acc) == 3.0
    assert settling_time(T, f, acc, from_s=5.0) == 5.0
    # The follower left at 6 s (leader -1 after): a big error after that is not judged.
    left = follower(10.0 + np.array([0, 0, 0, 0, 0, 0, 9, 9, 9, 9, 9]),
                    leader_t=[1] * 6 + [-1] * 5)
    assert settling_time(T, left, acc) == 0.0
    assert settling_time(T, left, acc, from_s=7.0) is None   # no life left to settle in


# ------------------------------------------------------------------ metrics and check

def test_steady_state_figures_over_the_window(paper):
    # Window from 6 s: samples at 6..10 s. Distance errors there 0.1, -0.3, 0.2, 0, 0.4
    # -> max |e| 0.4, RMS sqrt((.01+.09+.04+0+.16)/5) = sqrt(0.06); mean distance 10.08.
    dist = 10.0 + np.array([5, 5, 5, 5, 5, 5, 0.1, -0.3, 0.2, 0.0, 0.4])
    el = np.array([0, 0, 0, 0, 0, 0, 1.0, -1.0, 1.0, -1.0, 1.0])
    dv = np.array([3, 3, 3, 3, 3, 3, 0.1, 0.2, 0.3, 0.2, 0.1])
    sc = with_acceptance(paper, from_s=6.0, distance_tol_m=0.5)
    m = metrics(sc, run([follower(dist, el_deg=el, dv_mps=dv)]))
    b2 = m["followers"]["B2"]
    assert b2["distance_err_max_m"] == pytest.approx(0.4)
    assert b2["distance_err_rms_m"] == pytest.approx(math.sqrt(0.06))
    assert b2["distance_mean_m"] == pytest.approx(10.08)
    assert b2["elevation_err_max_deg"] == pytest.approx(1.0)
    assert b2["elevation_err_rms_deg"] == pytest.approx(1.0)
    assert b2["diff_speed_max_mps"] == pytest.approx(0.3)
    assert b2["settling_time_s"] == 6.0 and m["steady_from_s"] == 6.0
    assert m["passed"] and m["failures"] == []


def test_each_criterion_fails_with_a_sentence_naming_it(paper):
    dist = np.full(11, 10.6)                               # 0.6 m off
    az = np.full(11, 23.0)                                 # 3 deg off
    el = np.full(11, -2.5)                                 # 2.5 deg off
    dv = np.full(11, 0.7)
    sc = with_acceptance(paper, from_s=5.0, distance_tol_m=0.5, azimuth_tol_deg=2.0,
                         elevation_tol_deg=2.0, diff_speed_max_mps=0.5, min_separation_m=2.0,
                         settle_max_s=3.0, distance_rms_max_m=0.55)
    sep = np.r_[np.full(4, 8.0), 1.5, np.full(6, 8.0)]      # 1.5 m at 4 s
    m = metrics(sc, run([follower(dist, az_deg=az, el_deg=el, dv_mps=dv)], sep))
    text = "\n".join(m["failures"])
    assert not m["passed"]
    for what in ("B2: distance error 0.600 m > 0.5 m", "B2: azimuth error 3.000 deg > 2.0 deg",
                 "B2: elevation error 2.500 deg > 2.0 deg",
                 "B2: differential speed 0.700 m/s > 0.5 m/s",
                 "B2: RMS distance error 0.600 m > 0.55 m",
                 "B2: settling time None s > 3.0 s",
                 "minimum separation 1.50 m at 4.0 s < 2.0 m"):
        assert what in text, text
    assert len(m["failures"]) == 7


def test_a_run_that_ends_before_the_window_fails_and_says_why(paper):
    sc = with_acceptance(paper, from_s=40.0, distance_tol_m=0.5)
    m = metrics(sc, run([follower(np.full(11, 10.0))]))
    assert not m["passed"]
    assert m["steady_from_s"] == pytest.approx(7.5)       # the last quarter of 10 s
    assert "ends before the acceptance window" in m["failures"][0]


def test_recovery_after_each_event(paper):
    # A fault at 3 s throws B2 out until 6 s: back within 0.5 m at 7 s, so it took 4 s.
    dist = 10.0 + np.array([0, 0, 0, 0, 2, 2, 2, 0, 0, 0, 0])
    sc = with_acceptance(paper, from_s=8.0, distance_tol_m=0.5, recover_max_s=3.0)
    m = metrics(sc, run([follower(dist)], events=[(3.0, "link cut of B3")]))
    assert m["followers"]["B2"]["recover_s"] == [pytest.approx(4.0)]
    assert m["failures"] == ["B2: not recovered within 3.0 s of link cut of B3 at 3 s (took 4.0 s)"]


def test_separation_is_judged_when_the_scenario_sets_no_floor(paper):
    # No min_separation_m: the floor is two wingspans of the paper's MAV, b = 0.61 m
    # (the paper's table 1), so 2 x 0.61 = 1.22 m between centres.
    sc = with_acceptance(paper, distance_tol_m=0.5)
    sep = np.r_[np.full(4, 8.0), 1.0, np.full(6, 8.0)]      # 1.0 m at 4 s
    m = metrics(sc, run([follower(np.full(11, 10.0))], sep))
    assert m["separation_floor_m"] == pytest.approx(1.22)
    assert not m["passed"]
    assert m["failures"] == ["minimum separation 1.00 m at 4.0 s < 1.22 m (default: 2 wingspans "
                             "of paper_mav.toml: the scenario sets no min_separation_m)"]
    # 1.3 m clears it; every criterion the table leaves unset is named, none passed by default.
    sep[4] = 1.3
    m = metrics(sc, run([follower(np.full(11, 10.0))], sep))
    assert m["passed"] and m["failures"] == []
    assert m["not_judged_criteria"] == [
        "azimuth_tol_deg", "elevation_tol_deg", "diff_speed_max_mps", "slot_tol_m",
        "distance_rms_max_m", "azimuth_rms_max_deg", "elevation_rms_max_deg", "settle_max_s"]
    # A scenario's own floor wins, lower or higher.
    m = metrics(with_acceptance(paper, min_separation_m=1.0), run([follower(np.full(11, 10.0))], sep))
    assert m["passed"] and m["separation_floor_from"] == "acceptance.min_separation_m"
    # recover_max_s is named only where there is an event to recover from.
    m = metrics(sc, run([follower(np.full(11, 10.0))], sep, events=[(3.0, "link cut of B3")]))
    assert m["not_judged_criteria"][-1] == "recover_max_s"


def test_a_follower_gone_before_the_window_is_not_judged():
    acc = Acceptance(distance_tol_m=0.5)
    m = {"followers": {"B4": {"settling_time_s": None}}, "events": [], "steady_from_s": 40.0,
         "min_separation_m": 5.0, "min_separation_t_s": 1.0}
    assert check(acc, m) == []


def test_slot_error_is_a_criterion_of_its_own(paper):
    # Distance and angles perfect, but 0.8 m from the slot at 7 s (a slot on the
    # leader's path, say): only slot_tol_m sees it.
    slot_err = np.r_[np.zeros(7), 0.8, np.zeros(3)]
    f = follower(np.full(11, 10.0), slot_err_m=slot_err)
    assert settling_time(T, f, Acceptance(slot_tol_m=0.5)) == 8.0
    m = metrics(with_acceptance(paper, from_s=5.0, slot_tol_m=0.5, distance_tol_m=0.5), run([f]))
    assert m["followers"]["B2"]["slot_err_max_m"] == pytest.approx(0.8)
    assert m["failures"] == ["B2: slot error 0.800 m > 0.5 m after 5 s"]


@pytest.mark.parametrize("frame", ["leader_velocity", "leader_path"])
def test_series_slot_error_from_hand_built_tracks(paper, frame):
    # Every vehicle flies north at 15 m/s in its paper slot, except B2, 1 m east of
    # its slot: its slot error is 1 m in either slot frame (straight flight), the
    # others' 0, and B4 (behind B2) is judged against B2 where B2 really is.
    from swarm.report.logs import TlogTrack
    from swarm.report.metrics import series
    sc = dataclasses.replace(paper, companion=dataclasses.replace(
        paper.companion, params=dataclasses.replace(paper.companion.params, slot_frame=frame)))
    t = np.arange(0.0, 20.0, 0.04)
    x, y = 10 * math.cos(math.radians(20)), 10 * math.sin(math.radians(20))
    # (north, east) offsets from B1: B2, B4 on the left (west), B3, B5 on the right.
    offsets = {1: (0, 0), 2: (-x, -y + 1.0), 3: (-x, y), 4: (-2 * x, -2 * y + 1.0), 5: (-2 * x, 2 * y)}
    tracks = {}
    for s, (dn, de) in offsets.items():
        pos = np.column_stack([15.0 * t + dn, np.full_like(t, de), np.full_like(t, -100.0)])
        vel = np.tile([15.0, 0.0, 0.0], (len(t), 1))
        tracks[s] = TlogTrack(s, t, pos, vel, np.zeros(0), np.zeros((0, 3)))
    rs = series(sc, tracks)
    err = {rs.names[f.sysid]: f.slot_err_m[(rs.t_s > 5) & (rs.t_s < 15)] for f in rs.followers}
    assert_allclose(err["B2"], 1.0, atol=1e-6)
    for name in ("B3", "B4", "B5"):
        assert_allclose(err[name], 0.0, atol=1e-6)



def _paper_tracks(sysids):
    """The paper's V flown exactly (north at 15 m/s, every follower in its slot)."""
    from swarm.report.logs import TlogTrack
    t = np.arange(0.0, 60.0, 0.1)
    x, y = 10 * math.cos(math.radians(20)), 10 * math.sin(math.radians(20))
    offsets = {1: (0, 0), 2: (-x, -y), 3: (-x, y), 4: (-2 * x, -2 * y), 5: (-2 * x, 2 * y)}
    tracks = {}
    for s in sysids:
        dn, de = offsets[s]
        pos = np.column_stack([15.0 * t + dn, np.full_like(t, de), np.full_like(t, -100.0)])
        tracks[s] = TlogTrack(s, t, pos, np.tile([15.0, 0.0, 0.0], (len(t), 1)),
                          np.zeros(0), np.zeros((0, 3)))
    return tracks


def test_one_hosts_share_judges_the_followers_whose_leaders_it_flew(paper):
    # Host 2 of a 1,2 / 3,4 / 5 split: B3's leader B1 and B4's leader B2 flew elsewhere,
    # B2 and B5 not here at all (B5's leader B3 is): nothing to judge but B3-B4's
    # separation. B3 is one step right, B4 two steps left: 3 x 10 sin 20 = 10.26 m
    # across, 10 cos 20 = 9.40 m along, 13.92 m apart.
    from swarm.report.metrics import series
    rs = series(paper, _paper_tracks([3, 4]))
    m = metrics(paper, rs)
    assert m["followers"] == {} and m["vehicles"] == [3, 4]
    assert m["not_judged"] == {"B2": ["B1", "B2"], "B3": ["B1"], "B4": ["B2"], "B5": ["B5"]}
    assert m["min_separation_m"] == pytest.approx(math.hypot(3 * 10 * math.sin(math.radians(20)),
                                                             10 * math.cos(math.radians(20))), abs=1e-6)
    assert m["passed"]
    # Host 1 (B1, B2): B2 is judged, in its slot; host 3 (B5 alone) has no pair.
    m = metrics(paper, series(paper, _paper_tracks([1, 2])))
    assert set(m["followers"]) == {"B2"} and m["passed"]
    m = metrics(paper, series(paper, _paper_tracks([5])))
    assert m["min_separation_m"] is None and m["followers"] == {} and m["passed"]


# ------------------------------------------------------------------ crashes

def test_a_crash_fails_the_run_naming_the_vehicle_and_time(paper):
    # Every criterion met, separation too: the crash alone fails it.
    sc = with_acceptance(paper, from_s=5.0, distance_tol_m=0.5, min_separation_m=2.0)
    rs = run([follower(np.full(11, 10.0))])
    assert metrics(sc, rs)["passed"] and metrics(sc, rs)["crashes"] == {}
    rs.crashes = {3: 7.25}
    m = metrics(sc, rs)
    assert not m["passed"] and m["crashes"] == {"B3": 7.25}
    assert m["failures"] == ["B3: crashed at 7.2 s (its HEARTBEAT said MAV_STATE_EMERGENCY)"]


def test_until_s_ends_the_window(paper):
    # B2 on its slot until 6 s, then 3 m off (a sortie's break-up): judged to 6 s, it
    # holds; to the end, it does not.
    dist = 10.0 + np.array([0, 0, 0, 0, 0, 0, 0, 3, 3, 3, 3])
    m = metrics(with_acceptance(paper, from_s=2.0, until_s=6.0, distance_tol_m=0.5),
                run([follower(dist)]))
    assert m["passed"] and m["followers"]["B2"]["distance_err_max_m"] == pytest.approx(0.0)
    assert m["followers"]["B2"]["settling_time_s"] == 0.0
    m = metrics(with_acceptance(paper, from_s=2.0, distance_tol_m=0.5), run([follower(dist)]))
    assert not m["passed"]
