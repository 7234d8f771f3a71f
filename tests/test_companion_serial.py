"""The companion's serial link (``--mavlink serial:DEVICE:BAUD``) over a pseudo-terminal
pair: the test is the autopilot on the master side, writing a MAVLink byte stream cut
at arbitrary points with garbage between frames, as a UART delivers it."""
from __future__ import annotations

import os
import select
import subprocess
import sys
import time
import tty

import pytest
from companion_support import swarm_id, wait_for, write_scenario
from pymavlink.dialects.v20 import common as mav
from sitl_support import REPO

from companion.fix import Origin
from companion.link import AutopilotLink, Heartbeat, LinkUp, OwnFix, parse_mavlink_url
from formation_testing.fake_autopilot import ORIGIN, UTC_START_S
from messages.config import ConfigError
from messages.frames import ned_to_geodetic


@pytest.fixture
def pty_pair():
    master, slave = os.openpty()
    tty.setraw(slave)                    # no echo of what the autopilot writes
    yield master, os.ttyname(slave)
    for fd in (master, slave):
        try:
            os.close(fd)
        except OSError:
            pass


def _autopilot_stream(sysid: int, boot_ms: int, north_m: float) -> bytes:
    tx = mav.MAVLink(None, sysid, 1)
    lat, lon, alt = ned_to_geodetic([north_m, 100.0, -100.0], *ORIGIN)
    msgs = [mav.MAVLink_heartbeat_message(mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_PX4, 129,
                                          4 << 16 | 3 << 24, 4, 3),
            mav.MAVLink_system_time_message(int((UTC_START_S + boot_ms / 1000 - 40.0) * 1e6),
                                            boot_ms),
            mav.MAVLink_global_position_int_message(boot_ms, round(lat * 1e7), round(lon * 1e7),
                                                    round(alt * 1000), 100_000, 1500, 0, 0, 0)]
    out = b""
    for m in msgs:
        out += b"\x00\xfd\x07noise" + m.pack(tx)      # line noise, a false start, a frame
        tx.seq = (tx.seq + 1) & 0xFF
    return out


def test_serial_link_reads_a_cut_stream_and_writes_setpoints(pty_pair):
    master, path = pty_pair
    link = AutopilotLink(parse_mavlink_url(f"serial:{path}:115200"), 3, 5.0, Origin(*ORIGIN))
    try:
        stream = _autopilot_stream(3, 40_000, 12.0)
        for k in range(0, len(stream), 7):             # 7-byte pieces: frames span reads
            os.write(master, stream[k:k + 7])
        got: list = []
        wait_for(lambda: got.extend(link.poll()) or any(isinstance(r, OwnFix) for r in got),
                 3.0, "an own fix over the pty")
        assert isinstance(got[0], LinkUp) and any(isinstance(r, Heartbeat) for r in got)
        fix = next(r for r in got if isinstance(r, OwnFix))
        # SYSTEM_TIME said boot 40 s is UTC_START_S: this fix is then, 12 m north, 100 east.
        assert fix.time_utc_s == pytest.approx(UTC_START_S, abs=1e-6)
        assert fix.pos_ned_m == pytest.approx([12.0, 100.0, -100.0], abs=0.012)
        assert link.counters["mav_bad"] >= 3               # the noise, counted
        assert link.send_setpoint([0.5, -1.0, 0.25])
        rx = mav.MAVLink(None)
        rx.robust_parsing = True
        sp = []

        def read():
            if select.select([master], [], [], 0.01)[0]:
                sp.extend(m for m in rx.parse_buffer(os.read(master, 4096)) or []
                          if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED")
            return sp
        wait_for(read, 3.0, "the setpoint on the pty")
        assert (sp[0].afx, sp[0].afy, sp[0].afz) == (0.5, -1.0, 0.25) and sp[0].type_mask == 0x0C3F
        assert (sp[0].target_system, sp[0].get_srcComponent()) == (3, 191)
    finally:
        link.close()


def test_not_a_serial_port_is_a_config_error(tmp_path):
    plain = tmp_path / "not_a_tty"
    plain.write_text("")
    for url, word in ((f"serial:{tmp_path}/missing:57600", "cannot open"),
                      (f"serial:{plain}:57600", "not a serial port")):
        with pytest.raises(ConfigError, match=word):
            AutopilotLink(parse_mavlink_url(url), 1, 1.0, Origin(*ORIGIN))


def test_formation_companion_over_serial_asks_for_its_streams(tmp_path, pty_pair):
    master, path = pty_pair
    scen = write_scenario(tmp_path / "s.toml", swarm_id(), [1])
    p = subprocess.Popen([sys.executable, "-m", "companion.cli", "--sysid", "1", "--config",
                          str(scen), "--mavlink", f"serial:{path}:921600", "--no-multicast",
                          "--quiet"], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        rx = mav.MAVLink(None)
        rx.robust_parsing = True
        asked: set[int] = set()
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and len(asked) < 2:
            os.write(master, _autopilot_stream(1, 41_000, 0.0)[:40])   # a HEARTBEAT's worth
            os.write(master, _autopilot_stream(1, 41_000, 0.0)[40:])
            if select.select([master], [], [], 0.2)[0]:
                for m in rx.parse_buffer(os.read(master, 4096)) or []:
                    if m.get_type() == "COMMAND_LONG" and m.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
                        asked.add(int(m.param1))
                        ack = mav.MAVLink_command_ack_message(m.command, 0, 0, 0, 1, 191)
                        os.write(master, ack.pack(mav.MAVLink(None, 1, 1)))
            assert p.poll() is None, p.communicate()
        assert asked == {mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mav.MAVLINK_MSG_ID_SYSTEM_TIME}
    finally:
        p.terminate()
        p.wait(10)
    bad = subprocess.run([sys.executable, "-m", "companion.cli", "--sysid", "1", "--config",
                          str(scen), "--mavlink", "serial:/dev/ttyS0:12345"], cwd=REPO,
                         capture_output=True, text=True, timeout=30)
    assert bad.returncode == 2 and "serial:DEVICE:BAUD" in bad.stderr
    assert "Traceback" not in bad.stderr
