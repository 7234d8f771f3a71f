"""The paper's V flown over three hosts (Linux network namespaces) through one Zenoh
router, and one host's network link down for 3 s; judged from the SITLs' tlogs.

One run serves both of the issue's checks, in windows that do not overlap: its first
60 s are the paper's scenario exactly (nothing later can change them), judged by the
paper's criteria; the link of host 2 then goes down, and after it comes back the
formation is judged again. One run instead of two saves a start-up and a convergence
(some 40 s at x1). It runs at x1: at x2 every host kept the pace over the run, but on
a loaded 2-core machine the three SITLs stalled for up to 1.3 s, out of step with each
other, and the formation broke (docs/several-hosts.md).

Split 2 + 2 + 1: host 1 flies B1 (the main leader) and B2, host 2 B3 and B4, host 3 B5.
Every leader link but B2's crosses hosts (B3 -> B1, B4 -> B2, B5 -> B3). With host 2
cut off, B3 and B4 have no live leader up their chains: they hold course, altitude and
speed; B5 loses B3 and re-links to B1 at the composed slot; B1 and B2 fly on.

A second run flies the nine-vehicle turn (configs/v9_turn.toml) over the same three
hosts and cuts one host off for 3 s in the middle of the turn: the first of its two
vehicles loses its leader in the bank (the second, on the same host, follows it on),
and so does the first of the two behind them on the third host; after the link is back
every follower must be back in the V, and no two aircraft may ever have come closer
than the scenario's 3 m.

Numbers from the paper's scenario (configs/paper_v5.toml): d_e = 10 m, Az_c = +20 deg
(B2, B4) and -20 deg (B3, B5), El_c = 0; criteria from 40 s to 60 s: |d - d_e| <= 0.5 m,
|Az err| <= 2 deg, |El err| <= 2 deg, |v_L - v_F| <= 0.5 m/s, every follower settled
by 30 s, any two vehicles >= 2 m apart.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest
from companion_support import wait_for
from netns_support import ROUTER_PORT, read_liveliness
from repo_support import REPO
from tlog_support import read_placed
from tls_support import deployed, make_ca_and_node

from swarm.cli import main

# xdist: one worker: one set of namespaces at a time, their swarms not sharing the cores
pytestmark = [pytest.mark.multihost, pytest.mark.timeout(240), pytest.mark.xdist_group("netns")]

CONFIG = REPO / "configs" / "paper_v5.toml"
SPLIT = {1: [1, 2], 2: [3, 4], 3: [5]}      # host -> its vehicles
LEADER = {2: 1, 3: 1, 4: 2, 5: 3}
AZ_CMD_DEG = {2: 20.0, 3: -20.0, 4: 20.0, 5: -20.0}
D_E_M = 10.0
SPEEDUP = 1.0            # x2 held the pace but not the hosts' step on a loaded 2-core machine
DURATION_S = 80.0
AHEAD_S = 30.0           # the start instant this far ahead: every host started by then, on a
                         # loaded CI machine too (12 s was not: companions missed the bus)
CUT_HOST = 2
CUT_AT_S = 62.0          # simulated: after the paper's 60 s
CUT_WALL_S = 3.0         # the link is down this long on the wall clock (the issue's 3 s)
REFORM_S = 8.0           # re-formed this long (simulated) after the link is back
GRID_HZ = 10.0


def _swarm_key(tmp_path):
    """One key file for every host (bus signing), private as the launcher requires."""
    key = tmp_path / "swarm.key"
    key.write_bytes(os.urandom(32))
    key.chmod(0o600)
    return key


def _router(ns, tmp_path, endpoints, *extra, what="the router"):
    """The swarm's Zenoh router in its own namespace, listening on ``endpoints``."""
    log = tmp_path / "router.log"
    listen = [a for ep in endpoints for a in ("--listen", ep)]
    router = ns.python(ns.router_ns, ["-m", "swarm.cli", "router", *listen, *extra], log)
    wait_for(lambda: router.poll() is not None or b"listening on" in log.read_bytes(), 30.0, what)
    assert router.poll() is None, log.read_text()
    return router


