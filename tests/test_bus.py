"""messages.bus: keys, the FOLLOW_TARGET state codec, the JSON status codec.

No sockets: the codec is pure. Precisions asserted are the ones the module documents.
"""
from __future__ import annotations

import json
import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2

from messages.bus import (
    INVALID,
    OTHER_VERSION,
    BusKey,
    VehicleState,
    VehicleStatus,
    _state_problem,
    alive_key,
    all_alive_selector,
    all_states_selector,
    all_summaries_selector,
    cell_states_selector,
    check_state,
    decode_state,
    decode_status,
    encode_state,
    encode_status,
    parse_key,
    state_key,
    state_seq_hint,
    status_key,
    summary_key,
    swarm_tag,
    vehicle_states_selector,
)

B2 = VehicleState(sysid=2, seq=70_000, time_utc_s=1_767_225_612.345,   # 2026-01-01T00:00:12.345Z
                   pos_ned_m=(-20.123456789, 95.000001, -90.5),
                  vel_ned_mps=(16.0, 0.1, -0.2), lat_deg=47.1234567, lon_deg=8.7654321, alt_m=590.5,
                  turn_rate_rps=0.25)          # a 22 deg bank at 16 m/s; exact in float32


# ------------------------------------------------------------------ keys

def test_keys_and_parser():
    assert state_key("paper", 2, (0, 0)) == "swarm/paper/vehicle/2/state/c0_0"
    assert state_key("paper", 2, (-3, 12)) == "swarm/paper/vehicle/2/state/c-3_12"
    assert summary_key("paper", 2) == "swarm/paper/vehicle/2/summary"
    assert status_key("paper", 12) == "swarm/paper/vehicle/12/status"
    assert alive_key("paper", 254) == "swarm/paper/alive/254"
    assert all_states_selector("paper") == "swarm/paper/vehicle/*/state/*"
    assert vehicle_states_selector("paper", 7) == "swarm/paper/vehicle/7/state/*"
    assert cell_states_selector("paper", (1, -1)) == "swarm/paper/vehicle/*/state/c1_-1"
    assert all_summaries_selector("paper") == "swarm/paper/vehicle/*/summary"
    assert all_alive_selector("paper") == "swarm/paper/alive/*"
    make = {"summary": summary_key, "status": status_key, "alive": alive_key}
    for k in (summary_key("a-b_1", 7), status_key("x", 1), alive_key("x", 200)):
        parsed = parse_key(k)
        assert parsed is not None and parsed.cell is None
        assert parse_key(make[parsed.kind](parsed.swarm_id, parsed.sysid)) == parsed
    assert parse_key("swarm/paper/vehicle/2/state/c-3_12") == BusKey("paper", "state", 2, (-3, 12))
    assert parse_key(state_key("p", 9, (9_999_999, -9_999_999))).cell == (9_999_999, -9_999_999)


@pytest.mark.parametrize("key", [
    "", "swarm", "swarm/paper/vehicle/2", "swarm/paper/vehicle/2/state/x", "swarm//vehicle/2/state/c0_0",
    "swarm/paper/vehicle/02/state/c0_0", "swarm/paper/vehicle/0/state/c0_0",
    "swarm/paper/vehicle/255/state/c0_0", "swarm/paper/vehicle/-1/state/c0_0",
    "swarm/paper/vehicle/x/state/c0_0", "swarm/pa*per/vehicle/2/state/c0_0",
    "swarm/paper/vehicle/2/pose", "swarm/paper/alive/2/x", "swarms/paper/alive/2", "swarm/paper/alive/",
    "swarm/" + "a" * 33 + "/alive/1", "swarm/paper/vehicle/*/state/c0_0",
    # version 1's key, without a cell; cells not in canonical decimal, or too far
    "swarm/paper/vehicle/2/state", "swarm/paper/vehicle/2/state/c-0_0", "swarm/paper/vehicle/2/state/c01_0",
    "swarm/paper/vehicle/2/state/c+1_0", "swarm/paper/vehicle/2/state/c1_", "swarm/paper/vehicle/2/state/c1",
    "swarm/paper/vehicle/2/state/c10000000_0", "swarm/paper/vehicle/2/state/c*",
    "swarm/paper/vehicle/2/state/0_0",
    "swarm/paper/vehicle/2/state/c0_0/x", "swarm/paper/vehicle/2/summary/c0_0",
])
def test_parser_rejects_malformed_keys(key):
    assert parse_key(key) is None


