"""A host whose network goes silent must not silence the others.

Zenoh closes the link of a session that stopped answering when its lease runs out, on
one of its receive (rx) workers, and with data still unsent to that session the close
blocks the worker in the kernel for up to Zenoh's TCP linger of 10 s, or until the link
is back: one blocked worker per silent session. With Zenoh's default of two rx workers, a
host of three sessions cut off stops every other host's traffic through the same process
from its lease's end until its link is back (measured before the fix, a router: 2.1-2.3 s of a 3 s cut, 8.3 s
of a 9 s one; these tests with the old runtimes: 3.1 s through the router and 3.3 s
through the peer, of their 4 s cut). The router (swarm.run.router) and a peer-mode
companion (companion.bus_node) run more rx workers than the sessions that can go silent
at once; these tests cut host 2's link for CUT_S and judge the traffic of hosts 1 and 3.

Hosts: Linux network namespaces (tests/netns_support.py). Host 2 holds SILENT sessions,
more than Zenoh's default rx workers; hosts 1 and 3 one each. Every session pings at
25 Hz (40 ms apart) and holds a liveliness token. Numbers: the lease is 1 s, so host 2's
tokens go 1 s after the cut (we allow 2.5 s on a loaded machine); a healthy ping stream
has 40 ms gaps, and we allow MAX_GAP_S = 0.5 s, half a lease (a stall longer than a
lease is what broke test_multihost in CI: the router's lease checks fired when it woke).
"""
from __future__ import annotations

import time

import pytest
from companion_support import wait_for
from netns_support import read_liveliness
from repo_support import REPO

from swarm.run.router import DEFAULT_RX_WORKERS

# xdist: one worker: one set of namespaces at a time, their swarms not sharing the cores
pytestmark = [pytest.mark.multihost, pytest.mark.timeout(120), pytest.mark.xdist_group("netns")]

SUPPORT = str(REPO / "tests" / "netns_support.py")
SWARM = "silenthost"
SILENT = [21, 22, 23]            # host 2's sessions: one more than Zenoh's 2 rx workers
HEALTHY = {1: [11], 3: [31]}     # host -> its sessions
HEALTHY_SESSIONS = [s for v in HEALTHY.values() for s in v]
SWARM_SIZE = len(SILENT) + len(HEALTHY_SESSIONS)
STEADY_S = 3.0                   # pinging this long before the cut
CUT_S = 4.0                      # host 2's link down this long (wall clock)
# A cut-off client retries its router on Zenoh's default backoff (connect/retry:
# 1 s, doubling, at most 4 s apart), so it may be back up to 4 s after its link, plus
# the handshake: it must be within BACK_MAX_S, and the judging runs past that.
BACK_MAX_S = 5.0
AFTER_S = BACK_MAX_S + 1.0       # judged this long after the link comes back
MAX_GAP_S = 0.5


@pytest.fixture
def hosts(three_hosts):
    """The module's namespaces, emptied of this test's processes after it (the next test
    listens on the same addresses)."""
    yield three_hosts
    three_hosts.stop_processes()


def _start_pings(ns, tmp_path, seen):
    """One ping process per host, each a client of the hub on its link; returns once the
    watcher (``seen``) has every session's token."""
    for k, sysids in ((1, HEALTHY[1]), (2, SILENT), (3, HEALTHY[3])):
        host = ns.hosts[k - 1]
        ns.python(host.ns, [SUPPORT, "ping", host.router_endpoint, SWARM, *map(str, sysids)],
                  tmp_path / f"ping{k}.log")
    want = set(SILENT) | set(HEALTHY_SESSIONS)
    wait_for(lambda: seen.exists() and want <= {s for _, kind, s in read_liveliness(seen)
                                               if kind == "PUT"}, 30.0, "every session's token")


def _cut_and_judge(ns, seen):
    cut = ns.hosts[1]
    t_cut_due = time.time() + STEADY_S
    wait_for(lambda: time.time() >= t_cut_due, STEADY_S + 5.0, "the steady part")
    down = time.time()
    ns.set_link(cut, up=False)
    assert not ns.link_is_up(cut)
    wait_for(lambda: time.time() >= down + CUT_S, CUT_S + 5.0, "the cut")
    ns.set_link(cut, up=True)
    up = time.time()
    wait_for(lambda: time.time() >= up + AFTER_S, AFTER_S + 5.0, "the time after")
    rows = read_liveliness(seen)

    for s in HEALTHY_SESSIONS:
        t = [t_ for t_, kind, k in rows if kind == "PING" and k == s and down - 1.0 <= t_ <= up + AFTER_S]
        assert t, f"no ping from {s}"
        gaps = [(b - a, a - down) for a, b in zip(t, t[1:])]
        worst = max(gaps)
        assert worst[0] <= MAX_GAP_S, (f"session {s} (a healthy host) unheard for {worst[0]:.2f} s, "
                                       f"{worst[1]:+.2f} s after the cut")
        assert t[0] <= down and t[-1] >= up + AFTER_S - MAX_GAP_S
    healthy_left = [(t_ - down, k) for t_, kind, k in rows
                    if kind == "DELETE" and k not in SILENT]
    assert not healthy_left, f"healthy sessions left the bus: {healthy_left}"
    for s in SILENT:
        gone = [t_ for t_, kind, k in rows if kind == "DELETE" and k == s]
        back = [t_ for t_, kind, k in rows if kind == "PUT" and k == s and t_ > up]
        assert gone and down < gone[0] < down + 2.5, f"session {s} left at {[g - down for g in gone]}"
        assert back and back[0] - up < BACK_MAX_S, f"session {s} back at {[b - up for b in back]}"


def test_router_routes_on_while_a_host_of_three_sessions_is_cut_off(hosts, tmp_path):
    """``formation-swarm router`` with its default rx workers."""
    ns = hosts
    log = tmp_path / "router.log"
    listen = [a for h in ns.hosts for a in ("--listen", h.router_endpoint)]
    router = ns.python(ns.router_ns, ["-m", "swarm.cli", "router", *listen], log)
    wait_for(lambda: router.poll() is not None or b"listening on" in log.read_bytes(), 30.0,
             "the router")
    assert router.poll() is None, log.read_text()
    assert f"rx: (worker_threads: {DEFAULT_RX_WORKERS})" in log.read_text()
    seen = tmp_path / "seen.txt"
    ns.python(ns.router_ns, [SUPPORT, "observe", ns.hosts[0].router_endpoint, SWARM, str(seen),
                             "60"], tmp_path / "observer.log")
    wait_for(lambda: seen.exists(), 30.0, "the observer")
    _start_pings(ns, tmp_path, seen)
    _cut_and_judge(ns, seen)


def test_peer_companion_hears_on_while_a_host_of_three_sessions_is_cut_off(hosts, tmp_path):
    """A peer with a companion's Zenoh runtimes for a swarm of SWARM_SIZE, every host's
    sessions its clients (as a peer mesh gives each member a link to each other)."""
    ns = hosts
    seen = tmp_path / "seen.txt"
    listen = ",".join(h.router_endpoint for h in ns.hosts)
    ns.python(ns.router_ns, [SUPPORT, "hub", listen, SWARM, str(seen), "60", str(SWARM_SIZE)],
              tmp_path / "hub.log")
    wait_for(lambda: seen.exists(), 30.0, "the peer")
    _start_pings(ns, tmp_path, seen)
    _cut_and_judge(ns, seen)
