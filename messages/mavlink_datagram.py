"""One UDP datagram into MAVLink messages, for both MAVLink edges (companion.link and
sitl.endpoint).

Why not pymavlink's ``parse_buffer``: it feeds its state machine a byte at a time
(``parse_char``), which was a seventh of the companion's loop at 50 Hz. A datagram holds
whole frames (PX4 packs several into one; none spans two), so each frame's length is in
its header and it can go to pymavlink's own ``decode`` directly: CRC with CRC_EXTRA,
signature (the parser's ``check_signature``, so messages.signing's rule holds), zero
padding of truncated MAVLink 2 payloads and the message object are still pymavlink's.

What comes out matches ``parse_buffer`` with ``robust_parsing``: a run of bytes that
does not start a frame is one ``MAVLink_bad_data`` ("Bad prefix"); a frame that does not
decode is a ``MAVLink_bad_data`` with pymavlink's reason ("Invalid signature" for a
refused signature, "invalid MAVLink CRC ..." and so on); an unknown message id is a
``MAVLink_unknown``. A datagram that ends inside a frame says so (``cut_short``) instead
of leaving bytes in a parser buffer to swallow the next datagram.

``wanted``: the message ids the caller reads. A frame of any other id is passed over
unread, by the id in its header, before pymavlink's CRC check and message object, which
are most of the cost of a frame: an autopilot streams a dozen messages a companion has
no use for (PX4's onboard link sends ATTITUDE, VFR_HUD, ... at up to 50 Hz each). Safe
on a datagram, whose frame boundaries are given; not on a byte stream (StreamFramer),
where a false start's length must not be believed unchecked.

``as_fields``: the message ids (of those wanted) whose unsigned MAVLink 2 frames come
back as ``FrameFields`` (header ids and the payload's fields in wire order) instead of
a message object: ``frame_fields`` does what pymavlink's ``decode`` does for them (CRC
with CRC_EXTRA, the class's own unpacker, zero padding) minus the generic object, which
was half the cost of reading a 50 Hz GLOBAL_POSITION_INT on a loop whose caches went
cold while it slept (docs/performance.md). ``pack_frame`` is the same for sending: what
pymavlink's ``pack`` gives, bit for bit, for an unsigned frame (tests/test_mavlink_datagram.py).
Signed frames always go through pymavlink (its signing is the one we trust).
"""
from __future__ import annotations

import struct
from typing import Any, NamedTuple

from pymavlink.dialects.v20 import common as mav

_V1, _V2 = mav.PROTOCOL_MARKER_V1, mav.PROTOCOL_MARKER_V2      # 0xFE, 0xFD
_SIGNED = mav.MAVLINK_IFLAG_SIGNED
_V1_OVERHEAD = mav.HEADER_LEN_V1 + 2                            # header 6 + CRC 2
_V2_OVERHEAD = mav.HEADER_LEN_V2 + 2                            # header 10 + CRC 2
_SIGNATURE = mav.MAVLINK_SIGNATURE_BLOCK_LEN                    # 13
_CRC = struct.Struct("<H")


class FrameFields(NamedTuple):
    """One unsigned MAVLink 2 frame read without pymavlink's message object."""
    msgid: int
    src_system: int
    src_component: int
    fields: tuple[Any, ...]      # the payload's fields in wire order (ordered_fieldnames)


def wire_positions(msgtype: type[mav.MAVLink_message]) -> dict[str, int | slice]:
    """Where each field of msgtype sits among its unpacker's values (wire order; an
    array field is a slice), from pymavlink's own tables."""
    at: dict[str, int | slice] = {}
    i = 0
    for name, n in zip(msgtype.ordered_fieldnames, msgtype.lengths):
        at[name] = i if n == 1 else slice(i, i + n)
        i += n
    return at


def scalar_positions(msgtype: type[mav.MAVLink_message], *names: str) -> tuple[int, ...]:
    """wire_positions of scalar fields (an array field's name is a programming error)."""
    at = wire_positions(msgtype)
    out = tuple(at[name] for name in names)
    if not all(isinstance(i, int) for i in out):
        raise TypeError(f"{msgtype.__name__}: an array among {names}")
    return out  # type: ignore[return-value]  # all ints, checked above


_CRC_EXTRA = [bytes((x,)) for x in range(256)]


def frame_fields(frame, msgtype: type[mav.MAVLink_message]) -> tuple[Any, ...] | None:
    """The payload of one whole MAVLink 2 frame (its length checked by the caller)
    unpacked in wire order, or None if its id is not msgtype's or its CRC is bad. A
    payload shorter than the message had its trailing zeros cut (MAVLink 2): padded
    back; a longer one (extensions we don't know) is cut to ours, as pymavlink does."""
    n = frame[1]
    if frame[7] | (frame[8] << 8) | (frame[9] << 16) != msgtype.id:
        return None
    crc = mav.x25crc(bytes(frame[1:10 + n]) + _CRC_EXTRA[msgtype.crc_extra])   # one call, not two
    if crc.crc != frame[10 + n] | (frame[11 + n] << 8):
        return None
    size = msgtype.unpacker.size
    payload = bytes(frame[10:10 + min(n, size)])
    return msgtype.unpacker.unpack(payload + bytes(size - len(payload)))


