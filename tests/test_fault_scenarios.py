"""configs/faults/: each fault scenario meets its own criteria, checked again from the logs
with mavutil and hand geometry. Lockstep where the fault is in the bus or the plant
model, distributed (real processes, x4) where it needs them."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from judge_support import criteria_failures
from pymavlink import mavutil
from repo_support import REPO, our_processes
from tlog_support import read_placed

from messages.mavlink_profile import AUTOPILOT_COMPID, decode_px4_custom_mode, is_hold, is_offboard
from swarm.cli import main

FAULTS = REPO / "configs" / "faults"


def _run(tmp_path, name, *extra, config=None):
    out = tmp_path / name
    rc = main(["run", str(config or FAULTS / f"{name}.toml"), *extra, "--out", str(out), "--quiet",
               "--no-figures"])
    m = json.loads((out / "metrics.json").read_text())
    return rc, out, m


def _positions(path: Path, sysid: int) -> dict[int, np.ndarray]:
    """ms since the run's start -> position in the scenario's NED frame (tlog_support:
    mavutil and pymap3d), on the run's clock from the first SYSTEM_TIME, sent at the start."""
    p = read_placed(path, sysid)
    return {int(t - p.first_utc_ms): x for t, x in zip(p.utc_ms, p.pos_ned_m)}


def _at(track: dict[int, np.ndarray], t_ms: np.ndarray) -> np.ndarray:
    """A track's positions linearly interpolated at the given times, so that comparing
    two vehicles of a distributed run does not rely on their samples sharing instants
    (a stream may fall behind on one of them, or they may be flown by different
    processes); lockstep logs share them by construction."""
    keys = np.array(sorted(track), dtype=float)
    pos = np.array([track[k] for k in sorted(track)])
    return np.column_stack([np.interp(t_ms, keys, pos[:, j]) for j in range(3)])


def _slot_az_deg(p_leader, p_follower):
    # Leader flying north (straight and level): s_LF = leader - follower, Az = atan2(E, N).
    d = p_leader - p_follower
    return math.degrees(math.atan2(d[1], d[0]))


def test_lose_b2_b4_reattaches_to_b1_and_keeps_the_v(tmp_path):
    rc, out, m = _run(tmp_path, "paper_v5_lose_b2", "--lockstep")
    assert rc == 0 and m["passed"], m["failures"]
    # B4's new slot to B1 composes B4->B2 (10 m, Az +20) and B2->B1 (10 m, Az +20): the
    # same vector twice, so 20 m at Az +20 deg, El 0 (graph.slot_to, worked by hand).
    b1 = _positions(out / "vehicle_1.tlog", 1)
    b4 = _positions(out / "vehicle_4.tlog", 4)
    for ms in range(50_000, 60_001, 1000):
        d = b1[ms] - b4[ms]
        assert abs(np.linalg.norm(d) - 20.0) < 0.5
        assert abs(_slot_az_deg(b1[ms], b4[ms]) - 20.0) < 2.0
    b4m = m["followers"]["B4"]
    assert b4m["leader_at_end"] == "B1" and b4m["recover_s"][0] <= 15.0
    assert m["followers"]["B2"]["left_formation_s"] == pytest.approx(29.9, abs=0.11)
    # Nobody closer than 2 m among the vehicles the formation can see (B2 until 30 s).
    pos = {s: _positions(out / f"vehicle_{s}.tlog", s) for s in range(1, 6)}
    worst = min(np.linalg.norm(pos[a][ms] - pos[b][ms])
                for ms in pos[1] for a in range(1, 6) for b in range(a + 1, 6)
                if ms in pos[a] and ms in pos[b] and (2 not in (a, b) or ms < 30_000))
    assert worst > 2.0 and worst == pytest.approx(m["min_separation_m"], abs=0.3)
    # B2's companion stopped commanding at 30 s: HOLD after the 0.5 s setpoint timeout.
    j = json.loads((out / "faults.json").read_text())
    assert j["mode_changes"] == [[pytest.approx(30.5, abs=0.021), 2, "HOLD"]]


