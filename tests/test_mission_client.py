"""The ground-station side of the mission protocol (swarm.run.mission_client): hand-made
message sequences as the MAVLink mission microservice spells them, timeouts by the
spec's defaults (1.5 s, 5 retries), and the same machine over a real UDP socket."""
from __future__ import annotations

import socket
import threading

import pytest
from pymavlink.dialects.v20 import common as mav

from messages import mission as mm
from messages.mission import MissionItem
from swarm.run.mission_client import (
    GCS_COMPID,
    GCS_SYSID,
    MissionDownload,
    MissionLink,
    MissionUpload,
    run_in_process,
    same_mission,
    wire,
)

V = 7      # the vehicle's sysid


def _items(n=3):
    return [MissionItem(k, mm.FRAME_GLOBAL_RELATIVE_ALT, mm.NAV_WAYPOINT, int(k == 0), 1,
                        0.0, 0.0, 0.0, 0.0, 473977420 + 1000 * k, 85455940, 100.0)
            for k in range(n)]


def _v(msg, sysid=V, compid=1):
    """As it arrives from the vehicle."""
    return wire(msg, sysid, compid)


def _req(seq, int_=True, mission_type=0):
    cls = mav.MAVLink_mission_request_int_message if int_ else mav.MAVLink_mission_request_message
    return _v(cls(GCS_SYSID, GCS_COMPID, seq, mission_type))


def _ack(result):
    return _v(mav.MAVLink_mission_ack_message(GCS_SYSID, GCS_COMPID, result, 0))


def test_upload_answers_both_requests_and_ends_on_ack():
    up = MissionUpload(V, items=_items())
    out = up.start(0.0)
    assert [m.get_type() for m in out] == ["MISSION_COUNT"] and out[0].count == 3
    assert out[0].target_system == V and out[0].target_component == 1
    sent = up.handle(_req(0), 0.01)
    assert sent[0].get_type() == "MISSION_ITEM_INT" and sent[0].seq == 0
    assert sent[0].x == 473977420
    # The deprecated float request is answered with MISSION_ITEM_INT too.
    sent = up.handle(_req(1, int_=False), 0.02)
    assert sent[0].get_type() == "MISSION_ITEM_INT" and sent[0].seq == 1
    # A re-request (our item 1 was lost) gets the item again.
    assert up.handle(_req(1), 0.03)[0].seq == 1 and up.counters["items_resent"] == 1
    assert up.handle(_req(2), 0.04)[0].seq == 2
    assert up.handle(_ack(mm.ACCEPTED), 0.05) == [] and up.ok and up.result == mm.ACCEPTED


def test_upload_ignores_other_vehicles_types_and_bad_seq():
    up = MissionUpload(V, items=_items())
    up.start(0.0)
    assert up.handle(_v(mav.MAVLink_mission_request_int_message(GCS_SYSID, GCS_COMPID, 0, 0),
                        sysid=V + 1), 0.0) == []
    assert up.handle(_req(0, mission_type=mm.MISSION_TYPE_FENCE), 0.0) == []
    assert up.handle(_v(mav.MAVLink_mission_request_int_message(GCS_SYSID - 1, 0, 0, 0)), 0.0) == []
    assert up.handle(_req(3), 0.0) == [] and up.counters["bad_requests"] == 1
    assert not up.done


def test_upload_refused_names_the_result():
    up = MissionUpload(V, items=_items())
    up.start(0.0)
    up.handle(_req(0), 0.0)
    up.handle(_ack(mm.UNSUPPORTED_FRAME), 0.1)
    assert up.done and not up.ok and up.result == mm.UNSUPPORTED_FRAME
    assert "MAV_MISSION_UNSUPPORTED_FRAME" in up.error


