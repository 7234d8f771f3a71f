"""Signed bus states (messages.bus + messages.signing.BusSigner), pure: what is signed,
what is refused and why, the replay rule, and the cost of signing per message."""
from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from formation_testing.fake_autopilot import UTC_START_S
from messages.bus import (
    BAD_SIGNATURE,
    INVALID,
    REPLAYED,
    UNSIGNED,
    VehicleState,
    check_state,
    decode_state,
    encode_state,
)
from messages.signing import (
    BUS_LINK_ID,
    NEW_STREAM_MAX_LAG,
    REPLAY_WINDOW,
    REPLAY_WINDOW_S,
    SIGNING_EPOCH_S,
    TICKS_PER_S,
    BusSigner,
    signature_timestamp,
    signature_valid,
    signing_now,
)

SWARM = "sec"
KEY = bytes(range(32))
WRONG = bytes(range(1, 33))
T0 = 1.7e9                               # a fixed wall clock (Unix seconds) for the tests


class Clock:
    def __init__(self, t=T0):
        self.t = t

    def __call__(self):
        return self.t


def state(seq=5, sysid=1, t_s=2.0):
    return VehicleState(sysid, seq, UTC_START_S + t_s, (1.0, 100.0, -100.0), (15.0, 0.0, 0.0),
                        47.3977, 8.5456, 100.0)


def test_signed_frame_layout_and_round_trip():
    clock = Clock()
    tx, rx = BusSigner(KEY, clock=clock), BusSigner(KEY, clock=clock)
    frame = encode_state(state(), SWARM, tx)
    unsigned = encode_state(state(), SWARM)
    assert frame[2] == mavlink2.MAVLINK_IFLAG_SIGNED and len(frame) == len(unsigned) + 13
    link_id, stamp = signature_timestamp(frame)
    assert link_id == BUS_LINK_ID == 1
    assert stamp == int((T0 - SIGNING_EPOCH_S) * TICKS_PER_S) == signing_now(clock)
    assert signature_valid(KEY, frame) and not signature_valid(WRONG, frame)
    # pymavlink itself (the reference implementation) verifies our signature.
    ref = mavlink2.MAVLink(None)
    ref.signing.secret_key = KEY
    ref.signing.timestamp = stamp
    assert ref.decode(bytearray(frame)).get_signed()
    got, why = check_state(frame, SWARM, 1, rx)
    assert why is None and got == decode_state(unsigned, SWARM, 1)
    assert rx.newest == {(1, BUS_LINK_ID): stamp}


def test_timestamps_strictly_increase_and_follow_the_wall_clock():
    clock = Clock()
    tx = BusSigner(KEY, clock=clock)
    stamps = [signature_timestamp(encode_state(state(seq=k), SWARM, tx))[1] for k in range(5)]
    assert stamps == list(range(stamps[0], stamps[0] + 5))     # same instant: +1 each
    clock.t += 1.0
    assert signature_timestamp(encode_state(state(), SWARM, tx))[1] == signing_now(clock)


def test_refusals_unsigned_wrong_key_tampered_replayed():
    clock = Clock()
    tx, rx = BusSigner(KEY, clock=clock), BusSigner(KEY, clock=clock)
    genuine = encode_state(state(seq=5), SWARM, tx)
    assert check_state(genuine, SWARM, 1, rx)[1] is None
    assert check_state(encode_state(state(seq=6), SWARM), SWARM, 1, rx) == (None, UNSIGNED)
    forged = encode_state(state(seq=7), SWARM, BusSigner(WRONG, clock=clock))
    assert check_state(forged, SWARM, 1, rx) == (None, BAD_SIGNATURE)
    # The genuine frame again: its timestamp is not newer than the newest accepted.
    assert check_state(genuine, SWARM, 1, rx) == (None, REPLAYED)
    # The genuine frame with its payload seq bumped (custom_state, low 32 bits) and the
    # CRC made right again, under the old signature: the hash no longer matches.
    bumped = rebuild_with_seq(genuine, seq=99)
    assert mavlink2.MAVLink(None).decode(bytearray(bumped)).custom_state & 0xFFFFFFFF == 99  # CRC ok
    assert check_state(bumped, SWARM, 1, rx) == (None, BAD_SIGNATURE)
    # Still broken frames are INVALID before anything else; no key: signed is INVALID.
    assert check_state(genuine[:-1], SWARM, 1, rx) == (None, INVALID)
    assert check_state(genuine, SWARM, 1) == (None, INVALID)
    assert check_state(genuine, SWARM, 2, BusSigner(KEY, clock=clock)) == (None, INVALID)
    # The next genuine state is taken.
    nxt = encode_state(state(seq=8), SWARM, tx)
    assert check_state(nxt, SWARM, 1, rx)[0].seq == 8


