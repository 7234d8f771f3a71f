"""The interest-based bus on real Zenoh sessions (loopback, multicast off): BusNodes in
one process, each its own session, signed states.

The receiver is B5 of a chain 5 -> 4 -> 3 -> 2 -> 1 (its leader B4, then B3, B2, B1),
in cells of 25 m (companion.interest: d_N 5 m, 37 m/s, 10 Hz). It listens to B4, B3,
B2 by sysid and to the 3 x 3 cells around (0, 0); B6 is near it, B7 far, B1 far.
"""
from __future__ import annotations

import os

import pytest
from companion_support import free_port, swarm_id, wait_for

from companion.bus_node import BusNode, ZenohOptions, zenoh_config
from companion.interest import CellGeometry, Interest, block
from messages.bus import VehicleState
from messages.signing import BusSigner

GEOM = CellGeometry(25.0, 2.5)
T0 = 1_767_225_600.0


class Swarm:
    def __init__(self, sysids):
        self.swarm = swarm_id()
        self.key = os.urandom(32)
        port = free_port()
        self.nodes: dict[int, BusNode] = {}
        for k in sysids:
            opts = (ZenohOptions(listen=[f"tcp/127.0.0.1:{port}"], multicast=False) if not self.nodes
                    else ZenohOptions(connect=[f"tcp/127.0.0.1:{port}"], multicast=False))
            self.nodes[k] = BusNode(zenoh_config(opts, 1.0), self.swarm, k, BusSigner(self.key))
        self.pos = {k: (0.0, 0.0) for k in sysids}
        self.trackers = {k: Interest(GEOM, ()) for k in sysids}
        self.seq = 0
        self.got: dict[int, list[VehicleState]] = {}

    def publish(self, *sysids) -> None:
        """One state of each, in the cell each is in."""
        self.seq += 1
        for k in sysids:
            n, e = self.pos[k]
            tracker = self.trackers[k]
            tracker.update((n, e, -100.0), None)
            self.nodes[k].publish_state(VehicleState(k, self.seq, T0 + 0.1 * self.seq, (n, e, -100.0),
                                                     (15.0, 0.0, 0.0), 47.4, 8.5, 100.0),
                                        tracker.cell)

    def drain(self, k: int) -> None:
        states, _ = self.nodes[k].drain()
        for st in states:
            self.got.setdefault(st.sysid, []).append(st)

    def until(self, receiver: int, cond, what: str, *senders) -> None:
        def step():
            self.publish(*senders)
            self.drain(receiver)
        wait_for(cond, 5.0, what, step)

    def close(self) -> None:
        for n in self.nodes.values():
            n.close()


@pytest.fixture
def five():
    s = Swarm([5, 4, 1, 6, 7])
    yield s
    s.close()


def test_leader_from_any_cell_near_peer_yes_far_peer_filtered_at_the_source(five):
    s = five
    r = Interest(GEOM, chain=(4, 3, 2, 1))
    r.update((1.0, 1.0, -100.0), 4)
    assert r.sysids == {4, 3, 2} and r.cells == block((0, 0))
    s.nodes[5].listen(r.sysids, r.cells)
    s.pos.update({4: (1000.0, 1000.0), 1: (-1000.0, 500.0), 6: (10.0, 10.0), 7: (100.0, 0.0)})
    s.until(5, lambda: len(s.got.get(4, [])) >= 3 and len(s.got.get(6, [])) >= 3,
            "B5 to get its leader (cell (40, 40)) and its near peer", 4, 1, 6, 7)
    # B7 (cell (4, 0)) and B1 (cell (-40, 20)) match none of B5's subscribers: Zenoh
    # knows it, and sends them nowhere.
    assert not s.nodes[7].state_matched() and not s.nodes[1].state_matched()
    assert s.nodes[4].state_matched() and s.nodes[6].state_matched()
    assert 7 not in s.got and 1 not in s.got
    c = s.nodes[5].counters
    assert c["bus_subscriptions"] == 3 + 9 and c["bus_redeclarations"] == 1
    assert c["bus_replayed"] == 0 and c["bus_dropped"] == 0

    # Re-link: B4 is lost, B5 follows B3 and now listens to B1 as well.
    r.update((1.0, 1.0, -100.0), 3)
    s.nodes[5].listen(r.sysids, r.cells)
    assert c["bus_redeclarations"] == 2 and c["bus_subscriptions"] == 4 + 9
    s.until(5, lambda: len(s.got.get(1, [])) >= 2, "B5 to get B1 after the re-link", 1, 6)
    s.nodes[5].listen(r.sysids, r.cells)                 # the same interest: nothing declared
    assert c["bus_redeclarations"] == 2

    # B7 crosses into cell (1, 0), next to B5's: its publisher is re-declared there.
    s.pos[7] = (30.0, 0.0)
    s.until(5, lambda: len(s.got.get(7, [])) >= 2, "B5 to get B7 in a cell of its block", 7)
    assert s.nodes[7].counters["bus_cell_changes"] == 1
    # B5 itself moves to cell (2, 0): B6 in (0, 0) drops out of its block.
    r.update((60.0, 1.0, -100.0), 3)
    s.nodes[5].listen(r.sysids, r.cells)
    wait_for(lambda: not s.nodes[6].state_matched(), 5.0, "B6's state to match no one")
    n7 = len(s.got[7])
    s.until(5, lambda: len(s.got[7]) >= n7 + 2, "B5 to keep B7 after its own move", 7)


