"""Hostile input to every decoder, property-based: whatever the bytes or values, a decoder
returns None (or raises its one documented error) and anything it does return holds the
contract. Pure: no sockets.

- bus state (messages.bus.decode_state): arbitrary bytes; valid frames mutated by a bit
  flip, truncation, extension, concatenation; frames built by hand from arbitrary floats
  (NaN, Inf, huge, float32 edge values) and arbitrary integer fields.
- bus status (decode_status): arbitrary bytes, arbitrary JSON documents, a valid
  document with one value replaced by anything.
- setpoints (messages.mavlink_profile.validate_setpoint): every field arbitrary, through
  the wire (pack, parse) and raw: accepted exactly when mask 0x0C3F, frame LOCAL_NED and
  a finite acceleration of at most 100 m/s^2.
- scenario files (swarm.scenario.file.load, and the readers it calls): TOML-ish text,
  mutations of a valid file, and a valid file with one value anywhere replaced by an
  arbitrary TOML value: only ConfigError, whose message names the key.
"""
from __future__ import annotations

import json
import math
import re
import struct
import tempfile
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2

from messages.bus import (
    COMPANION_COMPID,
    MAX_POS_M,
    MAX_SPEED_MPS,
    MAX_UTC_S,
    MIN_UTC_S,
    ROLES,
    STATE_VERSION,
    SYSID_MAX,
    SYSID_MIN,
    VehicleState,
    VehicleStatus,
    decode_state,
    decode_status,
    encode_state,
    encode_status,
    parse_key,
    swarm_tag,
)
from messages.config import ConfigError
from messages.mavlink_datagram import frame_fields
from messages.mavlink_profile import (
    SETPOINT_ACCEL_ABSURD_MPS2,
    SETPOINT_FRAME,
    SETPOINT_TYPE_MASK,
    validate_setpoint,
)

REPO = Path(__file__).resolve().parents[1]
SWARM = "fuzz_swarm"
FAST = settings(max_examples=150, deadline=None,
                suppress_health_check=[HealthCheck.too_slow])

# Floats as hostile as IEEE allows, float32's edges included.
F32_MAX = struct.unpack("<f", b"\xff\xff\x7f\x7f")[0]
hostile_floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=32),
    st.sampled_from([math.nan, math.inf, -math.inf, F32_MAX, -F32_MAX, 1e6, 1e6 + 1, -1e6,
                     100.0, 100.0001, 1e-45, -0.0, 0.05, 0.0500001]),
    st.floats(-2e6, 2e6, width=32))


def _state_holds_contract(s: VehicleState, expected_sysid=None) -> None:
    """Every field of a decoded state is finite and inside the documented range."""
    assert isinstance(s, VehicleState)
    assert isinstance(s.sysid, int) and SYSID_MIN <= s.sysid <= SYSID_MAX
    if expected_sysid is not None:
        assert s.sysid == expected_sysid
    assert isinstance(s.seq, int) and 0 <= s.seq < 2**32
    floats = (s.time_utc_s, *s.pos_ned_m, *s.vel_ned_mps, s.lat_deg, s.lon_deg, s.alt_m)
    assert all(isinstance(x, float) and math.isfinite(x) for x in floats), s
    assert len(s.pos_ned_m) == 3 and len(s.vel_ned_mps) == 3
    assert MIN_UTC_S <= s.time_utc_s <= MAX_UTC_S
    assert math.hypot(*s.pos_ned_m) <= MAX_POS_M
    assert math.hypot(*s.vel_ned_mps) <= MAX_SPEED_MPS
    assert -90.0 <= s.lat_deg <= 90.0 and -180.0 <= s.lon_deg <= 180.0
    assert abs(s.alt_m) <= MAX_POS_M
    assert isinstance(s.valid, bool)


def _decode_checked(data, swarm=SWARM, expected_sysid=None):
    out = decode_state(data, swarm, expected_sysid)
    if out is not None:
        _state_holds_contract(out, expected_sysid)
    return out


