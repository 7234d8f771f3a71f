"""MAVLink FTP on the ardupilot personality: hand-made FILE_TRANSFER_PROTOCOL frames over
real loopback UDP (pymavlink), and the packed parameter file checked byte by byte.

Every request payload is built here with struct from the protocol's layout (seq u16,
session, opcode, size, req_opcode, burst_complete, a pad byte, offset u32, 239 data
bytes), never with sitl.ftp's own packer; the parameter file is decoded with MAVProxy's
decoder (MAVProxy.modules.lib.param_ftp) and compared with the PARAM_VALUEs the same
vehicle sends. Opcode and error numbers are the MAVLink enums MAV_FTP_OPCODE_* and
MAV_FTP_ERR_*."""
from __future__ import annotations

import queue
import socket
import struct
import zlib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mav
from sitl_support import Client, ThreadedVehicles, one_vehicle, param_values

from sitl import param_pck

SYSID = 3
ACK, NAK = mav.MAV_FTP_OPCODE_ACK, mav.MAV_FTP_OPCODE_NAK
LIST, OPEN, READ, BURST = (mav.MAV_FTP_OPCODE_LISTDIRECTORY, mav.MAV_FTP_OPCODE_OPENFILERO,
                           mav.MAV_FTP_OPCODE_READFILE, mav.MAV_FTP_OPCODE_BURSTREADFILE)
PARAMS = b"@PARAM/param.pck"


# -- the packed parameter file, by hand --------------------------------------------------

def _f(x: float) -> bytes:
    return struct.pack("<f", x)


def test_param_pck_shares_name_prefixes_and_sends_a_default_only_where_it_differs():
    rows = [("AB_C", 1.0, 1.0), ("AB_D", 2.0, 3.0)]
    # header: magic, 2 in this file, 2 in all; entry: type 4 | flags << 4, then the
    # shared-prefix length | (rest length - 1) << 4, the rest, the value(s).
    plain = (b"\x1b\x67\x02\x00\x02\x00"
             + b"\x04\x30AB_C" + _f(1.0)
             + b"\x04\x03D" + _f(2.0))
    assert param_pck.pack(rows, 239) == plain
    with_defaults = (b"\x1c\x67\x02\x00\x02\x00"
                     + b"\x04\x30AB_C" + _f(1.0)                # equal to its default
                     + b"\x14\x03D" + _f(2.0) + _f(3.0))
    assert param_pck.pack(rows, 239, with_defaults=True) == with_defaults
    # start / count pick a slice; the first entry shares nothing; total stays 2
    assert param_pck.pack(rows, 239, start=1) == b"\x1b\x67\x01\x00\x02\x00\x04\x30AB_D" + _f(2.0)


def test_param_pck_pads_so_no_value_straddles_a_read_block():
    rows = [("AB_C", 1.0, 1.0), ("AB_D", 2.0, 2.0)]
    # Read in 14-byte blocks: unpadded, AB_C's value would sit at bytes 12..15 across
    # the boundary at 14, so two zero bytes go first and it sits at 14..17.
    data = param_pck.pack(rows, 14)
    assert data == (b"\x1b\x67\x02\x00\x02\x00" + b"\x00\x00" + b"\x04\x30AB_C" + _f(1.0)
                    + b"\x04\x03D" + _f(2.0))
    assert data[14:18] == _f(1.0)
    from MAVProxy.modules.lib.param_ftp import ftp_param_decode
    assert [(n, v) for n, v, _ in ftp_param_decode(data).params] == [(b"AB_C", 1.0), (b"AB_D", 2.0)]


@pytest.mark.parametrize("query, expected", [
    ("", (0, 0, False)), ("withdefaults=1", (0, 0, True)),
    ("start=2&count=3", (2, 3, False)), ("foo=1&withdefaults=0", (0, 0, False))])
def test_param_pck_query(query, expected):
    assert param_pck.parse_query(query) == expected


@pytest.mark.parametrize("query", ["start=65535", "count=70000", "withdefaults=2", "start=x"])
def test_param_pck_query_refused(query):
    with pytest.raises(param_pck.QueryError):
        param_pck.parse_query(query)


# -- over UDP ----------------------------------------------------------------------------