def test_a_state_through_two_subscribers_is_taken_once_and_is_no_replay(five):
    s = five
    r = Interest(GEOM, chain=(4, 3, 2, 1))
    r.update((1.0, 1.0, -100.0), 4)
    s.nodes[5].listen(r.sysids, r.cells)
    s.pos[4] = (5.0, 5.0)            # the leader in B5's own cell: two subscribers match it
    s.until(5, lambda: s.nodes[5].counters["bus_duplicates"] >= 5, "duplicates of B4's states", 4)
    seqs = [st.seq for st in s.got[4]]
    assert len(seqs) == len(set(seqs))                   # each state taken once
    c = s.nodes[5].counters
    assert c["bus_replayed"] == 0 and c["bus_dropped"] == 0
    assert c["state_rx"] == len(seqs) + c["bus_duplicates"]


def test_the_status_names_the_interest_counters_within_the_contract():
    from companion.node import STATUS_COUNTERS
    from messages.bus import MAX_STATUS_COUNTERS
    new = {"bus_cell_changes", "bus_redeclarations", "bus_subscriptions", "bus_duplicates"}
    assert new <= set(STATUS_COUNTERS) and len(STATUS_COUNTERS) <= MAX_STATUS_COUNTERS


def test_the_summary_carries_every_vehicle_at_10_hz_to_a_ground_view(five):
    import zenoh

    from messages.bus import SUMMARY_RATE_HZ, all_summaries_selector, decode_state, parse_key
    s = five
    ground = s.nodes[6].session.declare_subscriber(all_summaries_selector(s.swarm),
                                                   zenoh.handlers.RingChannel(1024))
    try:
        s.pos[7] = (500.0, 500.0)          # far from everyone: still in the ground view
        wait_for(lambda: s.nodes[7].summary_matched(), 5.0, "the ground view's subscription")
        got: list = []
        for k in range(50):                # 2 s of states at 25 Hz
            s.nodes[7].publish_state(VehicleState(7, 1000 + k, T0 + 0.04 * k, (500.0, 500.0, -100.0),
                                                  (15.0, 0.0, 0.0), 47.4, 8.5, 100.0), (20, 20))

        def twenty():
            while (x := ground.try_recv()) is not None:
                key = parse_key(str(x.key_expr))
                assert key is not None and key.kind == "summary" and key.sysid == 7
                got.append(decode_state(x.payload.to_bytes(), s.swarm, 7, BusSigner(s.key)))
            return len(got) >= 20
        wait_for(twenty, 5.0, "20 summaries")
        assert SUMMARY_RATE_HZ == 10.0 and len(got) == 20            # 2 s at 10 Hz
        assert all(st is not None for st in got)
        assert [round(st.time_utc_s - T0, 2) for st in got[:4]] == [0.0, 0.12, 0.2, 0.32]
    finally:
        ground.undeclare()
