"""Companions on real Zenoh sessions: states exchanged, commands equal to the controller's
on the same states, liveliness fed to the controller, hostile payloads dropped and
counted (seen in the published status)."""
from __future__ import annotations

import math
import os

import numpy as np
import pytest
from companion_support import FAR_CELL, BusWatcher, swarm_id, wait_for, write_scenario
from numpy.testing import assert_allclose
from pymavlink.dialects.v20 import common as mavlink2

from companion.bus_node import as_arrays
from companion.scenario import load_companion_scenario
from formation_testing.fake_autopilot import UTC_START_S
from messages.bus import (
    COMPANION_COMPID,
    STATE_VERSION,
    VehicleState,
    decode_state,
    encode_state,
    state_key,
    swarm_tag,
)


def _sync(c, others) -> None:
    """Step c until it holds the newest state each of ``others`` published."""
    wait_for(lambda: all((st := c.node.controller.peers.get(o.sysid)) is not None
                         and st.seq == o.node.seq for o in others),
             3.0, f"companion {c.sysid} to hold its peers' newest states", c.step)


# A state on every fix (rate_hz): these tests fly one fix at a time and check what each
# companion holds against what it was sent.
EVERY_FIX = {"state_rate_hz": 50.0}


def _expected(path, c, watcher, t_s):
    """The controller called directly on the states c holds (decoded from what the test's
    own session received) and c's own state, the fix it placed at vehicle time t_s (its
    GLOBAL_POSITION_INT: UTC, and positions to 1e-7 deg)."""
    fix = c.node.last_fix
    assert fix is not None and fix.time_utc_s == pytest.approx(UTC_START_S + t_s, abs=1e-6)
    assert fix.pos_ned_m == pytest.approx(c.pos(t_s), abs=0.012)
    ctl = load_companion_scenario(path).controller(c.sysid)
    ctl.start_utc_s = c.node.controller.start_utc_s
    for sysid, held in c.node.controller.peers.items():
        def seen(sysid=sysid, seq=held.seq):
            # The test's session may get a sample a moment after the companion's did.
            watcher.drain()
            decoded = (decode_state(p, watcher.swarm, sysid)
                       for p in watcher.state_payloads.get(sysid, []))
            return next((s for s in decoded if s is not None and s.seq == seq), None)
        st = wait_for(seen, 3.0, f"the test's session to receive {sysid}'s state {held.seq}")
        assert ctl.on_state(as_arrays(st))
    return ctl.update(fix.time_utc_s, fix.pos_ned_m, fix.vel_ned_mps)


def _heard(c, cs):
    """The companions among cs whose states c takes (its bus interest, companion.interest):
    B1 and B4 of the paper's V are 46 m apart, out of each other's cells."""
    return [o for o in cs if o is not c and o.node.interest.cell is not None
            and c.node.interest.wants(o.sysid, o.node.interest.cell)]


def _setpoint(msg) -> np.ndarray:
    return np.array([msg.afx, msg.afy, msg.afz])


def _mesh(cs, watcher, t0_s=1.0):
    """Fly rounds until every companion holds a state of every one it listens to."""
    t = t0_s
    def done():
        watcher.drain()                 # and the test's session hears them all too
        return all(set(c.node.controller.peers) == {o.sysid for o in _heard(c, cs)}
                   and watcher.state_payloads.get(c.sysid) for c in cs)
    while not done():
        for c in cs:
            c.fly(t)
        t += 0.02
        assert t < t0_s + 10.0, "companions never exchanged states"
    return t