GOOD = VehicleState(2, 4242, 1_767_225_612.5, (-20.25, 95.5, -90.0), (16.0, 0.5, -0.25),
                    47.3977, 8.5456, 90.0)
GOOD_FRAME = encode_state(GOOD, SWARM)


# ------------------------------------------------------------------- bus state

@FAST
@given(st.binary(max_size=400), st.one_of(st.none(), st.integers(-5, 300)))
def test_state_arbitrary_bytes(data, expected):
    _decode_checked(data, SWARM, expected)


@FAST
@given(st.binary(max_size=300))
def test_state_arbitrary_body_behind_a_plausible_header(body):
    # The header the decoder looks at first (magic, length, flags) made right, so the
    # bytes reach the CRC check, the unpacker and the field checks.
    data = bytes([0xFD, max(0, len(body) - 10) & 0xFF, 0]) + body
    _decode_checked(data)


@FAST
@given(st.data())
def test_state_mutated_valid_frame_is_refused(data):
    frame = bytearray(GOOD_FRAME)
    kind = data.draw(st.sampled_from(["flip", "truncate", "extend", "double", "byte"]))
    if kind == "flip":
        bit = data.draw(st.integers(0, 8 * len(frame) - 1))
        frame[bit // 8] ^= 1 << (bit % 8)
    elif kind == "truncate":
        frame = frame[:data.draw(st.integers(0, len(frame) - 1))]
    elif kind == "extend":
        frame += data.draw(st.binary(min_size=1, max_size=300))
    elif kind == "double":
        frame += GOOD_FRAME
    else:
        i = data.draw(st.integers(0, len(frame) - 1))
        new = data.draw(st.integers(0, 255).filter(lambda b: b != frame[i]))
        frame[i] = new
    # CRC-16/MCRF4XX catches every one-bit and one-byte error; the length is exact.
    assert _decode_checked(bytes(frame)) is None


def test_state_good_frame_decodes():
    assert _decode_checked(GOOD_FRAME, SWARM, 2) == decode_state(GOOD_FRAME, SWARM)
    assert decode_state(GOOD_FRAME, SWARM, 3) is None
    assert decode_state(GOOD_FRAME, "other_swarm") is None


def _raw_frame(sysid, timestamp, caps, lat, lon, alt, vel, acc, q, rates, cov, custom,
               compid=COMPANION_COMPID) -> bytes:
    """A FOLLOW_TARGET frame with a correct CRC carrying exactly these field values."""
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    msg = mav.follow_target_encode(timestamp, caps, lat, lon, alt, vel, acc, q, rates, cov,
                                   custom)
    return bytes(msg.pack(mav))


vec3 = st.lists(hostile_floats, min_size=3, max_size=3)


@settings(max_examples=400, deadline=None)
@given(sysid=st.integers(0, 255), timestamp=st.one_of(st.integers(0, 2**64 - 1),
                                                      st.integers(int(MIN_UTC_S * 1000) - 2,
                                                                  int(MAX_UTC_S * 1000) + 2)),
       caps=st.one_of(st.sampled_from([0, 3]), st.integers(0, 255)),
       lat=st.integers(-2**31, 2**31 - 1), lon=st.integers(-2**31, 2**31 - 1),
       alt=hostile_floats, vel=vec3, acc=vec3, rates=vec3,
       q=st.one_of(st.just([0.0] * 4), st.lists(hostile_floats, min_size=4, max_size=4)),
       cov=st.one_of(st.just([0.0] * 3), vec3),
       seq=st.integers(0, 2**32 - 1),
       version=st.one_of(st.just(STATE_VERSION), st.integers(0, 255)),
       tag_ok=st.booleans(), expected=st.one_of(st.none(), st.integers(1, 254)))
@example(sysid=2, timestamp=1_767_225_601_000, caps=3, lat=473977420, lon=85455940, alt=100.0,
         vel=[math.nan, 0.0, 0.0], acc=[0.0, 100.0, -100.0], rates=[0.0] * 3, q=[0.0] * 4,
         cov=[0.0] * 3, seq=1, version=2, tag_ok=True, expected=None)
@example(sysid=2, timestamp=1_767_225_601_000, caps=3, lat=473977420, lon=85455940, alt=100.0,
         vel=[15.0, 0.0, 0.0], acc=[F32_MAX, 0.0, 0.0], rates=[-F32_MAX, 0.0, 0.0],
         q=[0.0] * 4, cov=[0.0] * 3, seq=1, version=2, tag_ok=True, expected=None)
def test_state_well_formed_frames_with_hostile_values(sysid, timestamp, caps, lat, lon, alt,
                                                      vel, acc, rates, q, cov, seq, version,
                                                      tag_ok, expected):
    tag = swarm_tag(SWARM) if tag_ok else swarm_tag(SWARM) ^ 1
    custom = seq | (version << 32) | (tag << 40)
    frame = _raw_frame(sysid, timestamp, caps, lat, lon, alt, vel, acc, q, rates, cov, custom)
    out = _decode_checked(frame, SWARM, expected)
    if out is not None:
        assert tag_ok and version == STATE_VERSION and caps in (0, 3)
        assert out.seq == seq and out.valid == (caps == 3)


@settings(max_examples=300, deadline=None)
@given(vel=vec3, acc=vec3, rates=vec3, custom=st.integers(0, 2**64 - 1),
       lat=st.integers(-2**31, 2**31 - 1), zero_tail=st.booleans(),
       damage=st.sampled_from(["none", "flip", "msgid", "longer"]), where=st.integers(0, 10**6))
def test_state_fields_unpacked_as_pymavlink_decodes_them(vel, acc, rates, custom, lat,
                                                        zero_tail, damage, where):
    """The bus decoder unpacks FOLLOW_TARGET itself (speed); pymavlink's MAVLink.decode is
    the oracle: same values field for field, and None exactly where pymavlink refuses
    (CRC, another message). A zero tail is cut from the payload by MAVLink 2."""
    from messages.bus import _AT
    frame = bytearray(_raw_frame(3, 1234, 3, lat, 5, 1.5, vel, acc, [0.0] * 4, rates,
                                 [0.0] * 3, 0 if zero_tail else custom))
    if damage == "flip":
        bit = where % (8 * (len(frame) - 10)) + 80          # payload or CRC, not the header
        frame[bit // 8] ^= 1 << (bit % 8)
    elif damage == "msgid":
        frame = bytearray(mavlink2.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0, 0, 0).pack(
            mavlink2.MAVLink(None, 3, 191)))
    elif damage == "longer":   # a payload extension we don't know: pymavlink ignores it
        body = frame[10:-2] + b"\x07\x08"
        frame[1] = len(body)
        frame = frame[:10] + body
        crc = mavlink2.x25crc(frame[1:])
        crc.accumulate(bytes([mavlink2.MAVLink_follow_target_message.crc_extra]))
        frame += crc.crc.to_bytes(2, "little")
    try:
        ref = mavlink2.MAVLink(None).decode(bytearray(frame))
        if ref.get_msgId() != mavlink2.MAVLINK_MSG_ID_FOLLOW_TARGET:
            ref = None
    except mavlink2.MAVError:
        ref = None
    ours = frame_fields(bytearray(frame), mavlink2.MAVLink_follow_target_message)
    if ref is None:
        assert ours is None
        return
    assert ours is not None
    for name, at in _AT.items():
        value, expected = ours[at], getattr(ref, name)
        values, expecteds = (list(value), list(expected)) if isinstance(at, slice) \
            else ([value], [expected])
        assert len(values) == len(expecteds), name
        for x, y in zip(values, expecteds):
            assert type(x) is type(y) and (x == y or (x != x and y != y)), (name, x, y)


@FAST
@given(sysid=st.integers(-3, 258), seq=st.integers(-1, 2**32), time_s=hostile_floats,
       pos=vec3, vel=vec3, lat=hostile_floats, lon=hostile_floats, alt=hostile_floats,
       valid=st.booleans())
def test_state_encode_refuses_or_round_trips(sysid, seq, time_s, pos, vel, lat, lon, alt, valid):
    s = VehicleState(sysid, seq, time_s, tuple(pos), tuple(vel), lat, lon, alt, valid)
    try:
        frame = encode_state(s, SWARM)
    except ValueError:
        return          # the sender's bug, refused at the sender
    out = _decode_checked(frame, SWARM, sysid)
    # What encode accepted, decode gives back (to the documented precisions) or, for a
    # value on a range edge that quantisation pushes out, refuses.
    if out is not None:
        assert out.seq == seq and out.valid == valid
        assert all(abs(a - b) <= 1e-6 * max(1.0, abs(b)) for a, b in zip(out.pos_ned_m, pos))


@FAST
@given(st.text(max_size=60), st.binary(max_size=60).map(lambda b: b.decode("latin-1")))
def test_parse_key_never_raises(text, latin):
    for key in (text, latin, f"swarm/{text}/vehicle/{latin}/state", f"swarm/x/alive/{text}"):
        k = parse_key(key)
        if k is not None:
            assert k.kind in ("state", "status", "alive") and SYSID_MIN <= k.sysid <= SYSID_MAX
            assert re.fullmatch(r"[A-Za-z0-9_-]{1,32}", k.swarm_id)


# ------------------------------------------------------------------ bus status

def _status_holds_contract(s: VehicleStatus) -> None:
    assert SYSID_MIN <= s.sysid <= SYSID_MAX and 0 <= s.seq < 2**32
    assert math.isfinite(s.time_utc_s) and 0 <= s.time_utc_s <= MAX_UTC_S
    assert s.role in ROLES
    assert s.leader_sysid is None or SYSID_MIN <= s.leader_sysid <= SYSID_MAX
    assert len(s.a_behaviours_mps2) == 4
    assert all(math.isfinite(a) and 0 <= a < 1e4 for a in (*s.a_behaviours_mps2, s.a_total_mps2))
    assert all(isinstance(v, int) and v >= 0 for v in s.counters.values())


GOOD_STATUS = VehicleStatus(2, 7, 1_767_225_603.5, "follower", 1, (0.1, 0.2, 0.3, 0.4), 0.9,
                            {"bus_dropped": 3, "state_rx": 40})
GOOD_STATUS_DOC = json.loads(encode_status(GOOD_STATUS, SWARM))

json_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(), st.integers(-10**400, 10**400),
              st.floats(allow_nan=False, allow_infinity=False), st.text(max_size=20)),
    lambda inner: st.one_of(st.lists(inner, max_size=6),
                            st.dictionaries(st.text(max_size=10), inner, max_size=6)),
    max_leaves=20)


