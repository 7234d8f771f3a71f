"""MAVLink 2 frames for many rows of one message at once, compiled: what pymavlink's
``msg.pack(mav)`` makes of each (tests/test_telemetry_rows.py compares the bytes).

A frame is header (magic 0xFD, payload length, incompat flags, compat flags, seq,
sysid, compid, 24-bit msgid), the payload in the message's wire order with trailing
zero bytes cut (at least one kept), then CRC-16/MCRF4XX over everything after the
magic plus the message's CRC_EXTRA. A signed frame (incompat flag 0x01) then carries
link_id, a 48-bit timestamp and the first 6 bytes of SHA-256(key + frame so far)
(messages.signing): hashlib per frame, the one step left to Python (about 1 us a
frame; numba has no SHA-256).

The CRC is compiled once here (``x25_rows`` for the tlog reader, swarm.report.logs).
``frames`` packs rows into a (rows, MAX_FRAME) byte array and their lengths;
``datagrams`` lays out the frames of each link one after the other, cut into
datagrams of at most a given size as PX4 fills its UDP buffer, and optionally each
frame again behind its tlog stamp, so a host sends each datagram as one slice of
one buffer.
"""
from __future__ import annotations

import hashlib
import re

import numpy as np
from numba import njit
from pymavlink.dialects.v20 import common as mav

HEADER = 10
SIGNATURE_BLOCK = 13                       # link_id + 48-bit timestamp + 48-bit signature
MAX_FRAME = HEADER + 255 + 2 + SIGNATURE_BLOCK
STAMP = 8                                  # a tlog record's big-endian uint64 stamp
IFLAG_SIGNED = mav.MAVLINK_IFLAG_SIGNED


class PayloadLayout:
    """A message type's payload as a numpy structured dtype: its fields in wire order
    (pymavlink's struct format), arrays in place."""

    def __init__(self, msgtype):
        self.msgtype = msgtype
        codes = re.findall(r"(\d*)([a-zA-Z])", msgtype.unpacker.format)
        fields = []
        for name, (count, code), n in zip(msgtype.ordered_fieldnames, codes,
                                          msgtype.array_lengths):
            assert (int(count) if count else 1) == max(n, 1), msgtype   # one code per field
            fields.append((name, "<" + code, (n,)) if n else (name, "<" + code))
        self.dtype = np.dtype(fields)
        self.size = self.dtype.itemsize
        assert self.size == msgtype.unpacker.size
        self.names = msgtype.ordered_fieldnames

    def payloads(self, m: int, values: dict) -> np.ndarray:
        """(m, size) bytes of m payloads; ``values``: fields by name, arrays of rows or a
        scalar for all (a field not given is 0, as the constructors' defaults are)."""
        p = np.zeros(m, self.dtype)
        for name in self.names:
            v = values.get(name)
            if v is not None:
                p[name] = v
        return p.view(np.uint8).reshape(m, self.size)


_LAYOUTS: dict[int, PayloadLayout] = {}


def layout(msgtype) -> PayloadLayout:
    got = _LAYOUTS.get(msgtype.id)
    if got is None:
        got = _LAYOUTS[msgtype.id] = PayloadLayout(msgtype)
    return got


@njit(cache=True)
def _x25(buf, n, crc):
    """CRC-16/MCRF4XX (MAVLink's X.25) of buf[:n], continuing from ``crc``: pymavlink's
    x25crc.accumulate, byte for byte."""
    for k in range(n):
        tmp = (buf[k] ^ (crc & 0xFF)) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


@njit(cache=True)
def x25_rows(rows, lengths):
    """The CRC of each row's first ``lengths`` bytes, from 0xFFFF as a frame's starts
    (the tlog reader checks every frame of a type at once: swarm.report.logs)."""
    out = np.empty(rows.shape[0], np.int64)
    for r in range(rows.shape[0]):
        out[r] = _x25(rows[r], lengths[r], 0xFFFF)
    return out


@njit(cache=True)
def _frames(body, src, msgid, crc_extra, seq, sysid, compid, incompat, out, lens, dest):
    """Row src[r] of ``body`` as a frame into out[dest[r]], its length into lens[dest[r]]."""
    size = body.shape[1]
    for r in range(dest.shape[0]):
        b = body[src[r]]
        plen = size
        while plen > 1 and b[plen - 1] == 0:
            plen -= 1
        o = out[dest[r]]
        o[0] = 0xFD
        o[1] = plen
        o[2] = incompat[r]
        o[3] = 0
        o[4] = seq[r] & 0xFF
        o[5] = sysid[r] & 0xFF
        o[6] = compid & 0xFF
        o[7] = msgid & 0xFF
        o[8] = (msgid >> 8) & 0xFF
        o[9] = (msgid >> 16) & 0xFF
        for k in range(plen):
            o[HEADER + k] = b[k]
        crc = _x25(o[1:], HEADER - 1 + plen, 0xFFFF)
        extra = np.empty(1, np.uint8)
        extra[0] = crc_extra
        crc = _x25(extra, 1, crc)
        o[HEADER + plen] = crc & 0xFF
        o[HEADER + plen + 1] = crc >> 8
        lens[dest[r]] = HEADER + plen + 2