class FtpClient:
    """Hand-made FTP frames from a pymavlink Client on the vehicle's GCS link."""

    def __init__(self, client: Client):
        self.c = client

    def send(self, seq: int, session: int, opcode: int, data: bytes = b"", size: int | None = None,
             offset: int = 0) -> None:
        size = len(data) if size is None else size
        payload = struct.pack("<HBBBBBBI", seq, session, opcode, size, 0, 0, 0, offset)
        payload += data.ljust(239, b"\0")
        self.c.send(mav.MAVLink_file_transfer_protocol_message(0, SYSID, 1, payload))

    def replies(self, seq: int, until=lambda r: True, timeout_s: float = 3.0) -> list[dict]:
        """Replies from seq + 1 on, until ``until(reply)`` holds for one."""
        got: list[dict] = []

        def done(m) -> bool:
            r = _decode(m)
            if r["seq"] < (seq + 1) & 0xFFFF:
                return False
            got.append(r)
            return until(r)

        self.c.wait("FILE_TRANSFER_PROTOCOL", timeout_s, cond=done)
        return got

    def ask(self, seq: int, session: int, opcode: int, data: bytes = b"", **kw) -> dict:
        self.send(seq, session, opcode, data, **kw)
        got = self.replies(seq, until=lambda r: r["seq"] == (seq + 1) & 0xFFFF)
        return got[-1]


def _decode(m) -> dict:
    p = bytes(m.payload)
    seq, session, opcode, size, req, burst, _pad, offset = struct.unpack_from("<HBBBBBBI", p)
    return dict(seq=seq, session=session, opcode=opcode, size=size, req_opcode=req,
                burst_complete=burst, offset=offset, data=p[12:12 + size], target=(
                    m.target_system, m.target_component))


@pytest.fixture
def arduplane():
    comp = Client()
    gcs = Client(sysid=255, compid=mav.MAV_COMP_ID_MISSIONPLANNER)
    v = ThreadedVehicles(one_vehicle(SYSID, comp.port, gcs.port), 1.0, firmware="ardupilot")
    gcs.wait("HEARTBEAT", 5.0)                # learns the vehicle's GCS-link address
    comp.wait("HEARTBEAT", 5.0)
    yield v, FtpClient(gcs), comp
    v.stop()
    comp.close()
    gcs.close()


def _read_all(ftp: FtpClient, session: int, seq: int, block: int) -> tuple[bytes, int]:
    """ReadFile in ``block``-byte requests until the EOF NAK; (the bytes, next seq)."""
    data = b""
    while True:
        r = ftp.ask(seq, session, READ, size=block, offset=len(data))
        seq += 1
        if r["opcode"] == NAK:
            assert r["data"] == bytes([mav.MAV_FTP_ERR_EOF])
            return data, seq
        assert r["opcode"] == ACK and r["offset"] == len(data) and 0 < r["size"] <= block
        data += r["data"]


def test_list_then_read_gives_the_vehicles_own_parameters(arduplane):
    from MAVProxy.modules.lib.param_ftp import ftp_param_decode
    v, ftp, comp = arduplane
    n = len(v.endpoints[0].params)
    root = ftp.ask(0, 1, LIST, b"/")
    assert root["opcode"] == ACK and root["req_opcode"] == LIST and root["session"] == 1
    assert root["target"] == (255, mav.MAV_COMP_ID_MISSIONPLANNER)      # to the asker
    assert root["data"].split(b"\0")[:-1] == [b"D@PARAM"]
    assert ftp.ask(1, 1, LIST, b"/", offset=1)["data"] == bytes([mav.MAV_FTP_ERR_EOF])
    d = ftp.ask(2, 1, LIST, b"@PARAM/")
    assert d["data"] == f"Fparam.pck\t{12 * n}\0".encode()    # ArduPilot's 12 B/param estimate
    assert ftp.ask(3, 1, LIST, b"/etc")["data"] == bytes([mav.MAV_FTP_ERR_FILENOTFOUND])

    opened = ftp.ask(4, 1, OPEN, PARAMS)
    assert opened["opcode"] == ACK and struct.unpack("<I", opened["data"]) == (12 * n,)
    data, seq = _read_all(ftp, 1, 5, 239)
    assert struct.unpack_from("<HHH", data) == (0x671B, n, n)
    pdata = ftp_param_decode(data)
    by_ftp = {name.decode(): value for name, value, _ in pdata.params}
    assert by_ftp == param_values(comp, SYSID, n)                # float32 both ways: exact
    assert ftp.ask(seq, 1, mav.MAV_FTP_OPCODE_TERMINATESESSION)["opcode"] == ACK