@FAST
@given(st.binary(max_size=500))
def test_status_arbitrary_bytes(data):
    out = decode_status(data, SWARM)
    if out is not None:
        _status_holds_contract(out)


@FAST
@given(json_values)
def test_status_arbitrary_json(doc):
    assert decode_status(json.dumps(doc).encode(), SWARM) is None or doc == GOOD_STATUS_DOC


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(sorted(GOOD_STATUS_DOC)),
       st.one_of(json_values, st.sampled_from(["NaN", "Infinity", "-Infinity", "1e999"])),
       st.one_of(st.none(), st.integers(0, 256)))
def test_status_valid_doc_with_one_value_replaced(key, value, expected):
    text = json.dumps(dict(GOOD_STATUS_DOC, **{key: "@@"}), separators=(",", ":"))
    raw = value if isinstance(value, str) and value in ("NaN", "Infinity", "-Infinity", "1e999") \
        else json.dumps(value)
    data = text.replace('"@@"', raw).encode()
    out = decode_status(data, SWARM, expected)
    if out is not None:
        _status_holds_contract(out)
        assert expected in (None, out.sysid)


def test_status_refuses_oversized_and_constants():
    assert decode_status(encode_status(GOOD_STATUS, SWARM), SWARM) == GOOD_STATUS
    assert decode_status(b" " * 5000 + encode_status(GOOD_STATUS, SWARM), SWARM) is None
    for c in (b"NaN", b"Infinity", b"-Infinity"):
        assert decode_status(encode_status(GOOD_STATUS, SWARM).replace(b"0.9", c), SWARM) is None


