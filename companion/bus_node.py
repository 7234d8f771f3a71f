"""The companion's Zenoh side: one session, its publishers, the subscribers of its
interest (companion.interest) whose samples wait in ring channels for the main loop, and
a liveliness token.

Interest: ``listen(sysids, cells)`` declares one subscriber per leader-chain vehicle
(``vehicle_states_selector``) and per cell of its block (``cell_states_selector``),
the new ones before the old ones go (so nothing in both is missed), and is a no-op
when nothing changed. ``publish_state(state, cell)`` puts the state on its cell's key,
the publisher re-declared when the cell changes, and every 1/SUMMARY_RATE_HZ of state
time the same frame on the summary key. A state that matches two of our subscribers
(a leader in our block) is delivered to each: the second copy is dropped before any
check and counted bus_duplicates, so a signed state is never refused as its own replay;
the same bytes twice through the same subscriber are a real replay and are checked as
such. States from different subscribers are taken in sequence order, so a peer that
changed cell between two states is not seen to go back in time.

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
bus_unsigned, bus_bad_signature and bus_replayed (bus_dropped stays "not a valid frame");
with a key or without, a state of our swarm on another version of the contract is
counted bus_other_version.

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
  certificate is signed by the swarm's CA (docs/security.md has the openssl lines)::

    { mode: "peer", scouting: { multicast: { enabled: false } },
      listen: { endpoints: ["tls/127.0.0.1:0"] },
      transport: { link: { tls: { root_ca_certificate: "ca.pem",
          listen_private_key: "node_key.pem", listen_certificate: "node_cert.pem",
          enable_mtls: true, connect_private_key: "node_key.pem",
          connect_certificate: "node_cert.pem", verify_name_on_connect: true } } } }
"""
from __future__ import annotations

import json
import math
import os
from collections import Counter, OrderedDict
from dataclasses import dataclass, field

import numpy as np
import zenoh

from companion.interest import StateGate
from companion.radio import Radio, RadioPort
from messages.bus import (
    INVALID,
    SUMMARY_RATE_HZ,
    Cell,
    VehicleState,
    VehicleStatus,
    alive_key,
    all_alive_selector,
    all_states_selector,
    cell_states_selector,
    check_state,
    encode_state,
    encode_status,
    parse_key,
    state_key,
    state_seq_hint,
    status_key,
    summary_key,
    vehicle_states_selector,
)
from messages.config import ConfigError
from messages.signing import BusSigner

STATE_RING = 1024      # per subscriber: >= 10 peers x 50 Hz x the longest loop stall we
                       # tolerate (2 s): one cell, or one key, may carry all of them
ALIVE_RING = 256
RECENT_PER_PEER = 8    # the last distinct frames of each peer kept to spot duplicates
# Zenoh's five tokio runtimes (app, acc, tx, rx, net; six threads by default): app, acc,
# tx and net handed over to one runtime with one worker thread. A companion moves about a
# thousand small messages a second, and on a small onboard computer the extra workers cost
# more in wake-ups than they give: a tenth of the companion's CPU at 10 peers x 50 Hz
# (docs/performance.md). The RON syntax is the zenoh-runtime crate's.
#
# In a peer mesh rx keeps a pool of its own, one worker more than the links that can go
# silent at once. Zenoh closes the link of a peer that stopped answering (out of radio
# range, a cable pulled) on an rx worker when its lease runs out, and with data still
# unsent to it that close blocks the worker in the kernel for up to Zenoh's TCP linger of
# 10 s, or until the link is back (docs/references.md, "Zenoh from Python"). With every rx
# worker blocked so, nothing is received from anyone, however healthy their links. A
# client has one link, the router's: silent, there is no one else to hear, and rx stays on
# the one worker (a separate pair cost each of 31 clients 0.1-0.2 % of a core more).
ONE_WORKER = "app: (worker_threads: 1), acc: (handover: app), tx: (handover: app), net: (handover: app)"