@pytest.mark.parametrize("bad", ["", "a/b", "a*", "x" * 33, "$x"])
def test_key_builders_refuse_bad_swarm_ids(bad):
    with pytest.raises(ValueError):
        state_key(bad, 1, (0, 0))


@pytest.mark.parametrize("cell", [(0.0, 0), (True, 0), (10_000_000, 0), (0, -10_000_000)])
def test_key_builders_refuse_bad_cells(cell):
    with pytest.raises(ValueError):
        state_key("paper", 1, cell)


def test_seq_hint_reads_the_claimed_seq_without_trusting_it():
    assert state_seq_hint(encode_state(B2, "paper")) == 70_000
    assert state_seq_hint(b"\xfd\x00") == 0


def test_key_builders_refuse_bad_sysids():
    for sysid in (0, 255, True, 2.0):
        with pytest.raises(ValueError):
            alive_key("paper", sysid)


# ------------------------------------------------------------------ state codec

def test_state_round_trip_within_the_documented_precision():
    got = decode_state(encode_state(B2, "paper"), "paper", expected_sysid=2)
    assert got is not None
    assert (got.sysid, got.seq, got.valid) == (2, 70_000, True)
    assert got.time_utc_s == pytest.approx(1_767_225_612.345, abs=0.5e-3)  # ms
    # On the wire, FOLLOW_TARGET.timestamp is UTC in ms since 1970 (version 2 on), the
    # turn rate in attitude_q[0] (version 3).
    raw = mavlink2.MAVLink(None).parse_buffer(encode_state(B2, "paper"))[0]
    assert raw.timestamp == 1_767_225_612_345 and (raw.custom_state >> 32) & 0xFF == 3
    assert got.turn_rate_rps == 0.25
    for a, b in zip(got.pos_ned_m, B2.pos_ned_m):                          # hi + lo float32
        assert abs(a - b) <= 1e-8
    for a, b in zip(got.vel_ned_mps, B2.vel_ned_mps):                      # float32
        assert abs(a - b) <= 100 * 2**-24
    assert abs(got.lat_deg - B2.lat_deg) <= 0.5e-7 and abs(got.lon_deg - B2.lon_deg) <= 0.5e-7
    assert got.alt_m == pytest.approx(590.5, abs=1e-4)


def test_an_unsigned_state_frame_is_what_pymavlink_packs_for_its_fields():
    """encode_state packs unsigned frames itself (speed): pymavlink's FOLLOW_TARGET of the
    contract's fields for B2, worked out here, from its sysid with the state's seq as the
    frame's, is the oracle."""
    f32 = [struct.unpack("<f", struct.pack("<f", p))[0] for p in B2.pos_ned_m]   # hi
    src = mavlink2.MAVLink(None, srcSystem=2, srcComponent=191)
    src.seq = 70_000 & 0xFF
    ref = src.follow_target_encode(
        1_767_225_612_345, 3, 471234567, 87654321, 590.5, list(B2.vel_ned_mps), f32,
        [0.25, 0.0, 0.0, 0.0], [p - h for p, h in zip(B2.pos_ned_m, f32)], [0.0] * 3,
        70_000 | (3 << 32) | (swarm_tag("paper") << 40))
    assert encode_state(B2, "paper") == bytes(ref.pack(src))


