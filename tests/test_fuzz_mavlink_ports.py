"""Datagram fuzz of both MAVLink ports: the vehicle's (formation-sitl's endpoint, hosted in
a thread so its counters are readable) and the companion's (formation-companion as a
process, flown by a fake autopilot). A seeded corpus (tests/fuzz_support.py) of random
bytes, well-formed frames of every message id with random payloads (from strangers and
from the ids the receiver trusts), bit flips, truncations, extensions, unknown ids,
signed-flag and MAVLink 1 frames, oversized datagrams, hostile commands and setpoints,
frames for someone else, then a flood. Afterwards each process still works, nothing it
sent during the fuzz held a NaN or an Inf, and its counters show the drops.

The existing tests/test_sitl_badinput.py throws a fixed list at the vehicle; this adds
the randomised corpus, every message id and the trusted-source payloads on both sides.
"""
from __future__ import annotations

import collections
import math
import random
import time

import pytest
from companion_support import swarm_id, wait_for, write_scenario
from fuzz_support import (
    INVALID_KINDS,
    Receiver,
    corpus,
)
from pymavlink.dialects.v20 import common as mav
from sitl_support import all_finite

from messages.bus import decode_state

BARRIER_CMD = 31990          # an unsupported command: its ACK proves a batch was read
SYSID = 2
T = (SYSID, 1)
DROP_COUNTERS = ("rx_bad", "rx_truncated", "rx_oversized", "rx_unknown", "rx_unsigned_refused")
SEED = 20240611


def _valid_vehicle_frames(client) -> list[bytes]:
    frames = []
    for msg in (mav.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3),
                mav.MAVLink_command_long_message(*T, 31996, 0, 0, 0, 0, 0, 0, 0, 0),
                mav.MAVLink_set_position_target_local_ned_message(
                    0, *T, 1, 0x0C3F, 0, 0, 0, 0, 0, 0, 0.5, 0.0, 0.0, 0, 0),
                mav.MAVLink_param_request_read_message(*T, b"COM_OF_LOSS_T", -1)):
        frames.append(bytes(msg.pack(client.mav)))
    return frames


@pytest.fixture
def stranger():
    """A second sender, on another port, closed after the test."""
    r = Receiver()
    r.sock.setblocking(False)
    yield r
    r.close()


