"""The companion's MAVLink side against a fake autopilot on loopback UDP: URL syntax,
refusals (bad bytes, other sources, stale and absurd fixes, NaN setpoints), command
retries, and a lost link that comes back (streams and OFFBOARD asked for again)."""
from __future__ import annotations

import math
import os

import numpy as np
import pytest
from companion_support import swarm_id, wait_for, write_scenario
from pymavlink.dialects.v20 import common as mav

from companion.commands import RETRIES, CommandQueue
from companion.fix import Origin
from companion.link import AutopilotLink, LinkLost, LinkUp, MavlinkUrl, OwnFix, parse_mavlink_url
from formation_testing.fake_autopilot import ORIGIN, UTC_START_S, FakeAutopilot
from messages.config import ConfigError


@pytest.mark.parametrize("text, want", [
    ("udpin:127.0.0.1:14540", MavlinkUrl("udpin", "127.0.0.1", 14540)),
    ("udp://:14541", MavlinkUrl("udpin", "0.0.0.0", 14541)),
    ("udpin://0.0.0.0:14540", MavlinkUrl("udpin", "0.0.0.0", 14540)),
    ("udpout:10.0.0.2:14580", MavlinkUrl("udpout", "10.0.0.2", 14580)),
    ("serial:/dev/ttyAMA0:921600", MavlinkUrl("serial", "/dev/ttyAMA0", 921600)),
    ("serial:/dev/serial/by-id/usb-Hex_ProfiCNC_CubeOrange:57600",
     MavlinkUrl("serial", "/dev/serial/by-id/usb-Hex_ProfiCNC_CubeOrange", 57600)),
])
def test_url_syntax(text, want):
    assert parse_mavlink_url(text) == want


@pytest.mark.parametrize("text", ["tcp:127.0.0.1:5760", "udpin:127.0.0.1", "udpin:h:0",
                                  "udpin:h:70000", "serial:/dev/ttyS0", "serial:/dev/ttyS0:12345",
                                  "serial::57600", "14540"])
def test_bad_url_is_a_config_error(text):
    with pytest.raises(ConfigError, match="--mavlink"):
        parse_mavlink_url(text)


@pytest.fixture
def pair():
    link = AutopilotLink(MavlinkUrl("udpin", "127.0.0.1", 0), 3, link_timeout_s=0.3,
                         origin=Origin(*ORIGIN))
    fake = FakeAutopilot(3, link.sock.getsockname())
    yield link, fake
    link.close()
    fake.close()


def _records(link, want, timeout_s=2.0):
    got = []
    wait_for(lambda: got.extend(link.poll()) or len(got) >= want, timeout_s, f"{want} records")
    return got


def test_refuses_bad_bytes_other_sources_stale_and_absurd_fixes(pair):
    link, fake = pair
    fake.heartbeat()
    assert isinstance(_records(link, 2)[0], LinkUp)
    fake.fix(2.0, [1.0, 2.0, -100.0], [15.0, 0.0, 0.0])
    fix = next(r for r in _records(link, 1) if isinstance(r, OwnFix))
    # Boot clock: the fake (sysid 3) booted 30 + 7.25 * 3 = 51.75 s before; UTC from its
    # SYSTEM_TIME. The position to GLOBAL_POSITION_INT's 1e-7 deg (1.1 cm) and 1 mm, not
    # LOCAL_POSITION_NED's (its own origin, 1.2 km away).
    assert fix.time_boot_ms == 53_750 and fix.time_utc_s == pytest.approx(UTC_START_S + 2.0, abs=1e-6)
    assert fix.pos_ned_m == pytest.approx([1.0, 2.0, -100.0], abs=0.012)
    assert fix.vel_ned_mps == pytest.approx([15.0, 0.0, 0.0], abs=1e-4)   # axes 2 m apart: 5 um/s
    before = dict(link.counters)
    for n in (1, 5, 40, 300):
        fake.send_raw(os.urandom(n))
    fake.send_raw(b"\xfd" + os.urandom(30))                        # MAVLink 2 magic, then junk
    other = mav.MAVLink(None, 9, 1)                                # another vehicle's frame
    fake.send_raw(mav.MAVLink_global_position_int_message(60_000, 0, 0, 0, 0, 0, 0, 0, 0).pack(other))
    fake.fix(1.5, [0.0, 0.0, -100.0], [15.0, 0.0, 0.0])                         # older: stale
    fake.send(mav.MAVLink_global_position_int_message(fake.boot_ms(2.5), 950_000_000, 0, 0, 0,
                                                      0, 0, 0, 0))             # lat 95 deg
    fake.fix(2.6, [0.0, 0.0, -100.0], [300.0, 0.0, 0.0])                        # absurd speed
    fake.fix(2.02, [1.3, 2.0, -100.0], [15.0, 0.0, 0.0])                        # the good one
    got = _records(link, 1)
    assert [r.time_boot_ms for r in got if isinstance(r, OwnFix)] == [53_770]
    c, f = link.counters, link.fix.counters
    assert c["mav_bad"] - before.get("mav_bad", 0) >= 5
    assert c["mav_other_src"] - before.get("mav_other_src", 0) == 1
    assert f["fix_stale"] == 1 and f["fix_invalid"] == 2