def _observer(ns, tmp_path, endpoint, swarm_id, lifetime_s):
    """What the bus itself sees: a client of the router logging the swarm's liveliness."""
    seen = tmp_path / "liveliness.txt"
    ns.python(ns.router_ns, [str(REPO / "tests" / "netns_support.py"), "observe", endpoint,
                             swarm_id, str(seen), str(lifetime_s)], tmp_path / "observer.log")
    wait_for(lambda: seen.exists() and b"READY" in seen.read_bytes(), 30.0, "the observer")
    return seen


def _warm_sitl(config) -> None:
    """The SITL's numba kernels compiled and cached first (a fresh checkout compiles for
    half a minute): the start instant need only cover a warm start of every host."""
    warm = subprocess.run([sys.executable, "-m", "sitl.cli", "--scenario", str(config),
                           "--only", "1", "--duration", "0.05", "--quiet"],
                          capture_output=True, text=True, timeout=180, cwd=REPO)
    assert warm.returncode == 0, warm.stderr


def _launch(ns, hosts, tmp_path, config, split, endpoints, start, key, speedup, duration_s,
            *extra):
    """One ``formation-swarm run --only`` per host, all from the ``start`` instant; the
    hosts' run folders and launcher processes."""
    dirs, launchers = {}, []
    for host in hosts:
        dirs[host.k] = tmp_path / f"host{host.k}"
        launchers.append(ns.python(host.ns, [
            "-m", "swarm.cli", "run", str(config), "--only", ",".join(map(str, split[host.k])),
            "--zenoh-connect", endpoints[host.k], *extra, "--start-utc", f"{start:.3f}",
            "--bus-key", str(key), "--speedup", str(speedup), "--duration", str(duration_s),
            "--out", str(dirs[host.k])], tmp_path / f"host{host.k}.log"))
    return dirs, launchers


def _errors(pos, vel, f, lead, d_e_m, az_cmd_deg):
    """|d - d_e|, |Az - Az_c| (deg), |El - 0| (deg), |v_L - v_F| of follower f against
    ``lead`` at slot (d_e_m, az_cmd_deg, 0): s_LF = p_L - p_F in the leader's velocity
    frame (x along its velocity, y to its right, z down), Az = atan2(y, x),
    El = atan2(-z, hypot(x, y)); a follower on the leader's left sees it to the right."""
    s = pos[lead] - pos[f]
    v = vel[lead]
    chi = np.arctan2(v[:, 1], v[:, 0])
    gam = np.arctan2(-v[:, 2], np.hypot(v[:, 0], v[:, 1]))
    fwd = np.column_stack([np.cos(gam) * np.cos(chi), np.cos(gam) * np.sin(chi), -np.sin(gam)])
    right = np.column_stack([-np.sin(chi), np.cos(chi), np.zeros_like(chi)])
    down = np.cross(fwd, right)
    x, y, z = (np.sum(s * e, axis=1) for e in (fwd, right, down))
    az = np.degrees(np.arctan2(y, x))
    el = np.degrees(np.arctan2(-z, np.hypot(x, y)))
    return (np.abs(np.linalg.norm(s, axis=1) - d_e_m), np.abs(az - az_cmd_deg), np.abs(el),
            np.linalg.norm(vel[lead] - vel[f], axis=1))


def _tracks(dirs: dict[int, object], start_utc_s: float, t: np.ndarray, split=None,
            duration_s: float = DURATION_S):
    """Every vehicle's position and velocity on grid ``t`` (simulated s from the shared
    start instant), each read from the tlog of the host that flew it."""
    pos, vel = {}, {}
    for host, sysids in (split or SPLIT).items():
        for s in sysids:
            placed = read_placed(dirs[host] / f"vehicle_{s}.tlog", s)
            ts = placed.utc_ms / 1000.0 - start_utc_s
            assert ts[0] < 0.5 and ts[-1] > duration_s - 0.5, f"B{s}: logged {ts[0]}..{ts[-1]} s"
            pos[s] = np.column_stack([np.interp(t, ts, placed.pos_ned_m[:, k]) for k in range(3)])
            vel[s] = np.column_stack([np.interp(t, ts, placed.vel_ned_mps[:, k]) for k in range(3)])
    return pos, vel


