"""A keyless attacker on a distributed run's bus, and the run flown under its attack.

``Attacker`` is a raw Zenoh session with no key on the launcher's loopback endpoint
(multicast off). It records genuine B1 states and the companions' statuses and answers
each new genuine B1 state with one attack, taking ``kinds`` in turn:

- ``unsigned``: B1's newest state moved ``offset_e_m`` to the east, seq 500 ahead,
  unsigned (what any process on the bus can publish);
- ``wrong_key``: the same, signed with a key that is not the swarm's;
- ``replay``: a genuine state captured 20 states earlier, re-published as it was;
- ``bumped_seq``: that one with its seq 500 ahead under its old signature.

Genuine states are told apart with ``verify_key`` (the run's key, None for an unsigned
run): the test's own check only, never used to sign. Its own puts never come back to
it (remote origin only), so on an unsigned bus it never answers its own forgeries.

``fly_under_attack`` runs a flight function in a thread while the attacker polls the
bus, with a deadline; the verdict is then the tlogs' (swarm.report.run_report).
"""
from __future__ import annotations

import json
import threading
import time

import zenoh
from companion_support import FAR_CELL
from test_security_codec import rebuild_with_seq

from messages.bus import (
    all_states_selector,
    all_status_selector,
    decode_state,
    decode_status,
    encode_state,
    parse_key,
    state_key,
)
from messages.signing import BusSigner

ALL_KINDS = ("unsigned", "wrong_key", "replay", "bumped_seq")
SEQ_AHEAD = 500       # 10 s of B1's 50 Hz stream: a follower that takes one is fooled long
CAPTURE_LAG = 20      # a replayed state is this many states old (~0.4 s): everyone has newer


class Attacker:
    def __init__(self, swarm: str, zenoh_port: int, verify_key: bytes | None,
                 kinds: tuple[str, ...] = ALL_KINDS, offset_e_m: float = 30.0):
        cfg = zenoh.Config()
        cfg.insert_json5("mode", '"peer"')
        cfg.insert_json5("scouting/multicast/enabled", "false")
        cfg.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{zenoh_port}"]))
        self.swarm, self.verify_key = swarm, verify_key
        self.kinds, self.offset_e_m = kinds, offset_e_m
        self.session = zenoh.open(cfg)
        self.states = self.session.declare_subscriber(
            all_states_selector(swarm), zenoh.handlers.RingChannel(4096),
            allowed_origin=zenoh.Locality.REMOTE)
        self.status = self.session.declare_subscriber(all_status_selector(swarm),
                                                      zenoh.handlers.RingChannel(4096))
        self.genuine: list[bytes] = []
        self.sent = {k: 0 for k in kinds}
        self.counters: dict[int, dict] = {}
        self.leaders: dict[int, set] = {}

    def _decode(self, frame: bytes):
        # A fresh signer each time: the test's check must not keep a replay table.
        signer = BusSigner(self.verify_key) if self.verify_key is not None else None
        return decode_state(frame, self.swarm, 1, signer)

    def poll(self) -> None:
        while (s := self.states.try_recv()) is not None:
            key = parse_key(str(s.key_expr))
            data = s.payload.to_bytes()
            if key is None or key.sysid != 1:
                continue
            if self._decode(data) is not None:
                self.genuine.append(data)
                self._attack()
        while (s := self.status.try_recv()) is not None:
            st = decode_status(s.payload.to_bytes(), self.swarm)
            if st is not None:
                self.counters[st.sysid] = dict(st.counters)
                if any(self.sent.values()):     # from the first attack on
                    self.leaders.setdefault(st.sysid, set()).add(st.leader_sysid)

    def _attack(self) -> None:
        if len(self.genuine) < CAPTURE_LAG:
            return
        kind = self.kinds[sum(self.sent.values()) % len(self.kinds)]
        old = self.genuine[-CAPTURE_LAG]
        last = self._decode(self.genuine[-1])
        if kind in ("unsigned", "wrong_key"):
            # Plausible: B1's newest state moved east, seq far ahead.
            n, e, d = last.pos_ned_m
            forged = type(last)(1, last.seq + SEQ_AHEAD, last.time_utc_s + 0.02,
                                (n, e + self.offset_e_m, d), last.vel_ned_mps,
                                last.lat_deg, last.lon_deg, last.alt_m)
            frame = encode_state(forged, self.swarm,
                                 BusSigner(bytes(32)) if kind == "wrong_key" else None)
        elif kind == "replay":
            frame = old
        else:
            frame = rebuild_with_seq(old, last.seq + SEQ_AHEAD)
        self.session.put(state_key(self.swarm, 1, FAR_CELL), frame)
        self.sent[kind] += 1

    def close(self) -> None:
        self.states.undeclare()
        self.status.undeclare()
        self.session.close()


def fly_under_attack(fly, make_attacker, deadline_s: float = 90.0):
    """Run ``fly()`` in a thread; once it runs, ``make_attacker()`` (which may wait for
    what the run writes first, e.g. its key) and poll the attacker until the flight
    ends. Returns (attacker, fly's result, wall seconds); re-raises fly's exception."""
    result: list = []
    errors: list[BaseException] = []

    def run():
        try:
            result.append(fly())
        except BaseException as e:  # noqa: BLE001 - re-raised in the test's thread
            errors.append(e)
    t0 = time.monotonic()
    runner = threading.Thread(target=run, daemon=True)
    runner.start()
    try:
        attacker = make_attacker()
    except BaseException:
        runner.join(deadline_s)           # the run ends by itself; its children with it
        raise
    try:
        while runner.is_alive():
            attacker.poll()
            runner.join(0.005)            # polling the bus while the run goes on
            assert time.monotonic() - t0 < deadline_s, "the run did not end"
        attacker.poll()
    finally:
        attacker.close()
        runner.join(30)
    if errors:
        raise errors[0]
    return attacker, (result[0] if result else None), time.monotonic() - t0