def test_never_sends_a_nan_or_absurd_setpoint(pair):
    link, fake = pair
    fake.heartbeat()
    _records(link, 2)                          # learns the vehicle's address
    assert not link.send_setpoint(np.array([math.nan, 0.0, 0.0]))
    assert not link.send_setpoint(np.array([0.0, math.inf, 0.0]))
    assert not link.send_setpoint(np.array([0.0, 0.0, 1e3]))
    assert link.send_setpoint(np.array([1.0, -2.0, 0.5]))
    wait_for(lambda: fake.poll() or fake.setpoints, 2.0, "the valid setpoint")
    assert len(fake.setpoints) == 1 and link.counters["setpoints_refused"] == 3
    m = fake.setpoints[0][1]
    assert (m.afx, m.afy, m.afz) == (1.0, -2.0, 0.5)
    assert m.type_mask == 0x0C3F and m.coordinate_frame == mav.MAV_FRAME_LOCAL_NED
    assert (m.target_system, m.target_component) == (3, 1)
    assert (m.get_srcSystem(), m.get_srcComponent()) == (3, 191)


def test_lost_link_is_reported_once(pair):
    link, fake = pair
    fake.heartbeat()
    _records(link, 2)
    lost = wait_for(link.tick, 3.0, "LinkLost")
    assert isinstance(lost, LinkLost) and lost.silent_s > 0.3
    assert link.tick() is None and link.counters["link_lost"] == 1
    fake.heartbeat()
    assert isinstance(_records(link, 2)[0], LinkUp)


def test_command_queue_one_in_flight_retries_then_gives_up():
    sent = []
    q = CommandQueue(lambda cmd, params, conf: sent.append((cmd, params, conf)) or True)
    q.submit(511, (32, 20000))
    q.submit(511, (32, 20000))                 # same one: not queued twice
    q.submit(511, (33, 20000))
    q.tick(0.0)
    assert sent == [(511, (32.0, 20000.0), 0)]
    q.on_ack(511, mav.MAV_RESULT_ACCEPTED)
    q.tick(0.01)
    assert sent[-1] == (511, (33.0, 20000.0), 0)
    for k in range(1, RETRIES + 1):            # no ACK: resent with confirmation + 1
        q.tick(0.01 + 0.6 * k)
        assert sent[-1] == (511, (33.0, 20000.0), k)
    q.tick(10.0)
    assert q.counters["cmd_no_ack"] == 1 and not q.pending(511)


def test_link_cut_and_back_asks_streams_and_offboard_again(tmp_path, companions):
    path = write_scenario(tmp_path / "s.toml", swarm_id(), [1],
                          companion={"link_timeout_s": 0.3})
    c = companions(path, [1])[1]
    def intervals():
        return [m for m in c.fake.commands if m.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL]
    t = [1.0]

    def fly():
        t[0] += 0.02
        c.fly(t[0])
        return c.fake.offboard

    wait_for(fly, 5.0, "OFFBOARD")
    fly()
    # What it reads: its position at the guidance rate, UTC at 1 Hz; never LOCAL_POSITION_NED.
    assert {int(m.param1): m.param2 for m in intervals()} == {
        mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: pytest.approx(1e6 / 50.0),
        mav.MAVLINK_MSG_ID_SYSTEM_TIME: pytest.approx(1e6)}
    first = len(intervals())
    # The cut: nothing from the vehicle; it falls back to hold without our setpoints.
    wait_for(lambda: not c.link.up, 3.0, "the link to be declared lost", c.step)
    c.fake.offboard = False
    assert c.node.all_counters()["link_lost"] == 1
    wait_for(fly, 5.0, "OFFBOARD again after the link came back")
    assert len(intervals()) >= first + 2
    modes = [m for m in c.fake.commands if m.command == mav.MAV_CMD_DO_SET_MODE]
    assert len(modes) >= 2 and all(int(m.param2) == 6 and int(m.param1) & 1 for m in modes)
    fly()                                      # its HEARTBEAT now says OFFBOARD
    assert c.node.all_counters()["offboard_entries"] == 2
    assert c.node.all_counters()["in_offboard"] == 1