def _wait_wall(until_s: float, launchers) -> None:
    """Until the wall clock reads ``until_s`` (the shared start instant makes wall time
    simulated time), failing early if a host's launcher has died."""
    def due():
        dead = [p.args for p in launchers if p.poll() is not None]
        assert not dead, f"a host's launcher ended early: {dead}"
        return time.time() >= until_s
    wait_for(due, until_s - time.time() + 30.0, f"wall clock {until_s:.1f}")


def test_paper_v_over_three_hosts_with_one_link_down(three_hosts, tmp_path):
    ns = three_hosts
    config = tmp_path / "paper_v5_hosts.toml"      # a private copy: its own swarm id
    swarm_id = f"mh{os.getpid()}"
    config.write_text(CONFIG.read_text().replace('id = "paper_v5"', f'id = "{swarm_id}"'))
    key = _swarm_key(tmp_path)
    _router(ns, tmp_path, [h.router_endpoint for h in ns.hosts])
    seen = _observer(ns, tmp_path, ns.hosts[0].router_endpoint, swarm_id,
                     AHEAD_S + DURATION_S / SPEEDUP + 30.0)
    _warm_sitl(config)
    start = round(time.time() + AHEAD_S, 3)
    endpoints = {h.k: h.router_endpoint for h in ns.hosts}
    dirs, launchers = _launch(ns, ns.hosts, tmp_path, config, SPLIT, endpoints, start, key,
                              SPEEDUP, DURATION_S)

    cut = ns.hosts[CUT_HOST - 1]
    _wait_wall(start + CUT_AT_S / SPEEDUP, launchers)
    down_wall = time.time()
    ns.set_link(cut, up=False)
    assert not ns.link_is_up(cut)
    _wait_wall(down_wall + CUT_WALL_S, launchers)
    ns.set_link(cut, up=True)
    up_wall = time.time()
    assert ns.link_is_up(cut)

    for host, p in zip(ns.hosts, launchers):
        p.wait(timeout=DURATION_S / SPEEDUP + 60.0)
        log = (tmp_path / f"host{host.k}.log").read_text()
        # Each host judges its own share (host 1: B2 behind B1, never cut from it).
        assert p.returncode == 0, f"host {host.k}:\n{log}"
        m = json.loads((dirs[host.k] / "metrics.json").read_text())
        assert m["vehicles"] == SPLIT[host.k]
        assert not m["pace"]["fell_behind"], f"host {host.k} could not keep x{SPEEDUP:g}: {log}"

    # The bus saw host 2's companions go when its link went down and come back after,
    # and nobody else leave.
    in_run = (start, start + (DURATION_S - 1.0) / SPEEDUP)     # not the companions' ends
    events = [(t_, kind, s) for t_, kind, s in read_liveliness(seen) if in_run[0] < t_ < in_run[1]]
    for s in SPLIT[CUT_HOST]:
        gone = [t_ for t_, kind, s_ in events if s_ == s and kind == "DELETE"]
        back = [t_ for t_, kind, s_ in events if s_ == s and kind == "PUT" and t_ > up_wall]
        # Gone within a lease (1 s) of the cut, give or take a loaded router's slack.
        assert gone and down_wall < gone[0] < up_wall + 2.0, f"B{s} left the bus at {gone}"
        back = [t_ for t_ in back if t_ > gone[0]]
        assert back and back[0] - up_wall < 5.0, f"B{s} back at {back}"
    assert {s for _, kind, s in events if kind == "DELETE"} == set(SPLIT[CUT_HOST]), \
        [(round(t_ - down_wall, 3), kind, s) for t_, kind, s in events]   # s after the cut

    # Simulated time of the cut: the wall clock from the shared start instant, x speedup.
    cut_from, cut_to = ((w - start) * SPEEDUP for w in (down_wall, up_wall))
    assert 60.0 < cut_from and cut_to + REFORM_S + 2.0 < DURATION_S
    t = np.arange(0.0, DURATION_S - 0.2, 1.0 / GRID_HZ)
    pos, vel = _tracks(dirs, start, t)

    # (1) The paper's criteria on the paper's 60 s.
    steady = (t >= 40.0) & (t <= 60.0)
    settled = (t >= 30.0) & (t <= 60.0)
    for f, lead in LEADER.items():
        e_d, e_az, e_el, e_v = _errors(pos, vel, f, lead, D_E_M, AZ_CMD_DEG[f])
        assert np.all(e_d[settled] <= 0.5), f"B{f}: |d - d_e| up to {e_d[settled].max():.2f} m"
        assert np.all(e_az[settled] <= 2.0), f"B{f}: Az error up to {e_az[settled].max():.2f} deg"
        assert np.all(e_el[settled] <= 2.0), f"B{f}: El error up to {e_el[settled].max():.2f} deg"
        assert np.all(e_v[steady] <= 0.5), f"B{f}: |dv| up to {e_v[steady].max():.2f} m/s"

    # (2) Host 2 cut off. Judged from 1 s (simulated) after the cut began: the
    # followers drop a leader whose state is 0.5 s old (max_state_age_s).
    during = (t >= cut_from + 1.0) & (t <= cut_to)
    k0 = int(np.searchsorted(t, cut_from))
    for s in SPLIT[CUT_HOST]:            # B3, B4 hold the velocity they had
        dv = np.linalg.norm(vel[s][during] - vel[s][k0], axis=1)
        assert np.all(dv <= 0.5), f"B{s} held its velocity within {dv.max():.2f} m/s"
    e_d, e_az, e_el, _ = _errors(pos, vel, 2, 1, D_E_M, 20.0)     # B2 behind B1 as before
    assert e_d[during].max() <= 0.5 and e_az[during].max() <= 2.0 and e_el[during].max() <= 2.0
    # B5 at B1's composed slot: two legs of 10 m at -20 deg in line are 20 m at -20 deg;
    # each leg may be off by the paper's tolerance, so the sum of two.
    e_d, e_az, e_el, _ = _errors(pos, vel, 5, 1, 2 * D_E_M, -20.0)
    assert e_d[during].max() <= 1.0, f"B5 |d - 20 m| up to {e_d[during].max():.2f} m"
    assert e_az[during].max() <= 2.0 and e_el[during].max() <= 2.0

    # After: everyone back in the V within REFORM_S of the link's return.
    after = t >= cut_to + REFORM_S
    for f, lead in LEADER.items():
        e_d, e_az, e_el, e_v = _errors(pos, vel, f, lead, D_E_M, AZ_CMD_DEG[f])
        assert e_d[after].max() <= 0.5 and e_az[after].max() <= 2.0, \
            f"B{f} after the cut: |d - d_e| {e_d[after].max():.2f} m, Az {e_az[after].max():.2f} deg"
        assert e_el[after].max() <= 2.0 and e_v[after].max() <= 0.5

    closest = min(np.linalg.norm(pos[a] - pos[b], axis=1).min()
                  for a in pos for b in pos if a < b)
    assert closest >= 2.0, f"closest approach {closest:.2f} m"

    # The hosts' folders merged: one report over the whole swarm (its window runs to the
    # end, over the cut, so its verdict is not the paper's: its contents are checked).
    merged = tmp_path / "merged"
    assert main(["report", *(str(dirs[k]) for k in sorted(dirs)), "--out", str(merged)]) in (0, 1)
    m = json.loads((merged / "metrics.json").read_text())
    assert m["vehicles"] == [1, 2, 3, 4, 5] and not m["not_judged"]
    assert set(m["followers"]) == {"B2", "B3", "B4", "B5"}
    assert m["min_separation_m"] == pytest.approx(closest, abs=0.3)
    assert set(m["hosts"]) == {str(d) for d in dirs.values()}
    assert "fig4_distance.png" in m["figures"]