# -------------------------------------------------------------------- setpoint

def _expected_accepted(frame, mask, a) -> bool:
    return (mask == SETPOINT_TYPE_MASK and frame == SETPOINT_FRAME
            and all(math.isfinite(x) for x in a)
            and math.sqrt(sum(x * x for x in a)) <= SETPOINT_ACCEL_ABSURD_MPS2)


masks = st.one_of(st.just(SETPOINT_TYPE_MASK), st.integers(0, 0xFFFF),
                  st.sampled_from([SETPOINT_TYPE_MASK | 512, SETPOINT_TYPE_MASK & ~1,
                                   SETPOINT_TYPE_MASK | 0x1000, 0x0DFF, 0x0FFF, 0]))
frames = st.one_of(st.just(SETPOINT_FRAME), st.integers(0, 255))


@settings(max_examples=400, deadline=None)
@given(mask=masks, frame=frames, a=vec3, others=st.lists(hostile_floats, min_size=8, max_size=8),
       tgt=st.tuples(st.integers(0, 255), st.integers(0, 255)), t_ms=st.integers(0, 2**32 - 1))
@example(mask=SETPOINT_TYPE_MASK, frame=1, a=[100.0, 0.0, 0.0], others=[math.nan] * 8,
         tgt=(1, 1), t_ms=0)
