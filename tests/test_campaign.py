"""formation-swarm run --set/--seed and formation-swarm campaign (swarm.scenario.overrides,
swarm.campaign.rows, swarm.campaign.summary).

Every run here is paper_v5_field cut to SHORT_S simulated seconds, judged from 10 s, a
second or so of lockstep each. What is asserted: a bad --set is one line and exit 2;
a seed is the run (same seed, same figures; another seed, others); a campaign's rows
do not depend on when, where or in how many processes they were flown (twice, one
worker or two, a Dask cluster); the worst row's printed command re-flies that row; a
weak distance gain shows in the pass rate; Ctrl-C keeps the finished rows and
--resume flies only the rest; [acceptance] pass_rate makes the exit code.
"""
from __future__ import annotations

import json
import os
import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from messages.config import ConfigError
from messages.distribution import resolve_scenario
from swarm.campaign.rows import CSV_FILE, Plan, figures_of, fly_scenario, read_rows
from swarm.campaign.summary import summarize
from swarm.scenario import file as scenario_mod
from swarm.scenario.overrides import NAVIGATION, Overrides, derived_seed

SHORT_S = 15.0
SHORT = ["--duration", str(SHORT_S), "--set", "acceptance.from_s=10"]
# An eighth of the paper's distance gain f1 (0.16 /s^2): the followers trail their slots
# by more than the 4 m distance bound, every run fails.
WEAK = ["--set", "guidance.f1_per_s2=0.02"]
CLI = [sys.executable, "-m", "swarm.cli"]


def _cli(args: list[str], timeout: float = 240.0) -> subprocess.CompletedProcess:
    return subprocess.run(CLI + args, capture_output=True, text=True, timeout=timeout)


def _campaign(tmp: Path, name: str, runs: int | None, *extra: str, jobs: int = 2):
    out = tmp / name
    args = ["campaign", "paper_v5_field", "--out", str(out), "--jobs", str(jobs), "--quiet",
            *SHORT, *extra] + (["--runs", str(runs)] if runs is not None else [])
    return _cli(args), out


@pytest.fixture(scope="module")
def baseline(tmp_path_factory):
    """Four runs, two workers; [acceptance] pass_rate 0.2 given by --set (4 passes of 4:
    the Wilson lower bound 4 / (4 + 1.96^2) = 0.51 clears it)."""
    res, out = _campaign(tmp_path_factory.mktemp("campaign"), "base", None,
                         "--set", "acceptance.campaign_runs=4", "--set", "acceptance.pass_rate=0.2")
    return res, out


def test_set_refused_in_one_line_with_exit_2(tmp_path):
    for item, named, expected in (("guidance.bogus=1", "guidance.bogus", "unknown key"),
                                  ("guidance.d_n_m=abc", "guidance.d_n_m", "finite number"),
                                  ("vehicles.7.gps=rtk", "vehicles.7", "index 0..4")):
        res = _cli(["run", "paper_v5_field", "--lockstep", "--out", str(tmp_path / "r"),
                    "--set", item], timeout=60)
        assert res.returncode == 2, (item, res.stderr)
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and named in lines[0] and expected in lines[0], (item, lines)
        assert "Traceback" not in res.stderr
    res = _cli(["campaign", "paper_v5_field", "--runs", "2", "--out", str(tmp_path / "c"),
                "--vary", "environment.wind_speed_mps=0:40"], timeout=60)
    # The wind's bound is 30 m/s (sitl.field.MAX_WIND_MPS): the range's top end is refused.
    assert res.returncode == 2 and "wind_speed_mps" in res.stderr and "30" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_seed_sets_every_seeded_process_and_set_wins():
    doc = {"navigation": {"gps": "standard", "seed": 0}, "radio": {"class": "wifi"},
           "faults": [{"kind": "bus_drop", "fraction": 0.1}, {"kind": "lose_vehicle", "sysid": 2},
                      {"kind": "position_noise", "sigma_m": 0.5}],
           "vehicles": [{"sysid": 1, "pos_ned_m": [0.0, 0.0, -100.0]}]}
    a = Overrides(seed=7).apply(doc)
    seeds = [a["navigation"]["seed"], a["radio"]["seed"], a["faults"][0]["seed"],
             a["faults"][2]["seed"]]
    assert len(set(seeds)) == 4 and all(0 <= s < 2 ** 63 for s in seeds)
    assert "seed" not in a["faults"][1]          # lose_vehicle draws nothing, has no seed key
    assert Overrides(seed=7).apply(doc) == a and Overrides(seed=8).apply(doc) != a
    assert doc["navigation"]["seed"] == 0        # the file's document is left alone
    assert a["vehicles"] == doc["vehicles"]      # no scatter asked: the starts stay
    moved = Overrides(seed=7, scatter_m=3.0).apply(doc)["vehicles"][0]["pos_ned_m"]
    assert moved != doc["vehicles"][0]["pos_ned_m"] and abs(moved[2] + 100.0) < 30.0
    won = Overrides((("navigation.seed", 5),), seed=7).apply(doc)
    assert won["navigation"]["seed"] == 5
    assert derived_seed(7, NAVIGATION) == a["navigation"]["seed"]


