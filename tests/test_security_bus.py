"""Signed bus, in-process companions (the real Node, link and BusNode on real Zenoh
sessions) under attack by a raw Zenoh session without the key on the same loopback
endpoints and swarm id: a forged B1 state (unsigned, and signed with a wrong key), a
captured genuine B1 state re-published, and the same with its payload seq bumped under
the old signature. The follower ignores and counts them all, and its command is the one
the controller gives on the genuine states alone."""
from __future__ import annotations

import dataclasses
import os

import numpy as np
from companion_support import FAR_CELL, BusWatcher, free_port, swarm_id, wait_for, write_scenario
from inproc_companion import InProc
from numpy.testing import assert_allclose
from test_security_codec import rebuild_with_seq

from companion.bus_node import as_arrays
from companion.scenario import load_companion_scenario
from messages.bus import VehicleState, decode_state, encode_state, state_key
from messages.signing import BusSigner

WRONG = bytes(32)


def signed_scenario(tmp_path, swarm: str, sysids) -> tuple:
    # A state on every fix: the tests compare what B2 holds with what B1 was just sent.
    path = write_scenario(tmp_path / "s.toml", swarm, sysids, companion={"state_rate_hz": 50.0})
    key = os.urandom(32)
    (tmp_path / "swarm.key").write_bytes(key)
    path.write_text(path.read_text() + '\n[security]\nkey_file = "swarm.key"\n')
    return path, key


def _mesh(cs, t_s=1.0) -> float:
    while not all(len(c.node.controller.peers) == len(cs) - 1 for c in cs):
        for c in cs:
            c.fly(t_s)
        t_s += 0.02
        assert t_s < 11.0, "companions never exchanged states"
    return t_s


def test_forged_and_replayed_states_ignored_counted_command_unaffected(tmp_path, companions):
    swarm = swarm_id()
    path, key = signed_scenario(tmp_path, swarm, [1, 2])
    cs = companions(path, [1, 2])
    b1, b2 = cs[1], cs[2]
    attacker = BusWatcher(swarm, list(companions.ports.values()))   # no key
    try:
        t = _mesh([b1, b2])
        b1.fly(t)
        wait_for(lambda: b2.node.controller.peers[1].seq == b1.node.seq, 3.0,
                 "B2 to hold B1's newest state", b2.step)
        held = b2.node.controller.peers[1]
        # Genuine B1 states as the attacker sees them on the bus: signed, and a replay of
        # the newest one B2 holds is the strongest (nothing newer was accepted since).
        def captured():
            attacker.drain()
            return [p for p in attacker.state_payloads.get(1, [])
                    if (s := decode_state(p, swarm, 1, BusSigner(key))) is not None
                    and s.seq == held.seq]
        genuine = wait_for(captured, 3.0, "the attacker to capture B1's state")[0]
        assert genuine[2] == 0x01 and decode_state(genuine, swarm, 1) is None  # signed
        forged = dataclasses.replace(
            decode_state(genuine, swarm, 1, BusSigner(key)), seq=held.seq + 1000,
            time_utc_s=held.time_utc_s + 0.01, pos_ned_m=tuple(np.add(held.pos_ned_m, [0.0, 40.0, 0.0])))
        attacks = {"bus_unsigned": [encode_state(forged, swarm)],
                   "bus_bad_signature": [encode_state(forged, swarm, BusSigner(WRONG)),
                                         rebuild_with_seq(genuine, held.seq + 1000)],
                   "bus_replayed": [genuine]}
        accepted, stale = (b2.node.controller.counters.states_accepted,
                           b2.node.controller.counters.states_stale)
        c = b2.node.bus.counters
        rounds = 0

        def all_seen():
            nonlocal rounds
            rounds += 1                       # until routes are up, puts may go nowhere
            for frames in attacks.values():
                for f in frames:
                    attacker.put(state_key(swarm, 1, FAR_CELL), f)
            for _ in range(5):
                b2.step()
            return all(c[k] >= len(v) for k, v in attacks.items())
        wait_for(all_seen, 5.0, "B2 to refuse each attack at least once")
        counts = {k: c[k] for k in attacks}
        print(f"\nB2 refused after {rounds} attack rounds: {counts}, bus_dropped {c['bus_dropped']}")
        assert c["bus_dropped"] == 0                 # refused for their signature, not as junk
        ctl = b2.node.controller
        assert ctl.counters.states_accepted == accepted and ctl.counters.states_stale == stale
        assert ctl.peers[1].seq == held.seq
        assert_allclose(ctl.peers[1].pos_ned_m, held.pos_ned_m)

        # The formation goes on: B1 flies, B2 takes its genuine state and commands what
        # the controller gives on the genuine states alone.
        b1.fly(t + 0.02)
        wait_for(lambda: ctl.peers[1].seq == b1.node.seq, 3.0, "B2 to take B1's next state",
                 b2.step)
        sp = b2.fly(t + 0.04)
        assert b2.node.decision.leader_sysid == 1
        attacker.drain()
        verify = BusSigner(key)
        states = [s for p in attacker.state_payloads[1]
                  if (s := decode_state(p, swarm, 1, verify)) is not None]
        newest = next(s for s in states if s.seq == b1.node.seq)
        assert_allclose(newest.pos_ned_m, b1.pos(t + 0.02), atol=0.012)   # B1's own, genuine
        ref = load_companion_scenario(path).controller(2)
        assert ref.on_state(as_arrays(newest))
        own = b2.node.last_fix
        d = ref.update(own.time_utc_s, own.pos_ned_m, own.vel_ned_mps)
        assert np.linalg.norm(d.accel_ned_mps2) > 0.1
        assert_allclose([sp.afx, sp.afy, sp.afz], d.accel_ned_mps2.astype(np.float32),
                        rtol=1e-6, atol=1e-6)
        # The refusals are in B2's published status.
        st = wait_for(lambda: (s := attacker.status(2)) is not None
                      and all(s.counters[k] >= n for k, n in counts.items()) and s,
                      5.0, "the refusals in B2's status", b2.step)
        assert st.leader_sysid == 1
    finally:
        attacker.close()


