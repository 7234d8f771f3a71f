"""messages.mavlink_datagram against pymavlink's own robust parser as the oracle: for any
datagram built from good, damaged, cut and foreign frames and junk, the same messages
(type and reason) in the same order, and "cut short" exactly when parse_buffer is left
holding bytes. Plus the cases the edges rely on, by hand. Pure: no sockets."""
from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mav

from messages.mavlink_datagram import FrameFields, datagram_messages, pack_frame
from messages.signing import SignatureFirstMAVLink, setup_signing

KEY = bytes(range(32))
_SRC = mav.MAVLink(None, 2, 1)
_SIGNER = mav.MAVLink(None, 2, 1)
setup_signing(_SIGNER, KEY, 0)
GOOD = [
    _SRC.local_position_ned_encode(1000, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0).pack(_SRC),
    _SRC.heartbeat_encode(1, 12, 0, 0, 4).pack(_SRC),
    # Trailing zeros: MAVLink 2 truncates the payload, decode must pad it back.
    _SRC.follow_target_encode(1, 0, 0, 0, 0.0, [0.0] * 3, [0.0] * 3, [0.0] * 4, [0.0] * 3,
                              [0.0] * 3, 0).pack(_SRC),
    mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(_SRC, force_mavlink1=True),
    _SIGNER.local_position_ned_encode(2000, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0).pack(_SIGNER),
]


def _reason(m) -> str | None:
    # pymavlink appends the magic and length to its incompat_flags reason; the kind is
    # what the edges count.
    r = getattr(m, "reason", None)
    return r.split(" 0x")[0] if r else r


def _reference(data: bytes, key: bytes | None):
    p = mav.MAVLink(None)
    p.robust_parsing = True
    if key:
        setup_signing(p, key, 0)
    msgs = p.parse_buffer(data) or []
    return [(type(m).__name__, _reason(m)) for m in msgs], p.buf_len() > 0


def _ours(data: bytes, key: bytes | None):
    p = mav.MAVLink(None)
    if key:
        setup_signing(p, key, 0)
    msgs, cut = datagram_messages(p, data)
    return [(type(m).__name__, _reason(m)) for m in msgs], cut


@st.composite
def _piece(draw) -> bytes:
    frame = bytearray(draw(st.sampled_from(GOOD)))
    kind = draw(st.sampled_from(["good", "flip", "cut", "junk", "magic_junk"]))
    if kind == "flip":
        i = draw(st.integers(0, len(frame) - 1))
        frame[i] ^= 1 << draw(st.integers(0, 7))
    elif kind == "cut":
        frame = frame[:draw(st.integers(0, len(frame) - 1))]
    elif kind == "junk":
        frame = bytearray(draw(st.binary(min_size=1, max_size=40)))
    elif kind == "magic_junk":
        frame = bytearray(b"\xfd" + draw(st.binary(max_size=40)))
    return bytes(frame)


@settings(max_examples=600, deadline=None)
@given(st.lists(_piece(), min_size=1, max_size=4), st.sampled_from([None, KEY, bytes(32)]))
def test_same_messages_as_pymavlink_parse_buffer(pieces, key):
    data = b"".join(pieces)
    assert _ours(data, key) == _reference(data, key)


def test_several_frames_in_one_datagram_all_come_out_in_order():
    msgs, cut = datagram_messages(mav.MAVLink(None), GOOD[1] + GOOD[0] + GOOD[3])
    assert [m.get_type() for m in msgs] == ["HEARTBEAT", "LOCAL_POSITION_NED", "HEARTBEAT"]
    assert not cut
    assert msgs[1].time_boot_ms == 1000 and (msgs[1].x, msgs[1].vz) == (1.0, 6.0)


def test_truncated_payload_is_padded_like_pymavlink():
    (m,), _ = datagram_messages(mav.MAVLink(None), GOOD[2])
    assert m.get_type() == "FOLLOW_TARGET" and m.custom_state == 0 and m.vel == [0.0] * 3


