"""formation-swarm router: the Zenoh router a swarm spread over several hosts meets at.

eclipse-zenoh's Python package carries Zenoh's router: a session opened in mode
"router" routes for the clients connected to it, so nothing else need be installed
(there is no zenohd package on PyPI or in Debian; a zenohd built from Zenoh's releases
serves the same, given the lease below). Every session on the hosts, companions and
launchers, is a client of this router (swarm.distributed, docs/design.md "Several
hosts"): traffic between hosts goes through it and nowhere else.

Lease: the router's ``transport/link/tx/lease`` is ``lease_s``, like the companions'
(``[companion] liveliness_lease_s``, 1 s by default). A client then notices a lost
router within about a lease and connects again when the network is back (under a
second, measured through a veth link set down for 3 s), and the router drops a silent
host's liveliness tokens within a lease, so the other hosts' followers re-link at once.
"""
from __future__ import annotations

import threading

import zenoh

from companion.bus_node import ZenohOptions, zenoh_config
from messages.config import ConfigError

DEFAULT_LEASE_S = 1.0         # = [companion] liveliness_lease_s's default


def router_config(listen: list[str], lease_s: float) -> zenoh.Config:
    """Router mode on ``listen``, multicast scouting off: only endpoints given meet."""
    if not listen:
        raise ConfigError("--listen: expected one or more endpoints, e.g. tcp/10.0.0.1:7447")
    if not 0.1 <= lease_s <= 60.0:
        raise ConfigError(f"--lease {lease_s}: expected 0.1..60 s")
    return zenoh_config(ZenohOptions(listen=list(listen), multicast=False, mode="router"), lease_s)


class Router:
    """An open router session; ``close()`` on every path."""

    def __init__(self, listen: list[str], lease_s: float = DEFAULT_LEASE_S):
        # Zenoh's own runtimes, not the companions' one worker: a router serves every
        # host, and one of them cut off must not slow the routing for the others.
        cfg = router_config(listen, lease_s)
        try:
            self.session = zenoh.open(cfg)
        except Exception as e:  # noqa: BLE001 - zenoh raises ZError, e.g. an address not here
            raise ConfigError(f"--listen {' '.join(listen)}: cannot open the router: {e}") from None
        self.listen = list(listen)

    @property
    def zid(self) -> str:
        return str(self.session.info.zid())

    def close(self) -> None:
        self.session.close()


def serve(listen: list[str], lease_s: float, stop: threading.Event, show) -> None:
    """Route until ``stop`` is set (SIGINT, SIGTERM, the parent's death)."""
    router = Router(listen, lease_s)
    try:
        show(f"router {router.zid} listening on {', '.join(listen)} (lease {lease_s:g} s)")
        stop.wait()
    finally:
        router.close()