def test_vehicle_port_fuzz_drops_counts_and_keeps_working(vehicles, stranger):
    v, comp, gcs = vehicles(sysid=SYSID)
    ep = v.endpoints[0]
    rng = random.Random(SEED)
    rx_comp: list = []                        # every message the vehicle sent us
    batch = corpus(rng, 1200, T, (245, 191), _valid_vehicle_frames(comp))
    before = collections.Counter(ep.counters)
    t0 = time.monotonic()
    for k in range(0, len(batch), 100):
        for i, d in enumerate(batch[k:k + 100]):
            if i % 4 == 3:
                stranger.sock.sendto(d.data, comp.peer)
            else:
                comp.send_raw(d.data)
        comp.send(mav.MAVLink_command_long_message(*T, BARRIER_CMD, 0, 0, 0, 0, 0, 0, 0, 0))
        comp.wait("COMMAND_ACK", 5.0, cond=lambda m: m.command == BARRIER_CMD, collect=rx_comp)
        stranger.drain()
    after = collections.Counter(ep.counters)
    fuzz_s = time.monotonic() - t0
    delta = after - before
    kinds = collections.Counter(d.kind for d in batch)
    invalid = sum(kinds[k] for k in INVALID_KINDS)

    # The flood: valid frames far faster than anyone should send. The host drains what
    # the kernel keeps and still answers (with retries, as MAVSDK would).
    flood = bytes(mav.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3).pack(comp.mav))
    for _ in range(5000):
        comp.send_raw(flood)
    for attempt in range(3):
        comp.send(mav.MAVLink_command_long_message(*T, mav.MAV_CMD_REQUEST_MESSAGE, 0,
                                                   mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                                   0, 0, 0, 0, 0, 0))
        try:
            ack = comp.wait("COMMAND_ACK", 1.0, collect=rx_comp,
                            cond=lambda m: m.command == mav.MAV_CMD_REQUEST_MESSAGE)
            break
        except AssertionError:
            if attempt == 2:
                raise
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    comp.wait("AUTOPILOT_VERSION", 2.0, collect=rx_comp)
    # Still streaming at its rate (100 Hz ATTITUDE on the companion link); the drops
    # are visible on the wire too, in SYS_STATUS.errors_comm.
    tail = comp.collect_for(1.0)
    rx_comp += tail
    att = [m for m in tail if m.get_type() == "ATTITUDE"]
    assert len(att) / ((att[-1].time_boot_ms - att[0].time_boot_ms) / 1000) == \
        pytest.approx(100.0, rel=0.25)
    sys_status = [m for m in tail if m.get_type() == "SYS_STATUS"]
    assert sys_status and sys_status[-1].errors_comm >= min(delta["rx_bad"], 65535) > 0
    rx_gcs = gcs.collect_for(0.2)
    assert any(m.get_type() == "HEARTBEAT" for m in rx_gcs)

    # Nothing it sent, on any link, to anyone, held a NaN or an Inf.
    everything = rx_comp + rx_gcs + stranger.drain() + stranger.msgs
    assert len(everything) > 300
    bad = [m for m in everything if not all_finite(m)]
    assert not bad, bad[:3]
    assert comp.bad == 0 and stranger.bad == 0     # and every frame it sent was well formed

    # Every datagram was read and every hostile one dropped or refused, by name.
    assert delta["rx_datagrams"] >= len(batch)
    assert delta["handler_errors"] == 0 and delta["tx_pack_errors"] == 0, dict(delta)
    assert delta["rx_oversized"] == kinds["oversized"]
    assert sum(delta[c] for c in DROP_COUNTERS) >= invalid
    assert delta["rx_wrong_target"] >= kinds["wrong_target"]
    # Only the genuine setpoint frame carried whole inside "extend"/"several" datagrams
    # may be taken; no hostile one.
    assert delta["setpoints_accepted"] <= kinds["extend"] + 5 * kinds["several"]
    assert delta["setpoints_refused"] >= kinds["hostile_setpoint"]
    assert v.host.stats.ticks > 0
    bank = v.host.fleet.autopilot[0].bank_max_deg
    assert math.isfinite(bank)
    print(f"\nvehicle fuzz: {len(batch)} datagrams in {fuzz_s:.2f} s, kinds {dict(kinds)}; "
          f"counters moved {dict(sorted(delta.items()))}; {len(everything)} frames "
          f"received, all finite")


# ----------------------------------------------------------------------- companion

def _valid_companion_frames() -> list[bytes]:
    m = mav.MAVLink(None, 1, 1)
    return [bytes(x.pack(m)) for x in (
        mav.MAVLink_heartbeat_message(1, 12, 217, 4 << 16 | 3 << 24, 4, 3),
        mav.MAVLink_local_position_ned_message(1000, 1.0, 2.0, -100.0, 15.0, 0.0, 0.0),
        mav.MAVLink_global_position_int_message(1000, 473977420, 85455940, 100000, 100000,
                                                1500, 0, 0, 0),
        mav.MAVLink_command_ack_message(511, 0, 0, 0, 1, 191))]


