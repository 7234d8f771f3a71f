"""The shipped test kit (formation_testing): the pytest plugin's fixtures on real UDP
sockets, real Zenoh sessions on 127.0.0.1 and real processes, as a user's suite gets them
(this suite loads the plugin through its pytest11 entry point, like anyone's)."""
from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
import textwrap
import time
import uuid

import pytest
from pymavlink.dialects.v20 import common as mav

from formation_testing import wait_for, wait_message
from formation_testing.sitl_process import firmware_args


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    with open(f"/proc/{pid}/stat") as f:            # a zombie counts as gone
        return f.read().split(")")[-1].split()[0] == "Z"


def test_given_ports_shared_gcs_and_a_clean_stop(formation_sitl):
    c1, c2, gcs = _free_udp_port(), _free_udp_port(), _free_udp_port()
    sitl = formation_sitl(vehicles=2, companion_ports=[c1, c2], gcs_ports={1: gcs, 2: gcs},
                          speedup=2.0)
    assert sitl.sysids == [1, 2]
    assert (sitl.ports[1].companion, sitl.ports[2].companion) == (c1, c2)
    assert sitl.ports[1].gcs == sitl.ports[2].gcs == gcs
    one, two = sitl.connect(1), sitl.connect(2)
    assert (one.target_system, two.target_system) == (1, 2)
    ground = sitl.connect(1, link="gcs")       # PX4's one GCS port: every vehicle on it
    heard = set()
    wait_for(lambda: heard.add(wait_message(ground, "HEARTBEAT").get_srcSystem())
             or heard == {1, 2}, 10.0, "HEARTBEATs of both vehicles on the GCS port")
    pid = sitl.process.pid
    assert sitl.stop() == 0                     # SIGTERM: a clean end, exit 0
    assert _gone(pid)


def test_a_scenario_file_gives_the_starts_and_its_own_ports(formation_sitl, tmp_path):
    mine = _free_udp_port()
    path = tmp_path / "two.toml"
    path.write_text(textwrap.dedent(f"""
        [origin]
        lat_deg = 47.0
        lon_deg = 8.0
        alt_m = 0.0
        [[vehicles]]
        sysid = 1
        pos_ned_m = [0.0, 0.0, -100.0]
        vel_body_mps = [15.0, 0.0, 0.0]
        companion_port = {mine}
        [[vehicles]]
        sysid = 7
        pos_ned_m = [200.0, -30.0, -80.0]
        vel_body_mps = [18.0, 0.0, 0.0]
        heading_deg = 90.0
        """))
    sitl = formation_sitl(scenario=path, speedup=2.0, gps="ideal")   # exact positions below
    assert sitl.sysids == [1, 7] and sitl.ports[1].companion == mine
    conn = sitl.connect(7)
    first = wait_message(conn, "LOCAL_POSITION_NED")
    m = wait_message(conn, "LOCAL_POSITION_NED",
                     cond=lambda m: m.time_boot_ms > first.time_boot_ms + 1000)
    # Its LOCAL_POSITION_NED is about its own home, the ground below its start, as a
    # real EKF's: heading east at 18 m/s, 80 m up, north stays 0 and east grows 18 m/s
    # (time_boot_ms counts from its own boot, before the run).
    assert abs(m.vy - 18.0) < 0.3 and abs(m.vx) < 0.3
    assert abs(m.x) < 0.5 and abs(m.z + 80.0) < 1.0
    dt_s = (m.time_boot_ms - first.time_boot_ms) / 1000.0
    assert m.y - first.y == pytest.approx(18.0 * dt_s, abs=0.5)