@example(mask=SETPOINT_TYPE_MASK, frame=1, a=[57.735, 57.735, 57.736], others=[0.0] * 8,
         tgt=(1, 1), t_ms=0)
def test_setpoint_over_the_wire(mask, frame, a, others, tgt, t_ms):
    tx = mavlink2.MAVLink(None, 5, COMPANION_COMPID)
    msg = mavlink2.MAVLink_set_position_target_local_ned_message(
        t_ms, *tgt, frame, mask, *others[:6], *a, *others[6:])
    rx = mavlink2.MAVLink(None)
    got = rx.parse_buffer(bytes(msg.pack(tx)))
    assert len(got) == 1
    wire = got[0]
    check = validate_setpoint(wire)
    a_wire = (wire.afx, wire.afy, wire.afz)       # float32 as received
    assert (check.accel_ned_mps2 is None) != (check.reason is None)
    assert (check.reason is None) == _expected_accepted(frame, mask, a_wire), check.reason
    if check.reason is None:
        assert check.accel_ned_mps2.shape == (3,)
        assert all(math.isfinite(x) for x in check.accel_ned_mps2)
        assert list(check.accel_ned_mps2) == list(a_wire)


class _Raw:
    """A message-like object: what a caller other than pymavlink's parser might hand in
    (doubles beyond float32, Python ints, numpy scalars)."""
    def __init__(self, **kw):
        self.__dict__.update(kw)


@FAST
@given(mask=st.one_of(masks, st.integers(-2**40, 2**40)),
       frame=st.one_of(frames, st.integers(-2**40, 2**40)),
       a=st.lists(st.one_of(hostile_floats, st.floats(), st.integers(-2**63, 2**63),
                            st.floats(width=32).map(np.float32), st.floats().map(np.float64)),
                  min_size=3, max_size=3))
