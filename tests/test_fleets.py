"""Issue 10's acceptance fleets in lockstep: the paper's V flown (a) by ArduPlanes on
attitude output, (b) by PX4s on attitude output, (c) mixed (B1, B3, B5 ArduPlane; B2 PX4
on attitude; B4 PX4 on acceleration). Judged from the logs with pymavlink's mavutil and
the paper's geometry (d_e 10 m, Az +-20 deg, El 0), not from the run's own metrics; the
HEARTBEATs logged say each vehicle's firmware and mode."""
from __future__ import annotations

import math

import numpy as np
import pytest
from repo_support import REPO
from tlog_support import read_placed

from swarm.cli import main

FLEETS = REPO / "configs" / "fleets"
V = ((2, 1, 20.0), (3, 1, -20.0), (4, 2, 20.0), (5, 3, -20.0))
ARDUPILOT, PX4 = 3, 12                       # HEARTBEAT.autopilot
GUIDED, PX4_OFFBOARD = 15, 6 << 16


def _read(path):
    """(t_s, pos, vel) rows of GLOBAL_POSITION_INT in the scenario's NED frame, t_s its
    UTC (tlog_support: mavutil and pymap3d); and the last HEARTBEAT."""
    p = read_placed(path)
    return np.column_stack([p.utc_ms / 1000.0, p.pos_ned_m, p.vel_ned_mps]), p.heartbeat


@pytest.mark.parametrize("fleet, firmware", [
    ("paper_v5_ardupilot", {s: ARDUPILOT for s in range(1, 6)}),
    ("paper_v5_px4_attitude", {s: PX4 for s in range(1, 6)}),
    ("paper_v5_mixed", {1: ARDUPILOT, 2: PX4, 3: ARDUPILOT, 4: PX4, 5: ARDUPILOT}),
])
def test_fleet_forms_the_v_in_lockstep(fleet, firmware, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(FLEETS / f"{fleet}.toml"), "--lockstep", "--out", str(out),
                 "--quiet", "--no-figures"]) == 0
    assert "acceptance: PASS" in capsys.readouterr().out
    logs = {s: _read(out / f"vehicle_{s}.tlog") for s in range(1, 6)}
    for s, (_, hb) in logs.items():
        assert hb.autopilot == firmware[s]
        assert hb.custom_mode == (GUIDED if firmware[s] == ARDUPILOT else PX4_OFFBOARD)
    rows = {s: r for s, (r, _) in logs.items()}
    steady = rows[1][:, 0] >= rows[1][0, 0] + 40.0
    for follower, leader, az_c in V:
        lead, fol = rows[leader][steady], rows[follower][steady]
        assert np.array_equal(lead[:, 0], fol[:, 0])
        d = lead[:, 1:4] - fol[:, 1:4]
        assert np.max(np.abs(np.linalg.norm(d, axis=1) - 10.0)) <= 0.5
        psi = np.arctan2(lead[:, 5], lead[:, 4])        # the leader flies level: heading
        x = np.cos(psi) * d[:, 0] + np.sin(psi) * d[:, 1]
        y = -np.sin(psi) * d[:, 0] + np.cos(psi) * d[:, 1]
        az = np.degrees(np.arctan2(y, x))
        el = np.degrees(np.arctan2(-d[:, 2], np.hypot(x, y)))
        assert np.max(np.abs(az - az_c)) <= 2.0 and np.max(np.abs(el)) <= 2.0
        assert np.max(np.linalg.norm(lead[:, 4:7] - fol[:, 4:7], axis=1)) <= 0.5
    allpos = np.stack([rows[s][:, 1:4] for s in range(1, 6)])
    sep = min(np.min(np.linalg.norm(allpos[i] - allpos[j], axis=1))
              for i in range(5) for j in range(i + 1, 5))
    assert sep >= 2.0 and not math.isnan(sep)
