"""Bus payload fuzz against a running formation-companion (a process): a raw Zenoh session
on its loopback endpoint publishes, on the state keys of its swarm, garbage bytes,
mutated genuine frames and well-formed states with hostile values (NaN, Inf, huge,
wrong version, tag, capabilities, header sysid, seq), interleaved with its leader's
genuine states. Every payload the contract refuses is dropped and counted in its
published status; keys outside the layout are counted as bad keys; its formation
command stays finite and it keeps following its leader afterwards."""
from __future__ import annotations

import math
import os
import random

from companion_support import FAR_CELL, wait_for
from fuzz_support import (
    hostile_states,
)

from companion.scenario import load_companion_scenario
from formation_testing.fake_autopilot import UTC_START_S
from messages.bus import (
    INVALID,
    OTHER_VERSION,
    VehicleState,
    cell_chunk,
    check_state,
    encode_state,
    state_key,
    swarm_tag,
)

SEED = 7031


def test_bus_fuzz_dropped_counted_and_command_finite(flown):
    c = flown(2, [1, 2])                       # B2 follows B1; B1 is the test's session
    swarm, w = c.swarm, c.watcher
    key1 = state_key(swarm, 1, FAR_CELL)     # B1 is followed by sysid, in any cell
    seq = [0]

    def b1_state() -> bytes:
        seq[0] += 1
        t = c.t_s
        return encode_state(VehicleState(1, seq[0], UTC_START_S + t, (15.0 * t, 100.0, -100.0),
                                         (15.0, 0.0, 0.0), 47.3977, 8.5456, 100.0), swarm)

    def pump():
        w.put(key1, b1_state())
        c.pump()

    following = c.status(lambda s: s.leader_sysid == 1 and s.counters["setpoints_tx"] > 10,
                         30.0, "B2 following B1", pump)
    del following
    base = c.status(lambda s: True, 2.0, "a baseline", pump)
    n_sp0 = len(c.fake.setpoints)
    rng = random.Random(SEED)
    good = b1_state()
    payloads: list[tuple[str, bytes]] = []
    payloads += [(key1, os.urandom(rng.randrange(0, 300))) for _ in range(150)]
    for _ in range(150):                                   # mutated genuine frames
        b = bytearray(good)
        op = rng.randrange(3)
        if op == 0:
            bit = rng.randrange(8 * len(b))
            b[bit // 8] ^= 1 << (bit % 8)
        elif op == 1:
            b = b[:rng.randrange(len(b))]
        else:
            b += os.urandom(rng.randrange(1, 50))
        payloads.append((key1, bytes(b)))
    tag = swarm_tag(swarm)
    payloads += [(key1, p) for p in hostile_states(rng, 250, 1, tag, 10**6)]
    # Others reach B2 only from the cells around it (companion.interest): B2's own cell.
    here = load_companion_scenario(c.path).interest(2).geometry.cell_of(c.pos(c.t_s))
    payloads += [(state_key(swarm, k, here), p) for k in (3, 77, 254)
                 for p in hostile_states(rng, 30, k, tag, 1)]
    payloads += [(state_key(swarm, 2, here), good)] * 10     # its own key: not ours to read
    bad_keys = [f"swarm/{swarm}/vehicle/{k}/state/{cell_chunk(here)}"
                for k in ("01", "0", "255", "x", "1e1")]
    payloads += [(k, good) for k in bad_keys]
    rng.shuffle(payloads)

    def refusal(key, p):
        """Why B2 refuses this sample (None: taken, or never read as a peer's state)."""
        k = key.split("/")[3]
        if not k.isdigit() or k != str(int(k)) or not 1 <= int(k) <= 254 or int(k) == 2:
            return None
        return check_state(p, swarm, int(k))[1]
    why = [refusal(k, p) for k, p in payloads]
    drops, other_version = why.count(INVALID), why.count(OTHER_VERSION)
    assert drops > 0 and other_version > 0
    n_bad_key = len(bad_keys)
    n_rx = sum(1 for k, p in payloads if k.split("/")[3] in {"1", "3", "77", "254"})
    accepted_hostile = len(payloads) - drops - other_version - n_bad_key - 10   # well-formed, in range

    for i in range(0, len(payloads), 50):
        for k, p in payloads[i:i + 50]:
            w.put(k, p)
        pump()
    after = c.status(lambda s: s.counters["bus_dropped"] - base.counters["bus_dropped"] >= drops
                     and s.counters["bus_bad_key"] - base.counters["bus_bad_key"] >= n_bad_key
                     and s.counters["bus_other_version"] - base.counters["bus_other_version"]
                     >= other_version, 15.0, "the fuzz counted", pump)
    d = {k: after.counters[k] - base.counters[k] for k in after.counters}
    assert d["bus_dropped"] == drops and d["bus_other_version"] == other_version
    assert d["bus_bad_key"] == n_bad_key
    assert d["state_rx"] >= n_rx

    # It still follows B1 on B1's genuine states, with finite commands.
    n1 = len(c.fake.setpoints)
    wait_for(lambda: len(c.fake.setpoints) > n1 + 50, 10.0, "setpoints after the fuzz", pump)
    final = c.status(lambda s: s.leader_sysid == 1 and s.counters["states_accepted"]
                     > after.counters["states_accepted"] + 20, 10.0,
                     "B2 accepting B1's genuine states again", pump)
    sps = [m for _, m in c.fake.setpoints[n_sp0:]]
    assert all(math.isfinite(x) for m in sps for x in (m.afx, m.afy, m.afz))
    assert all(math.sqrt(m.afx ** 2 + m.afy ** 2 + m.afz ** 2) <= 100.0 for m in sps)
    assert math.isfinite(final.a_total_mps2) and final.role == "follower"
    assert c.proc.poll() is None
    print(f"\nbus fuzz: {len(payloads)} payloads, {drops} refused by the contract and "
          f"dropped (status bus_dropped +{d['bus_dropped']}), {n_bad_key} bad keys "
          f"(+{d['bus_bad_key']}), {accepted_hostile} well-formed hostile states in range; "
          f"{len(sps)} setpoints, all finite; counters moved "
          f"{ {k: v for k, v in d.items() if v} }")