@example(mask=SETPOINT_TYPE_MASK, frame=1, a=[1e200, 1e200, 0.0])     # a*a overflows
@example(mask=SETPOINT_TYPE_MASK, frame=1, a=[1e-200, 0.0, 100.0])
def test_setpoint_raw_values_never_raise(mask, frame, a):
    msg = _Raw(coordinate_frame=frame, type_mask=mask, afx=a[0], afy=a[1], afz=a[2])
    try:
        check = validate_setpoint(msg)
    except Exception as e:  # noqa: BLE001 - the property under test
        pytest.fail(f"validate_setpoint raised {type(e).__name__}: {e}")
    assert (check.reason is None) == _expected_accepted(frame, mask, [float(x) for x in a]), \
        check.reason
    if check.reason is None:
        assert all(math.isfinite(x) for x in check.accel_ned_mps2)
        assert math.sqrt(sum(float(x) ** 2 for x in check.accel_ned_mps2)) <= \
            SETPOINT_ACCEL_ABSURD_MPS2


# ------------------------------------------------------------------- scenarios

BASE_TEXT = (REPO / "configs" / "paper_v5.toml").read_text()
BASE_DOC = tomllib.loads(BASE_TEXT)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)               # a TOML basic string (no surrogates drawn)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, _Literal):
        return v.text
    raise TypeError(v)


class _Literal:
    """A TOML value written as is (dates and times)."""
    def __init__(self, text):
        self.text = text

    def __repr__(self):
        return self.text


def _toml_doc(doc: dict) -> str:
    top, tables = [], []
    for name, v in doc.items():
        if isinstance(v, dict):
            tables.append(f"[{name}]\n" + "".join(f"{json.dumps(k)} = {_toml_value(x)}\n"
                                                  for k, x in v.items()))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for x in v:
                tables.append(f"[[{name}]]\n" + "".join(f"{json.dumps(k)} = {_toml_value(y)}\n"
                                                        for k, y in x.items()))
        else:
            top.append(f"{json.dumps(name)} = {_toml_value(v)}\n")
    return "".join(top) + "\n" + "\n".join(tables)


def _load_text(text: str):
    from swarm.scenario.file import load
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "fuzz.toml"
        path.write_text(text, encoding="utf-8", errors="surrogatepass")
        try:
            return load(path), None
        except ConfigError as e:
            return None, e
        except Exception as e:  # noqa: BLE001 - the property under test
            pytest.fail(f"swarm.scenario.file.load raised {type(e).__name__}: {e}\n--- file:\n{text}")


def test_toml_writer_round_trips_the_base():
    assert tomllib.loads(_toml_doc(BASE_DOC)) == BASE_DOC
    assert _load_text(_toml_doc(BASE_DOC))[1] is None


toml_scalars = st.one_of(
    st.booleans(), st.integers(-2**63, 2**63 - 1), st.integers(-10**400, 10**400),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0, -1, 1, 0.0, -0.0, 1e308,
                                                                     1e-320, 254, 255, 65536]),
    st.text(st.characters(blacklist_categories=("Cs",)), max_size=12),
    st.sampled_from(["front", "leader", "straight", "turn", "waypoints", "B1", "a/b*", ""]),
    st.sampled_from([_Literal("1979-05-27T07:32:00Z"), _Literal("07:32:00"),
                     _Literal("1979-05-27")]))
toml_values = st.recursive(
    toml_scalars, lambda inner: st.one_of(
        st.lists(inner, max_size=4),
        st.dictionaries(st.text("abcxyz_", min_size=1, max_size=6), inner, max_size=3)),
    max_leaves=8)

# Every key the readers know, present in the base or not (optional ones included).
_OPTIONAL = {
    "run": ["duration_s", "rate_hz"],
    "companion": ["rate_hz", "max_state_age_s", "liveliness_lease_s", "link_timeout_s"],
    "trajectory": ["kind", "speed_mps", "start_ned_m", "course_deg", "turn_rate_deg_s",
                   "turn_start_s", "waypoints_ned_m", "turn_radius_m"],
    "guidance": ["a1_max_mps2", "a4_min_mps2", "a_total_max_mps2", "v_leader_min_mps",
                 "az_taper_m", "leader_feedforward", "d_n_m"],
    "formation": ["mode", "d_e_m"],
    "origin": ["lat_deg", "lon_deg", "alt_m"],
    "swarm": ["id"],
    "acceptance": ["from_s", "settle_max_s", "min_separation_m"],
    "radio": ["class", "drop", "latency_ms", "jitter_ms", "bandwidth_Bps", "queue_max_s", "seed"],
}
_VEHICLE_OPTIONAL = ["sysid", "name", "leader", "d_e_m", "az_cmd_deg", "el_cmd_deg",
                     "pos_ned_m", "vel_body_mps", "heading_deg", "companion_port", "gcs_port"]