def test_position_is_exact_to_well_below_a_centimetre_even_far_out():
    # float32 alone would be off by up to 3 cm at 1e6 m (half ulp 0.031 m); hi + lo is not.
    far = VehicleState(3, 1, 1_767_225_600.0, (577_000.123, -577_000.987, -577_000.004), (0.0, 0.0, 0.0),
                       0.0, 0.0, 0.0)
    got = decode_state(encode_state(far, "s"), "s")
    assert max(abs(a - b) for a, b in zip(got.pos_ned_m, far.pos_ned_m)) < 1e-8


def test_the_frame_is_a_standard_follow_target_a_third_party_can_read():
    # Decoded with pymavlink's own parser, no knowledge of this module beyond the schema.
    frame = encode_state(B2, "paper")
    mav = mavlink2.MAVLink(None)
    msgs = mav.parse_buffer(frame)
    assert len(msgs) == 1 and msgs[0].get_type() == "FOLLOW_TARGET"
    m = msgs[0]
    assert m.get_srcSystem() == 2 and m.get_srcComponent() == 191 and m.get_seq() == 70_000 & 0xFF
    assert m.timestamp == 1_767_225_612_345 and m.lat == 471234567 and m.lon == 87654321
    assert m.est_capabilities == 0b11                       # POS | VEL; ACCEL, ATT+RATES clear
    assert m.vel == pytest.approx([16.0, 0.1, -0.2], abs=1e-6)
    assert m.acc[0] + m.rates[0] == pytest.approx(-20.123456789, abs=1e-8)
    assert m.custom_state == 70_000 | (3 << 32) | (swarm_tag("paper") << 40)
    assert m.attitude_q == [0.25, 0.0, 0.0, 0.0]           # the turn rate; ATT+RATES clear


def test_invalid_flag_round_trips():
    s = VehicleState(**{**B2.__dict__, "valid": False})
    assert decode_state(encode_state(s, "paper"), "paper").valid is False


def test_encode_refuses_states_off_contract():
    for bad in ({"sysid": 0}, {"seq": -1}, {"time_utc_s": math.nan},
                {"time_utc_s": 12.345}, {"time_utc_s": 4.2e9}, {"vel_ned_mps": (101.0, 0, 0)},
                {"pos_ned_m": (2e6, 0, 0)}, {"lat_deg": 91.0}):
        with pytest.raises(ValueError):
            encode_state(VehicleState(**{**B2.__dict__, **bad}), "paper")


def test_decode_rejects_wrong_swarm_sysid_and_truncation():
    frame = encode_state(B2, "paper")
    assert decode_state(frame, "other") is None
    assert decode_state(frame, "paper", expected_sysid=3) is None
    for n in range(len(frame)):
        assert decode_state(frame[:n], "paper") is None
    assert decode_state(frame + b"\x00", "paper") is None


def test_decode_rejects_every_single_bit_flip():
    # The X.25 CRC catches every single-bit error of the frame.
    frame = bytearray(encode_state(B2, "paper"))
    for i in range(len(frame) * 8):
        flipped = bytearray(frame)
        flipped[i // 8] ^= 1 << (i % 8)
        assert decode_state(bytes(flipped), "paper") is None, i


def _forge(**fields):
    """A well-formed FOLLOW_TARGET with a valid CRC, from a hostile or buggy sender."""
    base = dict(timestamp=1_767_225_601_000, est_capabilities=3, lat=0, lon=0, alt=100.0, vel=[15.0, 0, 0],
                acc=[1.0, 2.0, 3.0], attitude_q=[0.0] * 4, rates=[0.0] * 3, position_cov=[0.0] * 3,
                custom_state=5 | (3 << 32) | (swarm_tag("paper") << 40))
    base.update(fields)
    sysid = base.pop("sysid", 2)
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=191)
    return bytes(mav.follow_target_encode(**base).pack(mav))


def test_the_forge_helper_makes_a_frame_that_decodes():
    got = decode_state(_forge(), "paper")
    assert got is not None and got.pos_ned_m == (1.0, 2.0, 3.0)


