"""configs/faults/paper_v5_field_radio.toml distributed: the field V over a WiFi mesh
losing 20 % of the states, 150 ms late, holds within paper_v5_field's bounds, and the
run says what loss and latency its companions saw (radio.json, metrics.json)."""
from __future__ import annotations

import json
import math

import pytest
from judge_support import criteria_failures
from repo_support import REPO, our_processes

from swarm.cli import main
from swarm.report.run_report import radio_line

CONFIG = REPO / "configs" / "faults" / "paper_v5_field_radio.toml"


@pytest.mark.timeout(120)
def test_field_v_over_a_lossy_late_mesh_holds_and_reports_what_it_saw(tmp_path):
    # A private copy: its path marks our children in /proc. At x2: the radio runs on the
    # vehicles' clock, so it is the same radio in simulated time as at x1. Not x4: the
    # field plant (GNSS errors, turbulence) costs the SITL 0.2-0.3 of a core at x1
    # here, and x4 fell behind (x2.3) on two cores shared with another run.
    config = tmp_path / "radio_ci.toml"
    config.write_text(CONFIG.read_text().replace('id = "paper_v5_field_radio"', 'id = "ci_radio"'))
    out = tmp_path / "run"
    rc = main(["run", str(config), "--speedup", "2", "--out", str(out), "--quiet",
               "--no-figures"])
    assert our_processes(str(config)) == []
    m = json.loads((out / "metrics.json").read_text())
    assert criteria_failures(m) == [] and rc == (0 if m["passed"] else 1), m["failures"]
    r = json.loads((out / "radio.json").read_text())
    assert m["radio"] == r
    assert (r["class"], r["drop"], r["latency_ms"], r["seed"]) == ("wifi_mesh", 0.2, 150.0, 1)
    seen = r["seen"]
    # Five companions hear four peers at 25 Hz for about 60 s: ~24 000 states judged.
    # The link's draws lose 20 % of those that reach the radio: sigma 0.003, 4 sigma.
    assert seen["lost"] + seen["heard"] > 20_000
    reached = seen["heard"] + seen["link_lost"]         # taken, or lost by the draws
    assert abs(seen["link_lost"] / reached - 0.2) < 4 * math.sqrt(0.2 * 0.8 / 20_000)
    assert seen["loss"] == pytest.approx(seen["link_loss"] + seen["bus_loss"])
    # The rest is the bus's own: 0.3 % on a quiet machine, 1.9 % once when four test
    # workers shared the two cores (a companion that falls behind loses the oldest of its
    # ring, companion.bus_node). A machine that could not keep the pace loses more, which
    # says nothing of the radio; the run says it fell behind.
    assert seen["bus_loss"] >= 0.0
    if not m["pace"]["fell_behind"]:
        assert seen["bus_loss"] < 0.02
    # 150 +- 5 ms, released on the receiver's next fix after it (a 20 ms grid) and aged
    # by its clock, which is its last fix's: 150..150 + 20 + 20 ms.
    assert 150.0 <= seen["age_mean_ms"] <= 195.0
    assert seen["tx_dropped"] == 0                 # 75 kB/s a vehicle: far above 3 kB/s
    assert set(seen["vehicles"]) == {"1", "2", "3", "4", "5"}
    assert "radio wifi_mesh (drop 20 %, latency 150 +- 5 ms" in radio_line(r)