def test_a_frame_cut_short_is_said_and_the_frames_before_it_kept():
    msgs, cut = datagram_messages(mav.MAVLink(None), GOOD[1] + GOOD[0][:-1])
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"] and cut


def test_bad_crc_is_bad_data_and_the_next_frame_still_decodes():
    bad = bytearray(GOOD[0])
    bad[-1] ^= 0xFF
    msgs, _ = datagram_messages(mav.MAVLink(None), bytes(bad) + GOOD[1])
    assert isinstance(msgs[0], mav.MAVLink_bad_data) and "CRC" in msgs[0].reason
    assert msgs[1].get_type() == "HEARTBEAT"


def test_signature_refusals_keep_pymavlinks_reason():
    """The parser's check_signature decides (SignatureFirstMAVLink here, as on both edges):
    unsigned input other than HEARTBEAT and a wrong key are 'Invalid signature'."""
    signer = mav.MAVLink(None, 2, 1)
    setup_signing(signer, KEY, 0)         # now: a timestamp within the receiver's minute
    signed = signer.local_position_ned_encode(2000, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0).pack(signer)
    p = SignatureFirstMAVLink(None, 1, 191)
    setup_signing(p, bytes(32), 0)
    msgs, _ = datagram_messages(p, GOOD[0] + signed + GOOD[1])
    assert [(type(m).__name__, getattr(m, "reason", None)) for m in msgs] == [
        ("MAVLink_bad_data", "Invalid signature"),     # unsigned LOCAL_POSITION_NED
        ("MAVLink_bad_data", "Invalid signature"),     # signed with another key
        ("MAVLink_heartbeat_message", None)]           # unsigned HEARTBEAT: let through
    q = SignatureFirstMAVLink(None, 1, 191)
    setup_signing(q, KEY, 0)
    (m,), _ = datagram_messages(q, signed)
    assert m.get_type() == "LOCAL_POSITION_NED" and m.get_signed()


def test_empty_datagram_is_nothing():
    assert datagram_messages(mav.MAVLink(None), b"") == ([], False)


_HB, _LPN = mav.MAVLINK_MSG_ID_HEARTBEAT, mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED


@settings(max_examples=200, deadline=None)
@given(st.lists(st.sampled_from(GOOD), min_size=1, max_size=5),
       st.sets(st.sampled_from([_HB, _LPN, mav.MAVLINK_MSG_ID_FOLLOW_TARGET])))
def test_wanted_gives_exactly_the_frames_of_those_ids_in_order(frames, wanted):
    data = b"".join(frames)
    every, _ = datagram_messages(SignatureFirstMAVLink(None), data)
    some, cut = datagram_messages(SignatureFirstMAVLink(None), data, frozenset(wanted))
    assert [m.get_msgbuf() for m in some] == [m.get_msgbuf() for m in every
                                             if m.get_msgId() in wanted]
    assert not cut


def test_unwanted_frames_are_passed_over_by_their_header_id_even_if_damaged():
    # LOCAL_POSITION_NED (id 32) with a broken CRC, a HEARTBEAT, a MAVLink 1 HEARTBEAT:
    # reading HEARTBEATs only, the damaged frame is never checked, both HEARTBEATs come out.
    bad = bytearray(GOOD[0])
    bad[-1] ^= 0xFF
    msgs, cut = datagram_messages(mav.MAVLink(None), bytes(bad) + GOOD[1] + GOOD[3],
                                  frozenset({_HB}))
    assert [m.get_type() for m in msgs] == ["HEARTBEAT", "HEARTBEAT"] and not cut
    # A damaged frame of a wanted id is still refused, as without the filter.
    msgs, _ = datagram_messages(mav.MAVLink(None), bytes(bad) + GOOD[1], frozenset({_LPN}))
    assert len(msgs) == 1 and isinstance(msgs[0], mav.MAVLink_bad_data) and "CRC" in msgs[0].reason


