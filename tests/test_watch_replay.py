"""A finished run played back from its tlogs alone (formation-swarm view) in a real
headless Chromium, and written as run.mcap for Foxglove (report --mcap), read back by
the mcap package's own reader. The run: the bundled paper_v5, lockstep, into a folder
of the test's own (a run of a bundled scenario, as someone would mail it)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from browser_support import browser, stop, wait_js  # noqa: F401 - browser is a fixture
from pymavlink import mavutil

from messages.frames import geodetic_to_ned
from swarm.run.lockstep_tlogs import LOCKSTEP_EPOCH_US
from swarm.scenario import file as scenario_mod

# xdist: the module-scoped run is made once, on one worker
pytestmark = pytest.mark.xdist_group("watch_replay")

DURATION_S = 52.0
SEEK_S = 50.0


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("paper_v5_run")
    r = subprocess.run([sys.executable, "-m", "swarm.cli", "run", "paper_v5", "--lockstep",
                        "--duration", str(DURATION_S), "--out", str(out), "--quiet",
                        "--no-figures"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode in (0, 1), r.stderr          # 1: a criterion failed; the logs are whole
    return out


def _tlog_at(path: Path, t_s: float, origin) -> tuple[float, float, float]:
    """(north, east, altitude above the origin) of the GLOBAL_POSITION_INT logged at run
    time t_s, read with pymavlink's own tlog reader and placed by messages.frames."""
    mlog = mavutil.mavlink_connection(str(path))
    t0, best = None, None
    while (msg := mlog.recv_match(type=["GLOBAL_POSITION_INT", "SYSTEM_TIME"])) is not None:
        t0 = msg._timestamp if t0 is None else t0
        if msg.get_type() == "GLOBAL_POSITION_INT" and abs(msg._timestamp - t0 - t_s) < 1e-3:
            best = msg
            break
    assert best is not None, f"no GLOBAL_POSITION_INT at {t_s} s in {path}"
    n, e, d = geodetic_to_ned(best.lat / 1e7, best.lon / 1e7, best.alt / 1e3,
                              origin.lat_deg, origin.lon_deg, origin.alt_m)
    return n, e, -d


@pytest.mark.timeout(240)
def test_view_plays_a_run_and_seeks_to_50_s(run_dir, browser):  # noqa: F811 - the fixture
    p = subprocess.Popen([sys.executable, "-m", "swarm.cli", "view", str(run_dir), "--speed", "4"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = p.stdout.readline()
        assert line.startswith("view: http://127.0.0.1:"), line + p.stderr.read()
        browser.get(line.split()[1])
        # It plays by itself: the time moves on, five aircraft and four slots drawn.
        t1 = float(wait_js(browser, "return document.body.dataset.t", 30, "a first frame"))
        wait_js(browser, f"return Number(document.body.dataset.t) > {t1} + 1", 30, "the replay playing")
        assert browser.execute_script("return document.getElementById('top').dataset.aircraft") == "5"
        assert browser.execute_script("return document.getElementById('top').dataset.slots") == "4"
        # As a user does: pause, then drag the slider to 50 s.
        browser.find_element("id", "play").click()
        wait_js(browser, "return document.getElementById('play').textContent === 'play'", 10, "paused")
        browser.execute_script(f"const s = document.getElementById('seek'); s.value = {SEEK_S};"
                               "s.dispatchEvent(new Event('input'));")
        wait_js(browser, f"return Number(document.body.dataset.t) === {SEEK_S}", 10, "t = 50 s shown")
        rows = browser.execute_script("""
            return [...document.querySelectorAll('#vehicles tbody tr')].map(tr => [
                Number(tr.dataset.sysid), tr.querySelector('.n').textContent,
                tr.querySelector('.e').textContent, tr.querySelector('.alt').textContent]);""")
        # North up: the same aircraft and slots, drawn in the other frame.
        browser.find_element("id", "frame-toggle").click()
        wait_js(browser, "return document.getElementById('top').dataset.view === 'north'", 10,
                "the north-up view")
        top = browser.execute_script("const c = document.getElementById('top');"
                                     "return [c.dataset.aircraft, c.dataset.slots]")
        assert top == ["5", "4"]
        sc = scenario_mod.load(run_dir / "scenario.toml")
        assert sorted(r[0] for r in rows) == sc.sysids
        for sysid, n, e, alt in rows:
            want = _tlog_at(run_dir / f"vehicle_{sysid}.tlog", SEEK_S, sc.companion.origin)
            # Printed to 0.1 m; lat/lon in degE7 place a fix to ~1 cm.
            for shown, w in zip((n, e, alt), want):
                assert abs(float(shown) - w) <= 0.05 + 0.02, (sysid, (n, e, alt), want)
    finally:
        stop(p)
    assert p.returncode == 0, p.stderr.read()


def test_report_mcap_reads_back_with_the_mcap_reader(run_dir):
    pytest.importorskip("foxglove", reason="foxglove-sdk is not installed (pip install -e '.[test]')")
    reader_mod = pytest.importorskip("mcap.reader", reason="mcap is not installed")
    r = subprocess.run([sys.executable, "-m", "swarm.cli", "report", str(run_dir), "--mcap"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode in (0, 1), r.stderr
    path = run_dir / "run.mcap"
    assert f"Foxglove: {path}" in r.stdout
    sc = scenario_mod.load(run_dir / "scenario.toml")
    names = [n.name for n in sc.companion.graph.nodes]
    followers = [n.name for n in sc.companion.graph.nodes if n.leader is not None]
    with open(path, "rb") as f:
        reader = reader_mod.make_reader(f)
        summary = reader.get_summary()
        by_topic = {c.topic: c for c in summary.channels.values()}
        schema = {t: summary.schemas[c.schema_id].name for t, c in by_topic.items()}
        fixes = [t for t, name in schema.items() if name == "foxglove.LocationFix"]
        assert sorted(fixes) == sorted(f"/vehicle/{n}/fix" for n in names)      # one per vehicle
        assert schema["/scene"] == "foxglove.SceneUpdate"
        # Times on the run's UTC clock: a lockstep run flies from its fixed epoch
        # (2026-01-01T00:00:00Z), for DURATION_S at the report's 10 Hz grid.
        start_ns = LOCKSTEP_EPOCH_US * 1000
        assert summary.statistics.message_start_time == start_ns
        assert summary.statistics.message_end_time == start_ns + int(DURATION_S * 1e9)
        counts = summary.statistics.channel_message_counts
        assert all(counts[by_topic[t].id] == int(DURATION_S * 10) + 1 for t in fixes)
        scenes = [m.data for _, ch, m in reader.iter_messages(topics=["/scene"])]
        errors = [m for _, _, m in reader.iter_messages(topics=["/formation/errors"])]
    # Protobuf carries strings as their UTF-8 bytes: every slot and aircraft entity is there.
    last = scenes[-1]
    for n in followers:
        assert f"slot {n}".encode() in last
    for n in names:
        assert f"aircraft {n}".encode() in last
    row = json.loads(errors[-1].data)
    assert sorted(row["followers"]) == sorted(followers)
    assert errors[-1].log_time == start_ns + int(DURATION_S * 1e9)
