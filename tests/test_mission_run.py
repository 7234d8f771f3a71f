"""A mission-led formation's start, both ways a run starts it: [[vehicles]] params set
before anything flies (lockstep in process, formation-sitl before it streams), and the
leader's mission uploaded through the vehicle's own mission protocol, read back equal,
and flown in AUTO / Mission from t = 0 (swarm.run.mission_client against sitl.mission_protocol)."""
from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mav

from messages.config import ConfigError
from messages.mavlink_profile import ARDUPLANE_MODE_AUTO, MISSION_MODE, encode_px4_custom_mode
from sitl.mission_protocol import MissionProtocol
from swarm.run.lockstep import _Lockstep
from swarm.run.mission_client import (
    MissionDownload,
    MissionLink,
    MissionUpload,
    run_in_process,
    same_mission,
)
from swarm.scenario import file as scenario_mod
from swarm.scenario.mission_file import load_mission

REPO = Path(__file__).resolve().parents[1]
CONFIGS = REPO / "configs"


def _scenario(tmp_path, params_line, firmware="ardupilot"):
    text = (CONFIGS / "paper_v5_mission.toml").read_text()
    text = text.replace('firmware = "ardupilot"', f'firmware = "{firmware}"')
    text = text.replace("params = { ROLL_LIMIT_DEG = 20, WP_LOITER_RAD = 150 }", params_line)
    text = text.replace('mission_file = "missions/paper_v5_survey.plan"',
                        f'mission_file = "{CONFIGS / "missions" / "paper_v5_survey.plan"}"')
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("line, firmware, words", [
    ("params = { FOO_BAR = 1 }", "ardupilot", ["vehicles[0].params.FOO_BAR = 1",
                                              "unknown parameter 'FOO_BAR'", "WP_LOITER_RAD"]),
    ("params = { ROLL_LIMIT_DEG = 100 }", "ardupilot", ["params.ROLL_LIMIT_DEG = 100",
                                                        "expected 0..90"]),
    # ArduPlane 4.5 renamed LIM_ROLL_CD (centidegrees) ROLL_LIMIT_DEG (degrees) and
    # refuses the old name over MAVLink; the refusal says the new one.
    ("params = { LIM_ROLL_CD = 2000 }", "ardupilot", ["params.LIM_ROLL_CD = 2000",
                                                      "renamed ROLL_LIMIT_DEG in ArduPlane 4.5"]),
    # PX4 names its loiter radius NAV_LOITER_RAD: ArduPlane's name is unknown there.
    ("params = { WP_LOITER_RAD = 150 }", "px4", ["params.WP_LOITER_RAD", "unknown parameter"]),
    ('params = { WP_LOITER_RAD = "big" }', "ardupilot", ["params.WP_LOITER_RAD = 'big'",
                                                         "expected a finite number"]),
    ("params = 3", "ardupilot", ["vehicles[0].params = 3", "expected a table"]),
])
def test_params_refused_at_load(tmp_path, line, firmware, words):
    with pytest.raises(ConfigError) as e:
        scenario_mod.load(_scenario(tmp_path, line, firmware))
    for w in words:
        assert w in str(e.value), str(e.value)


def test_lockstep_sets_params_and_flies_the_mission_from_t0(tmp_path):
    sc = scenario_mod.load(_scenario(tmp_path, "params = { ROLL_LIMIT_DEG = 20, "
                                               "WP_LOITER_RAD = 150 }"))
    run = _Lockstep(sc, tmp_path / "run", None)
    try:
        leader = run.vehicles[0]
        assert leader.params.value("WP_LOITER_RAD") == 150.0
        assert leader.params.value("ROLL_LIMIT_DEG") == 20.0
        # In AUTO before the first tick, with the file's 7 items after ArduPlane's home.
        assert leader.custom_mode == ARDUPLANE_MODE_AUTO
        stored = leader.mission.mission
        assert [i.command for i in stored] == [16, 16, 16, 16, 16, 18, 20]
        assert run.flown == [True, False, False, False, False]
        for k in range(50):                # one simulated second
            run.tick(k)
            run.advance(1.0 / sc.rate_hz)
        assert leader.custom_mode == ARDUPLANE_MODE_AUTO
        # No controller command for the leader: its accelerations are its navigator's.
        assert run.controllers[0].start_utc_s is not None and run.controllers[0].peers
    finally:
        run.close()


@pytest.mark.parametrize("firmware", ["ardupilot", "px4"])
def test_upload_and_check_back_against_the_sitl_protocol(firmware):
    mission = load_mission(CONFIGS / "missions" / "paper_v5_survey.plan", firmware)
    home = (47.397742, 8.5469187, 0.0)
    proto = MissionProtocol(firmware, 1, 1, lambda: home)
    sent = mission.items(firmware)
    up = MissionUpload(1, items=sent)
    run_in_process(up, proto)
    assert up.ok, up.error
    dl = MissionDownload(1)
    run_in_process(dl, proto)
    assert dl.ok and same_mission(sent, dl.items, home_first=firmware == "ardupilot") is None
    # ArduPlane keeps home at 0 and the 7 items after it; PX4 the 7 items from 0.
    assert len(proto.items) == (8 if firmware == "ardupilot" else 7)