def test_a_companion_without_the_key_takes_no_signed_state(tmp_path, companions):
    """Mixed swarms don't half-work: an unkeyed companion drops signed states as junk, and
    its own unsigned states are refused by keyed ones."""
    swarm = swarm_id()
    signed_path, _ = signed_scenario(tmp_path, swarm, [1, 2])
    plain_path = write_scenario(tmp_path / "plain.toml", swarm, [1, 2],
                                companion={"state_rate_hz": 50.0})
    c1 = companions(signed_path, [1])[1]
    c2 = InProc(plain_path, 2, free_port(), [companions.ports[1]])
    try:
        t = 1.0

        def both_refused():
            nonlocal t
            c1.fly(t)
            c2.fly(t)
            t += 0.02
            return c2.bus.counters["bus_dropped"] >= 1 and c1.bus.counters["bus_unsigned"] >= 1
        wait_for(both_refused, 6.0, "each to refuse the other's states")
        assert 1 not in c2.node.controller.peers and 2 not in c1.node.controller.peers
    finally:
        c2.close()


def test_a_genuine_state_a_radio_delivers_after_a_newer_one_is_taken_late(tmp_path, companions):
    """Reordering is not a replay: B1's states 2 then 1, signed with the swarm key, reach
    B2 over a real Zenoh session. Its bus takes both (bus_replayed does not move), its
    controller keeps 2 as the newest and counts 1 stale; 1 once more is a duplicate."""
    swarm = swarm_id()
    path, key = signed_scenario(tmp_path, swarm, [1, 2])
    b2 = companions(path, [2])[2]
    radio = BusWatcher(swarm, list(companions.ports.values()))
    try:
        b2.fly(1.0)
        t = b2.node.last_fix.time_utc_s
        tx = BusSigner(key)
        s1, s2 = (encode_state(VehicleState(1, seq, t + 0.02 * seq, (20.0 * seq, 100.0, -100.0),
                                            (15.0, 0.0, 0.0), 47.3977, 8.5456, 100.0), swarm, tx)
                  for seq in (1, 2))
        ctl, c = b2.node.controller, b2.node.bus.counters
        where = state_key(swarm, 1, FAR_CELL)

        def holds_2():       # until Zenoh's routes are up a put may go nowhere: again
            radio.put(where, s2)
            for _ in range(5):
                b2.step()
            return 1 in ctl.peers and ctl.peers[1].seq == 2
        wait_for(holds_2, 5.0, "B2 to take B1's state 2")
        replayed, stale = c["bus_replayed"], ctl.counters.states_stale   # (2's extra copies)
        radio.put(where, s1)
        wait_for(lambda: ctl.counters.states_stale > stale, 3.0, "B2 to hear the late state 1",
                 b2.step)
        assert c["bus_replayed"] == replayed
        assert ctl.peers[1].seq == 2 and ctl.peers[1].pos_ned_m[0] == 40.0
        radio.put(where, s1)
        wait_for(lambda: c["bus_replayed"] > replayed, 3.0, "B2 to refuse 1 a second time", b2.step)
        assert ctl.counters.states_stale == stale + 1
    finally:
        radio.close()