def test_burst_read_is_the_same_file_as_read_file_and_ends_with_eof(arduplane):
    v, ftp, _ = arduplane
    assert ftp.ask(0, 7, OPEN, PARAMS)["opcode"] == ACK
    by_read, _ = _read_all(ftp, 7, 1, 100)
    assert ftp.ask(40, 8, OPEN, PARAMS)["opcode"] == ACK
    ftp.send(41, 8, BURST, size=100)
    frames = ftp.replies(41, until=lambda r: r["opcode"] == NAK)
    acks, eof = frames[:-1], frames[-1]
    assert [r["seq"] for r in frames] == list(range(42, 42 + len(frames)))
    assert [r["offset"] for r in acks] == [100 * i for i in range(len(acks))]
    assert all(r["size"] == 100 and not r["burst_complete"] for r in acks[:-1])
    assert acks[-1]["burst_complete"] == 1 and acks[-1]["size"] < 100
    assert eof["data"] == bytes([mav.MAV_FTP_ERR_EOF]) and eof["offset"] == len(by_read)
    assert b"".join(r["data"] for r in acks) == by_read
    # packed for 100-byte reads, padded elsewhere than for 239, the same table
    from MAVProxy.modules.lib.param_ftp import ftp_param_decode
    assert ftp.ask(60, 9, OPEN, PARAMS)["opcode"] == ACK
    by_239, _ = _read_all(ftp, 9, 61, 239)
    assert ftp_param_decode(by_read).params == ftp_param_decode(by_239).params
    assert len(ftp_param_decode(by_read).params) == len(v.endpoints[0].params)


def test_a_repeated_seq_gets_the_last_reply_again_not_a_second_open(arduplane):
    _, ftp, _ = arduplane
    first = ftp.ask(10, 2, OPEN, PARAMS)
    again = ftp.ask(10, 2, OPEN, PARAMS)                     # reply lost, say: re-sent
    assert first == again and first["opcode"] == ACK
    # a new seq really opens again, which a session holding a file refuses
    assert ftp.ask(11, 2, OPEN, PARAMS)["data"] == bytes([mav.MAV_FTP_ERR_FAIL])
    r1 = ftp.ask(12, 2, READ, size=50, offset=0)
    assert ftp.ask(12, 2, READ, size=50, offset=0) == r1 and r1["size"] == 50


def test_refusals_carry_the_protocols_nak_codes(arduplane):
    _, ftp, _ = arduplane

    def nak(seq, session, opcode, data=b"", **kw) -> bytes:
        r = ftp.ask(seq, session, opcode, data, **kw)
        assert r["opcode"] == NAK and r["req_opcode"] == opcode, r
        return r["data"]

    E = mav
    assert nak(0, 1, OPEN, b"@PARAM/nothing.here") == bytes([E.MAV_FTP_ERR_FILENOTFOUND])
    assert nak(1, 1, READ, size=10) == bytes([E.MAV_FTP_ERR_INVALIDSESSION])   # nothing open
    assert nak(2, 1, BURST) == bytes([E.MAV_FTP_ERR_INVALIDSESSION])
    assert nak(3, 1, OPEN, PARAMS, size=3) == bytes([E.MAV_FTP_ERR_INVALIDDATASIZE])
    assert nak(4, 1, READ, size=240) == bytes([E.MAV_FTP_ERR_INVALIDDATASIZE])
    assert nak(5, 1, 99) == bytes([E.MAV_FTP_ERR_UNKNOWNCOMMAND])
    assert nak(6, 1, E.MAV_FTP_OPCODE_CREATEDIRECTORY, b"@PARAM") == \
        bytes([E.MAV_FTP_ERR_FILEEXISTS])
    for seq, op, name in [(7, E.MAV_FTP_OPCODE_REMOVEFILE, PARAMS),
                          (8, E.MAV_FTP_OPCODE_CREATEFILE, b"/tmp/x"),
                          (9, E.MAV_FTP_OPCODE_OPENFILEWO, PARAMS)]:
        assert nak(seq, 1, op, name) == bytes([E.MAV_FTP_ERR_FILEPROTECTED])   # read-only
    # ArduPilot's parser refuses start >= 65535: FailErrno with EINVAL (22) after it
    assert nak(10, 1, OPEN, PARAMS + b"?start=70000") == bytes([E.MAV_FTP_ERR_FAILERRNO, 22])
    # five sessions at once, ArduPilot's number; a sixth waits until they're reset
    assert ftp.ask(19, 0, E.MAV_FTP_OPCODE_RESETSESSION)["opcode"] == ACK
    for s in range(5):
        assert ftp.ask(20 + s, 10 + s, OPEN, PARAMS)["opcode"] == ACK
    assert nak(30, 99, OPEN, PARAMS) == bytes([E.MAV_FTP_ERR_NOSESSIONSAVAILABLE])
    assert ftp.ask(31, 0, E.MAV_FTP_OPCODE_RESETSESSION)["opcode"] == ACK
    assert ftp.ask(32, 99, OPEN, PARAMS)["opcode"] == ACK