def test_a_signed_sitl_gives_signed_connections(formation_sitl):
    key = bytes(range(32))
    sitl = formation_sitl(signing_key=key, speedup=2.0)
    conn = sitl.connect(1)
    assert wait_message(conn, "ATTITUDE").get_signed()
    conn.mav.command_long_send(1, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
    ack = wait_message(conn, "COMMAND_ACK", cond=lambda m: m.command == mav.MAV_CMD_REQUEST_MESSAGE)
    assert ack.result == mav.MAV_RESULT_ACCEPTED       # our signed command was taken


def test_firmware_px4_runs_and_others_are_refused_or_passed_through(formation_sitl):
    from sitl.cli import _parser

    assert firmware_args("px4") in ([], ["--firmware", "px4"])
    option = _parser()._option_string_actions.get("--firmware")
    if option is None:                  # no personalities yet: say so, never fly px4 instead
        with pytest.raises(ValueError, match=r"firmware='ardupilot': .*no --firmware option"):
            formation_sitl(firmware="ardupilot")
    else:
        assert firmware_args("ardupilot") == ["--firmware", "ardupilot"]
        sitl = formation_sitl(firmware="ardupilot")
        assert "--firmware" in sitl.process.args and "ardupilot" in sitl.process.args
        # An ArduPlane as a client sees it: autopilot MAV_AUTOPILOT_ARDUPILOTMEGA (3),
        # a fixed wing (1), starting in LOITER (custom_mode 12).
        hb = wait_message(sitl.connect(1), "HEARTBEAT", cond=lambda m: m.get_srcComponent() == 1)
        assert (hb.autopilot, hb.type, hb.custom_mode) == (3, 1, 12)
    # Refused by the kit (no option, or not among its choices) or by formation-sitl itself.
    with pytest.raises((ValueError, RuntimeError), match="bogus"):
        formation_sitl(firmware="bogus")


@pytest.mark.parametrize("options, word", [
    ({"vehicles": 0}, "vehicles=0"),
    ({"signing_key": b"x" * 31}, "31 bytes"),
    ({"scenario": "no_such_scenario"}, "no bundled scenario"),
])
def test_bad_options_are_named(formation_sitl, options, word):
    from messages.config import ConfigError

    with pytest.raises((ValueError, ConfigError), match=word):
        formation_sitl(**options)


def test_a_failing_test_still_ends_its_sitl(tmp_path):
    """The fixture's teardown, seen from outside: an inner pytest run whose test starts a
    SITL and then fails leaves no process behind."""
    pid_file = tmp_path / "pid"
    inner = tmp_path / "inner"
    inner.mkdir()
    (inner / "test_inner.py").write_text(textwrap.dedent(f"""
        def test_starts_then_fails(formation_sitl):
            sitl = formation_sitl(vehicles=1)
            open({str(pid_file)!r}, "w").write(str(sitl.process.pid))
            assert False, "on purpose"
        """))
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(inner)],
                       cwd=inner, capture_output=True, text=True, timeout=110)
    assert r.returncode == 1 and "1 failed" in r.stdout, r.stdout + r.stderr
    assert _gone(int(pid_file.read_text()))


UTC_2026_S = 1_767_225_600.0      # 2026-01-01T00:00:00Z: bus stamps are UTC


def test_two_bus_sessions_meet_on_loopback_and_decode_states(formation_zenoh):
    from messages.bus import VehicleState, encode_state, state_key

    swarm = "t" + uuid.uuid4().hex[:12]
    here = formation_zenoh()
    there = formation_zenoh(connect=here.endpoint)
    assert here.companion_args == ["--zenoh-connect", here.endpoint, "--no-multicast"]
    state = VehicleState(sysid=4, seq=9, time_utc_s=UTC_2026_S + 12.5, pos_ned_m=(10.0, -20.0, -100.0),
                         vel_ned_mps=(15.0, 0.0, 0.0), lat_deg=47.0, lon_deg=8.0, alt_m=100.0)

    def publish_and_read():
        here.session.put(state_key(swarm, 4, (0, -1)), encode_state(state, swarm))
        there.poll(swarm)
        return there.states.get((swarm, 4))
    got = wait_for(publish_and_read, 10.0, "the state across the two sessions")
    assert (got.sysid, got.seq) == (4, 9)
    assert got.time_utc_s == pytest.approx(UTC_2026_S + 12.5, abs=1e-3)   # bus stamps are ms
    assert got.pos_ned_m == pytest.approx((10.0, -20.0, -100.0), abs=1e-6)
    with pytest.raises(ValueError, match="loopback"):
        formation_zenoh(connect="tcp/10.1.2.3:7447")


def test_formation_run_distributed_and_a_bad_name(formation_run):
    r = formation_run("paper_v5", lockstep=False, duration_s=4.0, speedup=4.0)
    # 4 s is too short for the criteria (judged from 40 s): a finished run that fails them.
    assert r.returncode in (0, 1) and r.metrics is not None, r.output
    assert math.isclose(r.metrics["duration_s"], 4.0, abs_tol=0.5)
    assert {f"vehicle_{k}.tlog" for k in range(1, 6)} <= {p.name for p in r.run_dir.iterdir()}
    bad = formation_run("no_such_scenario")
    assert bad.returncode == 2 and "no bundled scenario" in bad.output and bad.metrics is None


def test_wait_for_returns_the_value_or_fails_at_the_deadline():
    t0 = time.monotonic()
    assert wait_for(lambda: time.monotonic() - t0 > 0.05 and "done", 2.0, "50 ms") == "done"
    t1 = time.monotonic()
    with pytest.raises(AssertionError, match="the impossible: not within 0.2 s"):
        wait_for(lambda: False, 0.2, "the impossible")
    assert time.monotonic() - t1 >= 0.2