def _free_udp() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.timeout(90)
def test_formation_sitl_sets_params_before_it_streams(tmp_path):
    """Over formation-sitl's GCS link (real UDP): the scenario's PARAMs are the ones it
    reports from its first answer on."""
    path = _scenario(tmp_path, "params = { ROLL_LIMIT_DEG = 20, WP_LOITER_RAD = 150 }")
    gcs = _free_udp()
    link = MissionLink(gcs)
    p = subprocess.Popen([sys.executable, "-m", "sitl.cli", "--scenario", str(path),
                          "--speedup", "1", "--duration", "60", "--gcs-port", str(gcs),
                          "--companion-port-base", str(_free_udp())],
                         stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, cwd=REPO)
    try:
        link.wait_heartbeat(1, 60.0)
        got = {}
        deadline = time.monotonic() + 10.0
        while len(got) < 2 and time.monotonic() < deadline:
            for name in ("WP_LOITER_RAD", "ROLL_LIMIT_DEG"):
                if name not in got:
                    link.send(1, [mav.MAVLink_param_request_read_message(1, 1, name.encode(), -1)])
            link._wait(0.1)
            for m in link._read():
                if m.get_type() == "PARAM_VALUE" and m.get_srcSystem() == 1:
                    got[m.param_id] = m.param_value
        assert got == {"WP_LOITER_RAD": 150.0, "ROLL_LIMIT_DEG": 20.0}
    finally:
        p.terminate()
        p.wait(10)
        link.close()


def test_px4_mission_mode_number():
    # What the distributed launcher waits for in the HEARTBEAT: PX4 AUTO (4) / MISSION (4).
    assert encode_px4_custom_mode(MISSION_MODE) == (4 << 16) | (4 << 24)


def test_leader_rtl_fault_keys(tmp_path):
    text = (CONFIGS / "faults" / "paper_v5_mission_rtl.toml").read_text().replace(
        '"../missions/paper_v5_survey.plan"', f'"{CONFIGS / "missions" / "paper_v5_survey.plan"}"')
    p = tmp_path / "rtl.toml"
    p.write_text(text)
    sc = scenario_mod.load(p)
    assert sc.fault_plan.events() == [(60.0, "leader_rtl")]
    p.write_text(text + '\n[[faults]]\nkind = "leader_rtl"\nat_s = 90.0\n')
    with pytest.raises(ConfigError, match="more than one kind = \"leader_rtl\""):
        scenario_mod.load(p)
    # A leader its companion steers would be released by the mode change: refused.
    paper = (CONFIGS / "paper_v5.toml").read_text() + '\n[[faults]]\nkind = "leader_rtl"\nat_s = 9.0\n'
    p.write_text(paper)
    with pytest.raises(ConfigError, match="needs a main leader its autopilot flies"):
        scenario_mod.load(p)


def _with_plan(tmp_path, old, new):
    plan = tmp_path / "bad.plan"
    plan.write_text((CONFIGS / "missions" / "paper_v5_survey.plan").read_text().replace(old, new, 1))
    text = (CONFIGS / "paper_v5_mission.toml").read_text().replace(
        '"missions/paper_v5_survey.plan"', f'"{plan}"')
    p = tmp_path / "s.toml"
    p.write_text(text)
    return plan, p


def test_bad_mission_file_is_a_config_error_at_load(tmp_path):
    plan, p = _with_plan(tmp_path, '"command": 16', '"command": 31')
    with pytest.raises(ConfigError) as e:
        scenario_mod.load(p)
    assert str(e.value).startswith(f"{plan}: mission item 1 (doJumpId 1): command "
                                   "MAV_CMD_NAV_LOITER_TO_ALT is not flown by a ardupilot vehicle")


def test_cli_exit_2_on_a_bad_mission_before_anything_flies(tmp_path):
    plan, p = _with_plan(tmp_path, "47.4013398", "97.4013398")
    r = subprocess.run([sys.executable, "-m", "swarm.cli", "run", str(p), "--out",
                        str(tmp_path / "run")], capture_output=True, text=True, timeout=60,
                       cwd=REPO)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "latitude 97.4013398" in lines[0] and "item 1" in lines[0], r.stderr
    assert not (tmp_path / "run").exists()


def test_run_folder_keeps_the_mission_and_reads_without_it(tmp_path):
    from swarm.commands import _copy_mission
    sc = scenario_mod.load(CONFIGS / "paper_v5_mission.toml")
    out = tmp_path / "run"
    out.mkdir()
    _copy_mission(sc, out)
    assert (out / "missions" / "paper_v5_survey.plan").read_bytes() == \
        (CONFIGS / "missions" / "paper_v5_survey.plan").read_bytes()
    # A name leading out of the run folder is not written there; the folder's scenario
    # still reads for a report.
    rtl = scenario_mod.load(CONFIGS / "faults" / "paper_v5_mission_rtl.toml")
    other = tmp_path / "run2"
    other.mkdir()
    _copy_mission(rtl, other)
    assert not (tmp_path / "missions").exists() and list(other.iterdir()) == []
    (other / "scenario.toml").write_text((CONFIGS / "faults" / "paper_v5_mission_rtl.toml")
                                         .read_text())
    assert scenario_mod.load(other / "scenario.toml", read_mission=False).mission is None