def zenoh_runtime(rx_workers: int, one_worker: bool = True) -> str:
    """The ZENOH_RUNTIME value: ``rx_workers`` rx threads (1: rx on the one worker too)
    and, with ``one_worker``, the other runtimes on one thread (a companion's; a router
    keeps Zenoh's other defaults)."""
    if rx_workers < 1:
        raise ValueError(f"rx_workers {rx_workers}: expected at least 1")
    if not one_worker:
        return f"(rx: (worker_threads: {rx_workers}))"
    rx = "rx: (handover: app)" if rx_workers == 1 else f"rx: (worker_threads: {rx_workers})"
    return f"({ONE_WORKER}, {rx})"


def rx_workers_for(cfg: zenoh.Config, swarm_size: int) -> int:
    """A client's 1 (its one link is the router's), or in peer (or router) mode one more
    than the links that can go silent at once: one to each other member of the swarm."""
    mode = json.loads(cfg.get_json("mode"))
    return 1 if mode == "client" else max(2, swarm_size)


def use_zenoh_runtime(runtime: str, environ=os.environ) -> str:
    """Make ``runtime`` (a ``zenoh_runtime`` value) this process's ZENOH_RUNTIME, unless
    the user set one; the one in force. Call before the process opens its first session:
    Zenoh reads the variable once, when it starts its runtimes."""
    return environ.setdefault("ZENOH_RUNTIME", runtime)


def use_companion_runtime(cfg: zenoh.Config, swarm_size: int, environ=os.environ) -> str:
    """A companion's runtimes (``use_zenoh_runtime``) for its session's ``cfg`` in a swarm
    of ``swarm_size`` vehicles."""
    return use_zenoh_runtime(zenoh_runtime(rx_workers_for(cfg, swarm_size)), environ)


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
                        lat_deg=s.lat_deg, lon_deg=s.lon_deg, alt_m=s.alt_m, valid=s.valid,
                        pos_sigma_m=s.pos_sigma_m, turn_rate_rps=s.turn_rate_rps)


def _seq_of(item: tuple) -> int:
    """The seq hint of a drained (sub_id, sample, payload)."""
    return state_seq_hint(item[2])


