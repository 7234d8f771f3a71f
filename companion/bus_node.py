"""The companion's Zenoh side: one session, publishers declared once, subscribers whose
samples wait in ring channels for the main loop, and a liveliness token.

Why ring channels and no callbacks (docs/references.md, "Zenoh from Python"): a Python
callback runs on a Zenoh thread where blocking or calling Zenoh can deadlock, and a live
callback subscriber hangs the interpreter at exit. A ``RingChannel`` drops the oldest
sample when the loop falls behind, which is the right loss for states (only the newest
counts) and never stalls the network thread. The loop drains it with ``try_recv``.

The liveliness lease that matters is ``transport/link/tx/lease`` of the node that
disappears, so each companion sets its own to ``liveliness_lease_s``: a hung companion
is noticed by the others within about one lease; a killed one at once.

With a swarm key (a ``messages.signing.BusSigner``), our states go out signed and a
state of another vehicle is taken only if it is signed with the key and newer than the
last one accepted from it (messages.bus, "Signed states"); the refused ones are counted
bus_unsigned, bus_bad_signature and bus_replayed (bus_dropped stays "not a valid frame").

Transport security (``--zenoh-config FILE``, the zenoh pip package alone, no router):
signing authenticates states, not who is on the bus (liveliness and status are not
signed). To keep strangers off the bus, give every node one of these files (the
command-line endpoints override the file's; tests/test_security_zenoh.py proves both):

- ``configs/zenoh/usrpwd.json5``, user/password; each node presents ``user`` and
  ``password`` and checks connecting peers against ``dictionary_file`` ("user:pw" lines)::

    { mode: "peer", scouting: { multicast: { enabled: false } },
      transport: { auth: { usrpwd: { user: "swarm", password: "change-me",
                                     dictionary_file: "swarm_users.txt" } } } }

- ``configs/zenoh/mtls.json5``, mutual TLS on ``tls/HOST:PORT`` endpoints; every node's
  certificate is signed by the swarm's CA (README "Security" has the openssl lines)::

    { mode: "peer", scouting: { multicast: { enabled: false } },
      listen: { endpoints: ["tls/127.0.0.1:0"] },
      transport: { link: { tls: { root_ca_certificate: "ca.pem",
          listen_private_key: "node_key.pem", listen_certificate: "node_cert.pem",
          enable_mtls: true, connect_private_key: "node_key.pem",
          connect_certificate: "node_cert.pem", verify_name_on_connect: true } } } }
"""
from __future__ import annotations

import json
import os
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
import zenoh

from messages.bus import (
    INVALID,
    VehicleState,
    VehicleStatus,
    alive_key,
    all_alive_selector,
    all_states_selector,
    check_state,
    encode_state,
    encode_status,
    parse_key,
    state_key,
    status_key,
)
from messages.config import ConfigError
from messages.signing import BusSigner

STATE_RING = 1024      # >= 10 peers x 50 Hz x the longest loop stall we tolerate (2 s)
ALIVE_RING = 256
# Zenoh's five tokio runtimes (app, acc, tx, rx, net; six threads by default) handed
# over to one runtime with one worker thread. A companion moves about a thousand small
# messages a second, and on a small onboard computer the extra workers cost more in
# wake-ups than they give: a tenth of the companion's CPU at 10 peers x 50 Hz
# (README, performance). The RON syntax is the zenoh-runtime crate's.
ONE_WORKER_ZENOH_RUNTIME = ("(app: (worker_threads: 1), acc: (handover: app), "
                            "tx: (handover: app), rx: (handover: app), net: (handover: app))")


def use_one_zenoh_worker(environ=os.environ) -> None:
    """Make this process's Zenoh runtimes ONE_WORKER_ZENOH_RUNTIME, unless the user set
    ZENOH_RUNTIME. Call before the process opens its first session: Zenoh reads the
    variable once, when it starts its runtimes."""
    environ.setdefault("ZENOH_RUNTIME", ONE_WORKER_ZENOH_RUNTIME)


@dataclass
class ZenohOptions:
    config_file: str | None = None
    listen: list[str] = field(default_factory=list)
    connect: list[str] = field(default_factory=list)
    multicast: bool | None = None      # None: what the file (or Zenoh's default) says
    mode: str | None = None            # None: the file's, else "peer"