def test_only_names_the_flag_the_value_and_the_sysids(capsys):
    assert main(["run", str(CONFIG), "--only", "1,9", "--zenoh-connect", "tcp/10.231.1.1:7447",
                 "--start-utc", str(time.time() + 60), "--insecure"]) == 2
    err = capsys.readouterr().err
    assert "--only 1,9" in err and "'9'" in err and "1, 2, 3, 4, 5" in err
    assert "Traceback" not in err
    assert main(["run", str(CONFIG), "--only", "1,2"]) == 2
    assert "--zenoh-connect" in capsys.readouterr().err
    assert main(["run", str(CONFIG), "--only", "1", "--zenoh-connect", "tcp/10.231.1.1:7447",
                 "--start-utc", "yesterday", "--insecure"]) == 2
    assert "--start-utc yesterday" in capsys.readouterr().err


def test_merging_refuses_folders_of_different_runs(tmp_path, capsys):
    def host(name, scenario_text, vehicles):
        d = tmp_path / name
        d.mkdir()
        (d / "scenario.toml").write_text(scenario_text)
        (d / "metrics.json").write_text(json.dumps({"vehicles": vehicles}))
        return str(d)
    text = CONFIG.read_text()
    a, b = host("a", text, [1, 2]), host("b", text.replace("60.0", "61.0"), [3, 4, 5])
    c = host("c", text, [2, 3])
    out = str(tmp_path / "merged")
    assert main(["report", a, b, "--out", out]) == 2
    assert "not the scenario of" in capsys.readouterr().err
    assert main(["report", a, c, "--out", out]) == 2
    assert "vehicle 2 flown by" in capsys.readouterr().err
    assert main(["report", a, c]) == 2
    assert "--out" in capsys.readouterr().err