def test_upload_retries_every_1500_ms_five_times_then_fails():
    up = MissionUpload(V, items=_items())
    up.start(0.0)
    assert up.poll(1.49) == []
    resent = [t for t in (1.5, 3.0, 4.5, 6.0, 7.5) if up.poll(t)]
    assert resent == [1.5, 3.0, 4.5, 6.0, 7.5] and up.counters["retries"] == 5
    assert up.poll(8.9) == [] and not up.done
    assert up.poll(9.0) == [] and up.done and "5 retries of MISSION_COUNT" in up.error


def test_upload_retry_count_restarts_on_progress():
    up = MissionUpload(V, items=_items(2))
    up.start(0.0)
    up.poll(1.5)
    up.poll(3.0)                       # two retries of COUNT, then the vehicle answers
    up.handle(_req(0), 3.1)
    # The item waits a full timeout from when it went out, and has five retries of its own.
    assert up.poll(4.5) == []
    assert [m.get_type() for m in up.poll(4.6)] == ["MISSION_ITEM_INT"]
    for t in (6.1, 7.6, 9.1, 10.6):
        assert up.poll(t)
    assert not up.done
    up.poll(12.1)
    assert up.done and "MISSION_ITEM_INT" in up.error


def test_ack_before_every_item_is_a_failure():
    up = MissionUpload(V, items=_items())
    up.start(0.0)
    up.handle(_req(0), 0.0)
    up.handle(_ack(mm.ACCEPTED), 0.1)
    assert up.done and not up.ok and "1 of its 3 items" in up.error


def _item_msg(item):
    return _v(item.to_msg(GCS_SYSID, GCS_COMPID))


def test_download_requests_each_item_and_acks():
    items = _items(2)
    dl = MissionDownload(V)
    assert [m.get_type() for m in dl.start(0.0)] == ["MISSION_REQUEST_LIST"]
    out = dl.handle(_v(mav.MAVLink_mission_count_message(GCS_SYSID, GCS_COMPID, 2, 0)), 0.0)
    assert out[0].get_type() == "MISSION_REQUEST_INT" and out[0].seq == 0
    # An item out of order is not taken; the request for 0 stands (and is resent).
    assert dl.handle(_item_msg(items[1]), 0.0) == [] and dl.counters["items_out_of_order"] == 1
    assert dl.poll(1.5)[0].seq == 0
    assert dl.handle(_item_msg(items[0]), 1.6)[0].seq == 1
    out = dl.handle(_item_msg(items[1]), 1.7)
    assert out[0].get_type() == "MISSION_ACK" and out[0].type == mm.ACCEPTED
    assert dl.ok and dl.items == items


def test_download_of_an_empty_mission_and_an_error():
    dl = MissionDownload(V)
    dl.start(0.0)
    out = dl.handle(_v(mav.MAVLink_mission_count_message(GCS_SYSID, GCS_COMPID, 0, 0)), 0.0)
    assert out[0].get_type() == "MISSION_ACK" and dl.ok and dl.items == []
    dl = MissionDownload(V)
    dl.start(0.0)
    dl.handle(_ack(mm.DENIED), 0.0)
    assert dl.done and "MAV_MISSION_DENIED" in dl.error


def test_same_mission():
    sent = _items(3)
    got = list(sent)
    assert same_mission(sent, got, home_first=False) is None
    # ArduPilot fills its own home into item 0.
    home = MissionItem(0, 0, 16, 0, 1, 0, 0, 0, 0, 1, 2, 3.0)
    assert same_mission(sent, [home] + got[1:], home_first=True) is None
    assert "item 0 differs" in same_mission(sent, [home] + got[1:], home_first=False)
    # GLOBAL_RELATIVE_ALT_INT means GLOBAL_RELATIVE_ALT; 100.1 is the float32 100.09999847.
    same = MissionItem(1, mm.FRAME_GLOBAL_RELATIVE_ALT_INT, 16, 0, 1, 0, 0, 0, 0,
                       sent[1].x, sent[1].y, 100.0)
    assert same_mission(sent, [got[0], same, got[2]], False) is None
    moved = MissionItem(2, 3, 16, 0, 1, 0, 0, 0, 0, sent[2].x + 1, sent[2].y, 100.0)
    assert "item 2 differs" in same_mission(sent, got[:2] + [moved], False)
    assert "holds 2 items, 3 were sent" in same_mission(sent, got[:2], False)