class BusNode:
    """Vehicle ``sysid``'s presence on swarm ``swarm_id``. ``drain()`` returns what came
    since the last call: (states of others, [(sysid, alive)]). It takes no states until
    ``listen`` names some (``listen_all``: every state, for tools and tests that want the
    old firehose). Close it on every path."""

    def __init__(self, config: zenoh.Config, swarm_id: str, sysid: int,
                 signer: BusSigner | None = None, listen_all: bool = False,
                 radio: Radio | None = None):
        self.swarm_id, self.sysid, self.signer = swarm_id, sysid, signer
        self.counters: Counter = Counter()
        # The scenario's [radio] (companion.radio): None is the bus as it is, untouched.
        self.air = RadioPort(radio, sysid) if radio is not None else None
        try:
            self.session = zenoh.open(config)
        except Exception as e:  # noqa: BLE001 - e.g. a listen endpoint already in use
            raise ConfigError(f"cannot open the Zenoh session: {e}") from None
        self._state_pub: zenoh.Publisher | None = None
        self._pub_cell: Cell | None = None
        self._subs: dict[str, tuple[int, zenoh.Subscriber]] = {}   # key expression -> (id, sub)
        self._next_sub_id = 0
        self._listening: tuple | None = None
        self._retired: list[tuple[int, zenoh.Sample]] = []   # read off undeclared subscribers
        self._recent: dict[int, OrderedDict[bytes, set[int]]] = {}
        # Whose states can come through two subscribers: a vehicle's that has (or had) a
        # subscriber of its own, since a state key matches one cell subscriber only.
        # None: anyone's (listen_all's selector matches every key).
        self._two_ways: set[int] | None = None if listen_all else set()
        # Slots of UTC: 10 a second on average from states at any rate above it.
        self._summary_gate = StateGate(SUMMARY_RATE_HZ, 0.0)
        try:
            s = self.session
            self._summary_pub = s.declare_publisher(summary_key(swarm_id, sysid))
            self._status_pub = s.declare_publisher(status_key(swarm_id, sysid))
            self._token = s.liveliness().declare_token(alive_key(swarm_id, sysid))
            self._alive = s.liveliness().declare_subscriber(
                all_alive_selector(swarm_id), zenoh.handlers.RingChannel(ALIVE_RING),
                history=True)
            if listen_all:
                self._declare(all_states_selector(swarm_id))
        except Exception:
            self.session.close()
            raise

    # -- out ----------------------------------------------------------------------------
    def publish_state(self, state: VehicleState, cell: Cell) -> None:
        """Our state on cell's key (the cell we are in, companion.interest), and on the
        summary key when one is due."""
        frame = encode_state(state, self.swarm_id, self.signer)
        if cell != self._pub_cell:
            # Express: a state is sent at once, not batched with the next one (latency);
            # DROP: a slow peer never blocks our control loop.
            pub = self.session.declare_publisher(
                state_key(self.swarm_id, self.sysid, cell),
                congestion_control=zenoh.CongestionControl.DROP,
                priority=zenoh.Priority.REAL_TIME, express=True)
            if self._state_pub is not None:
                self._state_pub.undeclare()
                self.counters["bus_cell_changes"] += 1
            self._state_pub, self._pub_cell = pub, cell
        assert self._state_pub is not None
        if self.air is None:
            self._state_pub.put(frame)
        else:
            self._air_send(state.time_utc_s, frame)
        self.counters["state_tx"] += 1
        if self._summary_gate.due(state.time_utc_s):
            self._summary_pub.put(frame)

    def _air_send(self, t_s: float, frame: bytes) -> None:
        """Through the radio's queue: at once, later (held here until its time), or lost."""
        assert self.air is not None and self._state_pub is not None
        self._air_flush(t_s)
        wait = self.air.send(t_s, len(frame))
        if wait is None:
            return
        key = str(self._state_pub.key_expr)
        if wait == 0.0 and not len(self.air.tx_waiting):
            self._state_pub.put(frame)
        else:
            self.air.tx_waiting.push(t_s + wait, (key, frame))

    def _air_flush(self, now_s: float) -> None:
        """Queued states whose time has come, each on the key it was published for."""
        if self.air is None:
            return
        for key, frame in self.air.tx_waiting.due(now_s):
            if self._state_pub is not None and key == str(self._state_pub.key_expr):
                self._state_pub.put(frame)
            else:                       # we changed cell since: its own key, same options
                self.session.put(key, frame, congestion_control=zenoh.CongestionControl.DROP,
                                 priority=zenoh.Priority.REAL_TIME, express=True)

    def state_matched(self) -> bool:
        """Whether some other session subscribes to our state's key now: Zenoh sends a
        state only then (it filters at the source)."""
        if self._state_pub is None:
            return False
        status = self._state_pub.matching_status
        return bool(status.matching)  # type: ignore[attr-defined]  # the 1.10 stub says bool; it is a MatchingStatus

    def summary_matched(self) -> bool:
        """Whether some other session subscribes to our summary key now."""
        status = self._summary_pub.matching_status
        return bool(status.matching)  # type: ignore[attr-defined]  # the 1.10 stub says bool; it is a MatchingStatus

    def publish_status(self, status: VehicleStatus) -> None:
        self._status_pub.put(encode_status(status, self.swarm_id))

    # -- in -----------------------------------------------------------------------------
    def listen(self, sysids, cells) -> None:
        """Take the states of these vehicles (any cell) and of these cells (any vehicle),
        and no others (Zenoh then sends us no others). Called on every fix: the same sets
        as last time cost one comparison."""
        if (sysids, cells) == self._listening:
            return
        self._listening = (sysids, cells)
        if self._two_ways is not None:
            self._two_ways.update(sysids)
        wanted = ({vehicle_states_selector(self.swarm_id, k) for k in sysids if k != self.sysid}
                  | {cell_states_selector(self.swarm_id, c) for c in cells})
        if wanted == set(self._subs):
            return
        for expr in sorted(wanted - set(self._subs)):
            self._declare(expr)
        for expr in set(self._subs) - wanted:
            sub_id, sub = self._subs.pop(expr)
            while (sample := sub.try_recv()) is not None:
                self._retired.append((sub_id, sample))
            sub.undeclare()
        self.counters["bus_redeclarations"] += 1
        self.counters["bus_subscriptions"] = len(self._subs)

    def _declare(self, expr: str) -> None:
        sub = self.session.declare_subscriber(expr, zenoh.handlers.RingChannel(STATE_RING),
                                              allowed_origin=zenoh.Locality.REMOTE)
        self._subs[expr] = (self._next_sub_id, sub)
        self._next_sub_id += 1

    def drain(self, now_s: float = 0.0) -> tuple[list[VehicleState], list[tuple[int, bool]]]:
        """``now_s``: the vehicle's clock (its last fix's UTC), by which the radio, if
        there is one, holds what it heard and lets our queued states go."""
        samples, self._retired = self._retired, []
        for sub_id, sub in self._subs.values():
            while (sample := sub.try_recv()) is not None:
                samples.append((sub_id, sample))
        states: list[VehicleState] = []
        data = [(sub_id, s, s.payload.to_bytes()) for sub_id, s in samples]
        if len(self._subs) > 1:
            data.sort(key=_seq_of)     # stable: one ring stays in order
        if self.air is None:
            for sub_id, sample, payload in data:
                st = self._take(sub_id, sample, payload)
                if st is not None:
                    states.append(st)
        else:
            states = self._air_hear(now_s, data)
        alive: list[tuple[int, bool]] = []
        while (sample := self._alive.try_recv()) is not None:
            key = parse_key(str(sample.key_expr))
            if key is None or key.kind != "alive":
                self.counters["bus_bad_key"] += 1
                continue
            if key.sysid != self.sysid:
                alive.append((key.sysid, sample.kind == zenoh.SampleKind.PUT))
        return states, alive

    def _air_hear(self, now_s: float, data: list) -> list[VehicleState]:
        """The radio between the bus and our checks: each first copy of a state lost or
        held (companion.radio.link_fate), then what is due taken as without a radio."""
        assert self.air is not None
        self._air_flush(now_s)
        for sub_id, sample, payload in data:
            sysid = self._first_copy(sub_id, sample, payload)
            if sysid is not None:
                self.air.hear(now_s, sysid, (sysid, payload))
        states = []
        for sysid, payload in self.air.rx_held.due(now_s):
            st = self._check(sysid, payload)
            if st is not None:
                self.air.meter.took(st.sysid, st.seq, now_s - st.time_utc_s if now_s > 0
                                    else math.nan)
                states.append(st)
        for name, value in self.air.counters().items():   # gauges of the meter's totals
            self.counters[name] = value
        return states

    def _take(self, sub_id: int, sample: zenoh.Sample, payload: bytes) -> VehicleState | None:
        sysid = self._first_copy(sub_id, sample, payload)
        return None if sysid is None else self._check(sysid, payload)

    def _first_copy(self, sub_id: int, sample: zenoh.Sample, payload: bytes) -> int | None:
        """The sender's sysid, if this is a state of another vehicle not seen before
        through another subscriber; None (and counted) if not."""
        key = parse_key(str(sample.key_expr))
        if key is None or key.kind != "state":
            self.counters["bus_bad_key"] += 1
            return None
        if key.sysid == self.sysid:
            return None                # another session using our sysid: not our data
        self.counters["state_rx"] += 1
        if self._two_ways is None or key.sysid in self._two_ways:
            recent = self._recent.setdefault(key.sysid, OrderedDict())
            via = recent.get(payload)
            if via is not None and sub_id not in via:
                via.add(sub_id)        # the same sample through a second subscriber
                self.counters["bus_duplicates"] += 1
                return None
            recent[payload] = {sub_id}     # refused or not: one sample is judged, and counted, once
            if len(recent) > RECENT_PER_PEER:
                recent.popitem(last=False)
        return key.sysid

    def _check(self, sysid: int, payload: bytes) -> VehicleState | None:
        st, why = check_state(payload, self.swarm_id, sysid, self.signer)
        if st is None:                 # garbage, other swarm, NaN/Inf, absurd values, replay
            self.counters["bus_dropped" if why == INVALID else f"bus_{why}"] += 1
        return st

    def close(self) -> None:
        # Undeclare first: a session closed with live subscribers can hang at exit.
        things: list = [sub for _, sub in self._subs.values()]
        things += [self._alive, self._token, self._state_pub, self._summary_pub, self._status_pub]
        for thing in things:
            try:
                if thing is not None:
                    thing.undeclare()
            except Exception:  # noqa: BLE001 - already gone with a dead session
                pass
        self.session.close()