def test_crc32_is_ardupilots_over_the_file_as_it_reads_it(arduplane):
    _, ftp, _ = arduplane
    # ArduPilot's crc32() reads 64 bytes at a time, which fixes param.pck's padding; the
    # CRC is the reflected table from seed 0, no final inversion (MAVProxy's crclocal).
    assert ftp.ask(0, 4, OPEN, PARAMS)["opcode"] == ACK
    data, _ = _read_all(ftp, 4, 1, 64)
    r = ftp.ask(100, 5, mav.MAV_FTP_OPCODE_CALCFILECRC, PARAMS)
    assert r["opcode"] == ACK and r["size"] == 4
    assert struct.unpack("<I", r["data"])[0] == zlib.crc32(data, 0xFFFFFFFF) ^ 0xFFFFFFFF


def test_ftp_is_advertised_and_served_on_ardupilot_only():
    for firmware, served in (("ardupilot", True), ("px4", False)):
        comp, gcs = Client(), Client(sysid=255, compid=mav.MAV_COMP_ID_MISSIONPLANNER)
        v = ThreadedVehicles(one_vehicle(SYSID, comp.port, gcs.port), 1.0, firmware=firmware)
        try:
            gcs.wait("HEARTBEAT", 5.0)
            gcs.send(mav.MAVLink_command_long_message(
                SYSID, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                0, 0, 0, 0, 0, 0))
            caps = gcs.wait("AUTOPILOT_VERSION").capabilities
            assert bool(caps & mav.MAV_PROTOCOL_CAPABILITY_FTP) == served
            # An FTP request, then a command: handled in order, so the ACK of the command
            # comes after any FTP reply there is.
            seen: list = []
            FtpClient(gcs).send(0, 1, LIST, b"/")
            gcs.send(mav.MAVLink_command_long_message(
                SYSID, 1, mav.MAV_CMD_GET_MESSAGE_INTERVAL, 0, 0, 0, 0, 0, 0, 0, 0))
            gcs.wait("COMMAND_ACK", 5.0, collect=seen,
                     cond=lambda m: m.command == mav.MAV_CMD_GET_MESSAGE_INTERVAL)
            assert any(m.get_type() == "FILE_TRANSFER_PROTOCOL" for m in seen) == served
        finally:
            v.stop()
            comp.close()
            gcs.close()


_NAMES = st.sampled_from([PARAMS, b"/", b"@PARAM", PARAMS + b"?withdefaults=1",
                          PARAMS + b"?start=1&count=1", PARAMS + b"?start=2", b"x"])
_REQUEST = st.builds(
    lambda seq, session, op, size, offset, name: struct.pack(
        "<HBBBBBBI", seq, session, op, len(name) if size is None else size, 0, 0, 0,
        offset) + name,
    st.integers(0, 5), st.integers(0, 6), st.integers(0, 17) | st.integers(0, 255),
    st.none() | st.integers(0, 255), st.integers(0, 40) | st.integers(0, 2**32 - 1),
    _NAMES | st.binary(max_size=239))


