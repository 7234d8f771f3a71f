"""A 30 m GNSS glitch on one follower mid-run (configs/faults/paper_v5_gps_glitch.toml):
beyond EK3_GLITCH_RAD its EKF steps, its companion refuses the fix (position_jump), no
setpoint goes out on it, the vehicle's failsafe holds it after COM_OF_LOSS_T (0.5 s),
the glitch ends and it rejoins; the closest pair, on truth, stays >= 2 m. In lockstep
(seconds), and distributed with the glitch sent as PARAM_SETs over the SITL's GCS link
(slow)."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest
from pymavlink import mavutil

from swarm.scenario.faults import JOURNAL
from tests.repo_support import REPO

SCENARIO = REPO / "configs" / "faults" / "paper_v5_gps_glitch.toml"
GLITCH_AT_S = 30.0


def _run(out, *mode) -> dict:
    r = subprocess.run([sys.executable, "-m", "swarm.cli", "run", str(SCENARIO), *mode,
                        "--duration", "45", "--out", str(out), "--quiet", "--no-figures"], cwd=REPO,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode in (0, 1), r.stderr
    return json.loads((out / "metrics.json").read_text())


@pytest.mark.timeout(300)
def test_lockstep_glitch_is_refused_held_and_rejoined(tmp_path):
    m = _run(tmp_path, "--lockstep")
    journal = json.loads((tmp_path / JOURNAL).read_text())
    assert journal["fixes"] == {"B4": {"fix_jumps": 1, "fix_position_jump": 1}}
    # No setpoint for COM_OF_LOSS_T after the glitch's first fix: hold; back once it ends.
    (t_hold, s_hold, m_hold), (t_back, s_back, m_back) = journal["mode_changes"]
    assert (s_hold, m_hold, s_back, m_back) == (4, "HOLD", 4, "OFFBOARD")
    assert t_hold == pytest.approx(GLITCH_AT_S + 0.5, abs=0.05)
    assert GLITCH_AT_S + 0.8 <= t_back <= GLITCH_AT_S + 2.0
    assert m["judged_on"] == "truth (SIM_STATE)"
    assert m["min_separation_m"] >= 2.0 and m["passed"], m["failures"]


def _modes(path):
    """(time s from the log's start, (main, sub) custom mode) of the autopilot's HEARTBEATs."""
    c = mavutil.mavlink_connection(str(path), dialect="common")
    out, t0 = [], None
    while (x := c.recv_match(type="HEARTBEAT")) is not None:
        t0 = x._timestamp if t0 is None else t0
        if x.get_srcComponent() == 1:
            mode = ((x.custom_mode >> 16) & 0xFF, (x.custom_mode >> 24) & 0xFF)
            if not out or out[-1][1] != mode:
                out.append((x._timestamp - t0, mode))
    return out


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_distributed_glitch_by_param_set(tmp_path):
    m = _run(tmp_path)
    assert m["judged_on"] == "truth (SIM_STATE)" and m["min_separation_m"] >= 2.0
    applied = [what for _, what in json.loads((tmp_path / JOURNAL).read_text())["applied"]]
    assert applied == ["gps_glitch 4 on", "gps_glitch 4 off"]
    after = [(t, mode) for t, mode in _modes(tmp_path / "vehicle_4.tlog") if t > GLITCH_AT_S - 1]
    # PX4 custom modes: AUTO (4) LOITER (3) is hold, OFFBOARD is 6.
    assert [mode for _, mode in after[:2]] == [(4, 3), (6, 0)]
    assert after[1][0] - after[0][0] < 3.0
