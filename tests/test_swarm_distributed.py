"""formation-swarm run (distributed): real formation-sitl and formation-companion
processes on UDP and Zenoh, judged from the SITL's tlogs, compared with lockstep."""
from __future__ import annotations

import json

from judge_support import criteria_failures
from repo_support import REPO, our_processes

from swarm.cli import main

CONFIG = REPO / "configs" / "paper_v5.toml"


def test_distributed_paper_v5_meets_criteria_and_agrees_with_lockstep(tmp_path):
    # A private copy of the scenario: its path marks our children in /proc.
    config = tmp_path / "paper_v5_dist.toml"
    config.write_text(CONFIG.read_text().replace('id = "paper_v5"', 'id = "ci_dist"'))
    dist, lock = tmp_path / "dist", tmp_path / "lock"
    rc = main(["run", str(config), "--speedup", "4", "--out", str(dist), "--quiet",
               "--no-figures"])
    assert our_processes(str(config)) == []   # nothing left behind
    assert main(["run", str(config), "--lockstep", "--out", str(lock), "--quiet",
                 "--no-figures"]) == 0
    d = json.loads((dist / "metrics.json").read_text())
    k = json.loads((lock / "metrics.json").read_text())
    assert d["mode"] == "distributed" and criteria_failures(d) == [], d["failures"]
    assert rc == (0 if d["passed"] else 1)
    # The agreement: steady-state errors within 0.3 m and 1 deg of lockstep's.
    for name, fd in d["followers"].items():
        fk = k["followers"][name]
        assert abs(fd["distance_mean_m"] - fk["distance_mean_m"]) < 0.3
        assert abs(fd["distance_err_max_m"] - fk["distance_err_max_m"]) < 0.3
        assert abs(fd["azimuth_mean_deg"] - fk["azimuth_mean_deg"]) < 1.0
        assert abs(fd["elevation_mean_deg"] - fk["elevation_mean_deg"]) < 1.0
    # Each vehicle's tlog is the SITL's, with what it received from its companion too.
    for s in range(1, 6):
        assert (dist / f"vehicle_{s}.tlog").stat().st_size > 100_000