def test_forged_future_timestamp_does_not_lock_out_the_genuine_sender():
    clock = Clock()
    tx, rx = BusSigner(KEY, clock=clock), BusSigner(KEY, clock=clock)
    future = BusSigner(WRONG, clock=Clock(T0 + 3600.0))         # an hour ahead, wrong key
    assert check_state(encode_state(state(seq=1), SWARM, future), SWARM, 1, rx)[1] == BAD_SIGNATURE
    assert rx.newest == {}
    assert check_state(encode_state(state(seq=2), SWARM, tx), SWARM, 1, rx)[1] is None


def test_a_new_stream_may_lag_the_receiver_by_a_minute_at_most():
    old = encode_state(state(), SWARM, BusSigner(KEY, clock=Clock(T0 - 61.0)))
    recent = encode_state(state(), SWARM, BusSigner(KEY, clock=Clock(T0 - 59.0)))
    assert NEW_STREAM_MAX_LAG == 60 * TICKS_PER_S
    assert check_state(old, SWARM, 1, BusSigner(KEY, clock=Clock()))[1] == REPLAYED
    assert check_state(recent, SWARM, 1, BusSigner(KEY, clock=Clock()))[1] is None


def test_streams_are_per_sysid_and_link_id():
    clock = Clock()
    rx = BusSigner(KEY, clock=clock)
    a = encode_state(state(sysid=1), SWARM, BusSigner(KEY, clock=clock))
    b = encode_state(state(sysid=2), SWARM, BusSigner(KEY, clock=clock))    # same stamp
    c = encode_state(state(sysid=1), SWARM, BusSigner(KEY, link_id=7, clock=clock))
    assert [check_state(f, SWARM, None, rx)[1] for f in (a, b, c)] == [None, None, None]
    assert [check_state(f, SWARM, None, rx)[1] for f in (a, b, c)] == [REPLAYED] * 3


def _stream(n, dt_s=0.1):
    """n genuine states of B1 signed dt_s apart on the sender's clock, as a 10 Hz sender
    makes them, and the receiver's clock (at the last one's time)."""
    clock = Clock()
    tx = BusSigner(KEY, clock=clock)
    frames = []
    for k in range(n):
        frames.append(encode_state(state(seq=k + 1), SWARM, tx))
        clock.t += dt_s
    return frames, clock


def test_a_genuine_state_after_a_newer_one_is_taken_once():
    # The radio delivers 1, 3, 2 (SiK's jitter): 2 is late, not a replay.
    (s1, s2, s3), clock = _stream(3)
    rx = BusSigner(KEY, clock=clock)
    got = [check_state(f, SWARM, 1, rx) for f in (s1, s3, s2)]
    assert [why for _, why in got] == [None, None, None]
    assert [st.seq for st, _ in got] == [1, 3, 2]
    # ...and each of them a second time is a duplicate: refused.
    assert [check_state(f, SWARM, 1, rx)[1] for f in (s2, s1, s3)] == [REPLAYED] * 3
    # The newest stays the newest: a late one does not move it back.
    assert rx.newest[(1, BUS_LINK_ID)] == signature_timestamp(s3)[1]


def test_the_window_holds_the_last_64_accepted_and_refuses_what_fell_out():
    assert REPLAY_WINDOW == 64                       # RFC 4303's recommended width
    frames, clock = _stream(REPLAY_WINDOW + 2, dt_s=0.01)   # 0.66 s: inside the 1 s span
    rx = BusSigner(KEY, clock=clock)
    skipped = frames[1]                              # lost on the radio, for now
    for f in frames[:1] + frames[2:]:                # 65 accepted: the first one falls out
        assert check_state(f, SWARM, 1, rx)[1] is None
    assert check_state(frames[0], SWARM, 1, rx)[1] == REPLAYED     # left of the window
    # Never accepted, but older than the 64th newest accepted: left of the window too.
    assert check_state(skipped, SWARM, 1, rx)[1] == REPLAYED