def test_two_companions_follower_command_from_leader_state(tmp_path, companions):
    path = write_scenario(tmp_path / "s.toml", swarm_id(), [1, 2], companion=EVERY_FIX)
    cs = companions(path, [1, 2])
    watcher = BusWatcher(cs[1].scenario.swarm_id, list(companions.ports.values()))
    try:
        t = _mesh([cs[1], cs[2]], watcher)
        cs[1].fly(t)
        _sync(cs[2], [cs[1]])
        sp = cs[2].fly(t + 0.02)
        d = _expected(path, cs[2], watcher, t + 0.02)
        assert d.leader_sysid == 1 and d.mode == "formation"
        assert np.linalg.norm(d.accel_ned_mps2) > 0.1      # a real command, not a zero
        assert_allclose(_setpoint(sp), d.accel_ned_mps2.astype(np.float32), rtol=1e-6, atol=1e-6)
    finally:
        watcher.close()


def test_three_companions_chain_commands_match_controller(tmp_path, companions):
    path = write_scenario(tmp_path / "s.toml", swarm_id(), [1, 2, 4], companion=EVERY_FIX)
    cs = companions(path, [1, 2, 4])
    watcher = BusWatcher(cs[1].scenario.swarm_id, list(companions.ports.values()))
    try:
        t = _mesh(list(cs.values()), watcher)
        order = [cs[1], cs[2], cs[4]]
        for i, c in enumerate(order):
            _sync(c, [o for o in _heard(c, order) if o.node.seq > 0])
            t_c = t + 0.005 * i
            sp = c.fly(t_c)
            d = _expected(path, c, watcher, t_c)
            assert_allclose(_setpoint(sp), d.accel_ned_mps2.astype(np.float32),
                            rtol=1e-6, atol=1e-6, err_msg=f"B{c.sysid}")
        assert cs[4].node.decision.leader_sysid == 2
        assert cs[1].node.decision.role == "main_leader"
    finally:
        watcher.close()


def test_vanished_liveliness_reattaches_before_the_state_ages(tmp_path, companions):
    path = write_scenario(tmp_path / "s.toml", swarm_id(), [1, 2, 4], companion=EVERY_FIX)
    cs = companions(path, [1, 2, 4])
    watcher = BusWatcher(cs[1].scenario.swarm_id, list(companions.ports.values()))
    try:
        t = _mesh(list(cs.values()), watcher)
        assert cs[4].fly(t) and cs[4].node.decision.leader_sysid == 2
        cs[2].close_bus()                       # its session ends: the token is deleted
        # Vehicle time stands still: B2's last state is fresh, only liveliness says "gone".
        wait_for(lambda: 2 in cs[4].node.controller.gone, 3.0, "B4 to see B2's token vanish",
                 cs[4].step)
        cs[1].fly(t + 0.01)
        _sync(cs[4], [cs[1]])
        cs[4].fly(t + 0.02)
        assert cs[4].node.decision.leader_sysid == 1
        assert cs[4].node.controller.counters.leader_switches >= 1
    finally:
        watcher.close()


# --------------------------------------------------------------------- hostile payloads

def _raw_follow_target(sysid, seq, swarm, vel=(15.0, 0.0, 0.0), pos=(0.0, 100.0, -100.0),
                       time_ms=1_767_225_601_000):
    """A FOLLOW_TARGET frame built by hand, so it can carry what encode_state refuses."""
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=COMPANION_COMPID)
    custom = seq | (STATE_VERSION << 32) | (swarm_tag(swarm) << 40)
    msg = mav.follow_target_encode(time_ms, 3, 473977420, 85455940, 100.0, list(vel),
                                   list(pos), [0.0] * 4, [0.0] * 3, [0.0] * 3, custom)
    return bytes(msg.pack(mav))