@settings(max_examples=300, deadline=None)
@given(st.lists(_REQUEST | st.binary(max_size=260), max_size=12))
def test_any_payload_gets_a_reply_within_the_protocol_or_none(payloads):
    from sitl import ftp
    rows = [("AB_C", 1.0, 1.0), ("AB_D", 2.0, 3.0)]
    server = ftp.Server(ftp.ParamTree(lambda: rows))
    for i, p in enumerate(payloads):
        req = ftp.parse(p)
        for r in server.handle(("gcs", 255, 190), req, 0.5 * i):
            # ArduPilot's re-send matches the seq alone: a new request with the last
            # one's seq gets the last reply
            assert r.opcode in (ACK, NAK)
            assert r.req_opcode == req.opcode or r.seq == (req.seq + 1) & 0xFFFF
            assert r.session == req.session and r.size == len(r.data) <= 239
            assert len(ftp.pack(r)) == 251


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.timeout(60)
def test_mavsdk_lists_and_downloads_the_parameter_file(tmp_path):
    """MAVSDK's own FTP client (native, ComponentType ground station) on the GCS link:
    the listing, and param.pck downloaded with ReadFile and with burst reads, each the
    vehicle's own table."""
    from MAVProxy.modules.lib.param_ftp import ftp_param_decode
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.ftp import FilesystemEntry, Ftp, FtpResult

    port, comp = _free_udp_port(), Client()
    v = ThreadedVehicles(one_vehicle(SYSID, comp.port, port), 1.0, firmware="ardupilot")
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        comp.wait("HEARTBEAT", 5.0)
        n = len(v.endpoints[0].params)
        truth = param_values(comp, SYSID, n)
        assert int(sdk.add_any_connection(f"udpin://127.0.0.1:{port}")) == 0
        system = sdk.first_autopilot(10.0)
        assert system is not None, "MAVSDK did not discover the vehicle"
        ftp = Ftp(system)
        [root] = ftp.list_directory("/").entries
        assert (root.name, root.entry_type) == ("@PARAM", FilesystemEntry.EntryType.DIRECTORY)
        [pck] = ftp.list_directory("@PARAM").entries
        assert (pck.name, pck.entry_type, pck.size_bytes) == (
            "param.pck", FilesystemEntry.EntryType.FILE, 12 * n)
        for burst in (False, True):
            into = tmp_path / ("burst" if burst else "read")
            into.mkdir()
            results: queue.Queue = queue.Queue()
            ftp.download_async("@PARAM/param.pck", str(into), burst,
                               lambda r, _data, _ud: results.put(r))
            while (r := results.get(timeout=15.0)) == FtpResult.NEXT:
                pass
            assert r == FtpResult.SUCCESS
            pdata = ftp_param_decode((into / "param.pck").read_bytes())
            assert {name.decode(): value for name, value, _ in pdata.params} == truth
    finally:
        sdk.destroy()
        v.stop()
        comp.close()


def test_session_slots_are_taken_over_after_3_s_quiet_and_closed_after_20_s():
    """ArduPilot's timers, on the server itself with the clock given: five sessions
    busy refuse a sixth; 3 s after their last reply the sixth takes the oldest slot; a
    session quiet for 20 s is closed (its next read finds nothing open)."""
    from sitl import ftp
    server = ftp.Server(ftp.ParamTree(lambda: [("AB_C", 1.0, 1.0)]))
    peer = ("gcs", 255, 190)

    def req(seq, session, opcode, name=b"", size=None):
        return ftp.Frame(seq, session, opcode, len(name) if size is None else size, 0, 0, 0,
                         name.ljust(239, b"\0"))

    for s in range(5):
        assert server.handle(peer, req(s, s, OPEN, PARAMS), 10.0 + s * 0.1)[0].opcode == ACK
    busy = server.handle(peer, req(10, 9, OPEN, PARAMS), 12.0)[0]
    assert busy.data == bytes([mav.MAV_FTP_ERR_NOSESSIONSAVAILABLE])
    # session 0 replied last at 10.0 s: free from 13.0 s on, the others not yet
    assert server.handle(peer, req(11, 9, OPEN, PARAMS), 13.05)[0].opcode == ACK
    assert server.handle(peer, req(12, 8, OPEN, PARAMS), 13.05)[0].data == \
        bytes([mav.MAV_FTP_ERR_NOSESSIONSAVAILABLE])
    # session 1 (last reply 10.1 s) read at 30.0 s: still open; at 50.2 s, 20.2 s quiet
    assert server.handle(peer, req(20, 1, READ, size=4), 30.0)[0].opcode == ACK
    assert server.handle(peer, req(21, 1, READ, size=4), 50.2)[0].data == \
        bytes([mav.MAV_FTP_ERR_INVALIDSESSION])
