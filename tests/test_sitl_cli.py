"""formation-sitl as a process: scenario files, user errors, signals, parent death,
and .tlog files that pymavlink's tools read even after a SIGKILL."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest
from pymavlink.dialects.v20 import common as mav
from sitl_support import REPO, Client

CLI = [sys.executable, "-m", "sitl.cli"]


def _spawn(args, **kw) -> subprocess.Popen:
    return subprocess.Popen(CLI + args, cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


@pytest.fixture
def procs():
    started = []
    yield started
    for p in started:
        if p.poll() is None:
            p.kill()
        p.wait(10)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie (exited, not yet reaped by a dead parent's reaper) counts as gone.
    with open(f"/proc/{pid}/stat") as f:
        return f.read().split(")")[-1].split()[0] != "Z"


def test_user_errors_exit_2_with_one_line_and_no_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[origin]\nlat_deg = 47.0\nlon_deg = 8.0\nalt_m = 0.0\n"
                   "[[vehicles]]\nsysid = 1\npos_ned_m = [0, 0, 'high']\nvel_body_mps = [15, 0, 0]\n")
    key = tmp_path / "short.key"
    key.write_bytes(b"x" * 31)
    for args, word in ((["--scenario", str(bad)], "pos_ned_m"),
                       (["--scenario", str(tmp_path / "missing.toml")], "no such file"),
                       (["--sysid", "0"], "--sysid"),
                       (["--sysid", "1", "--signing-key", str(key)], "32"),
                       (["--sysid", "1", "--speedup", "-1"], "--speedup")):
        r = subprocess.run(CLI + args, cwd=REPO, capture_output=True, text=True, timeout=30)
        assert r.returncode == 2, (args, r.stderr)
        assert "Traceback" not in r.stderr and word in r.stderr, (args, r.stderr)


TWO = """
    [origin]
    lat_deg = 47.0
    lon_deg = 8.0
    alt_m = 0.0
    [[vehicles]]
    sysid = 1
    pos_ned_m = [0.0, 0.0, -100.0]
    vel_body_mps = [15.0, 0.0, 0.0]
    companion_port = {c1}
    gcs_port = {gcs}
    [[vehicles]]
    sysid = 2
    pos_ned_m = [-20.0, 30.0, -110.0]
    vel_body_mps = [15.0, 0.0, 0.0]
    companion_port = {c2}
    gcs_port = {gcs}
    """
UTC_2026_S = 1767225600          # 2026-01-01T00:00:00Z


def test_each_vehicle_has_its_own_origin_and_boot_clock_and_utc_in_system_time(tmp_path, procs):
    from messages.frames import geodetic_to_ned

    c1, c2, gcs = Client(), Client(), Client()
    try:
        scen = tmp_path / "two.toml"
        scen.write_text(textwrap.dedent(TWO.format(c1=c1.port, c2=c2.port, gcs=gcs.port)))
        procs.append(_spawn(["--scenario", str(scen), "--speedup", "2",
                             "--utc-start", str(UTC_2026_S)]))
        # Boot ages 20 + 40 frac(k * 0.6180339887) s: sysid 1 44.721 s, sysid 2 29.443 s
        # before the start; SYSTEM_TIME's UTC - boot is then start - age, to the ms.
        for c, age_ms in ((c1, 44_721), (c2, 29_443)):
            st = c.wait("SYSTEM_TIME", 20.0)
            assert st.time_unix_usec // 1000 - st.time_boot_ms == pytest.approx(
                UTC_2026_S * 1000 - age_ms, abs=1)
        # Local frames start at each one's own start point (its home on the ground).
        b = c2.wait("LOCAL_POSITION_NED", 5.0)
        assert (b.y, b.z) == pytest.approx((0.0, -110.0), abs=3.0) and abs(b.x) < 15.0 * 30
        ack = c2.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
                         target=(2, 1))
        assert ack.result == 0
        o = c2.wait("GPS_GLOBAL_ORIGIN", 3.0)
        # 20 m south, 30 m east of (47 N, 8 E) on WGS-84: 1 deg of latitude is M pi/180,
        # of longitude N cos(lat) pi/180 (M, N the radii of curvature): 111 171 m, 76 056 m.
        assert o.latitude / 1e7 == pytest.approx(47.0 - 20.0 / 111_171.0, abs=2e-7)
        assert o.longitude / 1e7 == pytest.approx(8.0 + 30.0 / 76_056.0, abs=2e-7)
        # GLOBAL_POSITION_INT places both in the scenario's one frame: B2 keeps its offset.
        ga = c1.wait("GLOBAL_POSITION_INT", 5.0)
        gb = c2.wait("GLOBAL_POSITION_INT", 5.0)
        pa, pb = (geodetic_to_ned(g.lat / 1e7, g.lon / 1e7, g.alt / 1000, 47.0, 8.0, 0.0)
                  for g in (ga, gb))
        assert pb - pa == pytest.approx([-20.0, 30.0, -10.0], abs=2.0)
    finally:
        for c in (c1, c2, gcs):
            c.close()


def test_shared_frame_option_gives_one_origin_and_one_clock(tmp_path, procs):
    c1, c2, gcs = Client(), Client(), Client()
    try:
        scen = tmp_path / "two.toml"
        scen.write_text(textwrap.dedent(TWO.format(c1=c1.port, c2=c2.port, gcs=gcs.port)))
        procs.append(_spawn(["--scenario", str(scen), "--speedup", "2", "--shared-frame"]))
        a = c1.wait("LOCAL_POSITION_NED", 20.0)
        b = c2.wait("LOCAL_POSITION_NED", 5.0, cond=lambda m: m.time_boot_ms >= a.time_boot_ms)
        # Both in the one NED frame: vehicle 2 keeps its offset (same speed, same course).
        dt = (b.time_boot_ms - a.time_boot_ms) / 1000.0
        assert b.x - (a.x + a.vx * dt) == pytest.approx(-20.0, abs=2.0)
        assert b.y - a.y == pytest.approx(30.0, abs=1.0) and b.z == pytest.approx(-110.0, abs=3)
        assert a.get_srcSystem() == 1 and b.get_srcSystem() == 2
        seen = {gcs.wait("HEARTBEAT", 5.0).get_srcSystem()}
        seen.add(gcs.wait("HEARTBEAT", 5.0, cond=lambda m: m.get_srcSystem() not in seen)
                 .get_srcSystem())
        assert seen == {1, 2}                       # both talk to the one GCS port
    finally:
        for c in (c1, c2, gcs):
            c.close()


def test_sigterm_ends_cleanly_and_a_killed_run_leaves_readable_tlogs(tmp_path, procs):
    from pymavlink import mavutil

    for sig in (signal.SIGTERM, signal.SIGKILL):
        comp, gcs = Client(), Client()       # fresh: nothing left from the last run
        try:
            logs = tmp_path / sig.name
            p = _spawn(["--sysid", "5", "--companion-port", str(comp.port),
                        "--gcs-port", str(gcs.port), "--log-dir", str(logs), "--speedup", "4"])
            procs.append(p)
            comp.wait("HEARTBEAT", 20.0)
            ack = comp.command(mav.MAV_CMD_REQUEST_MESSAGE, 148, target=(5, 1))
            assert ack.result == 0
            t0 = comp.wait("ATTITUDE").time_boot_ms
            comp.wait("ATTITUDE", cond=lambda m: m.time_boot_ms > t0 + 2000)  # a few flushes on
            p.send_signal(sig)
            out, err = p.communicate(timeout=10)
            if sig == signal.SIGTERM:
                assert p.returncode == 0 and "ticks" in out and "Traceback" not in err
                # The pacing figures for a launcher: one tick per 5 ms simulated (200 Hz).
                pacing = json.loads((logs / "sitl_pacing.json").read_text())
                assert pacing["sim_s"] >= 2.0
                assert abs(pacing["ticks"] - pacing["sim_s"] * 200) <= 1
                assert 0 <= pacing["missed"] <= pacing["ticks"] and pacing["lag_mean_s"] >= 0
            tlog = logs / "vehicle_5.tlog"
            log = mavutil.mavlink_connection(str(tlog))
            types = set()
            while (m := log.recv_match()) is not None:
                types.add(m.get_type())
            # What it sent and what it received.
            assert {"HEARTBEAT", "ATTITUDE", "AUTOPILOT_VERSION", "COMMAND_LONG",
                    "COMMAND_ACK"} <= types, (sig, types)
            # The tool as a module of the pymavlink this interpreter imports: its script's
            # folder differs between venvs, conda and system installs.
            dump = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump",
                                   "--types", "COMMAND_ACK", str(tlog)],
                                  capture_output=True, text=True, timeout=60)
            assert dump.returncode == 0 and "COMMAND_ACK" in dump.stdout
        finally:
            comp.close()
            gcs.close()


def test_exits_when_its_parent_dies(procs):
    comp, gcs = Client(), Client()
    try:
        # A parent that starts formation-sitl, prints its pid, then is killed.
        parent = subprocess.Popen(
            [sys.executable, "-c", textwrap.dedent(f"""
                import subprocess, sys, time
                p = subprocess.Popen({CLI + ['--sysid', '1', '--companion-port', str(comp.port),
                                             '--gcs-port', str(gcs.port), '--quiet']!r},
                                     cwd={str(REPO)!r})
                print(p.pid, flush=True)
                time.sleep(120)
                """)], stdout=subprocess.PIPE, text=True)
        procs.append(parent)
        child = int(parent.stdout.readline())
        comp.wait("HEARTBEAT", 20.0)
        parent.kill()
        parent.wait(10)
        deadline = time.monotonic() + 10.0
        while _alive(child) and time.monotonic() < deadline:
            time.sleep(0.05)      # polling a pid: there is no message to wait for
        assert not _alive(child), "formation-sitl outlived its parent"
    finally:
        comp.close()
        gcs.close()


def test_only_some_vehicles_from_a_shared_start_instant(tmp_path):
    # One host's share of a scenario: --only 2 flies B2 alone; --start-at holds it until
    # the wall clock reads the instant, which is also the simulated UTC of t = 0.
    scen = REPO / "configs" / "paper_v5.toml"
    for args, code, word in ((["--only", "2,7"], 2, "'7'"), (["--only", "x"], 2, "--only x"),
                             (["--only", "2", "--start-at", str(time.time() - 5)], 1, "passed")):
        r = subprocess.run(CLI + ["--scenario", str(scen), "--duration", "0.1", *args], cwd=REPO,
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == code and word in r.stderr and "Traceback" not in r.stderr, r.stderr
    import socket

    from companion_support import free_port
    from tlog_support import read_placed
    start = round(time.time() + 8.0, 3)         # a loaded machine starts a SITL in 2-5 s
    r = subprocess.run(CLI + ["--scenario", str(scen), "--only", "2", "--duration", "0.2",
                              "--start-at", f"{start:.3f}", "--log-dir", str(tmp_path),
                              "--companion-port", str(free_port(socket.SOCK_DGRAM)),
                              "--gcs-port", str(free_port(socket.SOCK_DGRAM))],
                       cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert time.time() >= start + 0.2             # 0.2 s simulated at x1 from the instant
    assert sorted(p.name for p in tmp_path.glob("*.tlog")) == ["vehicle_2.tlog"]
    assert read_placed(tmp_path / "vehicle_2.tlog", 2).first_utc_ms == round(start * 1000)