TURN_CONFIG = REPO / "configs" / "v9_turn.toml"
# Host 1 flies the main leader and the arm outside the turn, host 2 the inside arm's
# first two, host 3 its last two: cut off, host 2's B3 loses B1 in the bank (and B5,
# behind it on the same host, follows B3 on), while host 3's B7 loses B5.
TURN_SPLIT = {1: [1, 2, 4, 6, 8], 2: [3, 5], 3: [7, 9]}
TURN_LEADER = {2: 1, 3: 1, 4: 2, 5: 3, 6: 4, 7: 5, 8: 6, 9: 7}
TURN_AZ_CMD_DEG = {2: 20.0, 3: -20.0, 4: 20.0, 5: -20.0, 6: 20.0, 7: -20.0, 8: 20.0, 9: -20.0}
TURN_CUT_HOST = 2
# B1 flies 337 m north at 15 m/s, then the 180 deg turn of 2 x 99 m of arc (63.0 m
# radius): 22.5 s to 35.7 s. B3 and B5 follow it into the bank 0.7 and 1.3 s later.
TURN_CUT_AT_S = 26.0
TURN_CUT_S = 3.0         # simulated: the issue's 3 s
# Half real time: nine companions and three SITLs at x1 on a loaded 2-core machine let
# one host fall half a second behind the others, and its states then reach the other
# hosts too old to use (max_state_age_s): the fault judged would be the machine's.
TURN_SPEEDUP = 0.5
TURN_REFORM_S = 12.0     # back in the V this long (simulated) after the link is back
TURN_DURATION_S = 46.0
TURN_DISTANCE_TOL_M = 2.0    # v9_turn's [acceptance]: distance_tol_m ...
TURN_SEPARATION_M = 3.0      # ... and min_separation_m
# ... and slot_tol_m = 2.5 m as an angle at 10 m (2.5 / 10 rad): on its side of the V.
# Az is in the leader's current velocity frame, so just out of the turn it reads 5-10
# deg off for a follower on its slot on the leader's path.
TURN_AZ_TOL_DEG = 14.0