def test_lossy_bus_keeps_the_v_and_counts_what_it_lost(tmp_path):
    rc, out, m = _run(tmp_path, "paper_v5_lossy_bus", "--lockstep")
    assert rc == 0 and m["passed"], m["failures"]
    bus = m["fault_journal"]["bus"]
    # 5 senders, 1501 states each (25 Hz over 60 s), each offered to the receivers whose
    # bus interest takes it (companion.interest): always down the chains (B1 to B2..B5,
    # B2 to B4, B3 to B5: 6 links), all 20 pairs while they are within a cell of each
    # other. 20 % of those dropped (binomial over > 9000, 4 sigma < 0.017).
    assert 6 * 1501 <= bus["sent"] <= 20 * 1501
    assert bus["dropped"] / bus["sent"] == pytest.approx(0.2, abs=0.017)
    assert bus["delivered"] <= bus["sent"] - bus["dropped"]
    stale = sum(c["states_stale"] for c in m["fault_journal"]["controllers"].values())
    assert bus["reordered"] > 0 and stale >= bus["reordered"]
    for f in m["followers"].values():
        assert f["distance_err_max_m"] < 0.5 and f["azimuth_err_max_deg"] < 2.0


def test_moderate_turbulence_rms_distance_error_under_1_m(tmp_path):
    rc, out, m = _run(tmp_path, "paper_v5_turbulence", "--lockstep",
                      config=REPO / "configs" / "paper_v5_turbulence.toml")
    assert rc == 0 and m["passed"], m["failures"]
    for f in m["followers"].values():
        assert f["distance_err_rms_m"] < 1.0
    # The air moved: with sigma_u 2.1 m/s and sigma_w 1.5 m/s the formation is visibly
    # shaken (a clean run's errors are below 0.01 m), yet nobody comes within 2 m.
    assert max(f["distance_err_max_m"] for f in m["followers"].values()) > 0.1
    assert m["min_separation_m"] > 2.0


def test_link_cut_lockstep_hold_then_offboard(tmp_path):
    rc, out, m = _run(tmp_path, "paper_v5_link_cut", "--lockstep")
    assert rc == 0 and m["passed"], m["failures"]
    # Cut at 30 s: the last setpoint at 29.98 s, HOLD once it is older than 0.5 s (the
    # first 50 Hz tick after 30.48 s is 30.50 s). Back at 33 s: OFFBOARD asked after
    # 5 setpoints, i.e. on the tick of 33.08 s.
    changes = m["fault_journal"]["mode_changes"]
    assert [c[1:] for c in changes] == [[3, "HOLD"], [3, "OFFBOARD"]]
    assert changes[0][0] == pytest.approx(30.5, abs=0.021)
    assert changes[1][0] == pytest.approx(33.08, abs=0.021)


def _modes(path: Path, sysid: int) -> list[tuple[float, str]]:
    """(seconds since the log's first record, mode) each time B<sysid>'s autopilot
    HEARTBEAT changes mode, read with mavutil; PX4 modes by messages.mavlink_profile."""
    log = mavutil.mavlink_connection(str(path))
    out, t0, last = [], None, None
    while (msg := log.recv_match()) is not None:
        t0 = msg._timestamp if t0 is None else t0
        if (msg.get_type() != "HEARTBEAT" or msg.get_srcSystem() != sysid
                or msg.get_srcComponent() != AUTOPILOT_COMPID):
            continue
        mode = decode_px4_custom_mode(msg.custom_mode)
        name = "HOLD" if is_hold(mode) else "OFFBOARD" if is_offboard(mode) else str(mode)
        if name != last:
            out.append((msg._timestamp - t0, name))
            last = name
    log.close()
    return out


