"""MAVLink FTP, the FILE_TRANSFER_PROTOCOL microservice, as ArduPilot's GCS_FTP serves it,
over a read-only tree held in memory (docs/references.md, "MAVLink FTP").

The tree is ArduPilot's virtual ``@PARAM`` directory and nothing else: ``param.pck`` is
packed from the vehicle's own parameter table when it is read (sitl.param_pck). No file
or directory of the host is ever read, listed or written; every request that would
change the tree is refused (FileExists, FileProtected).

Pure: ``parse`` / ``pack`` between a FILE_TRANSFER_PROTOCOL payload and a ``Frame``;
``Server.handle`` turns one request into its replies (a burst read: many) at a given
time. The endpoint does the wire side and makes a Server only when the first FTP
message arrives, so a vehicle nobody asks costs nothing.
"""
from __future__ import annotations

import errno
import struct
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import common as mav

from sitl import param_pck

PAYLOAD_LEN = 251                # FILE_TRANSFER_PROTOCOL.payload
DATA_LEN = 239                   # after the 12-byte header
_HEADER = struct.Struct("<HBBBBBxI")   # seq, session, opcode, size, req_opcode, burst_complete, pad, offset

MAX_SESSIONS = 5                 # ArduPilot's AP_MAVLINK_FTP_MAX_SESSIONS
SESSION_TIMEOUT_S = 3.0          # a session this long without a reply may be taken over
SESSION_KILL_TIMEOUT_S = 20.0    # and after this long it is closed
BURST_MAX_FRAMES = 2000          # replies in one burst; enough for any parameter file
CRC_READ_BYTES = 64              # ArduPilot's crc32() reads 64 bytes at a time

_PARAM_DIR, _PARAM_FILE = "@PARAM", "param.pck"
_WRITES = frozenset({
    mav.MAV_FTP_OPCODE_CREATEFILE, mav.MAV_FTP_OPCODE_OPENFILEWO,
    mav.MAV_FTP_OPCODE_REMOVEFILE, mav.MAV_FTP_OPCODE_CREATEDIRECTORY,
    mav.MAV_FTP_OPCODE_REMOVEDIRECTORY, mav.MAV_FTP_OPCODE_TRUNCATEFILE,
    mav.MAV_FTP_OPCODE_RENAME})
_CREATES = frozenset({mav.MAV_FTP_OPCODE_CREATEFILE, mav.MAV_FTP_OPCODE_CREATEDIRECTORY})

Rows = Callable[[], Sequence[tuple[str, float, float]]]   # (name, value, default)


@dataclass(frozen=True)
class Frame:
    """One FTP payload. ``data``: a request's whole 239 bytes, a reply's first ``size``."""
    seq: int
    session: int
    opcode: int
    size: int = 0
    req_opcode: int = 0
    burst_complete: int = 0
    offset: int = 0
    data: bytes = b""


def parse(payload) -> Frame:
    """A FILE_TRANSFER_PROTOCOL payload (MAVLink 2 may have trimmed its trailing zeros)."""
    b = bytes(payload)[:PAYLOAD_LEN].ljust(PAYLOAD_LEN, b"\0")
    seq, session, opcode, size, req_opcode, burst, offset = _HEADER.unpack_from(b)
    return Frame(seq, session, opcode, size, req_opcode, burst, offset, b[_HEADER.size:])


def pack(f: Frame) -> bytes:
    return (_HEADER.pack(f.seq & 0xFFFF, f.session, f.opcode, f.size, f.req_opcode,
                         f.burst_complete, f.offset)
            + f.data[:DATA_LEN].ljust(DATA_LEN, b"\0"))


def request_name(req: Frame) -> str | None:
    """The path in a request's data, or None where ArduPilot answers InvalidDataSize:
    ``size`` must count the name, with or without its terminating zero."""
    n = req.data.find(b"\0")
    n = len(req.data) if n < 0 else n
    if req.size == 0 or req.size not in (n, n + 1):
        return None
    return req.data[:n].decode("ascii", "replace")


