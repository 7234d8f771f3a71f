"""swarm.scenario.faults and swarm.run.lockstep_models: the [[faults]] format, refusals that name key, value
and expectation, and the bus / companion models checked against hand-worked numbers."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from repo_support import REPO

from messages.bus import VehicleState
from messages.config import ConfigError
from swarm.run.lockstep_models import BusModel, CompanionModel
from swarm.scenario.faults import (
    BusDrop,
    BusLatency,
    KillCompanion,
    LinkCut,
    LoseVehicle,
    PositionNoise,
    load_faults,
)

SYSIDS = (1, 2, 3, 4, 5)


def _plan(*tables):
    return load_faults(list(tables), "test.toml", SYSIDS, main_leader=1)


def test_every_kind_parses_to_its_values():
    plan = _plan({"kind": "kill_companion", "sysid": 2, "at_s": 30},
                 {"kind": "lose_vehicle", "sysid": 4, "at_s": 12.5},
                 {"kind": "link_cut", "sysid": 3, "at_s": 30, "duration_s": 3},
                 {"kind": "bus_drop", "fraction": 0.2, "sysid": 5, "direction": "to", "seed": 9},
                 {"kind": "bus_latency", "mean_ms": 100, "jitter_ms": 50, "from_s": 5, "until_s": 9},
                 {"kind": "position_noise", "sigma_m": 0.3})
    kill, lose, cut, drop, lat, noise = plan.faults
    assert kill == KillCompanion(2, 30.0) and lose == LoseVehicle(4, 12.5)
    assert cut == LinkCut(3, 30.0, 3.0) and cut.holds(32.99) and not cut.holds(33.0)
    assert isinstance(drop, BusDrop)
    assert (drop.fraction, drop.sysid, drop.direction, drop.seed) == (0.2, 5, "to", 9)
    assert isinstance(lat, BusLatency) and (lat.mean_s, lat.jitter_s) == (0.1, 0.05)
    assert lat.window.holds(5.0) and not lat.window.holds(9.0) and lat.sysid is None
    assert isinstance(noise, PositionNoise) and noise.sigma_m == 0.3
    assert [f.sysid for f in plan.departures] == [4, 2]


@pytest.mark.parametrize("table,words", [
    ({"kind": "melt"}, ["kind", "'melt'", "expected one of"]),
    ({"kind": "kill_companion", "sysid": 9, "at_s": 1}, ["sysid = 9", "expected a vehicle"]),
    ({"kind": "kill_companion", "sysid": 1, "at_s": 1}, ["sysid = 1", "main leader"]),
    ({"kind": "lose_vehicle", "sysid": 2}, ["at_s", "missing"]),
    ({"kind": "link_cut", "sysid": 3, "at_s": 1, "duration_s": 0}, ["duration_s = 0", "> 0"]),
    ({"kind": "bus_drop", "fraction": 1.5}, ["fraction = 1.5", "<= 1.0"]),
    ({"kind": "bus_drop", "fraction": 0.1, "direction": "to"}, ["direction", "needs a sysid"]),
    ({"kind": "bus_latency", "mean_ms": 10, "jitter_ms": 20}, ["jitter_ms = 20", "<= mean_ms"]),
    ({"kind": "bus_drop", "fraction": 0.1, "from_s": 5, "until_s": 2}, ["until_s = 2", "> from_s"]),
    ({"kind": "wind", "turbulence": "light"}, ["kind = 'wind'", "[environment]", "expected"]),
    ({"kind": "position_noise", "sigma_m": 0.1, "sigmaa": 1}, ["unknown key", "sigmaa"]),
])
def test_a_bad_fault_names_key_value_and_expectation(table, words):
    with pytest.raises(ConfigError) as e:
        _plan(table)
    assert "faults[0]" in str(e.value)
    for w in words:
        assert w in str(e.value)


def test_two_departures_of_one_vehicle_are_refused():
    with pytest.raises(ConfigError, match="leaves twice"):
        _plan({"kind": "lose_vehicle", "sysid": 2, "at_s": 1},
              {"kind": "kill_companion", "sysid": 2, "at_s": 2})


def test_cli_refuses_a_bad_fault_without_traceback_and_a_lockstep_fault_distributed(tmp_path):
    base = (REPO / "configs" / "paper_v5.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(base + '\n[[faults]]\nkind = "bus_drop"\nfraction = -0.1\n')
    r = subprocess.run([sys.executable, "-m", "swarm.cli", "run", str(bad), "--lockstep",
                        "--out", str(tmp_path / "x")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "faults[0].fraction = -0.1" in r.stderr and "expected" in r.stderr
    dist = tmp_path / "dist.toml"
    dist.write_text(base + '\n[[faults]]\nkind = "bus_drop"\nfraction = 0.1\n')
    r = subprocess.run([sys.executable, "-m", "swarm.cli", "run", str(dist), "--out",
                        str(tmp_path / "y")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "bus_drop" in r.stderr and "--lockstep" in r.stderr
    assert "Traceback" not in r.stderr


def _state(sysid, seq, t):
    return VehicleState(sysid, seq, t, np.array([float(seq), 0.0, -100.0]), np.zeros(3),
                        47.0, 8.0, 100.0, True)


def test_bus_drop_fraction_and_seed():
    plan = _plan({"kind": "bus_drop", "fraction": 0.2, "seed": 4})
    got = []
    for trial in range(2):
        bus = BusModel(plan, list(SYSIDS))
        arrived = [len(bus.deliver(0, 1, _state(1, k + 1, 0.02 * k), 0.02 * k)) for k in range(20000)]
        got.append(arrived)
    assert got[0] == got[1]                              # same seed, same drops
    # Binomial(20000, 0.2): std of the fraction 0.0028; 4 sigma.
    assert 1.0 - np.mean(got[0]) == pytest.approx(0.2, abs=0.012)


def test_bus_drop_only_on_the_named_link_direction():
    plan = _plan({"kind": "bus_drop", "fraction": 1.0, "sysid": 3, "direction": "to"})
    bus = BusModel(plan, list(SYSIDS))
    assert bus.deliver(0, 2, _state(1, 1, 0.0), 0.0) == []      # 1 -> 3: dropped
    assert len(bus.deliver(2, 0, _state(3, 1, 0.0), 0.0)) == 1  # 3 -> 1: passes


def test_latency_delivers_on_the_first_tick_at_or_after_arrival():
    # 100 ms, no jitter, 50 Hz ticks: sent at 0.0 s, it comes out at the 5th tick (0.10 s).
    bus = BusModel(_plan({"kind": "bus_latency", "mean_ms": 100.0}), list(SYSIDS))
    out = {}
    for k in range(10):
        t = 0.02 * k
        for st in bus.deliver(0, 1, _state(1, k + 1, t) if k == 0 else None, t):
            out[st.seq] = t
    assert out == {1: pytest.approx(0.10)}


def test_latency_jitter_bounds_and_reordering():
    # 100 +- 50 ms uniform: every delay in [50, 150] ms, quantised up to the next 20 ms
    # tick, so observed delays lie in [60, 160] ms; consecutive states 20 ms apart with
    # 100 ms of spread overtake each other often.
    bus = BusModel(_plan({"kind": "bus_latency", "mean_ms": 100.0, "jitter_ms": 50.0, "seed": 1}),
                   list(SYSIDS))
    sent, order, delays = {}, [], []
    for k in range(3000):
        t = 0.02 * k
        st = _state(1, k + 1, t) if k < 2900 else None
        if st is not None:
            sent[st.seq] = t
        for a in bus.deliver(0, 1, st, t):
            order.append(a.seq)
            delays.append(t - sent[a.seq])
    assert len(order) == 2900 and sorted(order) == list(range(1, 2901))
    assert min(delays) >= 0.06 - 1e-9 and max(delays) <= 0.16 + 1e-9
    assert np.mean(delays) == pytest.approx(0.11, abs=0.005)     # mean 100 + half a tick
    assert bus.counters["reordered"] > 300


def test_position_noise_has_the_given_sigma_and_only_on_the_sender_named():
    comps = CompanionModel(_plan({"kind": "position_noise", "sigma_m": 0.5, "sysid": 2}),
                           list(SYSIDS), lease_s=1.0)
    st2 = [comps.publish(1, _state(2, k + 1, 0.0), 0.0) for k in range(4000)]
    err = np.array([s.pos_ned_m - np.array([float(s.seq), 0.0, -100.0]) for s in st2])
    assert np.std(err) == pytest.approx(0.5, rel=0.05) and abs(np.mean(err)) < 0.03
    same = comps.publish(0, _state(1, 1, 0.0), 0.0)
    assert same.pos_ned_m.tolist() == [1.0, 0.0, -100.0]


def test_companion_model_tokens_and_link():
    plan = _plan({"kind": "kill_companion", "sysid": 2, "at_s": 10.0},
                 {"kind": "lose_vehicle", "sysid": 4, "at_s": 10.0},
                 {"kind": "link_cut", "sysid": 3, "at_s": 5.0, "duration_s": 3.0})
    comps = CompanionModel(plan, list(SYSIDS), lease_s=1.0)
    assert comps.running(2, 4.99) and not comps.running(2, 5.0) and comps.alive(2, 5.0)
    assert comps.running(2, 8.0)
    assert comps.alive(1, 9.99) and not comps.alive(1, 10.0) and not comps.alive(3, 10.0)
    # A killed companion's token goes at once; a lost one's lapses one lease later.
    assert comps.tokens_lost(9.99) == [] and comps.tokens_lost(10.0) == [2]
    assert comps.tokens_lost(10.99) == [] and comps.tokens_lost(11.0) == [4]
