"""The radio in a companion's bus session (companion.bus_node + companion.radio) on real
Zenoh sessions (loopback, multicast off), signed states, stepped on a simulated clock:
the sender publishes a state at 25 Hz of that clock and the receiver drains on it, as
a companion does on its fixes' UTC."""
from __future__ import annotations

import math
import os
import time

import pytest
from companion_support import free_port, swarm_id, wait_for

from companion.bus_node import BusNode, ZenohOptions, zenoh_config
from companion.interest import CellGeometry, Interest
from companion.radio import load_radio
from messages.bus import VehicleState, state_key
from messages.config import Section
from messages.signing import BusSigner

PERIOD_S = 0.04                 # 25 Hz
T0 = float(round(time.time()))  # near the wall: the signer refuses a first state far behind it


def _radio(**table):
    return load_radio(Section({"class": "wifi_mesh", **table}, "t.radio"), 5)


class Pair:
    """Sender 1 and receiver 2, each with its own radio (or none)."""

    def __init__(self, tx_radio=None, rx_radio=None):
        self.swarm, key, port = swarm_id(), os.urandom(32), free_port()
        listen = ZenohOptions(listen=[f"tcp/127.0.0.1:{port}"], multicast=False)
        connect = ZenohOptions(connect=[f"tcp/127.0.0.1:{port}"], multicast=False)
        self.tx = BusNode(zenoh_config(listen, 1.0), self.swarm, 1, BusSigner(key), radio=tx_radio)
        self.rx = BusNode(zenoh_config(connect, 1.0), self.swarm, 2, BusSigner(key), radio=rx_radio)
        self.rx.listen({1}, frozenset())
        self.cell = Interest(CellGeometry(25.0, 2.5), ())
        self.cell.update((0.0, 0.0, -100.0), None)
        self.got: list[VehicleState] = []

    def publish(self, k: int) -> None:
        self.tx.publish_state(VehicleState(1, k, T0 + PERIOD_S * k, (15.0 * PERIOD_S * k, 0.0, -100.0),
                                           (15.0, 0.0, 0.0), 47.4, 8.5, 100.0), self.cell.cell)

    def drain(self, now_s: float) -> None:
        self.got += self.rx.drain(now_s)[0]

    def close(self) -> None:
        self.tx.close()
        self.rx.close()


@pytest.fixture
def pair(request):
    p = Pair(*request.param)
    yield p
    p.close()


def _matched(p: Pair) -> None:
    """Until the sender's session knows the receiver's subscriber (a probe publisher on
    the state's key matched), so that no state is filtered at the source."""
    probe = p.tx.session.declare_publisher(state_key(p.swarm, 1, p.cell.cell))
    try:
        wait_for(lambda: probe.matching_status.matching, 5.0, "the receiver's subscriber matched")
    finally:
        probe.undeclare()


@pytest.mark.parametrize("pair", [(None, _radio(drop=0.2, latency_ms=150.0, jitter_ms=0.0,
                                                  seed=3))], indirect=True)
def test_heard_states_lost_at_the_drop_and_held_for_the_latency(pair):
    p = pair
    _matched(p)
    n = 250                         # 10 s of states
    for k in range(1, n + 1):
        p.publish(k)
        now = T0 + PERIOD_S * k
        # Every sample is on the receiver's antenna before its clock moves on.
        wait_for(lambda: p.rx.counters["state_rx"] >= k, 5.0, f"state {k} on the bus",
                 lambda: p.drain(now))
    c = p.rx.counters
    # 150 ms after the drain that heard it, released at the first drain at or after:
    # the fourth 40 ms step (160 ms), so each state is 160 ms old when taken.
    assert c["radio_heard"] > 0 and c["radio_age_ms_sum"] == 160 * c["radio_heard"]
    assert all(st.seq <= n - 4 for st in p.got)     # the last four are still held
    # 20 % lost: of ~245 judged, sigma = sqrt(0.2 * 0.8 / 245) = 0.026; 4 sigma.
    loss = c["radio_lost"] / (c["radio_lost"] + c["radio_heard"])
    assert abs(loss - 0.2) < 4 * math.sqrt(0.2 * 0.8 / 245)
    # What was lost is what the meter calls lost: every missing seq between two taken.
    seqs = sorted(st.seq for st in p.got)
    assert c["radio_lost"] == (seqs[-1] - seqs[0] + 1) - len(seqs)
    assert c["radio_heard"] == len(seqs) and c["state_rx"] == n
    # Every state reached the radio (state_rx), so each one neither taken nor still held
    # was lost by the link's draws, and none by the bus.
    assert c["radio_link_lost"] == n - len(p.got) - len(p.rx.air.rx_held)


@pytest.mark.parametrize("pair", [(_radio(drop=0.0, latency_ms=0.0, bandwidth_Bps=1000.0),
                                   None)], indirect=True)
def test_sent_states_capped_at_the_budget(pair):
    p = pair
    _matched(p)
    n = 250                         # states 0..250 over 10 s
    for k in range(n + 1):
        p.publish(k)
        # Each state the radio let go is received before the next is offered: offered all
        # at once, a loaded machine's Zenoh dropped some at the source (the publisher's
        # CongestionControl.DROP), which is the bus, not the budget under test. The budget
        # runs on the states' own clock, so this pacing changes nothing it decides.
        released = k + 1 - p.tx.air.tx_dropped - len(p.tx.air.tx_waiting)
        wait_for(lambda: len(p.got) >= released, 5.0, f"the {released} states let go by {k}",
                 lambda: p.drain(T0 + PERIOD_S * n))
    # A signed state is 118 B (MAVLink 2 FOLLOW_TARGET: 93 B of payload, 10 of header, 2
    # of CRC, 13 of signature), 208 B with the mesh's 90 B of overhead, offered at
    # 5200 B/s into 1000 B/s. What passes: the bucket's depth (0.1 s, 100 B) + 1000 B/s
    # x 10 s + the debt at the end. A state goes while at most the queue (0.25 s, 250
    # B) waits ahead, and 40 B accrue between two offers, so the debt after the last
    # one admitted is 418..458 B, and after the last offer 210..458 B: 10 310..10 558 B
    # = 49.6..50.8 states of 208 B, that is 50 of the 251, state 0 included.
    dropped = p.tx.air.tx_dropped
    assert n + 1 - dropped == 50
    sent = 50 - len(p.tx.air.tx_waiting)          # at most 458 B wait: two states
    assert sent in (48, 49, 50)
    wait_for(lambda: len(p.got) >= sent, 5.0, f"{sent} states received",
             lambda: p.drain(T0 + PERIOD_S * n))  # a receiver without radio: clock unused
    assert len(p.got) == sent
    # Spread over the run by the budget: one every 208 ms on average.
    t = sorted(st.time_utc_s for st in p.got)
    assert (t[-1] - t[0]) / (len(t) - 1) == pytest.approx(0.208, abs=0.01)
