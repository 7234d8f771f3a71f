"""formation-swarm router: the Zenoh router a swarm spread over several hosts meets at.

eclipse-zenoh's Python package carries Zenoh's router: a session opened in mode
"router" routes for the clients connected to it, so nothing else need be installed
(there is no zenohd package on PyPI or in Debian; a zenohd built from Zenoh's releases
serves the same, given the lease below). Every session on the hosts, companions and
launchers, is a client of this router (swarm.run.distributed, docs/design.md "Several
hosts"): traffic between hosts goes through it and nowhere else.

Lease: the router's ``transport/link/tx/lease`` is ``lease_s``, like the companions'
(``[companion] liveliness_lease_s``, 1 s by default). A client then notices a lost
router within about a lease and connects again when the network is back (under a
second, measured through a veth link set down for 3 s), and the router drops a silent
host's liveliness tokens within a lease, so the other hosts' followers re-link at once.

Receive workers: Zenoh's router closes the link of a host that went silent (its network
down) on one of its rx workers, and with data still unsent to that host the close blocks
the worker for up to Zenoh's TCP linger of 10 s, or until the network is back: one
worker per session behind the silent link (docs/references.md, "Zenoh from Python").
Zenoh's default of two rx workers then stops all routing while a host with two sessions
is cut off: the other hosts' states stop too. So the router runs ``rx_workers`` of them
(``--rx-workers``, DEFAULT_RX_WORKERS), one more than the most sessions one host holds
(its companions and its launcher's); ZENOH_RUNTIME, when the user sets it, wins.
"""
from __future__ import annotations

import threading

import zenoh

from companion.bus_node import ZenohOptions, use_zenoh_runtime, zenoh_config, zenoh_runtime
from messages.config import ConfigError
from messages.lifecycle import StopEvent

DEFAULT_LEASE_S = 1.0         # = [companion] liveliness_lease_s's default
DEFAULT_RX_WORKERS = 32       # hosts of up to 31 sessions each (idle threads cost nothing
                              # measurable: router CPU the same with 2 and 64, docs/references.md)


def router_config(listen: list[str], lease_s: float,
                  config_file: str | None = None) -> zenoh.Config:
    """Router mode on ``listen``, multicast scouting off: only endpoints given meet.
    ``config_file``: a Zenoh config under those (TLS certificates, user/password), as
    the companions' --zenoh-config (configs/zenoh/ground_router.json5)."""
    if not listen:
        raise ConfigError("--listen: expected one or more endpoints, e.g. tcp/10.0.0.1:7447")
    if not 0.1 <= lease_s <= 60.0:
        raise ConfigError(f"--lease {lease_s}: expected 0.1..60 s")
    return zenoh_config(ZenohOptions(config_file=config_file, listen=list(listen),
                                     multicast=False, mode="router"), lease_s)


class Router:
    """An open router session; ``close()`` on every path."""

    def __init__(self, listen: list[str], lease_s: float = DEFAULT_LEASE_S,
                 config_file: str | None = None):
        # A process's first session fixes its runtimes: serve() sizes the rx pool of a
        # router between hosts; a launcher's router on loopback, where no link goes
        # silent, runs with whatever its process has.
        cfg = router_config(listen, lease_s, config_file)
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


def serve(listen: list[str], lease_s: float, stop: threading.Event | StopEvent, show,
          rx_workers: int = DEFAULT_RX_WORKERS, config_file: str | None = None) -> None:
    """Route until ``stop`` is set (SIGINT, SIGTERM, the parent's death). Opens the
    process's first Zenoh session: its runtimes are chosen here (module doc)."""
    if not 2 <= rx_workers <= 1024:
        raise ConfigError(f"--rx-workers {rx_workers}: expected 2..1024")
    runtime = use_zenoh_runtime(zenoh_runtime(rx_workers, one_worker=False))
    router = Router(listen, lease_s, config_file)
    try:
        show(f"router {router.zid} listening on {', '.join(listen)} (lease {lease_s:g} s, "
             f"ZENOH_RUNTIME={runtime})")
        stop.wait()
    finally:
        router.close()