KEY_PATHS = sorted({(t, k) for t, ks in _OPTIONAL.items() for k in ks}
                   | {(t, k) for t, v in BASE_DOC.items() if isinstance(v, dict) for k in v}
                   | {(t, None) for t in list(_OPTIONAL) + ["vehicles", "faults"]}
                   | {("vehicles", i, k) for i in range(5) for k in _VEHICLE_OPTIONAL},
                   key=str)

# A value that makes another key wrong (a sysid nobody leads any more, a name a later
# vehicle already has) is reported at the key it broke; these are the keys it may name.
_RELATED = {"sysid": ("leader", "sysid", "vehicles"), "leader": ("leader", "cycle", "vehicles"),
            "name": ("name",), "rate_hz": ("rate_hz",), "d_n_m": ("d_n_m",),
            "d_e_m": ("d_e_m", "d_n_m"), "az_cmd_deg": ("az_cmd_deg", "d_n_m"),
            "el_cmd_deg": ("el_cmd_deg", "d_n_m"), "mode": ("mode", "d_n_m"),
            "kind": ("kind", "waypoints_ned_m"), "a4_min_mps2": ("a4_min_mps2",),
            "a1_max_mps2": ("a1_max_mps2", "a1_min_mps2"),
            # A [radio] key alone: the table's class is missing, and said so.
            **{k: ("class",) for k in ("drop", "latency_ms", "jitter_ms", "bandwidth_Bps",
                                       "queue_max_s", "seed")}}


def _usable(sc) -> None:
    """What load accepted, the programs can use: the swarm id makes bus keys, and the
    main leader's trajectory is finite over the run."""
    from messages.bus import state_key
    state_key(sc.companion.swarm_id, sc.sysids[0], (0, 0))     # ValueError for a bad id
    for t in (0.0, sc.duration_s / 2, sc.duration_s):
        leader = sc.companion.trajectory.at(t)
        assert all(math.isfinite(x) for v in vars(leader).values()
                   for x in np.atleast_1d(v)), (t, leader)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(path=st.sampled_from(KEY_PATHS), value=toml_values)
@example(path=("faults", None), value=5)
@example(path=("formation", "d_e_m"), value=10**400)
@example(path=("swarm", "id"), value="a/b*")
@example(path=("trajectory", "waypoints_ned_m"), value=[1, 2])
@example(path=("trajectory", "waypoints_ned_m"), value=[[1e308, 0, -100], [-1e308, 0, -100]])
def test_scenario_with_one_value_replaced_raises_only_config_error_naming_the_key(path, value):
    doc = json.loads(json.dumps(BASE_DOC))
    if path[0] == "vehicles" and len(path) == 3:
        doc["vehicles"][path[1]][path[2]] = value
        key = path[2]
    elif path[1] is None:
        doc[path[0]] = value
        key = path[0]
    else:
        table = doc.setdefault(path[0], {})
        if not isinstance(table, dict):
            return
        table[path[1]] = value
        key = path[1]
    if key == "kind" and value == "waypoints":
        doc["trajectory"]["waypoints_ned_m"] = [[0, 0, -100], [1000, 0, -100]]
    text = _toml_doc(doc)
    try:
        tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        assume(False)            # our writer can't say it in TOML (e.g. an empty key)
    scenario, err = _load_text(text)
    if err is None:
        _usable(scenario)
        return
    msg = str(err)
    names = _RELATED.get(key, ()) + (key,)
    assert any(n in msg for n in names), f"{path} = {value!r}: {msg}"


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kind=st.sampled_from(["straight", "turn", "waypoints"]), key=st.sampled_from(
    ["start_ned_m", "waypoints_ned_m", "speed_mps", "turn_radius_m", "turn_start_s",
     "turn_rate_deg_s", "course_deg"]),
       value=st.one_of(vec3.map(lambda v: [float(x) for x in v]),
                       st.lists(st.lists(st.sampled_from([1e308, -1e308, 1e154, 0.0, 1.0, 1e-300]),
                                         min_size=3, max_size=3), min_size=2, max_size=4),
                       st.sampled_from([1e308, 1e-320, 1e154, 89.999])))
