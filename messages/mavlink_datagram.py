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
"""
from __future__ import annotations

from pymavlink.dialects.v20 import common as mav

_V1, _V2 = mav.PROTOCOL_MARKER_V1, mav.PROTOCOL_MARKER_V2      # 0xFE, 0xFD
_SIGNED = mav.MAVLINK_IFLAG_SIGNED
_V1_OVERHEAD = mav.HEADER_LEN_V1 + 2                            # header 6 + CRC 2
_V2_OVERHEAD = mav.HEADER_LEN_V2 + 2                            # header 10 + CRC 2
_SIGNATURE = mav.MAVLINK_SIGNATURE_BLOCK_LEN                    # 13


def datagram_messages(parser: mav.MAVLink, data: bytes) -> tuple[list, bool]:
    """(messages, cut_short) of one datagram, decoded by ``parser``. Never raises."""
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
