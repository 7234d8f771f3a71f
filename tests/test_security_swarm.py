"""Signed swarm runs end to end. The scenario's [security] key_file checks (one-line
errors naming the key, the value and what was expected); a signed three-vehicle
distributed run (formation-sitl + one formation-companion each, real UDP and Zenoh)
flown while a raw Zenoh session without the key keeps publishing forged and replayed B1
states on the same bus (tests/attack_support.py): the followers refuse and count them
and the run meets its criteria. And the default: formation-swarm run with no key signs
the bus with a fresh key of its own, so the same keyless attack moves nobody, while the
run the user chose to leave unsigned (--insecure) is steered by it; both judged from
the SITL's tlogs."""
from __future__ import annotations

import json
import os
import shutil
import stat

import pytest
from attack_support import Attacker, fly_under_attack
from companion_support import swarm_id, wait_for, write_scenario
from judge_support import criteria_failures

from companion.cli import UNSIGNED_WARNING
from messages.config import ConfigError
from swarm.cli import main as swarm_main
from swarm.report.run_report import SCENARIO_COPY, report
from swarm.run.distributed import run_distributed
from swarm.run.ports import Ports
from swarm.run.security import RUN_KEY, run_keys
from swarm.scenario import file as scenario_mod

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


def test_signed_distributed_run_under_attack_meets_its_criteria(tmp_path):
    key = os.urandom(32)
    swarm = swarm_id()
    path = _scenario(tmp_path, key=key, swarm=swarm)
    sc = scenario_mod.load(path)
    ports = Ports.free(max(sc.sysids))
    out = tmp_path / "run"
    out.mkdir()
    shutil.copyfile(path, out / SCENARIO_COPY)      # as formation-swarm run does
    attacker, _, wall = fly_under_attack(lambda: run_distributed(sc, out, None, 4.0, ports=ports),
                                         lambda: Attacker(swarm, ports.zenoh, key))
    m = report(out, "distributed", figures=False)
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
    assert all(_signed(f) for f in _tlog_frames(out / "vehicle_2.tlog", 200))


def _tlog_frames(path, n: int) -> list:
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(path))
    frames = [log.recv_msg() for _ in range(n)]
    assert all(f is not None for f in frames)
    return frames


def _signed(frame) -> bool:
    buf = frame.get_msgbuf()
    return buf[0] == 0xFD and bool(buf[2] & 1)     # MAVLink 2, incompat flag SIGNED


# --------------------------------------------------------------- secure by default

def test_run_keys_scenario_wins_default_is_fresh_0600_insecure_is_none(tmp_path):
    scenario_key = tmp_path / "mine.key"
    scenario_key.write_bytes(b"s" * 32)
    keys = run_keys(scenario_key, "s.toml: security.key_file", tmp_path / "a", insecure=True)
    assert (keys.bus_key, keys.links_signed, keys.origin) == (b"s" * 32, True, "scenario")
    assert run_keys(None, "", tmp_path, insecure=True).bus_key is None
    made = []
    for d in ("b", "c"):
        (tmp_path / d).mkdir()
        keys = run_keys(None, "", tmp_path / d, insecure=False)
        path = tmp_path / d / RUN_KEY
        assert keys.key_file == path and not keys.links_signed and keys.origin == "run"
        assert path.read_bytes() == keys.bus_key and len(keys.bus_key) == 32
        assert stat.S_IMODE(path.stat().st_mode) == 0o600
        made.append(keys.bus_key)
    assert made[0] != made[1]          # fresh per run: 2**-256 to collide
    # A file already there may be someone's key: refused, never overwritten.
    with pytest.raises(ConfigError, match="already exists"):
        run_keys(None, "", tmp_path / "b", insecure=False)
    assert (tmp_path / "b" / RUN_KEY).read_bytes() == made[0]


def test_insecure_with_a_scenario_key_keeps_the_key_and_says_so(tmp_path, capsys):
    from swarm.commands import _run_keys
    sc = scenario_mod.load(_scenario(tmp_path, key=b"k" * 32))
    (tmp_path / "out").mkdir()
    keys = _run_keys(sc, tmp_path / "out", True, None)
    assert keys.bus_key == b"k" * 32 and keys.links_signed
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--insecure ignored" in err and "key_file" in err, err
    assert not (tmp_path / "out" / RUN_KEY).exists()


# The issue's attack: a keyless process publishes B1's state 50 m to the east with a
# newer payload seq, answering every genuine B1 state (so at B1's own 50 Hz).
GHOST_OFFSET_E_M = 50.0