def frames(msgtype, values: dict, m: int, seq, sysid, compid: int, incompat,
           out: np.ndarray, lens: np.ndarray, dest, src=None) -> None:
    """Frames of ``msgtype`` into out[dest], their lengths into lens[dest], frame r
    from row src[r] of the fields ``values`` of m rows (as telemetry_rows makes them;
    default: row r); seq, sysid, incompat: one a frame."""
    dest = np.asarray(dest, np.int64)
    src = np.arange(len(dest)) if src is None else np.asarray(src, np.int64)
    body = layout(msgtype).payloads(m, values)
    _frames(body, src, msgtype.id, msgtype.crc_extra, np.asarray(seq, np.int64),
            np.asarray(sysid, np.int64), compid, np.asarray(incompat, np.uint8), out, lens, dest)


def sign(out: np.ndarray, lens: np.ndarray, rows, key: bytes, link_id: int,
         timestamps) -> None:
    """Sign frames out[rows] (already packed with the signed flag): link_id, timestamp,
    then the first 6 bytes of SHA-256 over key and the frame so far."""
    for r, ts in zip(np.asarray(rows).tolist(), np.asarray(timestamps).tolist()):
        n = int(lens[r])
        out[r, n] = link_id
        out[r, n + 1:n + 7] = np.frombuffer(ts.to_bytes(6, "little"), np.uint8)
        h = hashlib.sha256(key)
        h.update(out[r, :n + 7].tobytes())
        out[r, n + 7:n + 13] = np.frombuffer(h.digest()[:6], np.uint8)
        lens[r] = n + SIGNATURE_BLOCK


@njit(cache=True)
def _datagrams(out, lens, link, max_bytes, stamps, buf, dgrams, records, record_at):
    """The frames (grouped by link, in order) laid out one after the other in buf, a new
    datagram where the next frame would take one past max_bytes (a frame alone may
    be longer): dgrams rows (start, end, frames, link). With ``stamps`` (one 8-byte
    stamp a frame) each frame also goes into ``records`` behind its stamp, frame f's
    record from record_at[f]. Returns the datagram count and the records' length."""
    pos, nd, rpos = 0, 0, 0
    start, count, cur = 0, 0, -1
    keep = stamps.shape[0] > 0
    for f in range(lens.shape[0]):
        n = lens[f]
        if count > 0 and (link[f] != cur or pos - start + n > max_bytes):
            dgrams[nd, 0], dgrams[nd, 1], dgrams[nd, 2], dgrams[nd, 3] = start, pos, count, cur
            nd += 1
            start, count = pos, 0
        cur = link[f]
        buf[pos:pos + n] = out[f, :n]
        pos += n
        count += 1
        if keep:
            record_at[f] = rpos
            records[rpos:rpos + STAMP] = stamps[f]
            records[rpos + STAMP:rpos + STAMP + n] = out[f, :n]
            rpos += STAMP + n
    if count > 0:
        dgrams[nd, 0], dgrams[nd, 1], dgrams[nd, 2], dgrams[nd, 3] = start, pos, count, cur
        nd += 1
    if keep:
        record_at[lens.shape[0]] = rpos
    return nd, rpos


def datagrams(out: np.ndarray, lens: np.ndarray, link: np.ndarray, max_bytes: int,
              stamps: np.ndarray | None = None):
    """(buffer, datagrams (k, 4): start, end, frames, link, records or None, each
    frame's record offset (frames + 1) or None): see ``_datagrams``; ``link`` sorted
    (each link's frames together, in sending order)."""
    total = int(lens.sum())
    buf = np.empty(total, np.uint8)
    dg = np.empty((len(lens), 4), np.int64)
    keep = stamps is not None
    st = stamps if keep else np.empty((0, STAMP), np.uint8)
    rec = np.empty(total + STAMP * len(lens) if keep else 0, np.uint8)
    at = np.zeros(len(lens) + 1, np.int64)
    nd, nrec = _datagrams(out, lens.astype(np.int64), link.astype(np.int64), max_bytes, st,
                          buf, dg, rec, at)
    return buf, dg[:nd], (rec[:nrec] if keep else None), (at if keep else None)


def stamp_bytes(stamps_us) -> np.ndarray:
    """tlog stamps (us) as rows of 8 big-endian bytes."""
    return np.asarray(stamps_us, ">u8").reshape(-1, 1).view(np.uint8)
