"""Whatever arrives on a vehicle's socket, it keeps flying, streaming and answering, and
never sends a NaN: each bad datagram is dropped or refused and counted."""
from __future__ import annotations

import collections
import math
import random

import pytest
from pymavlink.dialects.v20 import common as mav
from sitl_support import all_finite

SYSID = 2
T = (SYSID, 1)
NAN, INF = math.nan, math.inf


def _frame(client, msg) -> bytes:
    buf = msg.pack(client.mav)
    client.mav.seq = (client.mav.seq + 1) & 0xFF
    return buf


def test_garbage_of_every_kind_is_counted_and_survived(vehicles):
    v, comp, _ = vehicles(sysid=SYSID)
    ep = v.endpoints[0]
    rng = random.Random(1234)
    good = _frame(comp, mav.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
    corrupt = bytearray(good)
    corrupt[-1] ^= 0xFF                                         # bad CRC

    junk = []
    junk += [bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
             for _ in range(300)]                               # random bytes
    junk += [good[:k] for k in range(1, len(good))]            # every truncation
    junk += [bytes(corrupt)] * 20
    junk += [b"\xfd" + bytes(8000)]                             # oversized, starts like MAVLink
    junk += [bytes(60000)]
    junk += [b""]
    junk += [good * 7]                                          # several frames, fine
    junk += [_frame(comp, mav.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))[:-3] + good]
    v1 = mav.MAVLink(None, 9, 9)
    v1.protocol_marker = 254                                    # a MAVLink 1 frame
    junk += [mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(v1, force_mavlink1=True)]
    for a in ([NAN, 0, 0], [0, INF, 0], [0, 0, -INF], [1e30, 0, 0], [3e38, -3e38, 0]):
        junk.append(_frame(comp, mav.MAVLink_set_position_target_local_ned_message(
            0, *T, 1, 3135, 0, 0, 0, 0, 0, 0, *a, 0, 0)))
    bad_cmds = [(400, NAN, 0), (400, INF, 21196), (176, NAN, 6, 0), (176, 1, INF, 0),
                (511, 30, NAN), (511, INF, 1000), (511, 30, -5), (511, 30, 1e30),
                (512, NAN), (512, -1), (512, 1e20), (510, NAN)]
    for c, *p in bad_cmds:
        p += [0.0] * (7 - len(p))
        junk.append(_frame(comp, mav.MAVLink_command_long_message(*T, c, 0, *p)))
    for value in (NAN, INF, -INF, 1e38):
        junk.append(_frame(comp, mav.MAVLink_param_set_message(*T, b"BANK_MAX_DEG", value, 9)))
    junk.append(_frame(comp, mav.MAVLink_param_set_message(*T, b"\xff\xfe" * 8, 1.0, 9)))
    junk.append(_frame(comp, mav.MAVLink_param_request_read_message(*T, b"", 30000)))
    junk.append(_frame(comp, mav.MAVLink_param_request_read_message(*T, b"", -2)))
    for tgt in ((SYSID + 1, 1), (SYSID, 42), (255, 0)):
        junk.append(_frame(comp, mav.MAVLink_command_long_message(*tgt, 400, 0, 0, 21196,
                                                                  0, 0, 0, 0, 0)))
    junk.append(_frame(comp, mav.MAVLink_set_mode_message(SYSID, 1, 0xFFFFFFFF)))
    junk.append(_frame(comp, mav.MAVLink_timesync_message(0, -1)))

    # In batches, each closed by a command whose ACK proves the batch was read: the
    # kernel's socket buffer can't drop any of it, so the counts below are exact.
    for k in range(0, len(junk), 40):
        for d in junk[k:k + 40]:
            comp.send_raw(d)
        assert comp.command(31996, target=T, timeout_s=5.0).result == \
            mav.MAV_RESULT_UNSUPPORTED
    c = collections.Counter(ep.counters)
    # Then a flood of valid frames, faster than anyone should send: the host drains
    # what the kernel keeps and still answers (with a retry, as MAVSDK would).
    flood = _frame(comp, mav.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
    for _ in range(5000):
        comp.send_raw(flood)
    for attempt in range(3):
        try:
            assert comp.command(31995, target=T, timeout_s=1.0).result == \
                mav.MAV_RESULT_UNSUPPORTED
            break
        except AssertionError:
            if attempt == 2:
                raise
    # ... still streaming at its rate, still flying level at 100 m, all finite.
    msgs = comp.collect_for(1.0)
    att = [m for m in msgs if m.get_type() == "ATTITUDE"]
    span_s = (att[-1].time_boot_ms - att[0].time_boot_ms) / 1000
    assert len(att) / span_s == pytest.approx(100.0, rel=0.2)
    assert all(all_finite(m) for m in msgs)
    lpn = [m for m in msgs if m.get_type() == "LOCAL_POSITION_NED"][-1]
    assert lpn.z == pytest.approx(-100.0, abs=5.0) and math.hypot(lpn.vx, lpn.vy) > 12.0
    hb = [m for m in msgs if m.get_type() == "HEARTBEAT"]
    assert all(m.base_mode & 128 for m in hb)                 # nothing disarmed it
    assert comp.command(176, 1, 6, target=T).result == mav.MAV_RESULT_TEMPORARILY_REJECTED

    assert ep.counters["handler_errors"] == 0 and ep.counters["rx_datagrams"] > c["rx_datagrams"]
    assert c["handler_errors"] == 0 and c["tx_pack_errors"] == 0
    assert c["rx_bad"] >= 20                                  # CRC and junk frames
    assert c["rx_truncated"] >= 10
    assert c["rx_oversized"] == 2
    assert c["setpoints_refused"] == 5 and c["setpoints_accepted"] == 0
    assert c["rx_wrong_target"] == 3
    assert c["params_refused"] == 5
    bank = v.host.fleet.autopilot[0].bank_max_deg
    assert math.isfinite(bank) and 0 < bank < 80
    # Every bad command was answered, and none accepted.
    results = {k: n for k, n in c.items() if k.startswith("cmd_")}
    assert all(k.endswith("_result_2") or k.endswith("_result_3") or k.endswith("_result_1")
               for k in results), results
    assert c["rx_datagrams"] >= len(junk)