def test_campaign_keys_read_by_the_scenario_and_ignored_by_a_run():
    path = resolve_scenario("paper_v5_field")
    sc = scenario_mod.load(path, overrides=Overrides((("acceptance.campaign_runs", 50),
                                                      ("acceptance.pass_rate", 0.9))))
    assert (sc.campaign.campaign_runs, sc.campaign.pass_rate) == (50, 0.9)
    plain = scenario_mod.load(path)
    assert sc.acceptance == plain.acceptance        # a run's criteria: the same
    for bad in (("acceptance.pass_rate", 1.5), ("acceptance.pass_rate", 1.0),
                ("acceptance.campaign_runs", 0)):
        with pytest.raises(ConfigError, match=bad[0]):
            scenario_mod.load(path, overrides=Overrides((bad,)))


def test_a_seed_is_the_run():
    path = resolve_scenario("paper_v5_field")

    def figures(seed):
        ov = Overrides((("acceptance.from_s", 10),), seed)
        return figures_of(fly_scenario(scenario_mod.load(path, overrides=ov), ov, SHORT_S, None))
    a, b, c = figures(11), figures(11), figures(12)
    assert a == b
    assert a["slot_err_max_m"] != c["slot_err_max_m"]
    assert a["min_separation_m"] != c["min_separation_m"]


def test_campaign_rows_reproduce_and_the_worst_row_reflies(baseline, tmp_path):
    res, out = baseline
    assert res.returncode == 0, res.stderr        # acceptance met (see the fixture)
    assert "acceptance: PASS" in res.stdout
    rows = read_rows(out / CSV_FILE)
    assert [r["run"] for r in rows] == [0, 1, 2, 3] and [r["seed"] for r in rows] == [0, 1, 2, 3]
    assert len({r["slot_err_max_m"] for r in rows}) == 4      # each seed its own run
    # Flown again on one worker: the same file, byte for byte.
    res2, out2 = _campaign(tmp_path, "again", 4, "--set", "acceptance.campaign_runs=4",
                           "--set", "acceptance.pass_rate=0.2", jobs=1)
    assert res2.returncode == 0, res2.stderr
    assert (out2 / CSV_FILE).read_bytes() == (out / CSV_FILE).read_bytes()
    # The worst row, by the command the summary printed.
    command = re.search(r"re-fly it: (.*)", res.stdout).group(1)
    words = shlex.split(command)
    assert words[:2] == ["formation-swarm", "run"] and "--seed" in words
    k = int(words[words.index("--seed") + 1])
    refly = _cli(words[1:] + ["--quiet", "--out", str(tmp_path / "worst")])
    assert refly.returncode in (0, 1), refly.stderr
    again = figures_of(json.loads((tmp_path / "worst" / "metrics.json").read_text()))
    row = next(r for r in rows if r["run"] == k)
    assert again == {key: row[key] for key in again}
    worst_line = re.search(r"worst run: .*", res.stdout).group(0)
    assert f"slot error {again['slot_err_max_m']:.3f} m" in worst_line
    assert f"closest pair {again['min_separation_m']:.3f} m" in worst_line
    summary = json.loads((out / "campaign.json").read_text())
    assert summary["runs"] == 4 and summary["worst"]["run"] == k
    assert (out / "campaign_cdf.png").stat().st_size > 10_000