class SpecVehicle:
    """The vehicle side as the mission protocol spells it, enough to talk to: asks for
    each item with MISSION_REQUEST_INT, acks ACCEPTED; serves a download. ``drop`` loses
    the first answer to each of those seqs once (a lossy link)."""

    def __init__(self, sysid=V, drop=()):
        self.sysid, self.items, self.expect, self.drop = sysid, [], None, set(drop)

    def handle(self, msg, now_s):
        t = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if t == "MISSION_COUNT":
            self.expect, self.items = msg.count, []
            return [mav.MAVLink_mission_request_int_message(*src, 0, 0)]
        if t == "MISSION_ITEM_INT" and self.expect is not None:
            if msg.seq in self.drop:
                self.drop.discard(msg.seq)
                return []
            if msg.seq == len(self.items):
                self.items.append(MissionItem.from_msg(msg))
            if len(self.items) == self.expect:
                self.expect = None
                return [mav.MAVLink_mission_ack_message(*src, mm.ACCEPTED, 0)]
            return [mav.MAVLink_mission_request_int_message(*src, len(self.items), 0)]
        if t == "MISSION_REQUEST_LIST":
            return [mav.MAVLink_mission_count_message(*src, len(self.items), 0)]
        if t == "MISSION_REQUEST_INT":
            return [self.items[msg.seq].to_msg(*src)]
        return []


def test_in_process_upload_and_check_back_through_a_lossy_vehicle():
    vehicle = SpecVehicle(drop={1})
    up = MissionUpload(V, items=_items(4))
    run_in_process(up, vehicle)
    assert up.ok and up.counters["retries"] == 1      # the lost item 1, resent after 1.5 s
    dl = MissionDownload(V)
    run_in_process(dl, vehicle)
    assert dl.ok and same_mission(_items(4), dl.items, home_first=False) is None


def _free_udp():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.timeout(30)
def test_mission_link_over_udp():
    """A vehicle on its own UDP socket streaming HEARTBEATs to the GCS port, as
    formation-sitl's GCS link does; the upload, check-back and mode command over it."""
    gcs_port = _free_udp()
    link = MissionLink(gcs_port)
    stop = threading.Event()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.05)
    me = mav.MAVLink(None, V, 1)
    parser = mav.MAVLink(None)
    vehicle = SpecVehicle()

    def serve():
        while not stop.is_set():
            sock.sendto(mav.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3).pack(me),
                        ("127.0.0.1", gcs_port))
            try:
                data, addr = sock.recvfrom(4096)
            except socket.timeout:
                continue
            for m in parser.parse_buffer(data) or []:
                replies = vehicle.handle(m, 0.0)
                if m.get_type() == "COMMAND_LONG":
                    replies = [mav.MAVLink_command_ack_message(m.command, mav.MAV_RESULT_ACCEPTED)]
                for r in replies:
                    sock.sendto(r.pack(me), addr)

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    try:
        link.wait_heartbeat(V, 10.0)
        up = MissionUpload(V, items=_items(5))
        link.run(up, limit_s=10.0)
        assert up.ok, up.error
        dl = MissionDownload(V)
        link.run(dl, limit_s=10.0)
        assert dl.ok and same_mission(_items(5), dl.items, home_first=False) is None
        cmd = mav.MAVLink_command_long_message(V, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 10, 0,
                                               0, 0, 0, 0)
        assert link.command(V, cmd, timeout_s=2.0) == mav.MAV_RESULT_ACCEPTED
    finally:
        stop.set()
        th.join(5)
        sock.close()
        link.close()
