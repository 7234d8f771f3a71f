"""formation-swarm watch on a real Zenoh bus: two watcher processes (one without the
swarm key, one with it) join the test's session, which publishes what companions
publish (signed summaries, statuses) and then the bus tests' hostile corpus on the
watched keys. Without the key the vehicles are drawn, marked unverified; with it,
verified, and forged states do not move them; garbage is counted, never crashes a
watcher, and the frames go on."""
from __future__ import annotations

import json
import math
import os
import random
import subprocess
import sys
import time
import urllib.request

import zenoh
from browser_support import stop
from companion_support import free_port, swarm_id, wait_for, zenoh_config
from fuzz_support import corpus, hostile_states

from messages.bus import (
    VehicleState,
    VehicleStatus,
    alive_key,
    encode_state,
    encode_status,
    status_key,
    summary_key,
    swarm_tag,
)
from messages.signing import BusSigner

SEED = 2323
UTC0 = 1.8e9
V = (1, 2, 3, 4, 5)


def _frame(url: str):
    with urllib.request.urlopen(url + "frame.json", timeout=5) as r:
        text = r.read().decode()
    assert "NaN" not in text and "Infinity" not in text
    return json.loads(text)


def _watcher(args: list[str], log) -> tuple[subprocess.Popen, str]:
    p = subprocess.Popen([sys.executable, "-m", "swarm.cli", "watch", *args], stdout=subprocess.PIPE,
                         stderr=log, text=True)
    line = p.stdout.readline()            # "watch: URL  (Ctrl-C to stop)", or EOF if it failed
    assert line.startswith("watch: http://127.0.0.1:"), line
    return p, line.split()[1]