@pytest.mark.parametrize("fields", [
    {"vel": [math.nan, 0, 0]}, {"acc": [math.inf, 0, 0]}, {"rates": [0, math.nan, 0]},
    {"alt": math.nan}, {"attitude_q": [math.nan, 0, 0, 0]},
    {"vel": [80.0, 80.0, 0]},                                  # 113 m/s
    {"acc": [9e5, 9e5, 0]},                                    # |pos| 1.27e6 m
    {"rates": [0.5, 0, 0]},                                    # lo far beyond a float32 half-ulp
    {"sysid": 0}, {"sysid": 255},
    {"custom_state": 5 | (1 << 32) | (swarm_tag("paper") << 40)},   # version 1 (boot-clock time)
    {"custom_state": 5 | (2 << 32) | (swarm_tag("paper") << 40)},   # version 2 (no turn rate)
    {"custom_state": 5 | (4 << 32) | (swarm_tag("paper") << 40)},   # version 4
    {"attitude_q": [3.5, 0, 0, 0]},                            # a turn beyond MAX_TURN_RATE_RPS
    {"timestamp": 12_345},                                     # ms since a start: not UTC
    {"custom_state": 5 | (1 << 32) | (swarm_tag("other") << 40)},   # other swarm
    {"est_capabilities": 0b111},                               # claims an acceleration
    {"lat": 91 * 10**7}, {"lon": -181 * 10**7},
    {"alt": 1.5e6},                                            # beyond MAX_POS_M
    {"timestamp": 4_102_444_801_000},                          # past 2100-01-01 (MAX_UTC_S)
])
def test_decode_rejects_off_contract_frames_with_valid_crc(fields):
    assert decode_state(_forge(**fields), "paper") is None


def test_a_state_of_our_swarm_on_another_version_is_refused_as_such():
    """Not "invalid": a swarm whose companions run two versions of the contract counts
    it as what it is (bus_other_version); another swarm's frame stays invalid."""
    for version in (1, 2, 4):
        frame = _forge(custom_state=5 | (version << 32) | (swarm_tag("paper") << 40))
        assert check_state(frame, "paper") == (None, OTHER_VERSION)
    other = _forge(custom_state=5 | (2 << 32) | (swarm_tag("other") << 40))
    assert check_state(other, "paper") == (None, INVALID)
    assert check_state(_forge(), "paper")[1] is None


def test_decode_rejects_other_messages_mavlink1_and_signed_frames():
    mav = mavlink2.MAVLink(None, srcSystem=2, srcComponent=191)
    hb = bytes(mav.heartbeat_encode(6, 8, 0, 0, 4).pack(mav))
    assert decode_state(hb, "paper") is None
    frame = bytearray(_forge())
    frame[0] = 0xFE                                            # MAVLink 1 magic
    assert decode_state(bytes(frame), "paper") is None
    signer = mavlink2.MAVLink(None, srcSystem=2, srcComponent=191)
    signer.signing.secret_key = bytes(32)
    signer.signing.sign_outgoing = True
    signer.signing.timestamp = 1
    custom_state = 5 | (1 << 32) | (swarm_tag("paper") << 40)
    signed = bytes(signer.follow_target_encode(1000, 3, 0, 0, 100.0, [15.0, 0, 0], [1.0, 2, 3],
                                               [0.0] * 4, [0.0] * 3, [0.0] * 3, custom_state)
                   .pack(signer))
    assert signed[2] & 0x01 and decode_state(signed, "paper") is None


f = st.floats(-5e5, 5e5, allow_nan=False)
v = st.floats(-57.0, 57.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 254), st.integers(0, 2**32 - 1), st.floats(946_684_800, 4_102_444_800),
       st.tuples(f, f, f),
       st.tuples(v, v, v), st.booleans())
