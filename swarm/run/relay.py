"""A UDP relay between a vehicle and its companion that can cut the link (a link_cut fault).

    vehicle ──▶ 127.0.0.1:vehicle_side_port (relay) ──▶ 127.0.0.1:companion_port
    vehicle ◀── (same socket, to where the vehicle sent from) ◀── relay's second socket

The vehicle streams to the port its companion would have (companion_base + K - 1), the
companion listens (udpin) on another free port and answers to where datagrams came from,
that is the relay's second socket, and the relay passes those back to the vehicle's
address. While ``cut`` is set every datagram, either way, is dropped and counted. Loopback
only; one thread, select() with a short timeout so ``close`` ends it promptly.
"""
from __future__ import annotations

import selectors
import socket
import threading
from collections import Counter

MAX_DATAGRAM = 65535
POLL_S = 0.05


class UdpRelay:
    def __init__(self, vehicle_side_port: int, companion_port: int, host: str = "127.0.0.1"):
        self.companion_addr = (host, companion_port)
        self.vehicle_addr: tuple[str, int] | None = None
        self.cut = threading.Event()
        self.counters: Counter = Counter()
        self._a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)   # the vehicle's side
        self._b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)   # the companion's side
        try:
            self._a.bind((host, vehicle_side_port))
            self._b.bind((host, 0))
        except OSError:
            self._a.close()
            self._b.close()
            raise
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="udp-relay", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self._a, selectors.EVENT_READ, "to_companion")
        sel.register(self._b, selectors.EVENT_READ, "to_vehicle")
        try:
            while not self._stop.is_set():
                for key, _ in sel.select(POLL_S):
                    sock = self._a if key.data == "to_companion" else self._b
                    try:
                        data, addr = sock.recvfrom(MAX_DATAGRAM)
                    except OSError:        # e.g. ICMP port unreachable from a dead peer
                        continue
                    way = key.data
                    if way == "to_companion":
                        self.vehicle_addr = addr
                    if self.cut.is_set():
                        self.counters[f"dropped_{way}"] += 1
                        continue
                    try:
                        if way == "to_companion":
                            self._b.sendto(data, self.companion_addr)
                        elif self.vehicle_addr is not None:
                            self._a.sendto(data, self.vehicle_addr)
                        self.counters[f"passed_{way}"] += 1
                    except OSError:
                        self.counters[f"send_errors_{way}"] += 1
        finally:
            sel.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._a.close()
        self._b.close()