# Issue 29 part 5's acceptance: fails today (B5 1.32 m from B6 a second after its host's
# link is back, B3, B5, B7, B9 not back in the V by 41 s; docs/scenarios.md), so it runs
# only when asked for: pytest -m open_issue.
@pytest.mark.open_issue
@pytest.mark.timeout(300)       # 30 s to the start instant, 92 s of flight, three reports
def test_nine_vehicle_turn_over_three_hosts_with_one_cut_off_in_the_turn(three_hosts, tmp_path):
    """v9_turn at half real time (TURN_SPEEDUP), host 2 cut off for 3 s (simulated) from
    26 s, mid-turn: judged on the fault, not the machine.
    Its companions leave the bus and come back; every follower is back within the
    scenario's distance tolerance of the one ahead of it (and its Az) from 12 s after
    the link is back; no pair ever closer than 3 m; nothing left behind (the fixture's
    teardown removes the namespaces and every process started in them)."""
    ns = three_hosts
    port = ROUTER_PORT + 2               # the other tests' routers may still hold theirs
    endpoints = {h.k: f"tcp/{h.router_addr}:{port}" for h in ns.hosts}
    swarm_id = f"mv{os.getpid()}"
    config = tmp_path / "v9_turn_hosts.toml"
    config.write_text(TURN_CONFIG.read_text().replace('id = "v9_turn"', f'id = "{swarm_id}"'))
    key = _swarm_key(tmp_path)
    _router(ns, tmp_path, endpoints.values())
    seen = _observer(ns, tmp_path, endpoints[1], swarm_id,
                     AHEAD_S + TURN_DURATION_S / TURN_SPEEDUP + 30.0)
    _warm_sitl(config)
    start = round(time.time() + AHEAD_S, 3)
    dirs, launchers = _launch(ns, ns.hosts, tmp_path, config, TURN_SPLIT, endpoints, start, key,
                              TURN_SPEEDUP, TURN_DURATION_S)

    cut = ns.hosts[TURN_CUT_HOST - 1]
    _wait_wall(start + TURN_CUT_AT_S / TURN_SPEEDUP, launchers)
    down_wall = time.time()
    ns.set_link(cut, up=False)
    _wait_wall(down_wall + TURN_CUT_S / TURN_SPEEDUP, launchers)
    ns.set_link(cut, up=True)
    up_wall = time.time()
    assert ns.link_is_up(cut)

    paces = {}
    for host, p in zip(ns.hosts, launchers):
        p.wait(timeout=TURN_DURATION_S / TURN_SPEEDUP + 90.0)
        log = (tmp_path / f"host{host.k}.log").read_text()
        # 1 is a verdict: each host judges its share over the cut too.
        assert p.returncode in (0, 1), f"host {host.k}:\n{log}"
        m = json.loads((dirs[host.k] / "metrics.json").read_text())
        assert m["vehicles"] == TURN_SPLIT[host.k]
        paces[host.k] = m["pace"]
    machine = "; ".join(f"host {k}: x{p['achieved']:.2f}" + (", fell behind" if p["fell_behind"]
                                                              else "") for k, p in paces.items())

    # The cut host's companions left the bus within a lease or so and came back.
    in_run = (start, start + (TURN_DURATION_S - 1.0) / TURN_SPEEDUP)
    events = [(t_, kind, s) for t_, kind, s in read_liveliness(seen) if in_run[0] < t_ < in_run[1]]
    for s in TURN_SPLIT[TURN_CUT_HOST]:
        gone = [t_ for t_, kind, s_ in events if s_ == s and kind == "DELETE"]
        assert gone and down_wall < gone[0] < up_wall + 2.0, f"B{s} left the bus at {gone}"
        back = [t_ for t_, kind, s_ in events if s_ == s and kind == "PUT" and t_ > gone[0]]
        assert back and back[0] - up_wall < 5.0, f"B{s} back at {back}"

    cut_from, cut_to = ((w - start) * TURN_SPEEDUP for w in (down_wall, up_wall))
    assert cut_to + TURN_REFORM_S + 2.0 < TURN_DURATION_S
    t = np.arange(0.0, TURN_DURATION_S - 0.2, 1.0 / GRID_HZ)
    pos, vel = _tracks(dirs, start, t, TURN_SPLIT, TURN_DURATION_S)
    closest, when, pair = min((np.linalg.norm(pos[a] - pos[b], axis=1).min(),
                               t[np.argmin(np.linalg.norm(pos[a] - pos[b], axis=1))], (a, b))
                              for a in pos for b in pos if a < b)
    # Rejoined: none left out of the V (straight flight again by then).
    after = t >= cut_to + TURN_REFORM_S
    late = {}
    for f, lead in TURN_LEADER.items():
        e_d, e_az, _, _ = _errors(pos, vel, f, lead, 10.0, TURN_AZ_CMD_DEG[f])
        if e_d[after].max() > TURN_DISTANCE_TOL_M or e_az[after].max() > TURN_AZ_TOL_DEG:
            late[f"B{f}"] = (round(float(e_d[after].max()), 2), round(float(e_az[after].max()), 1))
    problems = []
    if late:
        problems.append(f"not back in the V by {cut_to + TURN_REFORM_S:.1f} s (|d - d_e| m, "
                        f"Az error deg): {late}")
    if closest < TURN_SEPARATION_M:
        problems.append(f"closest pair B{pair[0]}-B{pair[1]} {closest:.2f} m at {when:.1f} s "
                        f"(the link down {cut_from:.1f}-{cut_to:.1f} s)")
    assert not problems, "; ".join(problems) + f"; {machine}"


