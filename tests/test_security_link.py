"""The companion's side of a signed autopilot link (companion.link with a swarm key) on
loopback UDP: it signs what it sends, and a third process on its port can neither feed
it a position (unsigned, wrongly signed, or a replayed genuine frame) nor redirect its
setpoints with an unsigned HEARTBEAT. The vehicle's side (formation-sitl refusing
unsigned setpoints) is tests/test_sitl_protocol.py."""
from __future__ import annotations

import socket

import pytest
from companion_support import wait_for
from pymavlink.dialects.v20 import common as mav

from companion.fix import Origin
from companion.link import AutopilotLink, LinkUp, MavlinkUrl, OwnFix
from formation_testing.fake_autopilot import ORIGIN, UTC_START_S, FakeAutopilot
from messages.frames import ned_to_geodetic
from messages.mavlink_profile import AUTOPILOT_COMPID
from messages.signing import AUTOPILOT_LINK_ID, setup_signing

KEY = bytes(range(100, 132))
WRONG = bytes(32)
SYSID = 3


@pytest.fixture
def signed_pair():
    link = AutopilotLink(MavlinkUrl("udpin", "127.0.0.1", 0), SYSID, link_timeout_s=5.0,
                         origin=Origin(*ORIGIN), signing_key=KEY)
    fake = FakeAutopilot(SYSID, link.sock.getsockname())
    setup_signing(fake.mav, KEY, link_id=0)        # the vehicle signs, as formation-sitl does
    fake.rx.signing.secret_key = KEY               # and checks what the companion sends
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    attacker.bind(("127.0.0.1", 0))
    yield link, fake, attacker
    attacker.close()
    link.close()
    fake.close()


def _fixes(link, want: int, timeout_s: float = 2.0) -> list:
    got = []
    wait_for(lambda: got.extend(link.poll()) or sum(isinstance(r, OwnFix) for r in got) >= want,
             timeout_s, f"{want} own fix(es)")
    return [r for r in got if isinstance(r, OwnFix)]


def _lpn(t_ms: int, north_m: float):
    """A GLOBAL_POSITION_INT north_m north of the origin (what the companion reads)."""
    lat, lon, alt = ned_to_geodetic([north_m, 0.0, -100.0], *ORIGIN)
    return mav.MAVLink_global_position_int_message(t_ms, round(lat * 1e7), round(lon * 1e7),
                                                   round(alt * 1000), 100_000, 0, 0, 0, 0)


def _clock(fake, t_ms: int) -> None:
    """The vehicle's SYSTEM_TIME at boot time t_ms: the UTC its fixes are placed on."""
    fake.send(mav.MAVLink_system_time_message(int((UTC_START_S + t_ms / 1000) * 1e6), t_ms))


def test_signed_link_refuses_unsigned_wrong_key_and_replayed_positions(signed_pair):
    link, fake, attacker = signed_pair
    to_companion = link.sock.getsockname()
    fake.heartbeat()
    wait_for(lambda: any(isinstance(r, LinkUp) for r in link.poll()), 2.0, "link up")
    assert link.peer == fake.sock.getsockname()
    # What the companion sends is signed with the key, on its own link id.
    assert link.send_setpoint([0.0, 1.0, 0.0])
    sent = wait_for(lambda: [m for m in fake.poll() if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"],
                    2.0, "the companion's setpoint")
    assert sent[0].get_signed() and sent[0].get_msgbuf()[-13] == AUTOPILOT_LINK_ID

    _clock(fake, 1000)
    fake.send(_lpn(1000, 1.0))
    assert [f.time_boot_ms for f in _fixes(link, 1)] == [1000]
    _clock(fake, 2900)
    before = dict(link.counters)
    # A third process with the vehicle's ids: unsigned, then signed with a wrong key,
    # then a genuine signed frame (made with the key, sent by the vehicle first) replayed.
    unsigned = mav.MAVLink(None, SYSID, AUTOPILOT_COMPID)
    wrong = mav.MAVLink(None, SYSID, AUTOPILOT_COMPID)
    setup_signing(wrong, WRONG, link_id=0)
    attacker.sendto(_lpn(2000, 50.0).pack(unsigned), to_companion)
    attacker.sendto(_lpn(2001, 51.0).pack(wrong), to_companion)
    genuine = fake.mav
    frame = _lpn(3000, 3.0).pack(genuine)
    fake.send_raw(frame)
    attacker.sendto(frame, to_companion)                      # the same bytes again
    # An unsigned HEARTBEAT passes pymavlink (PX4's rule) but must not move the peer.
    attacker.sendto(mav.MAVLink_heartbeat_message(1, 12, 0, 0, 4, 3).pack(unsigned), to_companion)
    fake.send(_lpn(4000, 4.0))                                # a fence: the vehicle again
    fixes = _fixes(link, 2)
    assert [f.time_boot_ms for f in fixes] == [3000, 4000]    # only the vehicle's, once each
    assert [f.pos_ned_m[0] for f in fixes] == pytest.approx([3.0, 4.0], abs=0.012)
    c = {k: link.counters[k] - before.get(k, 0) for k in link.counters}
    assert c.get("mav_unsigned") == 2                         # the position and the HEARTBEAT
    assert c.get("mav_bad_signature") == 2                    # the wrong key and the replay
    assert c.get("mav_sig_refused") == 4
    assert link.peer == fake.sock.getsockname()               # setpoints still go to the vehicle
    print(f"\ncompanion link refused: {dict((k, v) for k, v in c.items() if 'sig' in k or 'unsigned' in k)}")


def test_a_forged_future_timestamp_does_not_lock_the_vehicle_out(signed_pair):
    """pymavlink 2.4.50 alone would record the forged frame's timestamp before finding
    its hash wrong, and then refuse every genuine frame as old."""
    link, fake, attacker = signed_pair
    to_companion = link.sock.getsockname()
    fake.heartbeat()
    wait_for(lambda: any(isinstance(r, LinkUp) for r in link.poll()), 2.0, "link up")
    forger = mav.MAVLink(None, SYSID, AUTOPILOT_COMPID)
    setup_signing(forger, WRONG, link_id=0)
    forger.signing.timestamp = fake.mav.signing.timestamp + 100 * 3600 * 100_000  # 100 h ahead
    _clock(fake, 5900)
    attacker.sendto(_lpn(5000, 9.0).pack(forger), to_companion)
    fake.send(_lpn(6000, 6.0))
    assert [f.time_boot_ms for f in _fixes(link, 1)] == [6000]
    assert link.counters["mav_bad_signature"] == 1


def test_unsigned_link_is_unchanged_without_a_key():
    link = AutopilotLink(MavlinkUrl("udpin", "127.0.0.1", 0), SYSID, link_timeout_s=5.0,
                         origin=Origin(*ORIGIN))
    fake = FakeAutopilot(SYSID, link.sock.getsockname())
    try:
        fake.heartbeat()
        _clock(fake, 1000)
        fake.send(_lpn(1000, 1.0))
        assert [f.time_boot_ms for f in _fixes(link, 1)] == [1000]
        assert link.send_setpoint([0.0, 0.0, 0.0])
        sent = wait_for(lambda: [m for m in fake.poll()
                                 if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"], 2.0, "setpoint")
        assert not sent[0].get_signed() and sent[0].get_msgbuf()[2] == 0
        assert link.counters["mav_sig_refused"] == 0
    finally:
        link.close()
        fake.close()
