"""Where a distributed run's processes meet: free loopback ports, the Zenoh endpoint,
and this host's share of a swarm flown over several hosts."""
from __future__ import annotations

import socket
from dataclasses import dataclass

from companion.bus_node import ZenohOptions


@dataclass(frozen=True)
class Hosting:
    """This host's share of a swarm flown over several hosts."""
    sysids: list[int]       # the vehicles flown here
    router: str             # the swarm's Zenoh router, e.g. tcp/10.0.0.1:7447
    start_utc_s: float      # the shared start instant: simulated UTC of t = 0, and the
                            # wall-clock instant every host's SITL starts stepping
    zenoh_config: str | None = None   # a Zenoh config file (TLS, user/password) for every
                                      # session of this host: the companions' and its own


@dataclass(frozen=True)
class Ports:
    companion_base: int     # vehicle K <-> its companion on companion_base + K - 1
    gcs: int
    zenoh: int              # one host: the run's router listens here
    router: str | None = None   # every session a client of this router (run_distributed
                                # sets it: the swarm's, or tcp/127.0.0.1:zenoh)
    zenoh_config: str | None = None   # several hosts: Hosting.zenoh_config

    def bus_options(self) -> ZenohOptions:
        """The launcher's own Zenoh session, on the bus as the companions are."""
        assert self.router is not None
        return ZenohOptions(config_file=self.zenoh_config, connect=[self.router],
                            multicast=False, mode="client")

    @classmethod
    def free(cls, n_vehicles: int) -> "Ports":
        """Ports nothing on this machine is bound to: a free run of n UDP ports, a free
        UDP port for the ground station and a free TCP port for Zenoh."""
        for _ in range(200):
            base = free_port(socket.SOCK_DGRAM)
            if base + n_vehicles < 65535 and all(_bindable(base + k) for k in range(n_vehicles)):
                return cls(base, free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_STREAM))
        raise RuntimeError("no free run of UDP ports on 127.0.0.1")


def free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _bindable(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
            return True
        except OSError:
            return False


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"