def test_watch_signed_swarm_with_and_without_the_key_and_hostile_bus(tmp_path):
    swarm = swarm_id()
    key = os.urandom(32)
    (tmp_path / "swarm.key").write_bytes(key)
    port = free_port()
    session = zenoh.open(zenoh_config(listen=[port]))
    procs = []
    log = open(tmp_path / "watch.log", "w")
    try:
        common = ["paper_v5", "--swarm", swarm, "--zenoh-connect", f"tcp/127.0.0.1:{port}"]
        p_nokey, url_nokey = _watcher(common, log)
        procs.append(p_nokey)
        p_key, url_key = _watcher(common + ["--bus-key", str(tmp_path / "swarm.key")], log)
        procs.append(p_key)
        signer = BusSigner(key)
        tokens = [session.liveliness().declare_token(alive_key(swarm, s)) for s in V]
        t = [0.0]
        seq = [0]
        t_start = time.monotonic()

        def publish():
            # Stamped on the wall clock, as a companion's are: a frame of now is one of
            # the newest states.
            t[0] = time.monotonic() - t_start
            seq[0] += 1
            for s in V:
                pos = (15.0 * t[0] - 10.0 * s, 10.0 * s, -100.0)
                st = VehicleState(s, seq[0], UTC0 + t[0], pos, (15.0, 0.0, 0.0), 47.39, 8.54, 500.0)
                session.put(summary_key(swarm, s), encode_state(st, swarm, signer))
                session.put(status_key(swarm, s), encode_status(VehicleStatus(
                    s, seq[0], UTC0 + t[0], "main_leader" if s == 1 else "follower",
                    None if s == 1 else 1, (0.1, 0.2, 0.3, 0.0), 0.4, {"bus_signed": 1}), swarm))

        def drawn(url, verified):
            publish()
            f = _frame(url)
            rows = f["vehicles"] if f else []
            return len(rows) == 5 and all(r["verified"] is verified and r["bus_signed"] == 1
                                          for r in rows) and f
        f = wait_for(lambda: drawn(url_nokey, False), 30.0, "5 vehicles drawn unverified without the key")
        assert all(r["state"] == "formation" for r in f["vehicles"])
        f = wait_for(lambda: drawn(url_key, True), 30.0, "5 vehicles drawn verified with the key")
        assert not any(f["drops"].values())         # genuine signed states: nothing refused

        # The hostile corpus on the watched keys: garbage bytes, mutated genuine frames,
        # well-formed states with hostile values, MAVLink datagrams of every kind,
        # unsigned forgeries, broken statuses, and keys outside the layout.
        rng = random.Random(SEED)
        good = encode_state(VehicleState(2, 10**6, UTC0 + 1.0, (0.0, 0.0, -100.0), (15.0, 0.0, 0.0),
                                         47.39, 8.54, 500.0), swarm, signer)
        bad: list[tuple[str, bytes]] = []
        bad += [(summary_key(swarm, 2), rng.randbytes(rng.randrange(0, 300))) for _ in range(100)]
        for _ in range(100):
            b = bytearray(good)
            bit = rng.randrange(8 * len(b))
            b[bit // 8] ^= 1 << (bit % 8)
            bad.append((summary_key(swarm, 2), bytes(b)))
        bad += [(summary_key(swarm, 3), h) for h in hostile_states(rng, 150, 3, swarm_tag(swarm), 10**6)]
        bad += [(summary_key(swarm, 4), d.data) for d in corpus(rng, 150, (4, 191), (4, 1), [good])]
        forged = encode_state(VehicleState(5, 10**7, UTC0 + 1e4, (5000.0, 5000.0, -100.0),
                                           (15.0, 0.0, 0.0), 47.39, 8.54, 500.0), swarm)
        bad += [(summary_key(swarm, 5), forged)] * 20
        bad += [(status_key(swarm, 2), rng.randbytes(rng.randrange(0, 5000))) for _ in range(60)]
        bad += [(status_key(swarm, 3), b'{"v": 2, "sysid": NaN}')] * 5
        bad += [(f"swarm/{swarm}/vehicle/{k}/summary", good) for k in ("01", "0", "255", "x")]
        rng.shuffle(bad)
        for k, payload in bad:       # BLOCK: a burst the default would drop in part
            session.put(k, payload, congestion_control=zenoh.CongestionControl.BLOCK)
        odd = [session.liveliness().declare_token(f"swarm/{swarm}/alive/{k}") for k in ("0", "x", "999")]

        def recovered(url, verified):
            """Every vehicle drawn where its genuine states put it, at their time."""
            f = drawn(url, verified)
            return f and f["utc_s"] > UTC0 + t[0] - 0.5 and all(
                all(math.isfinite(x) for x in r["pos_ned_m"])
                and abs(r["pos_ned_m"][1] - 10.0 * r["sysid"]) < 1.0 for r in f["vehicles"]) and f
        for url, verified in ((url_nokey, False), (url_key, True)):
            f = wait_for(lambda: recovered(url, verified), 20.0, f"frames going on after the corpus ({url})")
            assert {r["sysid"] for r in f["vehicles"]} == set(V)
        assert p_nokey.poll() is None and p_key.poll() is None
        # The keyed watcher counts every refusal, once the corpus has all come through
        # (the bus delivers each key's samples in order, not all keys' in one order).
        def counted():
            publish()
            d = _frame(url_key)["drops"]
            return d["bad_status"] == 65 and d["bad_key"] == 4 + len(odd) and d
        drops = wait_for(counted, 20.0, "the keyed watcher's drops to count the whole corpus")
        assert drops["bad_state"] >= 100 + 150          # the random bytes, the hostile values
        assert drops["unverified_ignored"] >= 20         # the unsigned forgeries of B5
        assert drops["replayed"] == 0
        for tok in tokens + odd:
            tok.undeclare()
    finally:
        stop(*procs)
        log.close()
        session.close()
    assert all(p.returncode == 0 for p in procs), (tmp_path / "watch.log").read_text()


def test_watch_and_view_bad_input_is_one_line_and_exit_2(tmp_path):
    cases = [
        (["watch", "--zenoh-connect", "tcp/127.0.0.1:7447"], "expected a SCENARIO or --swarm ID"),
        (["watch", "paper_v5", "--zenoh-connect", "nowhere"], "--zenoh-connect nowhere: expected"),
        (["watch", "paper_v5", "--swarm", "a/b", "--zenoh-connect", "tcp/127.0.0.1:7447"], "--swarm"),
        (["watch", "paper_v5", "--zenoh-connect", "tcp/127.0.0.1:7447", "--port", "70000"],
         "--port 70000: expected a TCP port"),
        (["watch", "paper_v5", "--zenoh-connect", "tcp/127.0.0.1:7447", "--bus-key",
          str(tmp_path / "none.key")], "--bus-key: cannot read"),
        (["view", str(tmp_path)], "no scenario.toml"),
        (["view", str(tmp_path / "missing")], "not a run folder"),
        (["run", "paper_v5", "--watch", "--watch-port", "-1"], "--watch-port -1"),
    ]
    for args, says in cases:
        r = subprocess.run([sys.executable, "-m", "swarm.cli", *args], capture_output=True,
                           text=True, timeout=60)
        assert r.returncode == 2 and says in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr
