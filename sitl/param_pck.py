"""ArduPilot's packed parameter file, ``@PARAM/param.pck``, as its MAVLink FTP serves it
(AP_Filesystem_Param; docs/references.md, "MAVLink FTP"): the whole table in one read
burst, which is how MAVProxy, MAVSDK and QGroundControl fetch an ArduPilot's parameters.

Pure: bytes from (name, value, default) rows. A header (magic, the number of entries in
this file, the vehicle's total), then per entry a type/flags byte, a byte of name
lengths (the bytes shared with the previous name, and the rest), the rest of the name
and the little-endian value, with the default after it when asked for and different.
Every value here is a float (type 4), as this vehicle's PARAM_VALUEs are REAL32.
"""
from __future__ import annotations

import struct
from collections.abc import Sequence
from urllib.parse import parse_qsl

MAGIC = 0x671B                   # values only
MAGIC_WITH_DEFAULTS = 0x671C     # ?withdefaults=1: an entry may carry its default too
HEADER = struct.Struct("<HHH")   # magic, num_params, total_params
AP_PARAM_FLOAT = 4               # AP_Param's type numbers: INT8 1, INT16 2, INT32 3, FLOAT 4
FLAG_DEFAULT = 1                 # the entry's value is followed by its default
STAT_BYTES_PER_PARAM = 12        # the size ArduPilot's stat() reports before packing
_FLOAT = struct.Struct("<f")
_QUERY_MAX = 0xFFFF              # start and count are uint16 in ArduPilot, refused from there


class QueryError(ValueError):
    """A ``param.pck?...`` query ArduPilot refuses (EINVAL)."""


def parse_query(query: str) -> tuple[int, int, bool]:
    """``start=N&count=C&withdefaults=0|1`` -> (start, count, with_defaults); count 0 = all.
    Other keys are passed over, as ArduPilot's parser does."""
    start, count, with_defaults = 0, 0, False
    for key, value in parse_qsl(query, keep_blank_values=True):
        if key not in ("start", "count", "withdefaults"):
            continue
        if not value.isdigit():
            raise QueryError(f"{key}={value!r}: expected a whole number")
        v = int(value)
        if key == "withdefaults":
            if v > 1:
                raise QueryError(f"withdefaults={v}: expected 0 or 1")
            with_defaults = v == 1
        elif v >= _QUERY_MAX:
            raise QueryError(f"{key}={v}: expected below {_QUERY_MAX}")
        elif key == "start":
            start = v
        else:
            count = v
    return start, count, with_defaults


def pack(rows: Sequence[tuple[str, float, float]], block: int, start: int = 0,
         count: int = 0, with_defaults: bool = False) -> bytes:
    """The file for ``rows`` (name, value, default) as read in ``block``-byte reads.

    ArduPilot pads with zero bytes so that an entry's last value never straddles a
    ``block`` boundary of the file (a re-read block can't then tear a value); a reader
    skips zero bytes where an entry would start. Raises QueryError where ArduPilot's
    read fails: nothing left after ``start``."""
    if block <= 0:
        raise ValueError(f"block = {block}: expected a positive read size")
    total = len(rows)
    if total <= start:
        raise QueryError(f"start={start}: the vehicle has {total} parameters")
    chosen = rows[start:start + count] if count else rows[start:]
    out = bytearray(HEADER.pack(MAGIC_WITH_DEFAULTS if with_defaults else MAGIC,
                                len(chosen), total))
    last = b""
    for name, value, default in chosen:
        raw = name.encode("ascii")
        common = 0
        while common < min(len(raw), len(last)) and raw[common] == last[common]:
            common += 1
        if common == len(raw):          # a prefix of the previous name: keep one byte
            common -= 1
        rest = raw[common:]
        if len(rest) > 16 or common > 15:   # 4 bits each: AP_Param names are <= 16 bytes
            raise ValueError(f"{name!r}: a param.pck name is at most 16 characters")
        add_default = with_defaults and _f32(value) != _f32(default)
        data = _FLOAT.pack(value) + (_FLOAT.pack(default) if add_default else b"")
        entry = bytes([AP_PARAM_FLOAT | (FLAG_DEFAULT << 4 if add_default else 0),
                       common | (len(rest) - 1) << 4]) + rest + data
        # ArduPilot's rule, on the entry's end: ending 1..3 bytes past a boundary means
        # its last 4-byte value crosses it; pad so that value starts on the boundary.
        end_mod = (len(out) + len(entry)) % block
        if 0 < end_mod < _FLOAT.size:
            out += bytes(_FLOAT.size - end_mod)
        out += entry
        last = raw
    return bytes(out)


def _f32(x: float) -> float:
    return _FLOAT.unpack(_FLOAT.pack(x))[0]