def pack_frame(msgtype: type[mav.MAVLink_message], wire_values: tuple, seq: int,
               src_system: int, src_component: int) -> bytes:
    """An unsigned MAVLink 2 frame of msgtype from its fields in wire order, as
    pymavlink's ``pack`` makes it: trailing zeros of the payload cut (one byte kept),
    CRC over header and payload, then CRC_EXTRA. Raises struct.error (and OverflowError)
    for a value its field cannot hold, as ``pack`` does."""
    payload = msgtype.unpacker.pack(*wire_values).rstrip(b"\0") or b"\0"
    mid = msgtype.id
    frame = bytes((_V2, len(payload), 0, 0, seq & 0xFF, src_system, src_component,
                   mid & 0xFF, (mid >> 8) & 0xFF, mid >> 16)) + payload
    crc = mav.x25crc(frame[1:])
    crc.accumulate(msgtype.crc_extra.to_bytes(1, "little"))
    return frame + _CRC.pack(crc.crc)


def datagram_messages(parser: mav.MAVLink, data: bytes, wanted: frozenset[int] | None = None,
                      passed_over: set[int] | None = None,
                      as_fields: frozenset[int] = frozenset()) -> tuple[list, bool]:
    """(messages, cut_short) of one datagram, decoded by ``parser``; with ``wanted``, only
    the frames of those message ids, the ids of the others added to ``passed_over``; the
    unsigned MAVLink 2 frames of ``as_fields`` ids as FrameFields. Never raises."""
    out: list = []
    i, n = 0, len(data)
    while i < n:
        magic = data[i]
        if magic != _V2 and magic != _V1:
            j = i + 1
            while j < n and data[j] != _V2 and data[j] != _V1:
                j += 1
            out.append(mav.MAVLink_bad_data(bytearray(data[i:j]), "Bad prefix"))
            i = j
            continue
        if n - i < 3:
            return out, True
        if magic == _V2:
            flags = data[i + 2]
            length = data[i + 1] + _V2_OVERHEAD + (_SIGNATURE if flags & _SIGNED else 0)
        else:
            flags = 0
            length = data[i + 1] + _V1_OVERHEAD
        if n - i < length:
            return out, True
        msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16 if magic == _V2 else data[i + 5]
        if wanted is not None and msgid not in wanted:
            if passed_over is not None:
                passed_over.add(msgid)
            i += length
            continue
        if flags == 0 and magic == _V2:
            if msgid in as_fields:
                fields = frame_fields(data[i:i + length], mav.mavlink_map[msgid])
                out.append(FrameFields(msgid, data[i + 5], data[i + 6], fields) if fields is not None
                           else mav.MAVLink_bad_data(bytearray(data[i:i + length]),
                                                     f"invalid MAVLink CRC in msgID {msgid}"))
                i += length
                continue
        frame = bytearray(data[i:i + length])
        i += length
        if flags & ~_SIGNED:
            out.append(mav.MAVLink_bad_data(frame, f"invalid incompat_flags 0x{flags:x}"))
            continue
        try:
            out.append(parser.decode(frame))
        except mav.MAVError as e:
            out.append(mav.MAVLink_bad_data(frame, e.message))
        except Exception as e:  # noqa: BLE001 - arbitrary bytes may break pymavlink in any way
            out.append(mav.MAVLink_bad_data(frame, f"undecodable: {type(e).__name__}"))
    return out, False


class StreamFramer:
    """MAVLink frames out of a byte stream (a serial link), for companion.link.

    A UART has no datagram boundaries: frames span reads, and line noise can look like a
    frame start. pymavlink's ``parse_buffer`` takes a false start's length at its word
    and throws away the real frame inside it; this framer, like mavlink-router's, tries
    each candidate frame and on a failed decode (bad CRC, bad signature) drops only the
    start byte and rescans, so a real frame after noise is still found. What comes out is
    what ``datagram_messages`` gives: messages, ``MAVLink_bad_data`` for refused frames
    and skipped bytes. Never raises; the buffer is bounded by one maximal frame."""

    MAX_FRAME = 280

    def __init__(self, parser: mav.MAVLink):
        self.parser = parser
        self.buf = bytearray()

    def feed(self, data: bytes) -> list:
        self.buf += data
        out: list = []
        buf = self.buf
        i, skipped = 0, 0
        while True:
            j = i
            while j < len(buf) and buf[j] != _V2 and buf[j] != _V1:
                j += 1
            skipped += j - i
            i = j
            if len(buf) - i < 3:
                break
            if buf[i] == _V2:
                flags = buf[i + 2]
                length = buf[i + 1] + _V2_OVERHEAD + (_SIGNATURE if flags & _SIGNED else 0)
            else:
                flags = 0
                length = buf[i + 1] + _V1_OVERHEAD
            if len(buf) - i < length:
                break                                  # wait for the rest of it
            frame = bytearray(buf[i:i + length])
            msg = None
            if not flags & ~_SIGNED:
                try:
                    msg = self.parser.decode(frame)
                except Exception:  # noqa: BLE001 - a false start or a corrupt frame
                    msg = None
            if msg is None:
                i += 1                                 # not a frame here: rescan after it
                skipped += 1
                continue
            if skipped:
                out.append(mav.MAVLink_bad_data(bytearray(skipped), "Bad prefix"))
                skipped = 0
            out.append(msg)
            i += length
        if skipped:
            out.append(mav.MAVLink_bad_data(bytearray(skipped), "Bad prefix"))
        del buf[:i]
        if len(buf) > self.MAX_FRAME:                  # cannot be one frame: drop the oldest
            out.append(mav.MAVLink_bad_data(bytearray(buf[:-self.MAX_FRAME]), "Bad prefix"))
            del buf[:-self.MAX_FRAME]
        return out