def test_a_mode_chosen_elsewhere_is_respected_until_the_link_is_remade(tmp_path, companions):
    # PX4 practice: a pilot or ground station that takes the vehicle out of OFFBOARD
    # while the companion's setpoints flow has decided; the companion must not grab it
    # back every second. A fallback after a gap in our stream (the vehicle's failsafe)
    # or a re-made link is different: then it asks again (previous test).
    path = write_scenario(tmp_path / "s.toml", swarm_id(), [1],
                          companion={"link_timeout_s": 0.3})
    c = companions(path, [1])[1]
    t = [1.0]

    def fly():
        t[0] += 0.02                          # 50 Hz fixes: no gap in our stream
        c.fly(t[0])
        return c.fake.offboard

    wait_for(fly, 5.0, "OFFBOARD")
    wait_for(lambda: (fly(), c.node.all_counters()["in_offboard"] == 1)[1], 3.0,
             "the companion to see OFFBOARD in a HEARTBEAT")
    def asks():
        return sum(1 for m in c.fake.commands if m.command == mav.MAV_CMD_DO_SET_MODE)
    before = asks()
    c.fake.offboard = False                   # a ground station chose HOLD
    wait_for(lambda: (fly(), c.node.all_counters()["in_offboard"] == 2)[1], 3.0,
             "the companion to see it was released")
    for _ in range(150):                      # 3 s of vehicle time, 3 retry periods
        fly()
    assert asks() == before and not c.fake.offboard
    assert c.node.counters["offboard_released"] == 1
    # The link goes and comes back: a failsafe, so the companion takes the vehicle back.
    wait_for(lambda: not c.link.up, 3.0, "the link to be declared lost", c.step)
    wait_for(fly, 5.0, "OFFBOARD again after the link came back")
    assert asks() > before


def test_mute_unread_streams_asks_each_unread_stream_off_once_and_again_after_a_relink(
        tmp_path, companions):
    # The fake streams LOCAL_POSITION_NED (id 32) with every fix, beside what the
    # companion reads (HEARTBEAT 0, SYSTEM_TIME 2, GLOBAL_POSITION_INT 33).
    path = write_scenario(tmp_path / "s.toml", swarm_id(), [1],
                          companion={"link_timeout_s": 0.3})
    c = companions(path, [1])[1]
    c.node.mute_unread = True
    t = [1.0]

    def muted():
        return [(int(m.param1), m.param2) for m in c.fake.commands
                if m.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL and m.param2 < 0]

    def fly():
        t[0] += 0.02
        c.fly(t[0])
        return muted()

    wait_for(fly, 5.0, "LOCAL_POSITION_NED asked off")
    for _ in range(20):
        fly()
    assert muted() == [(mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, -1.0)]   # once, and only it
    assert c.node.all_counters()["streams_muted"] == 1
    # A re-made link may be a rebooted autopilot with its default streams: ask again.
    wait_for(lambda: not c.link.up, 3.0, "the link to be declared lost", c.step)
    wait_for(lambda: len(fly()) == 2, 5.0, "LOCAL_POSITION_NED asked off again")


def test_mute_asks_off_at_most_max_muted_streams_whatever_ids_come():
    # Anyone on the link can make up message ids: 100 of them give 64 requests, lowest ids
    # first, and none again for ids already asked.
    from companion.fix import Origin
    from companion.link import MAX_MUTED_STREAMS, AutopilotLink, MavlinkUrl

    link = AutopilotLink(MavlinkUrl("udpin", "127.0.0.1", 0), 1, 1.0, Origin(47.0, 8.0, 0.0))
    try:
        link.unread_ids = set(range(1000, 1100))
        muted: set[int] = set()
        asked: list = []
        link.mute_unread_streams(lambda c, p: asked.append(p), muted)
        assert MAX_MUTED_STREAMS == 64 and asked == [(k, -1) for k in range(1000, 1064)]
        link.unread_ids |= {1000, 2000}
        link.mute_unread_streams(lambda c, p: asked.append(p), muted)
        assert len(asked) == 64 and not link.unread_ids
    finally:
        link.close()