def test_a_weak_gain_shows_in_the_pass_rate_and_fails_the_acceptance(baseline, tmp_path):
    res, out = _campaign(tmp_path, "weak", None, *WEAK, "--set", "acceptance.campaign_runs=3",
                         "--set", "acceptance.pass_rate=0.2")
    assert res.returncode == 1, res.stderr       # 0 of 3: lower bound 0 < 0.2
    assert "acceptance: FAIL" in res.stdout
    weak = json.loads((out / "campaign.json").read_text())
    base = json.loads((baseline[1] / "campaign.json").read_text())
    assert weak["pass_rate"] < base["pass_rate"]
    assert weak["slot_err_max_m"]["p50"] > base["slot_err_max_m"]["p100"]


def _data_rows(path: Path) -> int:
    if not path.exists():
        return 0
    return max(0, len(path.read_text().splitlines()) - 1)


def test_ctrl_c_keeps_the_rows_and_resume_completes(tmp_path):
    out = tmp_path / "c"
    # pass_rate 0: no statistical bar, so a finished campaign exits 0 (paper_v5_field's
    # own, 0.95, cannot be bounded by 6 runs).
    args = ["campaign", "paper_v5_field", "--runs", "6", "--jobs", "1", "--out", str(out), *SHORT,
            "--set", "acceptance.pass_rate=0"]
    # SIGINT as a terminal's Ctrl-C delivers it, even when this test runs where it is
    # ignored (a background job): Python installs its handler only if it is not.
    proc = subprocess.Popen(CLI + args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 200.0
        while _data_rows(out / CSV_FILE) < 1:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no row within 200 s"
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "--resume" in err
    kept = read_rows(out / CSV_FILE)
    assert 1 <= len(kept) < 6
    res = _cli(["campaign", "paper_v5_field", "--runs", "6", "--jobs", "2", "--resume", str(out),
                *SHORT, "--set", "acceptance.pass_rate=0"])
    assert res.returncode == 0, res.stderr
    assert f"{6 - len(kept)} runs flown" in res.stdout
    rows = read_rows(out / CSV_FILE)
    assert [r["run"] for r in rows] == list(range(6))
    for r in kept:                                    # the finished rows are kept as they were
        assert rows[r["run"]] == r


def test_a_dask_cluster_gives_the_same_rows(baseline, tmp_path):
    distributed = pytest.importorskip("distributed")   # the test extra installs it
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None,
                                  worker_dashboard_address=None) as cluster:
        res, out = _campaign(tmp_path, "dask", None, "--cluster", cluster.scheduler_address,
                             "--set", "acceptance.campaign_runs=4",
                             "--set", "acceptance.pass_rate=0.2")
    assert res.returncode == 0, res.stderr
    assert (out / CSV_FILE).read_bytes() == (baseline[1] / CSV_FILE).read_bytes()


def test_summary_interval_and_grid_cells():
    plan = Plan("s", "s", 6, grids=(("guidance.d_n_m", (3, 5)),))
    rows = [{"run": k, "seed": k, "passed": k != 4, "failures": "", "guidance.d_n_m": (3, 5)[k % 2],
             "slot_err_max_m": float(k), "min_separation_m": 10.0 - k} for k in range(6)]
    acc = scenario_mod.Acceptance(slot_tol_m=10.0)
    doc = summarize(plan, rows, acc, scenario_mod.CampaignAcceptance(6, 0.5))
    # Wilson, 5 of 6, z = 1.95996: centre (5 + z^2/2) / (6 + z^2), half-width
    # z sqrt(5 * 1 / 6 + z^2 / 4) / (6 + z^2).
    z = 1.959963984540054
    centre, half = (5 + z * z / 2) / (6 + z * z), z * np.sqrt(5 / 6 + z * z / 4) / (6 + z * z)
    assert doc["pass_rate_ci95"] == pytest.approx([centre - half, centre + half], abs=1e-9)
    assert doc["acceptance"]["passed"] == (centre - half >= 0.5)
    assert doc["worst"]["run"] == 4                  # the failed one, whatever its figures
    cells = {g["cell"]["guidance.d_n_m"]: (g["passed"], g["runs"]) for g in doc["grid"]}
    assert cells == {3: (2, 3), 5: (3, 3)}
    assert plan.overrides(3).sets == (("guidance.d_n_m", 5),)
    assert os.path.basename(doc["worst"]["command"].split()[2]) == "s"