class ParamTree:
    """ArduPilot's ``@PARAM`` directory, the only thing this server holds. Paths are
    taken with or without their leading and trailing slashes."""

    def __init__(self, rows: Rows):
        self._rows = rows

    def listdir(self, path: str) -> list[bytes] | None:
        """A directory's entries as FTP lists them ("D<name>", "F<name>\\t<size>")."""
        path = path.strip("/")
        if path == "":
            return [b"D" + _PARAM_DIR.encode()]
        if path == _PARAM_DIR:
            return [f"F{_PARAM_FILE}\t{self._stat_size()}".encode()]
        return None

    def exists(self, path: str) -> bool:
        path = path.strip("/")
        return path in ("", _PARAM_DIR) or self._query(path) is not None

    def stat(self, path: str) -> int | None:
        """A file's size as ArduPilot's stat() gives it (an estimate, 12 bytes per
        parameter, for param.pck), or None if there is no such file."""
        return None if self._query(path.strip("/")) is None else self._stat_size()

    def reader(self, path: str) -> Callable[[int], bytes] | None:
        """The file's bytes as packed for reads of a given size; None if there is no such
        file. Raises param_pck.QueryError for a query ArduPilot refuses."""
        query = self._query(path.strip("/"))
        if query is None:
            return None
        start, count, with_defaults = param_pck.parse_query(query)
        return lambda block: param_pck.pack(self._rows(), block, start, count, with_defaults)

    def _stat_size(self) -> int:
        return len(self._rows()) * param_pck.STAT_BYTES_PER_PARAM

    @staticmethod
    def _query(path: str) -> str | None:
        prefix = f"{_PARAM_DIR}/{_PARAM_FILE}"
        if path == prefix:
            return ""
        if path.startswith(prefix + "?"):
            return path[len(prefix) + 1:]
        return None


@dataclass
class _Session:
    peer: tuple | None = None
    session_id: int = -1
    last_send_s: float | None = None          # None: idle (ArduPilot's last_send_ms 0)
    reader: Callable[[int], bytes] | None = None
    data: bytes | None = None                 # the open file, packed at its first read

    def close(self) -> None:
        self.reader = self.data = None
        self.last_send_s = None