@example(kind="waypoints", key="waypoints_ned_m", value=[[1e308, 0, -100], [-1e308, 0, -100]])
def test_trajectory_extremes_raise_config_error_or_stay_finite(kind, key, value):
    doc = json.loads(json.dumps(BASE_DOC))
    doc["trajectory"] = {"kind": kind, "speed_mps": 15.0, key: value}
    if kind == "waypoints" and key != "waypoints_ned_m":
        doc["trajectory"]["waypoints_ned_m"] = [[0, 0, -100], [1000, 0, -100], [1000, 900, -100]]
    scenario, err = _load_text(_toml_doc(doc))
    if err is None:
        _usable(scenario)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_mutated_scenario_text_raises_only_config_error(data):
    lines = BASE_TEXT.splitlines()
    for _ in range(data.draw(st.integers(1, 4))):
        op = data.draw(st.sampled_from(["delete", "duplicate", "insert", "chars", "swap"]))
        i = data.draw(st.integers(0, len(lines) - 1))
        if op == "delete":
            del lines[i]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        elif op == "insert":
            lines.insert(i, data.draw(st.text(st.sampled_from(list('[]{}=",.#\'\\ \t-+_aeinx0159')),
                                              max_size=30)))
        elif op == "chars":
            s = lines[i]
            j = data.draw(st.integers(0, len(s)))
            lines[i] = s[:j] + data.draw(st.text(max_size=5)) + s[j + 1:]
        else:
            j = data.draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
        if not lines:
            lines = [""]
    _load_text("\n".join(lines))


@FAST
@given(st.text(st.sampled_from(list('[]{}=",.#\'\\\n \t-+_:aeifnrstuvx0159')), max_size=200))
def test_toml_ish_text_raises_only_config_error(text):
    _load_text(text)


@pytest.mark.parametrize("loader", ["sitl.airframe:load_airframe", "sitl.autopilot:load_autopilot",
                                    "sitl.scenario_file:load_scenario",
                                    "companion.scenario:load_companion_scenario"])
def test_other_loaders_on_mutated_files_raise_only_config_error(loader, tmp_path):
    import importlib
    import random
    mod, fn = loader.split(":")
    load = getattr(importlib.import_module(mod), fn)
    src = {"load_airframe": REPO / "configs/airframes/paper_mav.toml",
           "load_autopilot": REPO / "configs/autopilot.toml"}.get(fn, REPO / "configs/paper_v5.toml")
    base = tomllib.loads(src.read_text())
    rng = random.Random(fn)
    hostile = [math.nan, math.inf, -1e308, 10**400, -1, 0, "x", True, [], {}, [1, 2, 3],
               _Literal("1979-05-27")]
    paths = [(t, k) for t, v in base.items() if isinstance(v, dict) for k in v] + \
            [(t, None) for t in base]
    path = tmp_path / "f.toml"
    for _ in range(120):
        doc = json.loads(json.dumps(base))
        t, k = rng.choice(paths)
        v = rng.choice(hostile)
        if k is None:
            doc[t] = v
        else:
            doc[t][k] = v
        path.write_text(_toml_doc(doc))
        try:
            load(path)
        except ConfigError as e:
            assert (k or t) in str(e), f"{t}.{k} = {v!r}: {e}"
        except Exception as e:  # noqa: BLE001 - any other exception is the failure under test
            pytest.fail(f"{loader} on {t}.{k} = {v!r} raised {type(e).__name__}: {e}")