TLS_SPLIT = {1: [1, 2, 3], 2: [4, 5]}   # host -> its vehicles: B4 -> B2 and B5 -> B3 cross
TLS_DURATION_S = 30.0
TLS_FROM_S = 25.0                        # the V closes within 20 s (README's figure)


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command")
def test_paper_v_over_two_hosts_with_tls_between_router_and_companions(three_hosts, tmp_path):
    """The deployment's own Zenoh configs (configs/zenoh/ground_router.json5 on the
    router, aircraft.json5 on every host: `run --zenoh-config`, handed to each companion
    and the launcher's own session) over mutual TLS; the followers whose leaders fly on
    the other host close into the V. Short: 30 s at x1, judged from 25 s against the
    paper's spacing with a metre's margin (the paper's 0.5 m is for 40 s on)."""
    ns = three_hosts
    hosts = ns.hosts[:2]
    make_ca_and_node(tmp_path, ips=tuple(h.router_addr for h in hosts))
    port = ROUTER_PORT + 1                # the other test's router may still hold 7447
    endpoints = {h.k: f"tls/{h.router_addr}:{port}" for h in hosts}
    router_cfg = deployed(REPO / "configs" / "zenoh" / "ground_router.json5", tmp_path)
    aircraft = deployed(REPO / "configs" / "zenoh" / "aircraft.json5", tmp_path)
    swarm_id = f"mt{os.getpid()}"
    config = tmp_path / "paper_v5_tls.toml"
    config.write_text(CONFIG.read_text().replace('id = "paper_v5"', f'id = "{swarm_id}"'))
    key = _swarm_key(tmp_path)
    _router(ns, tmp_path, endpoints.values(), "--zenoh-config", str(router_cfg),
            what="the TLS router")
    _warm_sitl(config)                            # numba's kernels cached (the test above)
    start = round(time.time() + AHEAD_S, 3)
    dirs, launchers = _launch(ns, hosts, tmp_path, config, TLS_SPLIT, endpoints, start, key, 1,
                              TLS_DURATION_S, "--zenoh-config", str(aircraft))
    for host, p in zip(hosts, launchers):
        p.wait(timeout=AHEAD_S + TLS_DURATION_S + 90.0)
        log = (tmp_path / f"host{host.k}.log").read_text()
        assert p.returncode in (0, 1), f"host {host.k}:\n{log}"   # 1: its 40 s window is past the end
        assert (dirs[host.k] / "metrics.json").is_file(), log

    t = np.arange(TLS_FROM_S, TLS_DURATION_S - 0.2, 1.0 / GRID_HZ)
    pos, vel = {}, {}
    for host, sysids in TLS_SPLIT.items():
        for s in sysids:
            placed = read_placed(dirs[host] / f"vehicle_{s}.tlog", s)
            ts = placed.utc_ms / 1000.0 - start
            pos[s] = np.column_stack([np.interp(t, ts, placed.pos_ned_m[:, k]) for k in range(3)])
            vel[s] = np.column_stack([np.interp(t, ts, placed.vel_ned_mps[:, k]) for k in range(3)])
    for f, lead in LEADER.items():
        e_d, e_az, e_el, _ = _errors(pos, vel, f, lead, D_E_M, AZ_CMD_DEG[f])
        assert e_d.max() <= 1.0 and e_az.max() <= 5.0 and e_el.max() <= 5.0, (
            f"B{f} behind B{lead}: |d - d_e| {e_d.max():.2f} m, Az {e_az.max():.2f} deg, "
            f"El {e_el.max():.2f} deg")