def _cli_run_under_attack(tmp_path, monkeypatch, capsys, *options: str):
    """formation-swarm run under the attack: (run folder, exit status, metrics, attacker,
    the run's stderr)."""
    swarm = swarm_id()
    path = _scenario(tmp_path, security=None, swarm=swarm)
    ports = Ports.free(3)
    # formation-swarm picks free ports itself; the attacker must know the bus's.
    monkeypatch.setattr(Ports, "free", classmethod(lambda cls, n: ports))
    out = tmp_path / "run"
    key_path = out / RUN_KEY

    def attacker():
        key = None              # the test's check of genuine states, never used to sign
        if "--insecure" not in options:
            wait_for(lambda: key_path.exists() and key_path.stat().st_size == 32, 30.0,
                     "the run's key")
            key = key_path.read_bytes()
        return Attacker(swarm, ports.zenoh, key, kinds=("unsigned",),
                        offset_e_m=GHOST_OFFSET_E_M)
    argv = ["run", str(path), "--speedup", "4", "--out", str(out), "--quiet", "--no-figures",
            *options]
    attacker, rc, wall = fly_under_attack(lambda: swarm_main(argv), attacker)
    m = json.loads((out / "metrics.json").read_text())      # from the tlogs alone
    err = capsys.readouterr().err
    worst = max(m["followers"].values(), key=lambda f: f.get("distance_err_max_m", 0.0))
    lines = [f"\n{' '.join(options) or 'default'} run under the ghost attack: {wall:.1f} s "
          f"wall, exit {rc}, forged states sent {attacker.sent['unsigned']}; worst distance "
          f"error {worst['distance_err_max_m']:.3f} m, worst azimuth error "
          f"{max(f['azimuth_err_max_deg'] for f in m['followers'].values()):.1f} deg, "
          f"closest pair {m['min_separation_m']:.2f} m"]
    for s in (2, 3):
        c = attacker.counters[s]
        lines.append(f"  B{s}: bus_signed {c['bus_signed']}, bus_unsigned {c['bus_unsigned']}, "
                     f"states_accepted {c['states_accepted']}, states_stale {c['states_stale']}")
    with capsys.disabled():
        print("\n".join(lines))
    return out, rc, m, attacker, err


def test_default_run_signs_the_bus_with_its_own_key_and_keeps_its_slots(tmp_path, monkeypatch,
                                                                        capsys):
    out, rc, m, attacker, err = _cli_run_under_attack(tmp_path, monkeypatch, capsys)
    assert criteria_failures(m) == [] and rc == (0 if m["passed"] else 1), m["failures"]
    assert "WARNING" not in err, err
    key_path = out / RUN_KEY
    assert len(key_path.read_bytes()) == 32 and stat.S_IMODE(key_path.stat().st_mode) == 0o600
    assert attacker.sent["unsigned"] >= 100
    for s in (2, 3):
        c = attacker.counters[s]
        assert c["bus_signed"] == 1 and c["bus_unsigned"] > 0, c
        assert attacker.leaders[s] == {1}, attacker.leaders
        assert UNSIGNED_WARNING not in (out / f"companion_{s}.log").read_text()
        # Within the scenario's tolerance, against a ghost 25 tolerances away.
        assert m["followers"][f"B{s}"]["distance_err_max_m"] < 2.0
    # The MAVLink links stay unsigned by default, so a ground station needs no key.
    assert not any(_signed(f) for f in _tlog_frames(out / "vehicle_2.tlog", 200))


def test_insecure_run_says_so_and_the_ghost_pulls_the_followers_away(tmp_path, monkeypatch,
                                                                     capsys):
    out, rc, m, attacker, err = _cli_run_under_attack(tmp_path, monkeypatch, capsys,
                                                      "--insecure")
    assert rc == 1 and not m["passed"]
    assert "WARNING: bus UNSIGNED (--insecure)" in err, err
    assert not (out / RUN_KEY).exists()
    assert attacker.sent["unsigned"] >= 100
    for s in (2, 3):
        c = attacker.counters[s]
        assert c["bus_signed"] == 0 and c["bus_unsigned"] == 0, c
        log = (out / f"companion_{s}.log").read_text()
        assert log.count(UNSIGNED_WARNING) == 1, log
    # A follower that took the ghost for B1 flies its slot 50 m east of the real B1: 10 m
    # behind-and-beside the ghost at 20 deg is 47-54 m from B1 (|(-9.4, 50 -+ 3.4)|),
    # 37-44 m off the 10 m distance once it gets there. Judged at half the offset
    # (12x the scenario's 2 m tolerance), so a follower still on its way counts.
    worst = max(f["distance_err_max_m"] for f in m["followers"].values())
    assert worst > GHOST_OFFSET_E_M / 2