def test_bad_payloads_dropped_counted_and_command_finite(tmp_path, companions):
    swarm = swarm_id()
    path = write_scenario(tmp_path / "s.toml", swarm, [1, 2])
    cs = companions(path, [2])
    b2 = cs[2]
    watcher = BusWatcher(swarm, list(companions.ports.values()))
    key1 = state_key(swarm, 1, FAR_CELL)
    try:
        def good(seq, t_s):
            return encode_state(VehicleState(1, seq, UTC_START_S + t_s, (0.0, 100.0, -100.0),
                                             (15.0, 0.0, 0.0), 47.3977, 8.5456, 100.0), swarm)
        # Until B2 holds a state of B1, the routes may not be up yet: repeat.
        seq = 0
        def got_one():
            nonlocal seq
            seq += 1
            watcher.put(key1, good(seq, 1.0 + seq * 0.001))
            b2.step()
            return b2.node.controller.counters.states_accepted >= 1
        wait_for(got_one, 5.0, "B2 to accept a valid state")
        accepted = b2.node.controller.counters.states_accepted
        held = b2.node.controller.peers[1].seq
        t_held = b2.node.controller.peers[1].time_utc_s - UTC_START_S
        bad = [os.urandom(n) for n in (0, 1, 7, 60, 300)]
        bad += [good(held + 10, t_held + 0.05)[:-1],                          # truncated
                encode_state(VehicleState(1, held + 11, UTC_START_S + t_held + 0.05, (0, 100, -100),
                                          (15, 0, 0), 47.3, 8.5, 100.0), "another_swarm"),
                _raw_follow_target(1, held + 12, swarm, vel=(math.nan, 0.0, 0.0)),
                _raw_follow_target(1, held + 13, swarm, vel=(math.inf, 0.0, 0.0)),
                _raw_follow_target(1, held + 14, swarm, vel=(900.0, 0.0, 0.0)),   # absurd speed
                _raw_follow_target(1, held + 15, swarm, pos=(2e6, 0.0, 0.0)),     # absurd position
                _raw_follow_target(3, held + 16, swarm)]            # sysid differs from the key
        for payload in bad:
            watcher.put(key1, payload)
        watcher.put(key1, good(held, t_held + 0.06))                          # a replay (same seq)
        watcher.put(key1, good(held - 1, t_held + 0.06))                      # out of order
        stale_before = b2.node.controller.counters.states_stale
        wait_for(lambda: b2.node.bus.counters["bus_dropped"] >= len(bad)
                 and b2.node.controller.counters.states_stale >= stale_before + 2,
                 5.0, "B2 to drop the bad payloads", b2.step)
        assert b2.node.bus.counters["bus_dropped"] == len(bad)
        assert b2.node.controller.counters.states_accepted == accepted
        assert b2.node.controller.peers[1].seq == held
        sp = b2.fly(t_held + 0.1)
        assert all(math.isfinite(v) for v in (sp.afx, sp.afy, sp.afz))
        assert b2.node.decision.leader_sysid == 1
        wait_for(lambda: (s := watcher.status(2)) is not None
                 and s.counters["bus_dropped"] == len(bad)
                 and s.counters["states_stale"] >= stale_before + 2, 5.0,
                 "the drops in B2's status", b2.step)
        status = watcher.status(2)
        assert status.role == "follower" and status.leader_sysid == 1
        assert math.isfinite(status.a_total_mps2)
    finally:
        watcher.close()


def test_as_arrays_keeps_every_field():
    """as_arrays builds the state field by field (speed): a field added to VehicleState
    must not be dropped on the way to the controller."""
    import dataclasses
    st = VehicleState(7, 99, 1_767_225_612.5, (1.0, -2.0, -100.0), (15.0, 0.5, -0.25), 47.4, 8.5,
                      100.0, valid=False, pos_sigma_m=2.5, turn_rate_rps=-0.125)
    names = [f.name for f in dataclasses.fields(VehicleState)]
    assert names == ["sysid", "seq", "time_utc_s", "pos_ned_m", "vel_ned_mps", "lat_deg",
                     "lon_deg", "alt_m", "valid", "pos_sigma_m", "turn_rate_rps"], \
        "a new field: pass it on in as_arrays"
    out = as_arrays(st)
    for f in dataclasses.fields(VehicleState):
        a, b = getattr(out, f.name), getattr(st, f.name)
        if f.name in ("pos_ned_m", "vel_ned_mps"):
            assert isinstance(a, np.ndarray) and a.dtype == float and tuple(a) == b
        else:
            assert a == b and type(a) is type(b), f.name