def test_the_window_spans_one_second_behind_the_newest():
    assert REPLAY_WINDOW_S == 1.0
    # States 0.1 s apart: the newest is at 1.5 s; 0.4 s is 1.1 s behind it, 0.6 s 0.9 s.
    frames, clock = _stream(16)
    rx = BusSigner(KEY, clock=clock)
    assert check_state(frames[15], SWARM, 1, rx)[1] is None
    assert check_state(frames[4], SWARM, 1, rx)[1] == REPLAYED
    assert check_state(frames[6], SWARM, 1, rx)[1] is None
    assert check_state(frames[6], SWARM, 1, rx)[1] == REPLAYED


def test_a_forgery_inside_the_window_moves_nothing():
    (s1, s2, s3), clock = _stream(3)
    rx = BusSigner(KEY, clock=clock)
    assert check_state(s1, SWARM, 1, rx)[1] is None and check_state(s3, SWARM, 1, rx)[1] is None
    window = dict(rx.newest)
    # s2 with its seq bumped under the old signature, and s2's timestamp under a wrong key.
    assert check_state(rebuild_with_seq(s2, seq=77), SWARM, 1, rx)[1] == BAD_SIGNATURE
    forger = BusSigner(WRONG, clock=Clock(T0 + 0.1))
    assert check_state(encode_state(state(seq=2), SWARM, forger), SWARM, 1, rx)[1] == BAD_SIGNATURE
    assert rx.newest == window
    # The genuine s2 is still taken: the forgeries marked nothing in the window.
    assert check_state(s2, SWARM, 1, rx)[1] is None


def test_bad_keys_are_refused():
    with pytest.raises(ValueError):
        BusSigner(b"short")
    with pytest.raises(ValueError):
        BusSigner(KEY, link_id=256)


def test_cost_of_signing_per_message():
    """Not a limit, a measurement: printed with -s (best of 5 batches; the machine is
    shared, so the minimum is the honest figure)."""
    tx, rx = BusSigner(KEY), BusSigner(KEY)
    states = [state(seq=k) for k in range(500)]
    plain = encode_state(state(), SWARM)

    def best(fn) -> float:
        times = []
        for _ in range(5):
            t0 = time.perf_counter()
            fn()
            times.append((time.perf_counter() - t0) / len(states) * 1e6)
        return min(times)

    enc = best(lambda: [encode_state(s, SWARM) for s in states])
    enc_signed = best(lambda: [encode_state(s, SWARM, tx) for s in states])
    dec = best(lambda: [check_state(plain, SWARM, 1) for _ in states])

    def check_signed():
        frames = [encode_state(s, SWARM, tx) for s in states]
        t0 = time.perf_counter()
        for f in frames:
            assert check_state(f, SWARM, 1, rx)[1] is None
        return time.perf_counter() - t0
    dec_signed = min(check_signed() for _ in range(5)) / len(states) * 1e6
    print(f"\nbus state per message: encode {enc:.1f} us unsigned, {enc_signed:.1f} us signed; "
          f"check {dec:.1f} us unsigned, {dec_signed:.1f} us signed (+ replay check)")
    assert enc_signed < 1000 and dec_signed < 1000


def rebuild_with_seq(frame: bytes, seq: int) -> bytes:
    """A signed state frame with custom_state's seq replaced and the CRC recomputed, the
    signature block kept as it was (what an attacker without the key can do). Also used
    by test_security_bus and test_security_swarm."""
    from pymavlink.dialects.v20.common import x25crc
    buf = bytearray(frame)
    plen = buf[1]
    payload = bytearray(buf[10:10 + plen]) + bytearray(max(0, 93 - plen))
    custom = int.from_bytes(payload[8:16], "little")   # after timestamp (uint64s first)
    payload[8:16] = ((custom & ~0xFFFFFFFF) | seq).to_bytes(8, "little")
    payload = payload[:plen]
    crc = x25crc(bytes(buf[1:10]) + bytes(payload))
    crc.accumulate(bytes([mavlink2.MAVLink_follow_target_message.crc_extra]))
    return bytes(buf[:10]) + bytes(payload) + crc.crc.to_bytes(2, "little") + bytes(buf[-13:])