def zenoh_config(opts: ZenohOptions, lease_s: float) -> zenoh.Config:
    """The one place a companion's Zenoh config is built: file, then overrides."""
    try:
        cfg = zenoh.Config.from_file(opts.config_file) if opts.config_file else zenoh.Config()
    except Exception as e:  # noqa: BLE001 - zenoh raises ZError with the parser's message
        raise ConfigError(f"--zenoh-config {opts.config_file}: {e}") from None

    def put(key: str, value, flag: str) -> None:
        try:
            cfg.insert_json5(key, json.dumps(value))
        except Exception as e:  # noqa: BLE001 - zenoh raises its own ZError and ValueError here
            raise ConfigError(f"{flag} {value!r}: {e}") from None

    if opts.mode is not None or not opts.config_file:
        put("mode", opts.mode or "peer", "--zenoh-mode")
    if opts.listen:
        put("listen/endpoints", list(opts.listen), "--zenoh-listen")
    if opts.connect:
        put("connect/endpoints", list(opts.connect), "--zenoh-connect")
    if opts.multicast is not None:
        put("scouting/multicast/enabled", opts.multicast, "--no-multicast")
    put("transport/link/tx/lease", int(round(lease_s * 1000)), "liveliness_lease_s")
    return cfg


def as_arrays(s: VehicleState) -> VehicleState:
    """The state with numpy vectors, for a consumer that does vector arithmetic on them
    (the codec returns tuples; the controller takes either). Built field by field:
    dataclasses.replace costs three times as much."""
    return VehicleState(sysid=s.sysid, seq=s.seq, time_utc_s=s.time_utc_s,
                        pos_ned_m=np.array(s.pos_ned_m, float),
                        vel_ned_mps=np.array(s.vel_ned_mps, float),
                        lat_deg=s.lat_deg, lon_deg=s.lon_deg, alt_m=s.alt_m, valid=s.valid)


class BusNode:
    """Vehicle ``sysid``'s presence on swarm ``swarm_id``. ``drain()`` returns what came
    since the last call: (states of others, [(sysid, alive)]). Close it on every path."""

    def __init__(self, config: zenoh.Config, swarm_id: str, sysid: int,
                 signer: BusSigner | None = None):
        self.swarm_id, self.sysid, self.signer = swarm_id, sysid, signer
        self.counters: Counter = Counter()
        try:
            self.session = zenoh.open(config)
        except Exception as e:  # noqa: BLE001 - e.g. a listen endpoint already in use
            raise ConfigError(f"cannot open the Zenoh session: {e}") from None
        try:
            s = self.session
            # Express: a state is sent at once, not batched with the next one (latency);
            # DROP: a slow peer never blocks our control loop.
            self._state_pub = s.declare_publisher(
                state_key(swarm_id, sysid), congestion_control=zenoh.CongestionControl.DROP,
                priority=zenoh.Priority.REAL_TIME, express=True)
            self._status_pub = s.declare_publisher(status_key(swarm_id, sysid))
            self._token = s.liveliness().declare_token(alive_key(swarm_id, sysid))
            self._states = s.declare_subscriber(all_states_selector(swarm_id),
                                                zenoh.handlers.RingChannel(STATE_RING),
                                                allowed_origin=zenoh.Locality.REMOTE)
            self._alive = s.liveliness().declare_subscriber(
                all_alive_selector(swarm_id), zenoh.handlers.RingChannel(ALIVE_RING),
                history=True)
        except Exception:
            self.session.close()
            raise

    def publish_state(self, state: VehicleState) -> None:
        self._state_pub.put(encode_state(state, self.swarm_id, self.signer))
        self.counters["state_tx"] += 1

    def publish_status(self, status: VehicleStatus) -> None:
        self._status_pub.put(encode_status(status, self.swarm_id))

    def drain(self) -> tuple[list[VehicleState], list[tuple[int, bool]]]:
        states: list[VehicleState] = []
        while (sample := self._states.try_recv()) is not None:
            key = parse_key(str(sample.key_expr))
            if key is None or key.kind != "state":
                self.counters["bus_bad_key"] += 1
                continue
            if key.sysid == self.sysid:
                continue               # another session using our sysid: not our data
            self.counters["state_rx"] += 1
            st, why = check_state(sample.payload.to_bytes(), self.swarm_id, key.sysid,
                                  self.signer)
            if st is None:             # garbage, other swarm, NaN/Inf, absurd values
                self.counters["bus_dropped" if why == INVALID else f"bus_{why}"] += 1
                continue
            states.append(st)
        alive: list[tuple[int, bool]] = []
        while (sample := self._alive.try_recv()) is not None:
            key = parse_key(str(sample.key_expr))
            if key is None or key.kind != "alive":
                self.counters["bus_bad_key"] += 1
                continue
            if key.sysid != self.sysid:
                alive.append((key.sysid, sample.kind == zenoh.SampleKind.PUT))
        return states, alive

    def close(self) -> None:
        # Undeclare first: a session closed with live subscribers can hang at exit.
        for thing in (self._states, self._alive, self._token, self._state_pub, self._status_pub):
            try:
                thing.undeclare()
            except Exception:  # noqa: BLE001 - already gone with a dead session
                pass
        self.session.close()