def test_companion_port_fuzz_drops_counts_and_keeps_commanding(flown, stranger):
    c = flown()
    c.status(lambda s: s.counters["link_up"] == 1 and s.counters["setpoints_tx"] > 10, 30.0,
             "flying")
    base = c.status(lambda s: True, 2.0, "a baseline")
    n0 = len(c.fake.setpoints)
    rng = random.Random(SEED + 1)
    # The fuzz comes from the vehicle's own address (the companion can't tell it apart
    # by address) and from a stranger's; frames claim random ids and the vehicle's own.
    batch = corpus(rng, 1200, (1, 191), (1, 1), _valid_companion_frames())
    kinds = collections.Counter(d.kind for d in batch)
    sent = 0
    states_seen = 0
    t0 = time.monotonic()
    for k in range(0, len(batch), 50):
        for i, d in enumerate(batch[k:k + 50]):
            (stranger.sock.sendto(d.data, ("127.0.0.1", c.port)) if i % 4 == 3
             else c.fake.send_raw(d.data))
            sent += 1
        c.pump()
        stranger.drain()
    # Every datagram read (the status counts them) before the flood.
    st = c.status(lambda s: s.counters["mav_datagrams"] >= base.counters["mav_datagrams"] + sent,
                  10.0, "every fuzz datagram counted")
    fuzz_s = time.monotonic() - t0
    flood = _valid_companion_frames()[0]
    other = bytes(mav.MAVLink_heartbeat_message(1, 12, 0, 0, 4, 3).pack(mav.MAVLink(None, 9, 1)))
    for i in range(5000):
        stranger.sock.sendto(flood if i % 2 else other, ("127.0.0.1", c.port))
    # Still commanding: finite setpoints on every fix, its state on the bus.
    n1 = len(c.fake.setpoints)
    # 80: a fuzzed SYSTEM_TIME with our ids is a clock step, held (no setpoints) until
    # the vehicle's next genuine one, so fewer went out during the fuzz than before.
    c.setpoints_after(n1, 80, 10.0)
    after = c.status(lambda s: s.counters["setpoints_tx"] > st.counters["setpoints_tx"] + 20
                     and s.counters["state_tx"] > st.counters["state_tx"] + 20, 10.0,
                     "commanding and publishing after the fuzz")
    # More than a hundred messages to judge, however slowly a loaded machine pumps.
    wait_for(lambda: len(c.rx.msgs) + len(stranger.msgs) > 100, 20.0,
             "a hundred messages from the companion", lambda: (c.pump(), stranger.drain()))

    sent_to_vehicle = c.rx.msgs + stranger.msgs
    assert all(all_finite(m) for m in sent_to_vehicle), \
        [m for m in sent_to_vehicle if not all_finite(m)][:3]
    sps = [m for _, m in c.fake.setpoints[n0:]]
    assert sps and all(m.type_mask == 0x0C3F and m.coordinate_frame == 1 for m in sps)
    c.watcher.drain()
    payloads = c.watcher.state_payloads.get(1, [])
    states = [decode_state(p, c.swarm, 1) for p in payloads]
    states_seen = len(states)
    assert states and all(s is not None for s in states)          # each one decodes, finite
    assert math.isfinite(after.a_total_mps2)

    d = {k: after.counters[k] - base.counters[k] for k in after.counters}
    assert d["mav_datagrams"] >= sent
    assert d["mav_bad"] >= sum(kinds[k] for k in INVALID_KINDS)
    assert d["mav_other_src"] > 0 and d["fix_invalid"] + d["fix_stale"] > 0
    assert d["setpoints_refused"] == 0                  # its own commands stayed finite
    print(f"\ncompanion fuzz: {sent} datagrams in {fuzz_s:.2f} s (+5000 flood), kinds "
          f"{dict(kinds)}; status counters moved { {k: v for k, v in d.items() if v} }; "
          f"{len(sent_to_vehicle)} frames to the vehicle and {states_seen} states on the "
          "bus, all finite")


def test_one_bogus_future_fix_does_not_freeze_guidance(tmp_path, companions):
    """A well-formed GLOBAL_POSITION_INT with our vehicle's ids and a time_boot_ms far
    ahead (a corrupted frame whose CRC happens to hold, a reboot's clock, or any local
    process spoofing it: unsigned MAVLink can't tell) is not flown (no SYSTEM_TIME puts
    it on the clock), and must not make every genuine fix after it "stale" for as long
    as the link stays up."""
    c = companions(write_scenario(tmp_path / "s.toml", swarm_id(), [1]), [1])[1]
    t = 1.0
    for _ in range(5):
        t += 0.02
        c.fly(t)
    n = len(c.fake.setpoints)
    c.fake.global_position(t, c.pos(t), c.vel, boot_ms=4_000_000_000)
    wait_for(lambda: c.link.fix.state == "stale_clock", 3.0, "the bogus fix refused", c.step)
    assert len(c.fake.setpoints) == n
    for _ in range(30):                 # 0.6 s of genuine fixes at 50 Hz
        t += 0.02
        c.fake.heartbeat()
        c.fake.fix(t, c.pos(t), c.vel)
        c.step()
    sp = c.fly(t + 0.02)                # a genuine fix is acted on again
    assert all(math.isfinite(x) for x in (sp.afx, sp.afy, sp.afz))
    assert c.node.own_time_s == pytest.approx(c.fake.utc_s(t + 0.02))
    assert c.link.fix.counters["fix_stale"] >= 1 and c.link.fix.counters["fix_clock_resync"] == 1