def test_round_trip_property(sysid, seq, t, pos, vel, valid):
    s = VehicleState(sysid, seq, t, pos, vel, 45.0, 7.0, 100.0, valid)
    got = decode_state(encode_state(s, "prop"), "prop", expected_sysid=sysid)
    assert got is not None and (got.sysid, got.seq, got.valid) == (sysid, seq, valid)
    assert abs(got.time_utc_s - t) <= 0.5e-3 + 1e-6
    assert max(abs(a - b) for a, b in zip(got.pos_ned_m, pos)) <= 1e-8
    assert max(abs(a - b) for a, b in zip(got.vel_ned_mps, vel)) <= 57.0 * 2**-24


# ------------------------------------------------------------------ status

ST = VehicleStatus(sysid=2, seq=9, time_utc_s=1_767_225_603.5, role="follower", leader_sysid=1,
                   a_behaviours_mps2=(1.5, 0.25, 0.75, 0.0), a_total_mps2=1.9,
                   counters={"state_tx": 70, "drops": 3}, fix="clock_step")


def test_status_round_trip_is_exact():
    assert decode_status(encode_status(ST, "paper"), "paper", expected_sysid=2) == ST
    main = VehicleStatus(1, 0, 0.0, "main_leader", None, (0.0, 0.0, 0.0, 0.0), 0.0)
    assert decode_status(encode_status(main, "paper"), "paper") == main


def test_status_decode_rejections():
    good = json.loads(encode_status(ST, "paper"))
    assert decode_status(encode_status(ST, "paper"), "other") is None
    assert decode_status(encode_status(ST, "paper"), "paper", expected_sysid=3) is None
    for change in ({"v": 1}, {"fix": "fine"}, {"time_s": 3.5},
                   {"role": "boss"}, {"sysid": 0}, {"leader": "1"}, {"a_mps2": [1, 2, 3]},
                   {"a_total_mps2": -1}, {"counters": {"Bad Key": 1}}, {"counters": {"x": -1}},
                   {"extra": 1}, {"time_utc_s": True}):
        assert decode_status(json.dumps({**good, **change}).encode(), "paper") is None, change
    assert decode_status(json.dumps(good).replace("1.9", "NaN").encode(), "paper") is None
    assert decode_status(b"\xff\xfe", "paper") is None
    assert decode_status(b"[]", "paper") is None
    assert decode_status(b" " * 5000, "paper") is None


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=200))
def test_status_decode_of_arbitrary_bytes_never_raises(data):
    assert decode_status(data, "paper") is None


def test_encode_status_refuses_off_contract():
    with pytest.raises(ValueError):
        encode_status(VehicleStatus(2, 0, 0.0, "follower", 1, (math.nan, 0, 0, 0), 0.0), "paper")
    with pytest.raises(ValueError):
        encode_status(VehicleStatus(2, 0, 0.0, "boss", 1, (0, 0, 0, 0), 0.0), "paper")


@settings(max_examples=300, deadline=None)
@given(st.binary(min_size=1, max_size=93), st.integers(1, 254))
def test_random_payloads_behind_a_valid_crc_never_raise(payload, sysid):
    # Past the CRC, decode must still hold: whatever the 93 bytes say, a state it returns
    # satisfies the contract's checks, and nothing raises.
    from pymavlink.generator.mavcrc import x25crc
    header = bytes([0xFD, len(payload), 0, 0, 0, sysid, 191, 144, 0, 0])
    crc = x25crc(header[1:] + payload + bytes([mavlink2.MAVLink_follow_target_message.crc_extra]))
    got = decode_state(header + payload + struct.pack("<H", crc.crc), "paper")
    if got is not None:
        assert all(math.isfinite(x) for x in (*got.pos_ned_m, *got.vel_ned_mps, got.time_utc_s))
        assert math.hypot(*got.vel_ned_mps) <= 100.0 and math.hypot(*got.pos_ned_m) <= 1e6
        assert _state_problem(got) is None      # what decode takes, encode would send
