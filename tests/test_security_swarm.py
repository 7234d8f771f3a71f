"""[security] key_file end to end: the scenario's key checks (one-line errors naming the
key, the value and what was expected), and a signed three-vehicle distributed run
(formation-sitl + one formation-companion each, real UDP and Zenoh) flown while a raw
Zenoh session without the key keeps publishing forged and replayed B1 states on the
same bus: the followers refuse and count them and the run meets its criteria."""
from __future__ import annotations

import json
import os
import shutil
import threading
import time

import pytest
import zenoh
from companion_support import swarm_id, write_scenario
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
from swarm import scenario as scenario_mod
from swarm.cli import main as swarm_main
from swarm.distributed import Ports, run_distributed
from swarm.report import SCENARIO_COPY, report

# Loose enough for a loaded 2-core machine (the distributed loop has real latency), tight
# enough to catch one accepted forgery: it puts B1 30 m to the side with a seq 500 ahead,
# so a follower would chase the ghost for 10 s.
SHORT_RUN = """
[run]
duration_s = 24.0
[acceptance]
from_s = 16.0
distance_tol_m = 2.0
azimuth_tol_deg = 4.0
elevation_tol_deg = 4.0
min_separation_m = 2.0
settle_max_s = 20.0
"""

def _scenario(tmp_path, security: str | None = '[security]\nkey_file = "swarm.key"\n',
              key: bytes | None = None, swarm: str | None = None):
    # max_state_age_s 2 (vehicle clock, 0.5 s of wall at x4): a CPU-starved leader
    # companion on a loaded 2-core machine must not count as lost, the attack is the test.
    path = write_scenario(tmp_path / "s.toml", swarm or swarm_id(), [1, 2, 3],
                          companion={"max_state_age_s": 2.0})
    if key is not None:
        (tmp_path / "swarm.key").write_bytes(key)
    path.write_text(path.read_text() + SHORT_RUN + ("\n" + security if security else ""))
    return path


