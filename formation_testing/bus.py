"""A Zenoh session on a swarm's loopback bus, for tests: peer mode, explicit
tcp/127.0.0.1 endpoints, multicast scouting off, so two test runs never meet.

``Bus()`` listens on a free port (``endpoint``); companions join it with
``companion_args`` (``--zenoh-connect ENDPOINT --no-multicast``). ``Bus(connect=EP)``
joins a bus someone else listens on. ``wait_state``/``wait_alive`` read the swarm's keys
(messages/bus.py) with a deadline.
"""
from __future__ import annotations

import json
import socket
from typing import Any, Callable

from formation_testing.waits import wait_for


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Bus:
    def __init__(self, connect: str | list[str] | None = None, listen: bool | None = None,
                 signing_key: bytes | None = None):
        import zenoh

        connects = [connect] if isinstance(connect, str) else list(connect or [])
        for ep in connects:
            if not ep.startswith("tcp/127.0.0.1:"):
                raise ValueError(f"connect={ep!r}: expected a loopback endpoint tcp/127.0.0.1:PORT")
        listen = not connects if listen is None else listen
        self.endpoint = f"tcp/127.0.0.1:{free_tcp_port()}" if listen else None
        cfg = zenoh.Config()
        cfg.insert_json5("mode", '"peer"')
        cfg.insert_json5("scouting/multicast/enabled", "false")
        cfg.insert_json5("listen/endpoints", json.dumps([self.endpoint] if listen else []))
        cfg.insert_json5("connect/endpoints", json.dumps(connects))
        self.session: Any = zenoh.open(cfg)
        self._signing_key = signing_key
        self._signers: dict[str, Any] = {}
        self._subs: dict[tuple[str, str], Any] = {}
        self.states: dict[tuple[str, int], Any] = {}    # (swarm, sysid) -> newest VehicleState
        self.alive: dict[str, set[int]] = {}

    @property
    def companion_args(self) -> list[str]:
        """formation-companion options that put a companion on this bus."""
        if self.endpoint is None:
            raise ValueError("this session does not listen; give companions its peer's endpoint")
        return ["--zenoh-connect", self.endpoint, "--no-multicast"]

    def _subscribe(self, swarm_id: str) -> None:
        import zenoh

        from messages.bus import all_alive_selector, all_states_selector

        if (swarm_id, "state") in self._subs:
            return
        self._subs[(swarm_id, "state")] = self.session.declare_subscriber(
            all_states_selector(swarm_id), handler=zenoh.handlers.RingChannel(1024))
        self._subs[(swarm_id, "alive")] = self.session.liveliness().declare_subscriber(
            all_alive_selector(swarm_id), handler=zenoh.handlers.RingChannel(256), history=True)
        self.alive.setdefault(swarm_id, set())
        if self._signing_key is not None:
            from messages.signing import BusSigner
            # One per swarm: a signer remembers the newest stamp of each stream it read.
            self._signers[swarm_id] = BusSigner(self._signing_key)

    def poll(self, swarm_id: str) -> None:
        """Take in what arrived for ``swarm_id`` (subscribing on first use)."""
        import zenoh

        from messages.bus import decode_state, parse_key

        self._subscribe(swarm_id)
        states, alive = self._subs[(swarm_id, "state")], self._subs[(swarm_id, "alive")]
        while (s := alive.try_recv()) is not None:
            key = parse_key(str(s.key_expr))
            if key is not None:
                live = self.alive[swarm_id]
                (live.add if s.kind == zenoh.SampleKind.PUT else live.discard)(key.sysid)
        while (s := states.try_recv()) is not None:
            st = decode_state(s.payload.to_bytes(), swarm_id, signer=self._signers.get(swarm_id))
            if st is not None:
                self.states[(swarm_id, st.sysid)] = st

    def wait_state(self, swarm_id: str, sysid: int, timeout_s: float = 5.0,
                   cond: Callable[[Any], bool] | None = None) -> Any:
        """The next valid state vehicle ``sysid`` publishes (meeting ``cond``), decoded."""
        self.poll(swarm_id)
        self.states.pop((swarm_id, sysid), None)      # the next one, not one already read

        def seen():
            self.poll(swarm_id)
            st = self.states.get((swarm_id, sysid))
            return st if st is not None and (cond is None or cond(st)) else None
        return wait_for(seen, timeout_s, f"a state of vehicle {sysid} on swarm {swarm_id}")

    def wait_alive(self, swarm_id: str, sysids, timeout_s: float = 10.0) -> set[int]:
        """Wait until every vehicle in ``sysids`` holds its liveliness token."""
        want = set(sysids)

        def live():
            self.poll(swarm_id)
            return want <= self.alive[swarm_id]
        wait_for(live, timeout_s, f"tokens of {sorted(want)} on swarm {swarm_id}")
        return set(self.alive[swarm_id])

    def close(self) -> None:
        for sub in self._subs.values():
            try:
                sub.undeclare()
            except Exception:  # noqa: BLE001 - closing on a test's way out, whatever state
                pass
        self._subs = {}
        self.session.close()