def test_link_cut_distributed_hold_then_offboard_and_no_collision(tmp_path):
    config = tmp_path / "link_cut_dist.toml"
    config.write_text((FAULTS / "paper_v5_link_cut.toml").read_text().replace(
        'id = "paper_v5_link_cut"', 'id = "ci_link_cut"'))
    rc, out, m = _run(tmp_path, "cut", "--speedup", "4", config=config)
    assert our_processes(str(config)) == []
    assert criteria_failures(m) == [] and rc == (0 if m["passed"] else 1), m["failures"]
    # The SITL's own log: OFFBOARD from the start, HOLD within the cut, OFFBOARD again
    # after it. Timed from when the launcher actually cut and restored the relay (it
    # reads the simulated clock off the bus, so under load it acts a little late): HOLD
    # shows 0.5 s (setpoint timeout) to 0.5 + 1 s (the 1 Hz HEARTBEAT) after the cut;
    # OFFBOARD within the companion's 1 s retry plus a HEARTBEAT after the link is back.
    j = json.loads((out / "faults.json").read_text())
    (t_cut, what_cut), (t_end, what_end) = j["applied"]
    assert (what_cut, what_end) == ("link_cut 3", "link_cut 3 ends")
    # The journal keeps ms (round(t, 3)): 33.135 - 30.135 is 2.9999999999999964 in floats.
    assert 30.0 <= t_cut and t_end - t_cut >= 3.0 - 1e-9
    modes = _modes(out / "vehicle_3.tlog", 3)
    # The first HOLD after the cut and the first OFFBOARD after that. (A CPU-starved
    # companion at x4 can miss the 0.5 s setpoint timeout later on too, once seen in a
    # loaded full-suite run: a real fallback, taken back the same way, not this cut's.)
    assert [n for t, n in modes if t < t_cut][-1] == "OFFBOARD"
    t_hold = next(t for t, n in modes if t >= t_cut and n == "HOLD")
    t_back = next(t for t, n in modes if t > t_hold and n == "OFFBOARD")
    assert t_cut + 0.45 < t_hold < t_cut + 1.6
    assert t_end < t_back < t_end + 2.6
    relay = j["relays"]["3"]
    assert relay["dropped_to_companion"] > 0 and relay["passed_to_vehicle"] > 0
    # B5 (follower of B3) never within 2 m of B3, from the logs by hand.
    b3 = _positions(out / "vehicle_3.tlog", 3)
    b5 = _positions(out / "vehicle_5.tlog", 5)
    t5 = np.array(sorted(b5), dtype=float)
    t5 = t5[(t5 >= min(b3)) & (t5 <= max(b3))]
    assert len(t5) > 1000
    b5_at = np.array([b5[int(k)] for k in t5])
    assert np.min(np.linalg.norm(_at(b3, t5) - b5_at, axis=1)) > 2.0


def test_kill_companion_distributed_b4_reattaches(tmp_path):
    config = tmp_path / "kill_b2.toml"
    config.write_text((FAULTS / "paper_v5_lose_b2.toml").read_text()
                      .replace('kind = "lose_vehicle"', 'kind = "kill_companion"')
                      .replace('id = "paper_v5_lose_b2"', 'id = "ci_kill_b2"'))
    rc, out, m = _run(tmp_path, "kill", "--speedup", "4", config=config)
    assert our_processes(str(config)) == []
    assert criteria_failures(m) == [] and rc == (0 if m["passed"] else 1), m["failures"]
    applied = json.loads((out / "faults.json").read_text())["applied"]
    # The launcher applies it when it sees the simulated clock pass 30 s on the bus: a
    # 50 ms wall-clock poll is 0.2 s simulated at x4, more on a loaded machine.
    assert applied[0][1] == "kill_companion 2" and 30.0 <= applied[0][0] < 31.0
    b1 = _positions(out / "vehicle_1.tlog", 1)
    b4 = _positions(out / "vehicle_4.tlog", 4)
    last = max(k for k in b4 if k <= max(b1))
    assert last > 55_000
    p1 = _at(b1, np.array([float(last)]))[0]
    assert abs(np.linalg.norm(p1 - b4[last]) - 20.0) < 0.5
    assert abs(_slot_az_deg(p1, b4[last]) - 20.0) < 2.0
    assert _modes(out / "vehicle_2.tlog", 2)[-1][1] == "HOLD"


def test_v9_turn_lose_b4_in_the_turn_keeps_the_v(tmp_path):
    # B4 lost halfway round the 180 deg turn: B6 takes its composed slot behind B2,
    # 20 m at Az +20 deg (two 10 m, +20 deg steps), and the V closes up.
    rc, out, m = _run(tmp_path, "v9lose", "--lockstep", config=FAULTS / "v9_turn_lose_b4.toml")
    assert rc == 0 and m["passed"], m["failures"]
    b6 = m["followers"]["B6"]
    assert b6["leader_at_end"] == "B2" and m["followers"]["B4"]["left_formation_s"] < 32.1
    b2 = _positions(out / "vehicle_2.tlog", 2)
    b6p = _positions(out / "vehicle_6.tlog", 6)
    times = sorted(k for k in b6p if k in b2)
    last, before = times[-1], times[-26]
    assert abs(np.linalg.norm(b2[last] - b6p[last]) - 20.0) < 0.2
    # Az of s_LF in the leader's heading frame (level flight), heading from its track:
    # the V flies south after the turn, so x = along that heading, y = to its right.
    dn, de = (b2[last] - b2[before])[:2]
    psi = math.atan2(de, dn)
    assert abs(abs(math.degrees(psi)) - 180.0) < 5.0
    s = b2[last] - b6p[last]
    x = math.cos(psi) * s[0] + math.sin(psi) * s[1]
    y = -math.sin(psi) * s[0] + math.cos(psi) * s[1]
    assert abs(math.degrees(math.atan2(y, x)) - 20.0) < 1.0