@pytest.mark.parametrize("security, key, words", [
    ('[security]\nkey_file = "swarm.key"\n', None, ["security.key_file = 'swarm.key'", "cannot read",
                                                     "exactly 32 bytes"]),
    ('[security]\nkey_file = "swarm.key"\n', b"k" * 31, ["security.key_file", "31 bytes",
                                                         "exactly 32"]),
    ('[security]\nkey_file = "."\n', None, ["security.key_file = '.'", "cannot read"]),
    ('[security]\n', None, ["security.key_file: missing"]),
    ('[security]\nkey_file = "swarm.key"\nkey = "abc"\n', b"k" * 32, ["security", "unknown key(s) key"]),
    ('[security]\nkey_file = 32\n', None, ["security.key_file = 32", "expected a string"]),
])
def test_bad_key_config_is_one_line_exit_2(tmp_path, capsys, security, key, words):
    path = _scenario(tmp_path, security, key)
    assert swarm_main(["run", str(path), "--lockstep", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    for w in words:
        assert w in err, err
    assert not (tmp_path / "out" / "metrics.json").exists()


def test_companion_cli_key_errors_exit_2(tmp_path):
    from companion.cli import main as companion_main
    path = _scenario(tmp_path, None)
    (tmp_path / "short.key").write_bytes(b"x" * 5)
    assert companion_main(["--sysid", "2", "--config", str(path), "--signing-key",
                           str(tmp_path / "short.key")]) == 2
    assert companion_main(["--sysid", "2", "--config", str(path), "--signing-key",
                           str(tmp_path / "none.key")]) == 2


class Attacker:
    """A raw Zenoh session with no key on the run's bus (the launcher's loopback
    endpoint, multicast off): records genuine B1 states and statuses, and answers each
    new genuine B1 state with one attack, in turn: a forged state unsigned, the same
    signed with a wrong key, a genuine state captured earlier re-published, and that one
    with its seq bumped under the old signature."""

    KINDS = ("unsigned", "wrong_key", "replay", "bumped_seq")

    def __init__(self, swarm: str, zenoh_port: int, key: bytes):
        cfg = zenoh.Config()
        cfg.insert_json5("mode", '"peer"')
        cfg.insert_json5("scouting/multicast/enabled", "false")
        cfg.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{zenoh_port}"]))
        self.swarm, self.verify = swarm, BusSigner(key)     # the test's own check only
        self.session = zenoh.open(cfg)
        self.states = self.session.declare_subscriber(all_states_selector(swarm),
                                                      zenoh.handlers.RingChannel(4096))
        self.status = self.session.declare_subscriber(all_status_selector(swarm),
                                                      zenoh.handlers.RingChannel(4096))
        self.genuine: list[bytes] = []
        self.sent = {k: 0 for k in self.KINDS}
        self.counters: dict[int, dict] = {}
        self.leaders: dict[int, set] = {}

    def poll(self) -> None:
        while (s := self.states.try_recv()) is not None:
            key = parse_key(str(s.key_expr))
            data = s.payload.to_bytes()
            if key is None or key.sysid != 1:
                continue
            if decode_state(data, self.swarm, 1, self.verify) is not None:
                self.genuine.append(data)
                self._attack()
        while (s := self.status.try_recv()) is not None:
            st = decode_status(s.payload.to_bytes(), self.swarm)
            if st is not None:
                self.counters[st.sysid] = dict(st.counters)
                if any(self.sent.values()):     # from the first attack on
                    self.leaders.setdefault(st.sysid, set()).add(st.leader_sysid)

    def _attack(self) -> None:
        if len(self.genuine) < 20:
            return
        kind = self.KINDS[sum(self.sent.values()) % len(self.KINDS)]
        old = self.genuine[-20]               # ~0.4 s old: every receiver has seen newer
        last = decode_state(self.genuine[-1], self.swarm, 1, BusSigner(self.verify.key))
        if kind in ("unsigned", "wrong_key"):
            # Plausible: B1's newest state 30 m to the east, seq far ahead.
            forged = type(last)(1, last.seq + 500, last.time_utc_s + 0.02,
                                (last.pos_ned_m[0], last.pos_ned_m[1] + 30.0, last.pos_ned_m[2]),
                                last.vel_ned_mps, last.lat_deg, last.lon_deg, last.alt_m)
            frame = encode_state(forged, self.swarm,
                                 BusSigner(bytes(32)) if kind == "wrong_key" else None)
        elif kind == "replay":
            frame = old
        else:
            frame = rebuild_with_seq(old, last.seq + 500)
        self.session.put(state_key(self.swarm, 1), frame)
        self.sent[kind] += 1

    def close(self) -> None:
        self.states.undeclare()
        self.status.undeclare()
        self.session.close()


def test_signed_distributed_run_under_attack_meets_its_criteria(tmp_path):
    key = os.urandom(32)
    swarm = swarm_id()
    path = _scenario(tmp_path, key=key, swarm=swarm)
    sc = scenario_mod.load(path)
    ports = Ports.free(max(sc.sysids))
    out = tmp_path / "run"
    out.mkdir()
    shutil.copyfile(path, out / SCENARIO_COPY)      # as formation-swarm run does
    errors: list[BaseException] = []

    def fly():
        try:
            run_distributed(sc, out, None, 4.0, ports=ports)
        except BaseException as e:  # noqa: BLE001 - reported by the test
            errors.append(e)
    t0 = time.monotonic()
    runner = threading.Thread(target=fly, daemon=True)
    runner.start()
    attacker = Attacker(swarm, ports.zenoh, key)
    try:
        while runner.is_alive():
            attacker.poll()
            runner.join(0.005)            # polling the bus while the run goes on
            assert time.monotonic() - t0 < 90, "the run did not end"
        attacker.poll()
    finally:
        attacker.close()
        runner.join(30)
    assert not errors, errors
    m = report(out, "distributed")
    wall = time.monotonic() - t0
    print(f"\nsigned distributed run under attack: {wall:.1f} s wall, attacks sent "
          f"{attacker.sent}, passed {m['passed']}")
    for s in (2, 3):
        c = attacker.counters[s]
        print(f"  B{s} refused: bus_unsigned {c['bus_unsigned']}, bus_bad_signature "
              f"{c['bus_bad_signature']}, bus_replayed {c['bus_replayed']}, bus_dropped "
              f"{c['bus_dropped']}, mav_sig_refused {c['mav_sig_refused']}, states_accepted "
              f"{c['states_accepted']}")
        assert c["bus_unsigned"] > 0 and c["bus_bad_signature"] > 0 and c["bus_replayed"] > 0, c
        assert c["bus_dropped"] == 0 and c["mav_sig_refused"] == 0, c
        assert attacker.leaders[s] == {1}, attacker.leaders   # B1, all along
    assert min(attacker.sent.values()) >= 20
    assert m["passed"], m["failures"]
    # The vehicles' links were signed: every frame of the SITL's tlog carries a signature.
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(out / "vehicle_2.tlog"))
    frames = [log.recv_msg() for _ in range(200)]
    assert all(f is not None and f.get_msgbuf()[0] == 0xFD and f.get_msgbuf()[2] & 1
               for f in frames)