def test_a_frame_cut_short_is_said_whether_wanted_or_not():
    for wanted in (frozenset({_HB}), frozenset({_LPN})):
        _, cut = datagram_messages(mav.MAVLink(None), GOOD[1] + GOOD[0][:-1], wanted)
        assert cut


# -- as_fields and pack_frame: pymavlink's decode and pack are the oracles -------------

@settings(max_examples=300, deadline=None)
@given(st.lists(_piece(), min_size=1, max_size=4))
def test_as_fields_gives_what_pymavlink_decodes_field_for_field(pieces):
    """The same frames refused (bad CRC) and accepted, each accepted one's fields equal to
    the message object's, in wire order; signed frames still come as message objects."""
    data = b"".join(pieces)
    ids = frozenset({_LPN, _HB})
    every, cut = datagram_messages(mav.MAVLink(None), data)
    fast, cut_fast = datagram_messages(mav.MAVLink(None), data, as_fields=ids)
    assert cut_fast == cut and len(fast) == len(every)
    for f, m in zip(fast, every):
        if isinstance(f, FrameFields):
            assert m.get_msgId() == f.msgid and not m.get_signed()
            assert (f.src_system, f.src_component) == (m.get_srcSystem(), m.get_srcComponent())
            assert list(f.fields) == [getattr(m, k) for k in type(m).ordered_fieldnames]
        else:
            assert type(f) is type(m) and _reason(f) == _reason(m)
            if isinstance(m, mav.MAVLink_bad_data) and "CRC" in m.reason:
                assert "CRC" in f.reason


def test_a_payload_cut_by_mavlink2_is_padded_back_and_an_unknown_extension_cut():
    # LOCAL_POSITION_NED with vz = 0: its last four bytes are zeros, cut on the wire.
    frame = _SRC.local_position_ned_encode(7, 1.0, 2.0, 3.0, 4.0, 5.0, 0.0).pack(_SRC)
    assert frame[1] == 24
    (f,), _ = datagram_messages(mav.MAVLink(None), frame, as_fields=frozenset({_LPN}))
    assert f.fields == (7, 1.0, 2.0, 3.0, 4.0, 5.0, 0.0)
    body = bytes(frame[10:-2]) + bytes(4) + b"\x01\x02"      # 30 bytes: 2 we don't know
    head = bytes([0xFD, len(body)]) + frame[2:10]
    crc = mav.x25crc(head[1:] + body)
    crc.accumulate(bytes([mav.MAVLink_local_position_ned_message.crc_extra]))
    (g,), _ = datagram_messages(mav.MAVLink(None), head + body + crc.crc.to_bytes(2, "little"),
                                as_fields=frozenset({_LPN}))
    assert g.fields == f.fields


_f32 = st.floats(width=32, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(seq=st.integers(0, 255), boot=st.integers(0, 2**32 - 1), a=st.lists(_f32, min_size=3, max_size=3),
       q=st.lists(_f32, min_size=4, max_size=4), thrust=_f32, ids=st.integers(0, 255))
def test_pack_frame_is_pymavlinks_pack_bit_for_bit(seq, boot, a, q, thrust, ids):
    """Including the zero tail MAVLink 2 cuts (a = 0 and ids = 0 end in zeros)."""
    src = mav.MAVLink(None, 7, 191)
    src.seq = seq
    spt = mav.MAVLink_set_position_target_local_ned_message(
        boot, ids, ids, 1, 3135, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, *a, 0.0, 0.0)
    sat = mav.MAVLink_set_attitude_target_message(boot, ids, ids, ids, q, 0.0, 0.0, 0.0, thrust)
    for msg in (spt, sat):
        wire = [getattr(msg, k) for k in type(msg).ordered_fieldnames]
        flat = [v for w in wire for v in (w if isinstance(w, list) else [w])]
        assert pack_frame(type(msg), tuple(flat), seq, 7, 191) == bytes(msg.pack(src))