class Server:
    """ArduPilot's FTP sessions: a client picks its session number; up to MAX_SESSIONS
    (peer, number) pairs at once; a request repeated with the same seq gets the last
    reply again rather than being done twice. ``peer`` is (link, sysid, compid)."""

    def __init__(self, tree: ParamTree):
        self.tree = tree
        self._slots = [_Session() for _ in range(MAX_SESSIONS)]
        self._last: tuple[tuple, Frame] | None = None     # (peer, the last single reply)

    def handle(self, peer: tuple, req: Frame, now_s: float) -> list[Frame]:
        if req.opcode == mav.MAV_FTP_OPCODE_RESETSESSION:
            for s in self._slots:
                if s.peer == peer:
                    s.close()
            return self._remember(peer, _reply(req, mav.MAV_FTP_OPCODE_ACK))
        for s in self._slots:
            if s.last_send_s is not None and now_s - s.last_send_s > SESSION_KILL_TIMEOUT_S:
                s.close()
        session = next((s for s in self._slots
                        if s.peer == peer and s.session_id == req.session), None)
        if session is None:
            session = min(self._slots, key=lambda s: -1.0 if s.last_send_s is None
                          else s.last_send_s)
            if session.last_send_s is not None and \
                    now_s - session.last_send_s < SESSION_TIMEOUT_S:
                return self._remember(peer, _nak(req, mav.MAV_FTP_ERR_NOSESSIONSAVAILABLE))
            session.close()
            session.peer, session.session_id = peer, req.session
        last = self._last
        if (last is not None and last[0] == peer and last[1].session == req.session
                and last[1].seq == (req.seq + 1) & 0xFFFF and not _no_sessions(last[1])):
            session.last_send_s = now_s
            return [last[1]]
        if req.opcode in (mav.MAV_FTP_OPCODE_ACK, mav.MAV_FTP_OPCODE_NAK):
            return []                                # not a request: eaten, as ArduPilot does
        if req.opcode == mav.MAV_FTP_OPCODE_BURSTREADFILE:
            replies = self._burst(session, req)
            self._last = None if replies[-1].opcode == mav.MAV_FTP_OPCODE_ACK \
                else (peer, replies[-1])
        else:
            replies = self._remember(peer, self._one(session, req, now_s))
        session.last_send_s = (None if req.opcode == mav.MAV_FTP_OPCODE_TERMINATESESSION
                               else now_s)
        return replies

    def _remember(self, peer: tuple, reply: Frame) -> list[Frame]:
        self._last = (peer, reply)
        return [reply]

    def _one(self, s: _Session, req: Frame, now_s: float) -> Frame:
        op = req.opcode
        if req.size > DATA_LEN:
            return _nak(req, mav.MAV_FTP_ERR_INVALIDDATASIZE)
        if op == mav.MAV_FTP_OPCODE_NONE:
            return _reply(req, mav.MAV_FTP_OPCODE_ACK)
        if op == mav.MAV_FTP_OPCODE_TERMINATESESSION:
            s.close()
            return _reply(req, mav.MAV_FTP_OPCODE_ACK)
        if op == mav.MAV_FTP_OPCODE_LISTDIRECTORY:
            return self._list(req)
        if op == mav.MAV_FTP_OPCODE_OPENFILERO:
            return self._open(s, req, now_s)
        if op == mav.MAV_FTP_OPCODE_READFILE:
            if s.reader is None:
                return _nak(req, mav.MAV_FTP_ERR_INVALIDSESSION)
            try:
                chunk = _read(s, req.offset, min(DATA_LEN, req.size))
            except param_pck.QueryError:
                return _nak(req, mav.MAV_FTP_ERR_FAILERRNO, errno.EINVAL)
            if not chunk:
                return _nak(req, mav.MAV_FTP_ERR_EOF, offset=req.offset)
            return _reply(req, mav.MAV_FTP_OPCODE_ACK, chunk, req.offset)
        if op == mav.MAV_FTP_OPCODE_CALCFILECRC:
            return self._crc(req)
        if op == mav.MAV_FTP_OPCODE_WRITEFILE:
            return _nak(req, mav.MAV_FTP_ERR_INVALIDSESSION if s.reader is None
                        else mav.MAV_FTP_ERR_FAIL)   # open, but for reading
        if op in _WRITES:
            name = request_name(req)
            if name is None:
                return _nak(req, mav.MAV_FTP_ERR_INVALIDDATASIZE)
            if op in _CREATES and self.tree.exists(name):
                return _nak(req, mav.MAV_FTP_ERR_FILEEXISTS)
            return _nak(req, mav.MAV_FTP_ERR_FILEPROTECTED)
        return _nak(req, mav.MAV_FTP_ERR_UNKNOWNCOMMAND)

    def _open(self, s: _Session, req: Frame, now_s: float) -> Frame:
        if s.reader is not None and s.last_send_s is not None \
                and now_s - s.last_send_s > SESSION_TIMEOUT_S:
            s.close()               # the client never saw the first open's reply
        if s.reader is not None:
            return _nak(req, mav.MAV_FTP_ERR_FAIL)   # one file per session
        name = request_name(req)
        if name is None:
            return _nak(req, mav.MAV_FTP_ERR_INVALIDDATASIZE)
        size = self.tree.stat(name)
        if size is None:
            return _nak(req, mav.MAV_FTP_ERR_FILENOTFOUND)
        try:
            s.reader = self.tree.reader(name)
        except param_pck.QueryError:
            return _nak(req, mav.MAV_FTP_ERR_FAILERRNO, errno.EINVAL)
        return _reply(req, mav.MAV_FTP_OPCODE_ACK, struct.pack("<I", size))

    def _list(self, req: Frame) -> Frame:
        name = request_name(req)
        if name is None:
            return _nak(req, mav.MAV_FTP_ERR_INVALIDDATASIZE, offset=req.offset)
        entries = self.tree.listdir(name)
        if entries is None:
            return _nak(req, mav.MAV_FTP_ERR_FILENOTFOUND, offset=req.offset)
        out = bytearray()
        for entry in entries[req.offset:]:
            if len(out) + len(entry) + 1 > DATA_LEN:
                break               # the rest on the next request, from its offset
            out += entry + b"\0"
        if not out:
            return _nak(req, mav.MAV_FTP_ERR_EOF, offset=req.offset)
        return _reply(req, mav.MAV_FTP_OPCODE_ACK, bytes(out), req.offset)

    def _crc(self, req: Frame) -> Frame:
        name = request_name(req)
        if name is None:
            return _nak(req, mav.MAV_FTP_ERR_INVALIDDATASIZE)
        try:
            reader = self.tree.reader(name)
            if reader is None:
                return _nak(req, mav.MAV_FTP_ERR_FILENOTFOUND)
            data = reader(CRC_READ_BYTES)
        except param_pck.QueryError:
            return _nak(req, mav.MAV_FTP_ERR_FAILERRNO, errno.EINVAL)
        # ArduPilot's crc_crc32: the reflected CRC-32 table from a zero seed, no final
        # inversion; zlib's own two inversions cancel with these.
        crc = zlib.crc32(data, 0xFFFFFFFF) ^ 0xFFFFFFFF
        return _reply(req, mav.MAV_FTP_OPCODE_ACK, struct.pack("<I", crc))

    def _burst(self, s: _Session, req: Frame) -> list[Frame]:
        """Reads of ``size`` bytes (0: 239) from ``offset`` on, each its own reply with the
        next seq, until one comes short (burst_complete) and then an EOF NAK."""
        if req.size > DATA_LEN:
            return [_nak(req, mav.MAV_FTP_ERR_INVALIDDATASIZE)]
        if s.reader is None:
            return [_nak(req, mav.MAV_FTP_ERR_INVALIDSESSION)]
        step = req.size or DATA_LEN
        out: list[Frame] = []
        offset, complete = req.offset, 0
        for i in range(BURST_MAX_FRAMES):
            nxt = replace(req, seq=req.seq + i)
            try:
                chunk = _read(s, offset, step)
            except param_pck.QueryError:
                return out + [_nak(nxt, mav.MAV_FTP_ERR_FAILERRNO, errno.EINVAL, offset)]
            if not chunk:
                return out + [_nak(nxt, mav.MAV_FTP_ERR_EOF, offset=offset, burst=complete)]
            complete = int(len(chunk) < step or i == BURST_MAX_FRAMES - 1)
            out.append(_reply(nxt, mav.MAV_FTP_OPCODE_ACK, chunk, req.offset + i * step,
                              complete))
            offset += len(chunk)
        return out


def _read(s: _Session, offset: int, count: int) -> bytes:
    """``count`` bytes from ``offset`` of the session's file. The first read's size fixes
    how param.pck is padded (ArduPilot takes one read size per open file)."""
    if count <= 0:
        return b""
    if s.data is None:
        assert s.reader is not None
        s.data = s.reader(count)
    return s.data[offset:offset + count]


def _reply(req: Frame, opcode: int, data: bytes = b"", offset: int = 0,
           burst: int = 0) -> Frame:
    return Frame((req.seq + 1) & 0xFFFF, req.session, opcode, len(data), req.opcode, burst,
                 offset, data)


def _nak(req: Frame, error: int, err_no: int | None = None, offset: int = 0,
         burst: int = 0) -> Frame:
    """A NAK; FailErrno carries the errno in its second byte."""
    data = bytes([error]) if err_no is None else bytes([error, err_no])
    return _reply(req, mav.MAV_FTP_OPCODE_NAK, data, offset, burst)


def _no_sessions(f: Frame) -> bool:
    return (f.opcode == mav.MAV_FTP_OPCODE_NAK and f.size >= 1
            and f.data[0] == mav.MAV_FTP_ERR_NOSESSIONSAVAILABLE)
